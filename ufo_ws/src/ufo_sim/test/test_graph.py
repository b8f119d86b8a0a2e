"""sim_graph's command line (ufo_sim.graph): one --node EXECUTABLE --ros-args ... per node, the
sim last; a bad one or a bad node parameter is one line and exit code 2."""

import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from ufo_sim.graph import GraphArgumentError, graph_arguments, parse_graph_arguments

ROOT = Path(__file__).resolve().parents[4]


def test_the_demo_s_node_arguments_come_back_per_node():
    nodes = [('recorder', ['-p', 'output:=a.mcap', '-r', '__node:=calibration_recorder']),
             ('controller', ['--params-file', 'controller.yaml', '-p', 'use_sim_time:=true']),
             ('sim', ['-p', 'seed:=3', '-p', 'start_paused:=true'])]
    process_args, specs = parse_graph_arguments(graph_arguments(nodes))
    assert process_args == []
    assert specs == [(executable, ['--ros-args', *ros_args]) for executable, ros_args in nodes]
    process_args, _ = parse_graph_arguments(['--ros-args', '--log-level', 'warn',
                                             *graph_arguments(nodes)])
    assert process_args == ['--ros-args', '--log-level', 'warn']


@pytest.mark.parametrize('argv, expected', [
    ([], 'expected --node EXECUTABLE'),
    (['--node', 'talker', '--node', 'sim'], '--node talker: not a node of the sim graph'),
    (['--node', 'controller', '-p', 'x:=1', '--node', 'sim'],
     "--node controller: expected --ros-args after it, got '-p'"),
    (['--node', 'controller'], 'exactly one --node sim, the last one'),
    (['--node', 'sim', '--node', 'controller'], 'exactly one --node sim, the last one'),
    (['--node', 'sim', '--node', 'sim'], 'exactly one --node sim, the last one'),
    (['--node'], '--node: no executable given'),
    (['-p', 'x:=1', '--node', 'sim'], "expected --ros-args or --node, got '-p'"),
], ids=['nothing', 'unknown executable', 'no --ros-args', 'no sim', 'sim not last', 'two sims',
        'no executable', 'stray argument'])
def test_a_command_line_that_is_no_graph_is_refused_by_name(argv, expected):
    with pytest.raises(GraphArgumentError, match=expected):
        parse_graph_arguments(argv)


def test_a_bad_node_parameter_is_one_line_naming_the_node():
    result = subprocess.run(
        [str(ROOT / 'scripts' / 'run'), 'ufo_sim', 'sim_graph', '--node', 'controller',
         '--ros-args', '-p', 'control_rate:=5000.0', '--node', 'sim'],
        capture_output=True, text=True, timeout=60,
        env=dict(os.environ, ROS_DOMAIN_ID=os.environ.get('ROS_DOMAIN_ID', '0')))
    assert result.returncode == 2, result.stderr
    # pybullet prints its build time on stderr when imported: the refusal is the last line.
    assert result.stderr.strip().splitlines()[-1] == (
        'controller: parameter control_rate: 5000.0 is outside the allowed range '
        '[10.0, 1000.0]')
    assert 'Traceback' not in result.stderr + result.stdout


