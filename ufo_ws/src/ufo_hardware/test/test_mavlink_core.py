"""The MAVLink bridge's cores: frame conversions (property tests), thrust curve, link health,
TIMESYNC, the .tlog format (round trip through pymavlink's own reader)."""

import math
import os
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from scipy.spatial.transform import Rotation

from ufo_hardware.core.mavlink_link import (
    LinkConfigError,
    LinkMonitor,
    TimesyncEstimator,
    TlogError,
    TlogWriter,
    check_fcu_url,
    mavlink_frame_length,
    read_tlog,
)
from ufo_hardware.core.ned_enu import (
    FrameInputError,
    attitude_enu_flu_to_ned_frd,
    attitude_ned_frd_to_enu_flu,
    enu_to_ned,
    euler_zyx,
    frd_to_flu,
    ned_to_enu,
    wxyz_to_xyzw,
)
from ufo_common.core.rotation import quaternion_to_matrix
from ufo_hardware.core.thrust_curve import ThrustCurveError, fit_thrust_curve, load_thrust_curve

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def random_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def matrix(q):
    return quaternion_to_matrix(*q)


# --- frames -------------------------------------------------------------------------------------
def test_vector_maps_are_involutions_and_swap_the_axes():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(50, 3))
    np.testing.assert_array_equal(enu_to_ned(ned_to_enu(v)), v)
    np.testing.assert_array_equal(frd_to_flu(frd_to_flu(v)), v)
    np.testing.assert_array_equal(ned_to_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])   # N, E, D
    np.testing.assert_array_equal(frd_to_flu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])


def test_attitude_conversion_agrees_with_converting_the_vectors():
    """Property: for any attitude and body vector, rotating in PX4 frames then converting equals
    converting then rotating in ROS frames."""
    rng = np.random.default_rng(2)
    for q in random_quaternions(rng, 200):
        v_flu = rng.normal(size=3)
        q_ros = attitude_ned_frd_to_enu_flu(q)
        assert q_ros[3] >= 0.0 and abs(np.linalg.norm(q_ros) - 1.0) < 1e-12
        via_px4 = ned_to_enu(matrix(q) @ frd_to_flu(v_flu))
        np.testing.assert_allclose(matrix(q_ros) @ v_flu, via_px4, atol=1e-12)
        np.testing.assert_allclose(abs(np.dot(attitude_enu_flu_to_ned_frd(q_ros), q)), 1.0,
                                   atol=1e-12)


def test_attitude_known_cases():
    # Level, nose north in NED/FRD = nose along ENU +y: yaw +90 deg in ROS (w >= 0 form).
    np.testing.assert_allclose(attitude_ned_frd_to_enu_flu([0, 0, 0, 1]),
                               [0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)], atol=1e-12)
    np.testing.assert_allclose(euler_zyx(attitude_ned_frd_to_enu_flu([0, 0, 0, 1])),
                               [0.0, 0.0, math.pi / 2], atol=1e-12)
    # Nose east (NED yaw +90 deg) = ENU yaw 0.
    q_east = [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)]
    np.testing.assert_allclose(matrix(attitude_ned_frd_to_enu_flu(q_east)), np.eye(3),
                               atol=1e-12)
    # Right wing down 30 deg in FRD (roll +30) = left side up in FLU: a roll of +30 deg too.
    q_roll = [math.sin(math.pi / 12), 0, 0, math.cos(math.pi / 12)]
    rpy = euler_zyx(attitude_ned_frd_to_enu_flu(
        [math.sin(math.pi / 12), 0, 0, math.cos(math.pi / 12)]))
    assert rpy[0] == pytest.approx(math.radians(30.0))
    assert euler_zyx(q_roll)[0] == pytest.approx(math.radians(30.0))
    # At rest the accelerometer reads -g on FRD z, +g on FLU z.
    np.testing.assert_array_equal(frd_to_flu([0.0, 0.0, -9.81]), [0.0, 0.0, 9.81])


def gimbal_lock_quaternions():
    """Exactly +-90 deg pitch (and 1e-4 deg short of it) at several yaws and rolls."""
    for pitch_deg in (90.0, -90.0, 89.9999, -89.9999):
        for yaw_deg, roll_deg in ((0.0, 0.0), (30.0, 0.0), (-120.0, 45.0), (170.0, -60.0)):
            yield Rotation.from_euler('ZYX', [yaw_deg, pitch_deg, roll_deg],
                                      degrees=True).as_quat()


