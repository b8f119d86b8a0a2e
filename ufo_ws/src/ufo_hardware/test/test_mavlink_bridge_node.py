"""The mavlink_bridge as a process (./scripts/run) against real MAVLink peers over UDP loopback: a
pymavlink flight-controller stand-in, directly and through MAVProxy; bad input; heartbeat and
IMU loss; the .tlog it records, replayed into a second bridge."""

import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Imu
from ufo_msgs.msg import RotorThrusts

from ufo_hardware.core.mavlink_link import LinkConfigError, read_tlog
from ufo_hardware.mavlink_bridge_node import open_link, read_signing_key

os.environ['MAVLINK20'] = '1'
from pymavlink import mavutil  # noqa: E402  (after MAVLINK20: the stand-in speaks MAVLink 2)
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from fc_stand_in import (  # noqa: E402
    ACCEL_FRD,
    GYRO_FRD,
    RPY_NED,
    UNSAFE_DEFAULTS,
    SAFE_PARAMETERS,
    FcStandIn,
)

ROOT = Path(__file__).resolve().parents[4]
RUN = ROOT / 'scripts' / 'run'
MAX_THRUST = 6.5                  # N, config/thrust_curve_paper.yaml: u = sqrt(T / 6.5)
RELIABLE = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


class Harness(Node):
    """The ROS side: the controller's /ufo/rotor_thrusts and the mocap; reads /ufo/imu and
    /diagnostics."""

    def __init__(self):
        super().__init__('mavlink_bridge_test_harness')
        self.thrust_pub = self.create_publisher(RotorThrusts, '/ufo/rotor_thrusts', RELIABLE)
        self.mocap_pub = self.create_publisher(PoseStamped, '/ufo/mocap/pose',
                                               qos_profile_sensor_data)
        self.imu = []                          # (time.time_ns() at arrival, Imu)
        self.diagnostics = []
        self.create_subscription(Imu, '/ufo/imu', lambda m: self.imu.append((time.time_ns(), m)),
                                 QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE))
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.diagnostics.append(m), 10)
        self.sent = {}                         # stamp ns -> thrusts of each command published

    def publish_thrust(self, thrust, stamp_ns=None):
        msg = RotorThrusts()
        stamp_ns = time.time_ns() if stamp_ns is None else stamp_ns
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.thrust = [float(v) for v in thrust]
        self.thrust_pub.publish(msg)
        self.sent[stamp_ns // 1000] = np.asarray(thrust, dtype=float)

    def last_diagnostic(self):
        if not self.diagnostics:
            return {}
        status = self.diagnostics[-1].status[0]
        values = {kv.key: kv.value for kv in status.values}
        values['level'], values['message'] = status.level, status.message
        return values


@pytest.fixture()
def ros():
    rclpy.init()
    harness = Harness()
    executor = SingleThreadedExecutor()
    executor.add_node(harness)
    yield harness, executor
    executor.shutdown()
    harness.destroy_node()
    rclpy.shutdown()


def start_bridge(tmp_path, name, *params):
    args = [str(RUN), 'ufo_hardware', 'mavlink_bridge', '--ros-args']
    for param in params:
        args += ['-p', param]
    log = open(tmp_path / f'{name}.log', 'w')
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path)


def stop_process(process, timeout=10.0):
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def spin_for(executor, seconds, every=None):
    """Spin ``seconds``; call every[1](t) each every[0] s on a fixed schedule (catching up
    after a stall), t the scheduled wall-clock time in ns."""
    wall, start = time.time_ns(), time.monotonic()
    end, next_call = start + seconds, start
    while time.monotonic() < end:
        if every is not None and time.monotonic() >= next_call:
            every[1](wall + int((next_call - start) * 1e9))
            next_call += every[0]
        executor.spin_once(timeout_sec=0.0005 if every else 0.01)


def spin_until(executor, condition, timeout):
    end = time.monotonic() + timeout
    while not condition() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
    return condition()


