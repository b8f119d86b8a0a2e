"""sim_graph's command line (ufo_sim.graph): one --node EXECUTABLE --ros-args ... per node, the
sim last; a bad one or a bad node parameter is one line and exit code 2."""

import os
import subprocess
from pathlib import Path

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
    import time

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