def test_the_graph_s_sim_time_nodes_share_one_clock_subscription():
    """share_clock: one /clock subscription for the sim-time nodes, and every one of their
    clocks follows it over DDS; a wall-clock node keeps its own time."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from ufo_sim.graph import share_clock

    def clock_subscriptions(node):
        return sum(subscription.msg_type is Clock for subscription in node.subscriptions)

    rclpy.init()
    try:
        sim_time = [Parameter('use_sim_time', value=True)]
        nodes = [Node(f'share_clock_{i}', parameter_overrides=sim_time) for i in range(3)]
        wall = Node('share_clock_wall')
        source = Node('share_clock_source')
        publisher = source.create_publisher(Clock, '/clock', 10)
        assert [clock_subscriptions(node) for node in nodes] == [1, 1, 1]
        time_source = share_clock([*nodes, wall])
        assert time_source is not None
        assert [clock_subscriptions(node) for node in nodes] == [1, 0, 0]
        executor = EventsExecutor()
        for node in (*nodes, wall, source):
            executor.add_node(node)
        message = Clock()
        message.clock.sec, message.clock.nanosec = 42, 500
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and any(
                node.get_clock().now().nanoseconds != 42_000_000_500 for node in nodes):
            publisher.publish(message)
            executor.spin_once(timeout_sec=0.05)
        assert [node.get_clock().now().nanoseconds for node in nodes] == [42_000_000_500] * 3
        assert wall.get_clock().now().nanoseconds > 1e18       # wall time, untouched
        assert share_clock(nodes[:1] + [wall]) is None          # one sim-time node: its own
        executor.shutdown()
        for node in (*nodes, wall, source):
            node.destroy_node()
    finally:
        rclpy.try_shutdown()


def _fly_in_one_process(direct: bool) -> list:
    """The sim and the controller nodes in one process on one executor, as sim_graph builds
    them, with (``direct``) or without the in-process hand-off: a 3 s lockstep run of platform A
    (ideal profile, seed 4) with the exact A-hat, armed and taken off at the pause at 1 s.
    Returns every /ufo/rotor_thrusts a separate reader took over DDS, [(stamp ns, thrusts)]."""
    import rclpy
    from ament_index_python.packages import get_package_share_directory
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import Trigger
    from ufo_common.core.modules import load_modules
    from ufo_msgs.msg import ConfigurationMatrix, RotorThrusts

    from ufo_control.controller_node import ControllerNode
    from ufo_sim.core.platform import build_model, load_platform, paper_platform_path
    from ufo_sim.graph import hand_off, share_clock
    from ufo_sim.sim_node import SimNode

    config = Path(get_package_share_directory('ufo_bringup')) / 'config'
    model = build_model(load_platform(paper_platform_path('A')),
                        load_modules(config / 'modules_paper.yaml'))
    rclpy.init()
    try:
        specs = [('controller', ['--ros-args', '--params-file', str(config / 'controller.yaml'),
                                 '-p', 'use_sim_time:=true', '-p', 'sensor_reliability:=reliable']),
                 ('sim', ['--ros-args', '--params-file', str(config / 'sim.yaml'), '-p',
                          'use_sim_time:=true', '-p', 'profile:=ideal', '-p', 'seed:=4', '-p',
                          'calibration_seconds:=0.0', '-p', 'duration:=3.0', '-p',
                          'pause_times:=[1.0]', '-p', 'discovery_settle:=0.2', '-p',
                          "wait_for_subscribers:=['/ufo/imu', '/ufo/mocap/pose']"])]
        controller = ControllerNode(cli_args=specs[0][1], use_global_arguments=False)
        sim = SimNode(cli_args=specs[1][1], use_global_arguments=False)
        nodes = [controller, sim]
        time_source = share_clock(nodes)     # noqa: F841 (held for the run)
        if direct:
            assert hand_off(specs, nodes)
        mission = Node('hand_off_mission')
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        mission.create_publisher(ConfigurationMatrix, '/ufo/config_matrix', latched).publish(
            ConfigurationMatrix(num_rotors=4, matrix=model.config_matrix.ravel().tolist(),
                                mass=model.mass, max_thrust=model.max_thrust.tolist()))
        thrusts = []
        mission.create_subscription(
            RotorThrusts, '/ufo/rotor_thrusts',
            lambda msg: thrusts.append((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                                        np.array(msg.thrust))),
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        clients = [mission.create_client(Trigger, name)
                   for name in ('/ufo/arm', '/ufo/takeoff', '/ufo/sim/resume')]

        def call_in_turn(remaining):        # arm, take off, resume: each once the last answered
            if remaining:
                future = remaining[0].call_async(Trigger.Request())
                future.add_done_callback(lambda _: call_in_turn(remaining[1:]))

        paused = []

        def on_clock(msg):
            if msg.clock.sec * 10**9 + msg.clock.nanosec > 999_000_000 and not paused:
                paused.append(msg.clock)                           # the pause at 1 s
                call_in_turn(clients)
        mission.create_subscription(Clock, '/clock', on_clock, 10)
        executor = EventsExecutor()
        for node in (*nodes, mission):
            executor.add_node(node)
        for client in clients:
            assert client.wait_for_service(timeout_sec=10.0)
        sim.run(executor)
        deadline = time.monotonic() + 5.0       # the last commands still on their way
        while len(thrusts) < sim.commands_received and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        for node in (mission, sim, controller):
            node.destroy_node()
        return thrusts
    finally:
        rclpy.try_shutdown()


def test_the_in_process_hand_off_flies_the_commands_of_the_dds_path():
    """hand_off (sim_graph's default): the controller takes /ufo/imu and mocap, and the sim
    the commands, as direct calls; the commands, which another reader still takes over DDS,
    are those of the DDS path bit for bit, in flight (the take-off at 1 s)."""
    direct, over_dds = _fly_in_one_process(True), _fly_in_one_process(False)
    # 3 s at 150 Hz: 450 ticks (the answer to the last sample, which no tick waits for, may be
    # left untaken over DDS when the run ends)
    assert len(direct) >= 450 and len(over_dds) >= 450
    direct, over_dds = direct[:450], over_dds[:450]
    assert [stamp for stamp, _ in direct] == [stamp for stamp, _ in over_dds]
    assert all(np.array_equal(a, b) for (_, a), (_, b) in zip(direct, over_dds))
    assert max(float(np.max(thrust)) for _, thrust in direct) > 1.0      # N: flying


def test_the_hand_off_leaves_a_controller_remapped_elsewhere_on_dds():
    """hand_off connects the controller only when it reads the sim's /ufo/imu and mocap and
    writes the /ufo/rotor_thrusts the sim reads: remapped elsewhere, both stay on DDS."""
    import rclpy

    from ufo_control.controller_node import ControllerNode
    from ufo_sim.graph import hand_off
    from ufo_sim.sim_node import SimNode

    rclpy.init()
    try:
        sim = SimNode(cli_args=['--ros-args', '-p', 'calibration_seconds:=0.0'],
                      use_global_arguments=False)
        specs = [('controller', []), ('sim', [])]
        remapped = ControllerNode(cli_args=['--ros-args', '-r', 'imu:=other/imu'],
                                  use_global_arguments=False)
        assert remapped.hand_off_topics[0] == '/ufo/other/imu'
        assert hand_off(specs, [remapped, sim]) is False
        controller = ControllerNode(use_global_arguments=False)
        subscriptions = len(list(controller.subscriptions))
        assert len(list(remapped.subscriptions)) == subscriptions  # none dropped
        assert hand_off(specs, [controller, sim]) is True
        assert len(list(controller.subscriptions)) == subscriptions - 2  # imu, mocap
        for node in (remapped, controller, sim):
            node.destroy_node()
    finally:
        rclpy.try_shutdown()


def _calibrate_in_one_process(direct_modules: bool) -> list:
    """The sim, the controller (handed off) and the aggregator in one process on one executor,
    the module IMUs handed to the aggregator (``direct_modules``) or over DDS: 3.5 s of the
    calibration phase, lockstep, platform A (ideal profile, seed 2). Returns every
    /ufo/imu_set a separate reader took over DDS, [(stamp ns, stamps, gyro, accel)]."""
    import rclpy
    from ament_index_python.packages import get_package_share_directory
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from ufo_common.qos import topic_qos
    from ufo_common.topics import IMU_SET
    from ufo_msgs.msg import ImuSet

    from ufo_control.controller_node import ControllerNode
    from ufo_estimation.imu_aggregator_node import ImuAggregatorNode
    from ufo_sim.graph import hand_off, hand_off_module_imus, share_clock
    from ufo_sim.sim_node import SimNode

    config = Path(get_package_share_directory('ufo_bringup')) / 'config'
    rclpy.init()
    try:
        specs = [('imu_aggregator', ['--ros-args', '-p', 'use_sim_time:=true',
                                     '-p', 'reliability:=reliable']),
                 ('controller', ['--ros-args', '--params-file', str(config / 'controller.yaml'),
                                 '-p', 'use_sim_time:=true', '-p', 'sensor_reliability:=reliable']),
                 ('sim', ['--ros-args', '--params-file', str(config / 'sim.yaml'), '-p',
                          'use_sim_time:=true', '-p', 'profile:=ideal', '-p', 'seed:=2', '-p',
                          'calibration_seconds:=3.5', '-p', 'duration:=3.5', '-p',
                          'discovery_settle:=0.2', '-p', "wait_for_subscribers:=['/ufo/imu']"])]
        nodes = [ImuAggregatorNode(cli_args=specs[0][1], use_global_arguments=False),
                 ControllerNode(cli_args=specs[1][1], use_global_arguments=False),
                 SimNode(cli_args=specs[2][1], use_global_arguments=False)]
        time_source = share_clock(nodes)     # noqa: F841 (held for the run)
        assert hand_off(specs, nodes)
        if direct_modules:
            assert hand_off_module_imus(specs, nodes)
        reader = Node('module_hand_off_reader')
        sets = []
        reader.create_subscription(
            ImuSet, '/ufo/imu_set',
            lambda msg: sets.append((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                                     np.array(msg.stamps), np.array(msg.angular_velocity),
                                     np.array(msg.linear_acceleration))),
            topic_qos(IMU_SET))
        executor = EventsExecutor()
        for node in (*nodes, reader):
            executor.add_node(node)
        nodes[-1].run(executor)
        executor.spin_once(timeout_sec=0.2)
        executor.shutdown()
        for node in (reader, *reversed(nodes)):
            node.destroy_node()
        return sets
    finally:
        rclpy.try_shutdown()


def test_the_module_imus_handed_to_the_aggregator_give_the_sets_of_the_dds_path():
    """hand_off_module_imus (sim_graph's default): the aggregator handles each module IMU
    sample at its publication; the sets another reader takes over DDS are those of the DDS
    path bit for bit."""
    direct, over_dds = _calibrate_in_one_process(True), _calibrate_in_one_process(False)
    assert len(direct) >= 340       # 3.5 s of 10 ms sets (the hand motion from 3 s)
    assert len(direct) == len(over_dds)
    for a, b in zip(direct, over_dds):
        assert a[0] == b[0] and all(np.array_equal(x, y) for x, y in zip(a[1:], b[1:]))


def test_the_module_hand_off_leaves_an_aggregator_remapped_elsewhere_on_dds():
    """hand_off_module_imus connects the aggregator only when it reads the module IMU topics
    the sim writes: remapped elsewhere, it keeps its subscriptions."""
    import rclpy

    from ufo_estimation.imu_aggregator_node import ImuAggregatorNode
    from ufo_sim.graph import hand_off_module_imus
    from ufo_sim.sim_node import SimNode

    rclpy.init()
    try:
        sim = SimNode(cli_args=['--ros-args', '-p', 'calibration_seconds:=0.0'],
                      use_global_arguments=False)
        specs = [('imu_aggregator', []), ('sim', [])]
        remapped = ImuAggregatorNode(cli_args=['--ros-args', '-r', '__ns:=/other'],
                                     use_global_arguments=False)
        assert remapped.hand_off_topics[0] == '/other/module_0/imu'
        assert hand_off_module_imus(specs, [remapped, sim]) is False
        aggregator = ImuAggregatorNode(use_global_arguments=False)
        subscriptions = len(list(aggregator.subscriptions))
        assert len(list(remapped.subscriptions)) == subscriptions  # none dropped
        assert hand_off_module_imus(specs, [aggregator, sim]) is True
        assert len(list(aggregator.subscriptions)) == subscriptions - 5  # modules 0..4
        for node in (remapped, aggregator, sim):
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