class ThrustPattern:
    """150 Hz commands sweeping each rotor over [0, 6.5] N at its own phase, each stamped with
    its scheduled time: the commands' time_usec then tells which input the FC got, whatever
    this (loaded) test process's own stalls did to arrival times."""

    def __init__(self, harness, num_rotors=4):
        self.harness, self.k, self.n = harness, 0, num_rotors

    def __call__(self, stamp_ns):
        phases = np.arange(self.n) * 0.7 + self.k * 0.05
        self.harness.publish_thrust(0.5 * MAX_THRUST * (1.0 + np.sin(phases)), stamp_ns)
        self.k += 1


def commands_between(stand_in, start, end):
    """Commands the FC received for thrusts stamped in [start, end] (wall clock s)."""
    return [(m.time_usec * 1e-6, m) for _, m in stand_in.of_type('SET_ACTUATOR_CONTROL_TARGET')
            if start <= m.time_usec * 1e-6 <= end]


def follow_for_two_seconds(executor, stand_in, harness, publish):
    """Publish thrusts at 150 Hz for 2 s; the commands the stand-in got in the middle 1.6 s come
    at >= 140 Hz with the documented mapping. Returns the start, time.time() s."""
    start = time.time()
    spin_for(executor, 2.0, every=(1.0 / 150.0, publish))
    spin_for(executor, 0.2)
    commands = commands_between(stand_in, start + 0.2, start + 1.8)
    assert len(commands) / 1.6 >= 140.0
    check_mapping(harness, commands)
    return start


def disarm_and_rearm(executor, stand_in, pattern):
    """The FC reports disarmed (its next 1 Hz HEARTBEAT ends the bridge's latch), then armed
    again: commands reach it from the first HEARTBEAT that says so. Returns the monotonic time
    of the new arm (s)."""
    stand_in.armed = False
    disarmed = time.time()
    spin_for(executor, 1.3, every=(1.0 / 150.0, pattern))
    stand_in.armed = True
    rearmed, rearmed_monotonic = time.time(), time.monotonic()
    spin_for(executor, 1.3, every=(1.0 / 150.0, pattern))
    assert commands_between(stand_in, disarmed, math.inf)
    assert commands_between(stand_in, rearmed, math.inf)
    return rearmed_monotonic


def check_mapping(harness, commands):
    """Every command is the documented map of one published thrust array: controls[k] =
    sqrt(T_{k+1} / 6.5 N), controls[4:8] = 0, group 0, to system 1."""
    assert commands
    for _, message in commands:
        assert message.group_mlx == 0 and message.target_system == 1
        thrust = harness.sent[message.time_usec]
        np.testing.assert_allclose(message.controls[:4], np.sqrt(thrust / MAX_THRUST),
                                   atol=2e-7)
        assert list(message.controls[4:]) == [0.0] * 4


def check_imu_sample(msg):
    """/ufo/imu in FLU/ENU, checked against scipy's rotations (independent of the bridge)."""
    assert msg.header.frame_id == 'module_0'
    r_ned_frd = Rotation.from_euler('ZYX', RPY_NED[::-1]).as_matrix()
    swap = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    expected = swap @ r_ned_frd @ np.diag([1.0, -1.0, -1.0])
    q = msg.orientation
    np.testing.assert_allclose(Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix(), expected,
                               atol=1e-6)
    w, a = msg.angular_velocity, msg.linear_acceleration
    np.testing.assert_allclose([w.x, w.y, w.z], GYRO_FRD * [1, -1, -1], atol=1e-6)
    np.testing.assert_allclose([a.x, a.y, a.z], ACCEL_FRD * [1, -1, -1], atol=1e-5)