@pytest.mark.parametrize('source', ['random', 'gimbal_lock'])
def test_euler_matches_the_matrix(source):
    quaternions = (random_quaternions(np.random.default_rng(3), 100) if source == 'random'
                   else gimbal_lock_quaternions())
    for q in quaternions:
        roll, pitch, yaw = euler_zyx(q)
        cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                                  math.sin(pitch), math.cos(yaw), math.sin(yaw))
        rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        np.testing.assert_allclose(rz @ ry @ rx, matrix(q), atol=1e-9)


def test_frame_inputs_are_checked():
    with pytest.raises(FrameInputError, match='vector'):
        ned_to_enu([1.0, 2.0])
    with pytest.raises(FrameInputError, match='must be finite'):
        frd_to_flu([1.0, math.nan, 0.0])
    with pytest.raises(FrameInputError, match='zero quaternion'):
        attitude_ned_frd_to_enu_flu([0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(wxyz_to_xyzw([1.0, 2.0, 3.0, 4.0]), [2.0, 3.0, 4.0, 1.0])


# --- thrust curve -------------------------------------------------------------------------------
def test_paper_curve_is_the_documented_square_root():
    curve = load_thrust_curve(CONFIG / 'thrust_curve_paper.yaml')
    assert not curve.measured
    assert curve.max_thrust == pytest.approx(6.5)
    thrust = np.array([0.0, 0.01, 1.0, 3.2, 6.5])
    np.testing.assert_allclose(curve.command(thrust), np.sqrt(thrust / 6.5), atol=1e-9)
    np.testing.assert_array_equal(curve.command([-1.0, 9.0]), [0.0, 1.0])
    assert curve.saturated([-1.0, 3.0, 9.0]) == 2


def test_fitted_curve_inverts_a_measured_cubic():
    rng = np.random.default_rng(4)
    u = np.linspace(0.05, 1.0, 20)
    true = 0.3 + 1.0 * u + 4.0 * u ** 2 + 1.5 * u ** 3
    points = np.column_stack([u, true + rng.normal(scale=0.01, size=u.size)])
    curve = fit_thrust_curve(points, 3, 0.05)
    assert curve.rms_residual < 0.02
    probe = np.linspace(curve.min_thrust, curve.max_thrust, 37)
    np.testing.assert_allclose(curve.thrust(curve.command(probe)), probe, atol=1e-9)


def test_thrust_curve_validation_names_the_problem():
    good = [[0.0, 0.0], [0.5, 1.6], [0.8, 4.2], [1.0, 6.5]]
    with pytest.raises(ThrustCurveError, match='at least 4'):
        fit_thrust_curve(good[:3], 2, 0.05)
    with pytest.raises(ThrustCurveError, match='strictly increasing, got'):
        fit_thrust_curve([[0.0, 0.0], [0.5, 1.6], [0.4, 4.2], [1.0, 6.5]], 2, 0.05)
    with pytest.raises(ThrustCurveError, match=r'in \[0, 1\]'):
        fit_thrust_curve([[0.0, 0.0], [0.5, 1.6], [0.8, 4.2], [1.2, 6.5]], 2, 0.05)
    with pytest.raises(ThrustCurveError, match='misses them'):
        fit_thrust_curve([[0.0, 0.0], [0.3, 3.0], [0.6, 0.5], [0.8, 4.0], [1.0, 6.5]], 1, 0.05)
    with pytest.raises(ThrustCurveError, match='not strictly increasing on'):
        fit_thrust_curve([[0.0, 2.0], [0.2, 0.5], [0.4, 0.3], [0.7, 2.0], [1.0, 6.5]], 2, 1.0)
    with pytest.raises(ThrustCurveError, match='degree'):
        fit_thrust_curve(good, 7, 0.05)
    with pytest.raises(ThrustCurveError, match='thrust_curve.measured is missing'):
        load_thrust_curve({'thrust_curve': {'degree': 2, 'max_residual': 0.1, 'points': good}})
    with pytest.raises(ThrustCurveError, match='cannot read'):
        load_thrust_curve('/nonexistent/curve.yaml')
    curve = fit_thrust_curve(good, 2, 0.2)
    with pytest.raises(ThrustCurveError, match='finite'):
        curve.command([1.0, math.inf])


# --- link health --------------------------------------------------------------------------------
def test_link_monitor_failsafe_sequence():
    monitor = LinkMonitor(heartbeat_timeout=3.0, imu_timeout=0.05)
    assert monitor.status(0.0).state == 'waiting'
    assert monitor.heartbeat(0.0, armed=False)                    # first heartbeat connects
    assert monitor.status(0.0).reason == 'no IMU stream yet'
    assert monitor.status(0.0).state != 'up'
    monitor.imu(0.01)
    assert monitor.status(0.02).state == 'up'
    assert monitor.transition(0.02).state == 'up'
    assert monitor.transition(0.03) is None
    # IMU stale for several control periods: lost, although heartbeats go on.
    assert not monitor.heartbeat(1.0, armed=False)
    status = monitor.transition(1.0)
    assert status.state == 'lost' and 'IMU stream stale' in status.reason
    monitor.imu(1.01)
    assert monitor.transition(1.02).state == 'up'
    # Heartbeat silent for more than 3 s while the IMU goes on: lost at 3 s, not before.
    for k in range(1, 400):
        monitor.imu(1.0 + 0.01 * k)
    assert monitor.status(3.99).state == 'up'
    assert monitor.status(4.01).state != 'up'
    status = monitor.transition(4.01)
    assert status.state == 'lost' and 'no HEARTBEAT for 3.0 s' in status.reason
    assert monitor.heartbeat(4.5, armed=False)       # back: a reconnect, re-request the streams
    assert monitor.transition(4.5).state == 'up'


def test_a_loss_while_armed_latches_until_the_fc_reports_disarmed():
    """PX4 clears its offboard-loss lockdown when the link returns: the bridge must not."""
    monitor = LinkMonitor(heartbeat_timeout=3.0, imu_timeout=0.1)
    monitor.heartbeat(0.0, armed=True)
    monitor.imu(0.0)
    assert monitor.transition(0.01).state == 'up'
    # 4 s of silence from a serial dropout, then both streams back, still armed
    assert monitor.transition(2.0).state == 'lost'
    monitor.heartbeat(4.0, armed=True)
    monitor.imu(4.0)
    status = monitor.transition(4.01)
    assert status.state == 'latched' and 'until it reports disarmed' in status.reason
    assert monitor.status(4.01).state != 'up'
    for k in range(1, 301):                              # the IMU streams on at 100 Hz
        monitor.imu(4.0 + 0.01 * k)
        if k == 100:
            monitor.heartbeat(5.0, armed=True)
            assert monitor.status(5.0).state != 'up'
        if k == 200:
            monitor.heartbeat(6.0, armed=False)          # the FC disarmed: the latch ends
            assert monitor.status(6.0).state == 'up'
        if k == 250:
            monitor.heartbeat(6.5, armed=True)           # a new arm: commands flow
    assert monitor.status(7.0).state == 'up'


def test_a_gap_nobody_polled_still_latches_and_a_disarmed_loss_does_not():
    monitor = LinkMonitor(heartbeat_timeout=3.0, imu_timeout=0.1)
    monitor.heartbeat(0.0, armed=True)
    monitor.imu(0.0)
    assert monitor.status(0.05).state == 'up'
    monitor.imu(0.5)                                     # 0.5 s IMU gap, seen at its end
    assert monitor.status(0.51).state == 'latched'
    disarmed = LinkMonitor(heartbeat_timeout=3.0, imu_timeout=0.1)
    disarmed.heartbeat(0.0, armed=False)
    disarmed.imu(0.0)
    assert disarmed.status(0.05).state == 'up'
    disarmed.imu(0.5)
    assert disarmed.status(0.51).state == 'up'


def test_link_monitor_reconnect_without_transition_calls():
    monitor = LinkMonitor(heartbeat_timeout=3.0, imu_timeout=0.1)
    assert monitor.heartbeat(0.0, armed=False)
    assert not monitor.heartbeat(1.0, armed=False)
    assert monitor.heartbeat(5.0, armed=False)
    with pytest.raises(LinkConfigError, match='imu_timeout'):
        LinkMonitor(3.0, 0.0)


def test_timesync_estimate_converges_and_resets_on_reboot():
    rng = np.random.default_rng(5)
    true_offset = -1_700_000_000_000_000_000          # FC boot clock minus Unix time, ns
    estimator = TimesyncEstimator(max_rtt_ns=20_000_000, min_samples=5)
    local = 1_700_000_000_000_000_000
    for _ in range(30):
        up, down = rng.uniform(0.5e6, 3e6, size=2)
        remote = local + up + true_offset
        assert estimator.add_answer(local, int(remote), int(local + up + down))
        local += 200_000_000
    assert estimator.converged
    # The symmetric-delay assumption errs by half the asymmetry (at most 1.25 ms here).
    assert abs(estimator.offset_ns - true_offset) < 1.3e6
    assert estimator.to_local_ns(local + true_offset) == pytest.approx(local, abs=1.3e6)
    assert not estimator.add_answer(local, local + true_offset, local + 50_000_000)   # slow
    assert estimator.rejected == 1
    estimator.add_answer(local, local + true_offset + 10**12, local + 1_000_000)      # reboot
    assert estimator.resets == 1 and not estimator.converged
    assert estimator.to_local_ns(local) is None


def test_fcu_url_check():
    assert check_fcu_url('udpout:127.0.0.1:14540') == 'network'
    assert check_fcu_url('udpin:0.0.0.0:14550') == 'network'
    assert check_fcu_url('/dev/serial0') == 'serial'
    for bad in ('', 'udpout:127.0.0.1', 'udpin:host:99999', 'serial0', 'http://x:80'):
        with pytest.raises(LinkConfigError, match='fcu_url'):
            check_fcu_url(bad)


# --- tlog ---------------------------------------------------------------------------------------
def mavlink2():
    os.environ['MAVLINK20'] = '1'
    mavutil.set_dialect('common')
    return mavutil.mavlink


def test_tlog_round_trip_through_pymavlink(tmp_path):
    mavlink = mavlink2()
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    messages = [mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3),
                mavlink.MAVLink_set_actuator_control_target_message(
                    123, 0, 1, 1, [0.1, 0.2, 0.3, 0.4, 0, 0, 0, 0]),
                mavlink.MAVLink_timesync_message(0, 42)]
    path = tmp_path / 'link.tlog'
    writer = TlogWriter(path)
    stamps = [1_700_000_000_000_000 + 6667 * k for k in range(len(messages))]
    for stamp, message in zip(stamps, messages):
        frame = message.pack(encoder)
        assert frame[0] == 0xFD and mavlink_frame_length(frame) == len(frame)
        writer.write(stamp, frame)
    writer.close()
    contents = read_tlog(path)
    assert contents.trailing_bytes == 0
    assert [stamp for stamp, _ in contents.frames] == stamps
    # pymavlink's own .tlog reader (what mavlogdump.py uses) agrees on messages and times.
    log = mavutil.mavlink_connection(str(path), dialect='common')
    read = []
    while (message := log.recv_match()) is not None:
        read.append(message)
    assert [m.get_type() for m in read] == ['HEARTBEAT', 'SET_ACTUATOR_CONTROL_TARGET',
                                            'TIMESYNC']
    np.testing.assert_allclose([m._timestamp for m in read], np.array(stamps) * 1e-6, atol=1e-6)
    np.testing.assert_allclose(read[1].controls[:4], [0.1, 0.2, 0.3, 0.4], rtol=1e-6)
    with pytest.raises(LinkConfigError, match='never overwritten'):
        TlogWriter(path)


def test_tlog_reader_reports_a_cut_and_refuses_garbage(tmp_path):
    mavlink = mavlink2()
    frame = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(
        mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    path = tmp_path / 'cut.tlog'
    writer = TlogWriter(path)
    writer.write(10, frame)
    writer.write(20, frame)
    writer.close()
    data = path.read_bytes()
    path.write_bytes(data[:-5])
    contents = read_tlog(path)
    assert len(contents.frames) == 1 and contents.trailing_bytes == len(frame) + 8 - 5
    path.write_bytes(data[:8] + b'\x00garbage')
    with pytest.raises(TlogError, match='not a MAVLink frame marker'):
        read_tlog(path)
    writer = TlogWriter(tmp_path / 'other.tlog')
    with pytest.raises(TlogError, match='header says'):
        writer.write(0, frame + b'\x00')
    writer.close()
