"""The controller node in-process over real DDS: arming rules, the lockstep answer, failsafe."""

import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger
from ufo_msgs.msg import ConfigurationMatrix, ControllerState, FlightEvent, RotorThrusts

from ufo_control.controller_node import ControllerNode

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
sys.path.insert(0, str(Path(__file__).parent))
from flight_inputs import A_CAD  # noqa: E402


class Harness(Node):
    """Plays sim and ground station: publishes IMU, mocap, A-hat; records thrusts and state."""

    def __init__(self):
        super().__init__('controller_test_harness')
        self.imu_pub = self.create_publisher(Imu, '/ufo/imu', 10)
        self.mocap_pub = self.create_publisher(PoseStamped, '/ufo/mocap/pose', 10)
        self.config_pub = self.create_publisher(ConfigurationMatrix, '/ufo/config_matrix', LATCHED)
        self.thrusts = {}
        self.modes = []
        self.create_subscription(RotorThrusts, '/ufo/rotor_thrusts', self._on_thrust, 10)
        self.create_subscription(ControllerState, '/ufo/controller/state',
                                 lambda m: self.modes.append(m.mode), 10)
        self.clients_ = {name: self.create_client(Trigger, name)
                         for name in ('/ufo/arm', '/ufo/takeoff', '/ufo/land')}

    def _on_thrust(self, msg):
        self.thrusts[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = \
            np.array(msg.thrust)


@pytest.fixture()
def graph():
    rclpy.init()
    controller = ControllerNode()
    harness = Harness()
    executor = SingleThreadedExecutor()
    executor.add_node(controller)
    executor.add_node(harness)
    yield controller, harness, executor
    executor.shutdown()
    controller.destroy_node()
    harness.destroy_node()
    rclpy.shutdown()


def spin_until(executor, condition, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    return condition()


def call(executor, harness, name):
    client = harness.clients_[name]
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    assert spin_until(executor, future.done)
    return future.result()


def publish_imu(harness, t):
    msg = Imu()
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
    msg.orientation.w = 1.0
    msg.linear_acceleration.z = 9.81
    harness.imu_pub.publish(msg)
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def publish_mocap(harness, t, z=0.05):
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
    msg.pose.position.z = z
    msg.pose.orientation.w = 1.0
    harness.mocap_pub.publish(msg)


def publish_config(harness, matrix=A_CAD, n=4):
    msg = ConfigurationMatrix()
    msg.num_rotors = n
    msg.matrix = matrix.ravel().tolist()
    msg.mass = 0.98
    msg.max_thrust = [6.5] * n
    harness.config_pub.publish(msg)


def feed(executor, harness, t0, steps, mocap=True, z=0.05):
    """150 Hz IMU with 75 Hz mocap; returns the stamps (ns) of the IMU samples."""
    stamps = []
    for k in range(steps):
        t = t0 + k / 150.0
        if mocap and k % 2 == 0:
            publish_mocap(harness, t - 0.1, z)
        stamps.append(publish_imu(harness, t))
        spin_until(executor, lambda: stamps[-1] in harness.thrusts, timeout=2.0)
    return stamps


def test_refuses_to_arm_without_a_hat(graph):
    controller, harness, executor = graph
    feed(executor, harness, 10.0, 10)
    response = call(executor, harness, '/ufo/arm')
    assert not response.success
    assert 'A-hat' in response.message


def test_rejects_a_malformed_a_hat(graph):
    controller, harness, executor = graph
    publish_config(harness, matrix=np.ones((4, 3)), n=4)
    spin_until(executor, lambda: False, timeout=0.3)
    feed(executor, harness, 10.0, 10)
    assert not call(executor, harness, '/ufo/arm').success


def test_answers_every_sample_with_zero_thrust_while_disarmed(graph):
    controller, harness, executor = graph
    publish_config(harness)
    stamps = feed(executor, harness, 10.0, 30)
    assert all(stamp in harness.thrusts for stamp in stamps)
    assert all(np.all(harness.thrusts[s] == 0.0) for s in stamps)


@pytest.mark.parametrize('field', ['angular_velocity', 'linear_acceleration'])
def test_a_non_finite_imu_sample_is_dropped_and_the_next_one_answered(graph, field):
    controller, harness, executor = graph
    publish_config(harness)
    feed(executor, harness, 10.0, 5)
    bad = Imu()
    bad.header.stamp.sec, bad.header.stamp.nanosec = 10, 500_000_000
    bad.orientation.w = 1.0
    bad.linear_acceleration.z = 9.81
    getattr(bad, field).y = float('nan')
    harness.imu_pub.publish(bad)
    assert not spin_until(executor, lambda: 10_500_000_000 in harness.thrusts, timeout=0.5)
    good = publish_imu(harness, 10.6)
    assert spin_until(executor, lambda: good in harness.thrusts)


def test_arm_takeoff_commands_finite_thrusts_near_hover(graph):
    controller, harness, executor = graph
    publish_config(harness)
    feed(executor, harness, 10.0, 20)
    assert call(executor, harness, '/ufo/arm').success
    assert call(executor, harness, '/ufo/takeoff').success
    stamps = feed(executor, harness, 10.0 + 20 / 150.0, 60)
    thrusts = np.array([harness.thrusts[s] for s in stamps])
    assert thrusts.shape == (60, 4)
    assert np.all(np.isfinite(thrusts)) and np.all(thrusts >= 0.0) and np.all(thrusts <= 6.5)
    # A_cad row 1 is 1/m: hover needs sum T = g / 1.02 = 9.6 N; take-off starts near it
    assert 6.0 < thrusts[-1].sum() < 14.0


def test_stale_mocap_in_flight_triggers_the_failsafe(graph):
    controller, harness, executor = graph
    publish_config(harness)
    feed(executor, harness, 10.0, 20)
    assert call(executor, harness, '/ufo/arm').success
    assert call(executor, harness, '/ufo/takeoff').success
    feed(executor, harness, 10.0 + 20 / 150.0, 30)
    feed(executor, harness, 10.0 + 50 / 150.0, 150, mocap=False)  # 1 s without mocap
    assert spin_until(executor, lambda: 'failsafe' in harness.modes)
    assert controller.failsafe_count == 1
    assert not call(executor, harness, '/ufo/land').success  # already landing by failsafe


def test_every_event_kind_leaves_the_node_alive_and_ends_in_zero_thrust():
    """Refusal (warning), commands and mode changes (info), failsafe (error), the failsafe's end
    (warning), a landing (info), then another failsafe: rclpy raises when one call site changes
    severity, so each of these once killed the node in the air."""
    rclpy.init()
    controller = ControllerNode(parameter_overrides=[
        Parameter('mission.takeoff_duration', value=0.6),
        Parameter('mission.hover_position', value=[0.0, 0.0, 0.1]),
        Parameter('mission.landing_duration', value=0.5),
        Parameter('failsafe.disarm_after', value=0.0)])
    harness = Harness()
    events = []
    harness.create_subscription(FlightEvent, '/ufo/flight_events', events.append, 100)
    executor = SingleThreadedExecutor()
    executor.add_node(controller)
    executor.add_node(harness)
    try:
        t = 10.0
        feed(executor, harness, t, 10)
        assert not call(executor, harness, '/ufo/arm').success          # no A-hat: refusal
        publish_config(harness)
        spin_until(executor, lambda: controller._flight.controller is not None)
        for flight in range(2):
            t += 10 / 150.0
            feed(executor, harness, t, 10)
            assert call(executor, harness, '/ufo/arm').success
            assert call(executor, harness, '/ufo/takeoff').success
            t += 10 / 150.0
            feed(executor, harness, t, 120)                               # take-off -> hover
            t += 120 / 150.0
            if flight == 0:
                assert call(executor, harness, '/ufo/land').success
                stamps = feed(executor, harness, t, 120)                  # landed: disarmed
            else:
                stamps = feed(executor, harness, t, 240, mocap=False)     # failsafe, its end
            t += len(stamps) / 150.0
        assert controller.failsafe_count == 1
        assert controller._flight.mode == 'disarmed'
        assert np.all(harness.thrusts[stamps[-1]] == 0.0)
        assert spin_until(executor, lambda: {'refusal', 'command', 'mode', 'failsafe'}
                          <= {e.kind for e in events})
        assert {e.level for e in events} == {'info', 'warning', 'error'}
    finally:
        executor.shutdown()
        controller.destroy_node()
        harness.destroy_node()
        rclpy.shutdown()


def test_diagnostics_are_published_and_an_upset_stops_the_motors(graph):
    """/diagnostics from the supervisor, and a crash cut-off through the real node: an IMU that
    reports the vehicle upside down in flight gets zero thrust within the upset time."""
    from diagnostic_msgs.msg import DiagnosticArray
    controller, harness, executor = graph
    diagnostics, events = [], []
    harness.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
    harness.create_subscription(FlightEvent, '/ufo/flight_events', events.append, 100)
    publish_config(harness)
    t = 10.0
    feed(executor, harness, t, 20)
    assert call(executor, harness, '/ufo/arm').success
    assert call(executor, harness, '/ufo/takeoff').success
    t += 20 / 150.0
    feed(executor, harness, t, 30)
    t += 30 / 150.0
    stamps = []
    for k in range(90):                                    # 0.6 s upside down
        msg = Imu()
        tk = t + k / 150.0
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(tk), int(round((tk % 1) * 1e9))
        msg.orientation.x = 1.0                            # 180 deg about x
        msg.linear_acceleration.z = 9.81
        if k % 2 == 0:
            publish_mocap(harness, tk - 0.1)
        harness.imu_pub.publish(msg)
        stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        spin_until(executor, lambda: stamps[-1] in harness.thrusts, timeout=2.0)
    assert harness.thrusts[stamps[0]].any()
    cut = next(k for k, s in enumerate(stamps) if not harness.thrusts[s].any())
    assert cut / 150.0 <= 0.35
    assert controller._flight.mode == 'disarmed'
    assert spin_until(executor, lambda: any(e.kind == 'crash' for e in events))
    assert spin_until(executor, lambda: any(
        {v.key for v in d.status[0].values} >= {'mocap_age_s', 'mocap_rejected_gate',
                                                'mocap_frozen', 'imu_age_s', 'tilt_deg',
                                                'mode', 'last_decision'}
        and 'upset' in {v.key: v.value for v in d.status[0].values}['last_decision']
        for d in diagnostics), timeout=3.0)