def test_bridge_with_fc_stand_in_bad_input_failsafe_and_tlog(ros, tmp_path):
    harness, executor = ros
    port = free_udp_port()
    stand_in = FcStandIn(f'udpin:127.0.0.1:{port}')
    stand_in.start()
    tlog = tmp_path / 'live.tlog'
    bridge = start_bridge(tmp_path, 'bridge', f'fcu_url:=udpout:127.0.0.1:{port}',
                          f'tlog_path:={tlog}')
    try:
        assert spin_until(executor, lambda: len(harness.imu) > 20, 20.0), \
            (tmp_path / 'bridge.log').read_text()
        assert spin_until(executor, lambda: harness.last_diagnostic().get(
            'timesync_converged') == 'True', 5.0)
        # The bridge's heartbeats (onboard controller, MAVLink 2) and its stream requests.
        heartbeats = [m for _, m in stand_in.of_type('HEARTBEAT')]
        assert heartbeats and heartbeats[0].type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        assert heartbeats[0].get_srcComponent() == mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
        requested = {int(m.param1): m.param2 for _, m in stand_in.of_type('COMMAND_LONG')
                     if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
        assert requested == pytest.approx({105: 1e6 / 150, 31: 1e6 / 150})
        harness.imu.clear()

        # 2 s of 150 Hz commands and 75 Hz mocap; bad input in between.
        pattern = ThrustPattern(harness)
        bad_stamps = []

        def tick(stamp_ns):
            pattern(stamp_ns)
            if pattern.k % 2 == 0:
                pose = PoseStamped()
                pose.header.stamp = harness.get_clock().now().to_msg()
                pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = 1.0, 2.0, 0.5
                pose.pose.orientation.w = 1.0
                harness.mocap_pub.publish(pose)
            if pattern.k % 25 == 0:
                harness.publish_thrust([1.0, 2.0, 3.0], stamp_ns + 1000)         # wrong length
                harness.publish_thrust([1.0, math.nan, 1.0, 1.0], stamp_ns + 2000)  # non-finite
                bad_stamps.extend([stamp_ns // 1000 + 1, stamp_ns // 1000 + 2])
                other = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
                stand_in.send_raw(mavlink.MAVLink_highres_imu_message(
                    0, 99.0, 99.0, 99.0, 9.0, 9.0, 9.0, 0, 0, 0, 0, 0, 0, 0, 0).pack(other))
                stand_in.send_raw(b'\xfd\x09garbage bytes \x00\xff' * 3)

        start = follow_for_two_seconds(executor, stand_in, harness, tick)
        sent_stamps = {m.time_usec for _, m in stand_in.of_type('SET_ACTUATOR_CONTROL_TARGET')}
        assert bad_stamps and not sent_stamps & set(bad_stamps)
        assert all(first == 0xFD for _, _, first in stand_in.received if first is not None)
        # VISION_POSITION_ESTIMATE at 37.5 Hz (75 Hz mocap, at most 50 Hz), in NED.
        vision = [m for _, m in stand_in.of_type('VISION_POSITION_ESTIMATE')
                  if start + 0.2 <= m.usec * 1e-6 <= start + 1.8]
        assert 30.0 <= len(vision) / 1.6 <= 50.0
        assert (vision[0].x, vision[0].y, vision[0].z) == pytest.approx((2.0, 1.0, -0.5))
        assert vision[0].yaw == pytest.approx(math.pi / 2)
        # /ufo/imu: every sample in FLU/ENU, no value from system 7, stamped in ROS time (the
        # harness's own delay under load is in arrival - stamp: a median and a loose bound).
        assert len(harness.imu) / 2.2 >= 100.0
        delays = []
        for arrival_ns, msg in harness.imu:
            check_imu_sample(msg)
            delays.append(arrival_ns - (msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec))
        assert min(delays) > -5e6 and np.median(delays) < 20e6 and max(delays) < 500e6
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in harness.imu]
        assert all(np.diff(stamps) > 0)
        spin_until(executor, lambda: int(harness.last_diagnostic().get(
            'dropped_thrust_non_finite', 0)) >= len(bad_stamps) // 2, 2.0)
        diag = harness.last_diagnostic()
        assert int(diag['bad_data']) > 0 and int(diag['dropped_other_system']) > 0
        # Counted (the subscription is best effort: allow a lost sample under load).
        for key in ('dropped_thrust_wrong_length', 'dropped_thrust_non_finite'):
            assert 0.8 * len(bad_stamps) // 2 <= int(diag[key]) <= len(bad_stamps) // 2
        assert diag['armed'] == 'True' and diag['mode'] == 'OFFBOARD'
        links = [{kv.key: kv.value for kv in m.status[0].values}['link']
                 for m in harness.diagnostics]
        assert 'up' in links

        # IMU stream stale (heartbeats go on): no command after imu_timeout (0.2 s), and none
        # when it returns while the FC is armed (PX4 would restart the motors): only after the
        # FC reported disarmed.
        stand_in.imu_on = False
        pause = time.time()
        spin_for(executor, 0.7, every=(1.0 / 150.0, pattern))
        assert not commands_between(stand_in, pause + 0.3, pause + 0.7)
        stand_in.imu_on = True
        back = time.time()
        spin_for(executor, 1.5, every=(1.0 / 150.0, pattern))
        assert not commands_between(stand_in, back, math.inf)
        diag = harness.last_diagnostic()
        assert diag['link'] == 'latched' and 'until it reports disarmed' in diag['reason']
        assert int(diag['withheld_latched']) > 0
        disarm_and_rearm(executor, stand_in, pattern)

        # Heartbeats stop: commands go on to 3 s after the last one and stop before 3.5 s.
        stand_in.heartbeat_on = False
        spin_for(executor, 0.05)
        last_heartbeat = stand_in.heartbeats_sent[-1]
        spin_for(executor, 4.0, every=(1.0 / 150.0, pattern))
        flowing = commands_between(stand_in, last_heartbeat, math.inf)
        assert 2.4 < flowing[-1][0] - last_heartbeat < 3.5
        diag = harness.last_diagnostic()
        assert diag['link'] == 'lost' and 'no HEARTBEAT' in diag['reason']
        assert diag['level'] == DiagnosticStatus.ERROR
        # Heartbeats back, still armed: the streams are asked for again, commands stay
        # withheld until the FC reports disarmed.
        requests_before = len(stand_in.of_type('COMMAND_LONG'))
        stand_in.heartbeat_on = True
        back = time.time()
        spin_for(executor, 1.5, every=(1.0 / 150.0, pattern))
        assert len(stand_in.of_type('COMMAND_LONG')) >= requests_before + 2
        assert not commands_between(stand_in, back, math.inf)
        assert harness.last_diagnostic()['link'] == 'latched'
        disarm_and_rearm(executor, stand_in, pattern)
    finally:
        stop_process(bridge)
        stand_in.stop()
    assert bridge.returncode == 0, (tmp_path / 'bridge.log').read_text()

    # The .tlog holds both directions, in MAVLink 2.
    frames = read_tlog(tlog).frames
    sources = {(frame[5], frame[6]) for _, frame in frames}
    assert (1, 191) in sources and (1, 1) in sources and (7, 1) in sources
    live = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in harness.imu]

    # Replayed into a second bridge, it gives the same /ufo/imu samples, stamps included.
    harness.imu.clear()
    replay = start_bridge(tmp_path, 'replay', f'replay_tlog:={tlog}', 'replay_rate:=4.0')
    try:
        spin_until(executor, lambda: len(harness.imu) > 20, 15.0)
        spin_until(executor, lambda: 'replay finished' in (tmp_path / 'replay.log').read_text(),
                   10.0)
        spin_for(executor, 0.3)
    finally:
        stop_process(replay)
    # Equal to the microsecond the .tlog keeps its receive times in.
    replayed = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: m for _, m in harness.imu}
    replayed_stamps = np.array(sorted(replayed))
    matched = 0
    for stamp in live:
        nearest = replayed_stamps[np.argmin(np.abs(replayed_stamps - stamp))]
        if abs(nearest - stamp) <= 2000:
            matched += 1
            check_imu_sample(replayed[nearest])
    assert matched >= 0.95 * len(live)


def test_bridge_sends_nothing_to_an_fc_with_unsafe_parameters(ros, tmp_path):
    """require_safe_parameters (default true): PX4's default NAV_RCL_ACT (Return) withholds
    every actuator command, and /diagnostics names the parameter."""
    harness, executor = ros
    port = free_udp_port()
    stand_in = FcStandIn(f'udpin:127.0.0.1:{port}',
                         params={**SAFE_PARAMETERS, 'NAV_RCL_ACT': UNSAFE_DEFAULTS['NAV_RCL_ACT']})
    stand_in.start()
    # the subject is the parameter check: on a loaded machine a 0.2 s stall of the stand-in's
    # IMU stream latched a link loss (it reports armed), and that message took the diagnostic
    bridge = start_bridge(tmp_path, 'bridge', f'fcu_url:=udpout:127.0.0.1:{port}',
                          'imu_timeout:=2.0')
    try:
        assert spin_until(executor, lambda: len(harness.imu) > 20, 20.0), \
            (tmp_path / 'bridge.log').read_text()
        assert spin_until(executor, lambda: harness.last_diagnostic().get('parameters') ==
                          'unsafe', 5.0)
        pattern = ThrustPattern(harness)

        def tick(stamp_ns):
            pattern(stamp_ns)
            if pattern.k % 4 == 0:             # mocap captured 200 ms before it is published
                pose = PoseStamped()
                stamp = harness.get_clock().now().nanoseconds - 200_000_000
                pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                pose.pose.orientation.w = 1.0
                harness.mocap_pub.publish(pose)

        spin_for(executor, 1.5, every=(1.0 / 150.0, tick))
        spin_until(executor, lambda: harness.last_diagnostic().get(
            'mocap_age_ms_p50', 'nan') != 'nan', 2.0)
        diag = harness.last_diagnostic()
        assert not stand_in.of_type('SET_ACTUATOR_CONTROL_TARGET')
        # Vision is stamped with its send time (the stand-in's TIMESYNC requests answered on
        # the way): much closer to its arrival than the 200 ms old capture; the age is reported.
        with stand_in.lock:
            arrivals = [(t, m) for t, m, _ in stand_in.received
                        if m.get_type() == 'VISION_POSITION_ESTIMATE']
        lags = [time.time() - (time.monotonic() - t) - m.usec * 1e-6 for t, m in arrivals]
        assert len(lags) > 10 and np.median(lags) < 0.1
        assert float(diag['mocap_age_ms_p50']) >= 200.0
        assert [m for _, m in stand_in.of_type('TIMESYNC') if m.tc1 != 0]
        assert stand_in.timesync_answers
        assert 'NAV_RCL_ACT = 2' in diag['parameters_unsafe']
        assert diag['level'] == DiagnosticStatus.ERROR and 'NAV_RCL_ACT' in diag['message']
        assert int(diag['withheld_parameters_unsafe']) > 100
    finally:
        stop_process(bridge)
        stand_in.stop()


def test_link_dropout_while_armed_withholds_until_disarmed(ros, tmp_path):
    """The link gone both ways for 4 s while armed, then back with the FC still armed: no
    command reaches it until it reports disarmed; after the new arm commands flow."""
    harness, executor = ros
    port = free_udp_port()
    stand_in = FcStandIn(f'udpin:127.0.0.1:{port}')
    stand_in.start()
    bridge = start_bridge(tmp_path, 'bridge', f'fcu_url:=udpout:127.0.0.1:{port}')
    try:
        assert spin_until(executor, lambda: harness.last_diagnostic().get('parameters') ==
                          'safe' and len(harness.imu) > 20, 20.0), \
            (tmp_path / 'bridge.log').read_text()
        pattern = ThrustPattern(harness)
        spin_for(executor, 0.5, every=(1.0 / 150.0, pattern))
        assert stand_in.accepted                    # armed in OFFBOARD: PX4 takes them
        stand_in.drop_link(4.0)
        dropped = time.time()
        spin_for(executor, 5.5, every=(1.0 / 150.0, pattern))
        assert not commands_between(stand_in, dropped, math.inf)
        diag = harness.last_diagnostic()
        assert diag['link'] == 'latched' and int(diag['withheld_latched']) > 0
        rearmed = disarm_and_rearm(executor, stand_in, pattern)
        assert any(t > rearmed for t, *_ in stand_in.accepted)     # armed in OFFBOARD again
    finally:
        stop_process(bridge)
        stand_in.stop()


def test_bridge_through_mavproxy(ros, tmp_path):
    harness, executor = ros
    mavproxy = shutil.which('mavproxy.py')
    assert mavproxy, 'mavproxy.py missing: ./scripts/setup.sh installs MAVProxy (requirements)'
    fc_port, bridge_port = free_udp_port(), free_udp_port()
    stand_in = FcStandIn(f'udpin:127.0.0.1:{fc_port}')
    stand_in.start()
    router = subprocess.Popen(
        [mavproxy, f'--master=udpout:127.0.0.1:{fc_port}',
         f'--out=udpout:127.0.0.1:{bridge_port}', '--daemon', '--non-interactive',
         '--default-modules=', f'--state-basedir={tmp_path}'],
        stdout=open(tmp_path / 'mavproxy.log', 'w'), stderr=subprocess.STDOUT, cwd=tmp_path)
    bridge = start_bridge(tmp_path, 'bridge', f'fcu_url:=udpin:127.0.0.1:{bridge_port}')
    try:
        assert spin_until(executor, lambda: len(harness.imu) > 20, 20.0), \
            (tmp_path / 'bridge.log').read_text() + (tmp_path / 'mavproxy.log').read_text()
        check_imu_sample(harness.imu[-1][1])
        assert spin_until(executor, lambda: [
            m for _, m in stand_in.of_type('HEARTBEAT')
            if m.get_srcComponent() == mavlink.MAV_COMP_ID_ONBOARD_COMPUTER], 2.5), \
            'no bridge HEARTBEAT reached the FC through MAVProxy'
        requested = {int(m.param1) for _, m in stand_in.of_type('COMMAND_LONG')
                     if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
        assert requested == {105, 31}
        pattern = ThrustPattern(harness)
        follow_for_two_seconds(executor, stand_in, harness, pattern)

        stand_in.heartbeat_on = False
        spin_for(executor, 0.05)
        last_heartbeat = stand_in.heartbeats_sent[-1]
        spin_for(executor, 4.0, every=(1.0 / 150.0, pattern))
        flowing = commands_between(stand_in, last_heartbeat, math.inf)
        assert 2.4 < flowing[-1][0] - last_heartbeat < 3.5
    finally:
        stop_process(bridge)
        stop_process(router)
        stand_in.stop()


@pytest.mark.parametrize('url, expected', [
    ('serial0', 'is not a pymavlink connection string'),
    ('/dev/ttyNOPE', "cannot open '/dev/ttyNOPE'"),
])
def test_wrong_fcu_url_is_one_clear_line(url, expected):
    result = subprocess.run([str(RUN), 'ufo_hardware', 'mavlink_bridge', '--ros-args', '-p',
                             f'fcu_url:={url}'], capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    errors = [line for line in result.stderr.splitlines() if 'mavlink_bridge: fcu_url' in line]
    assert len(errors) == 1 and expected in errors[0]
    assert 'Traceback' not in result.stderr


def test_signed_link_signs_what_it_sends_and_refuses_unsigned_frames(tmp_path):
    key = bytes(range(32))
    (tmp_path / 'key.hex').write_text(key.hex() + '\n')
    (tmp_path / 'short.key').write_bytes(b'\x01' * 31)
    assert read_signing_key(str(tmp_path / 'key.hex')) == key
    with pytest.raises(LinkConfigError, match='signing_key_file'):
        read_signing_key(str(tmp_path / 'short.key'))
    port = free_udp_port()
    fc = mavutil.mavlink_connection(f'udpin:127.0.0.1:{port}', source_system=1,
                                    source_component=1, dialect='common')
    bridge = open_link(f'udpout:127.0.0.1:{port}', 921600, 1)
    bridge.setup_signing(key, sign_outgoing=True)
    try:
        bridge.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                  mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)
        heard = fc.recv_match(type='HEARTBEAT', blocking=True, timeout=2.0)
        assert heard is not None and heard.get_msgbuf()[0] == 0xFD
        assert heard.get_msgbuf()[2] & 0x01, 'the frame carries no signature'
        fc.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                              mavlink.MAV_STATE_ACTIVE)          # unsigned: refused
        refused = bridge.recv_match(blocking=True, timeout=1.0)
        assert refused is not None and refused.get_type() == 'BAD_DATA'
        assert 'Invalid signature' in refused.reason
        fc.setup_signing(key, sign_outgoing=True)
        fc.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                              mavlink.MAV_STATE_ACTIVE)
        accepted = bridge.recv_match(type='HEARTBEAT', blocking=True, timeout=2.0)
        assert accepted is not None and accepted.autopilot == mavlink.MAV_AUTOPILOT_PX4
    finally:
        bridge.close()
        fc.close()
