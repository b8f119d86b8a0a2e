"""Tests of the inertial mocap filter: accuracy NOW under the paper's mocap latency, bias recovery,
refusals and counters, dead reckoning, bounded memory, and a closed-loop hover in the sim core."""

import math
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from ufo_common.core.modules import load_modules
from ufo_sim.core.engine import SimConfig, SimulationEngine
from ufo_sim.core.platform import build_model, load_platform, paper_platform_path

from ufo_control.core.controller import (AdaptiveGeometricController, ControllerGains,
                                         SingularConfigurationError, VehicleState)
from ufo_control.core.position_filter import (InertialMocapFilter, NoMocapError,
                                              PositionFilterInputError)
from ufo_common.core.constants import GRAVITY
from ufo_common.core.rotation import quaternion_to_matrix
from ufo_control.core.state_estimation import MocapTracker
from ufo_control.core.trajectory import HoverMission

IMU_RATE_HZ = 150.0
MOCAP_RATE_HZ = 75.0
GRAVITY_WORLD = np.array([0.0, 0.0, -GRAVITY])
BODY_BIAS = np.array([0.08, -0.05, 0.06])            # m/s^2, accelerometer bias, body axes


def tilted_rotation() -> np.ndarray:
    """World-from-body: yaw 30 deg, pitch 5 deg, roll 10 deg (so body and world biases differ)."""
    def about_z(angle):
        c, s = math.cos(angle), math.sin(angle)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def about_y(angle):
        c, s = math.cos(angle), math.sin(angle)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])

    def about_x(angle):
        c, s = math.cos(angle), math.sin(angle)
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return about_z(math.radians(30)) @ about_y(math.radians(5)) @ about_x(math.radians(10))


def mocap_deliveries(rng, positions_at, duration_s):
    """(delivery s, capture s, position (3,)) at 75 Hz, 2 % drops, 100-300 ms latency kept in
    stamp order (as the sim's MocapModel), 0.5 mm noise."""
    deliveries, last_delivery = [], -math.inf
    for index in range(int(duration_s * MOCAP_RATE_HZ) + 1):
        capture = index / MOCAP_RATE_HZ
        if rng.random() < 0.02:
            continue
        last_delivery = max(capture + rng.uniform(0.1, 0.3), last_delivery)
        deliveries.append((last_delivery, capture,
                           positions_at(capture) + rng.normal(0.0, 0.0005, 3)))
    return deliveries


def run_constant_acceleration(seed, velocity0, acceleration, duration_s=15.0):
    """Fly p(t) = p0 + v0 t + a t^2 / 2 past the filter with a noisy, biased IMU at a constant
    tilt. Returns (rows (K, 10): t, position error (3,), velocity error (3,), error of the
    newest delivered mocap position (3,); the filter; the world-axes bias)."""
    rng = np.random.default_rng(seed)
    rotation = tilted_rotation()
    position0 = np.array([0.3, -0.2, 0.8])

    def positions_at(t):
        return position0 + velocity0 * t + 0.5 * acceleration * t * t

    deliveries = mocap_deliveries(rng, positions_at, duration_s)
    position_filter = InertialMocapFilter()
    next_delivery, newest_mocap, rows = 0, None, []
    for k in range(int(duration_s * IMU_RATE_HZ) + 1):
        t = k / IMU_RATE_HZ
        specific_force = (rotation.T @ (acceleration - GRAVITY_WORLD) + BODY_BIAS
                          + rng.normal(0.0, 0.02, 3))
        assert position_filter.add_imu(t, rotation, specific_force)
        while next_delivery < len(deliveries) and deliveries[next_delivery][0] <= t:
            _, capture, position = deliveries[next_delivery]
            assert position_filter.add_mocap(capture, position)
            newest_mocap = position
            next_delivery += 1
        if newest_mocap is not None:
            position, velocity = position_filter.estimate(t)
            true_position = positions_at(t)
            rows.append((t, *(position - true_position),
                         *(velocity - (velocity0 + acceleration * t)),
                         *(newest_mocap - true_position)))
    return np.array(rows), position_filter, rotation @ BODY_BIAS


@pytest.mark.parametrize('velocity0, acceleration', [
    (np.array([0.5, -0.3, 0.2]), np.zeros(3)),
    (np.array([0.1, 0.0, -0.1]), np.array([0.2, -0.1, 0.05]))],
    ids=['constant_velocity', 'constant_acceleration'])
def test_estimate_now_tracks_truth_and_recovers_bias(velocity0, acceleration):
    rows, position_filter, world_bias = run_constant_acceleration(3, velocity0, acceleration)
    converged = rows[rows[:, 0] > 3.0]
    position_rms = np.sqrt(np.mean(converged[:, 1:4] ** 2, axis=0))
    velocity_rms = np.sqrt(np.mean(converged[:, 4:7] ** 2, axis=0))
    naive_rms = np.sqrt(np.mean(converged[:, 7:10] ** 2, axis=0))
    assert (position_rms < 0.004).all(), position_rms
    assert np.abs(converged[:, 1:4]).max() < 0.015
    assert (velocity_rms < 0.015).all(), velocity_rms
    np.testing.assert_allclose(position_filter.bias, world_bias, atol=0.01)
    # The delayed position is off by v * latency: at least ten times worse on every moving axis.
    assert (naive_rms > 10.0 * position_rms).all(), (naive_rms, position_rms)
    assert position_filter.dropped_mocap_out_of_order == 0
    assert position_filter.dropped_mocap_outside_history == 0


def feed_still_imu(position_filter, stamps):
    for stamp in stamps:
        assert position_filter.add_imu(stamp, np.eye(3), np.array([0.0, 0.0, 9.81]))


def test_out_of_order_too_old_and_non_finite_samples_are_dropped_and_counted():
    position_filter = InertialMocapFilter(history_s=1.0)
    feed_still_imu(position_filter, np.arange(451) / IMU_RATE_HZ)    # 0 .. 3 s, history 2 .. 3
    assert not position_filter.add_mocap(1.5, np.zeros(3))           # before the IMU history
    assert position_filter.dropped_mocap_outside_history == 1
    with pytest.raises(NoMocapError):
        position_filter.estimate(3.0)
    assert position_filter.add_mocap(2.5, np.array([1.0, 2.0, 3.0]))
    assert not position_filter.add_mocap(2.4, np.zeros(3))           # older than the state
    assert not position_filter.add_mocap(2.5, np.zeros(3))           # duplicate stamp
    assert position_filter.dropped_mocap_out_of_order == 2
    assert not position_filter.add_mocap(2.6, np.array([0.0, math.nan, 0.0]))
    assert not position_filter.add_mocap(math.inf, np.zeros(3))
    assert position_filter.dropped_mocap_non_finite == 2
    assert position_filter.mocap_used == 1
    # The refused samples left the state alone: still at the first sample, at rest.
    position, velocity = position_filter.estimate(3.0)
    np.testing.assert_allclose(position, [1.0, 2.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(velocity, 0.0, atol=1e-12)
    assert position_filter.age(3.0) == pytest.approx(0.5)
    assert not position_filter.is_stale(3.0, 0.6)
    assert position_filter.is_stale(3.0, 0.4)


def test_no_mocap_raises_and_is_stale():
    position_filter = InertialMocapFilter()
    feed_still_imu(position_filter, np.arange(10) / IMU_RATE_HZ)
    with pytest.raises(NoMocapError):
        position_filter.estimate(0.1)
    with pytest.raises(NoMocapError):
        position_filter.age(0.1)
    assert position_filter.is_stale(0.1, 1.0)
    without_imu = InertialMocapFilter()
    assert not without_imu.add_mocap(0.0, np.zeros(3))      # no IMU history covers it
    assert without_imu.dropped_mocap_outside_history == 1


def test_bad_inputs_raise_named_errors():
    position_filter = InertialMocapFilter()
    with pytest.raises(PositionFilterInputError, match='specific_force'):
        position_filter.add_imu(0.0, np.eye(3), np.array([0.0, math.nan, 9.81]))
    with pytest.raises(PositionFilterInputError, match='rotation'):
        position_filter.add_imu(0.0, np.full((3, 3), math.inf), np.zeros(3))
    with pytest.raises(PositionFilterInputError, match='rotation'):
        position_filter.add_imu(0.0, np.eye(4), np.zeros(3))
    with pytest.raises(PositionFilterInputError, match='stamp_s'):
        position_filter.add_imu(math.nan, np.eye(3), np.zeros(3))
    with pytest.raises(PositionFilterInputError, match='stamp_s'):
        position_filter.add_imu('now', np.eye(3), np.zeros(3))
    with pytest.raises(PositionFilterInputError, match='position'):
        position_filter.add_mocap(0.0, np.zeros(2))
    assert position_filter.buffered_imu_samples == 0
    feed_still_imu(position_filter, [0.0, 0.1])
    assert not position_filter.add_imu(0.1, np.eye(3), np.zeros(3))     # not after the newest
    assert not position_filter.add_imu(0.05, np.eye(3), np.zeros(3))
    assert position_filter.dropped_imu_out_of_order == 2
    assert position_filter.buffered_imu_samples == 2
    assert position_filter.add_mocap(0.08, np.zeros(3))
    with pytest.raises(PositionFilterInputError, match='t_now'):
        position_filter.estimate(0.07)                                  # before the state
    with pytest.raises(PositionFilterInputError, match='t_now'):
        position_filter.estimate(math.nan)
    for name, value in (('position_noise_m', 0.0), ('accel_noise', -1.0), ('bias_walk', True),
                        ('history_s', math.inf), ('gravity', math.nan),
                        ('max_imu_rate_hz', 'fast'), ('initial_bias_sigma', 0.0)):
        with pytest.raises(PositionFilterInputError, match=name):
            InertialMocapFilter(**{name: value})


def reference_dead_reckoning(stamps, accelerations, t_start, position, t_end):
    """Step-by-step double integration from rest at t_start to t_end, each IMU acceleration held
    from its stamp to the next (the newest beyond)."""
    bounds = np.concatenate(([t_start], stamps[(stamps > t_start) & (stamps < t_end)], [t_end]))
    velocity = np.zeros(3)
    for begin, end in zip(bounds[:-1], bounds[1:]):
        held = accelerations[np.flatnonzero(stamps <= begin)[-1]]
        position = position + velocity * (end - begin) + 0.5 * held * (end - begin) ** 2
        velocity = velocity + held * (end - begin)
    return position, velocity


def test_dead_reckoning_without_mocap_matches_double_integration():
    rng = np.random.default_rng(7)
    history_s = 0.5
    position_filter = InertialMocapFilter(history_s=history_s)
    stamps = np.cumsum(rng.uniform(0.5, 1.5, 600) / IMU_RATE_HZ)       # ~4 s, jittered
    start_position, capture = np.array([0.2, -0.1, 1.0]), stamps[20] + 0.001
    accelerations = []
    for k, stamp in enumerate(stamps):
        tilt = rng.normal(0.0, 0.2, 3)                 # rotation vector, rad
        angle = float(np.linalg.norm(tilt))
        axis = tilt / angle
        rotation = quaternion_to_matrix(*(axis * math.sin(angle / 2)), math.cos(angle / 2))
        specific_force = rng.normal([0.0, 0.0, 9.81], 1.0)
        position_filter.add_imu(stamp, rotation, specific_force)
        accelerations.append(rotation @ specific_force + GRAVITY_WORLD)
        if k == 25:
            assert position_filter.add_mocap(capture, start_position)
    accelerations = np.array(accelerations)
    # 4 s without mocap, far past history_s: the lagged state was pushed on as the IMU left.
    assert position_filter.lagged_time_s > stamps[-1] - history_s - 0.02
    assert position_filter.is_stale(stamps[-1], 1.0)
    for t_now in (stamps[-1], stamps[-1] - 0.0031, stamps[-1] + 0.02):
        position, velocity = position_filter.estimate(t_now)
        expected_position, expected_velocity = reference_dead_reckoning(
            stamps, accelerations, capture, start_position, t_now)
        np.testing.assert_allclose(position, expected_position, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(velocity, expected_velocity, rtol=1e-9, atol=1e-9)
    assert np.linalg.norm(position - start_position) > 1.0     # a real excursion was integrated
    # The prediction-only steps grew the uncertainty from the initial 2 mm.
    assert math.sqrt(position_filter.covariance[0, 0]) > 0.5


def test_memory_is_bounded_over_ten_minutes_at_150_hz():
    position_filter = InertialMocapFilter()
    capacity = math.ceil(1.0 * 400.0) + 1
    rotation, specific_force = np.eye(3), np.array([0.0, 0.0, 9.81])
    ticks_per_minute = int(60 * IMU_RATE_HZ)
    largest_buffer = 0

    def fly_ticks(first, count):
        nonlocal largest_buffer
        for k in range(first, first + count):
            t = k / IMU_RATE_HZ
            position_filter.add_imu(t, rotation, specific_force)
            if k % 2 == 0 and t >= 0.2:
                position_filter.add_mocap(t - 0.2, np.zeros(3))
            largest_buffer = max(largest_buffer, position_filter.buffered_imu_samples)

    fly_ticks(0, 9 * ticks_per_minute)
    # Traced for the tenth minute only: tracemalloc slows numpy ten-fold.
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        fly_ticks(9 * ticks_per_minute, ticks_per_minute)
        growth = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert position_filter.mocap_used == 5 * ticks_per_minute - 15    # even ticks from 0.2 s
    assert largest_buffer <= min(capacity, int(1.0 * IMU_RATE_HZ) + 2)
    assert growth < 2_000, growth                     # bytes over the tenth minute


def hover_flight(feedback: str, duration_s: float = 30.0) -> dict:
    """Platform A in the sim core with the paper's mocap (75 Hz, 100-300 ms, 2 % drops), the
    hover gains, take-off to 0.8 m at 1 s, adaptation every sixth step, from an A_hat 10-20 %
    off the truth. feedback: 'filter' (InertialMocapFilter) or 'tracker' (MocapTracker, the
    delayed position). Returns times (K,) s and position errors (K, 3) m after take-off, the
    flight time reached, and why it ended early (or None)."""
    modules_path = (Path(__file__).resolve().parents[2] / 'ufo_bringup' / 'config'
                    / 'modules_paper.yaml')
    model = build_model(load_platform(paper_platform_path('A')), load_modules(modules_path))
    controller = AdaptiveGeometricController(
        ControllerGains.hover(), model.config_matrix * np.array([[1.0], [1.1], [0.9], [1.2]]),
        model.max_thrust)
    mission = HoverMission(takeoff_duration_s=5.0, landing_duration_s=6.0,
                           hover_position=np.array([0.0, 0.0, 0.8]))
    position_filter, tracker = InertialMocapFilter(), MocapTracker(window=5, max_age_s=0.5)
    times, errors, ended_by, steps = [], [], None, 0
    with SimulationEngine(model, SimConfig(mocap_latency_s=(0.1, 0.3), calibration_seconds=0.0),
                          np.random.default_rng(1)) as engine:
        out = engine.start()
        while out.time_s < duration_s:
            for sample in out.mocap:
                position_filter.add_mocap(sample.stamp_s, sample.position)
                tracker.add(sample.stamp_s, sample.position, sample.quaternion)
            rotation = quaternion_to_matrix(*out.attitude.quaternion)
            position_filter.add_imu(out.attitude.stamp_s, rotation, out.attitude.accel)
            thrust = np.zeros(model.num_rotors)
            if out.time_s > 1.0:
                if feedback == 'filter':
                    position, velocity = position_filter.estimate(out.time_s)
                else:
                    position, velocity, _ = tracker.estimate(out.time_s)
                if steps == 0:
                    mission.takeoff(out.time_s, position, yaw=0.0)
                setpoint = mission.sample(out.time_s)
                thrust = controller.step(VehicleState(position, velocity, rotation,
                                                      out.attitude.gyro), setpoint).thrust
                steps += 1
                times.append(out.time_s)
                errors.append(out.truth.position - setpoint.position)
                if np.abs(errors[-1]).max() > 2.0:
                    ended_by = 'position error above 2 m'
                    break
                if steps % 6 == 0:
                    try:
                        controller.adapt(1.0 / 25.0)
                    except SingularConfigurationError as error:   # the diverged flight's end
                        ended_by = f'adaptation: {error}'
                        break
            out = engine.advance(thrust)
    return {'times': np.array(times), 'errors': np.array(errors), 'end_s': out.time_s,
            'ended_by': ended_by}


def test_closed_loop_hover_with_the_filter_under_paper_latency():
    filtered, delayed = hover_flight('filter'), hover_flight('tracker')
    assert filtered['ended_by'] is None
    last = filtered['times'] > filtered['end_s'] - 10.0
    mean_error = np.abs(filtered['errors'][last]).mean(axis=0)
    max_error = np.abs(filtered['errors']).max(axis=0)
    print(f'\nfilter: mean |error| last 10 s {np.round(mean_error * 100, 2)} cm, '
          f'max after take-off {np.round(max_error * 100, 2)} cm')
    print(f"tracker: ended at {delayed['end_s']:.2f} s ({delayed['ended_by']}), max |error| "
          f"{np.round(np.abs(delayed['errors']).max(axis=0) * 100, 1)} cm")
    assert (mean_error < 0.03).all(), mean_error
    assert (max_error < 0.05).all(), max_error
    # The delayed position of the paper's tracker does far worse in the same loop.
    assert np.abs(delayed['errors']).max() > 5.0 * max_error.max()


def dead_reckoned_accelerations(lateral_tau_s, in_flight, seed=7, duration_s=5.0):
    """The world acceleration (K - 1, 3) m/s^2 that the velocity estimate shows from one IMU
    sample to the next (what the controller's horizontal observer differences), dead reckoning
    from one mocap sample, of a level vehicle at rest whose IMU has the hardware profile's
    vibration (0.3 m/s^2 white per sample and axis)."""
    rng = np.random.default_rng(seed)
    position_filter = InertialMocapFilter(lateral_force_time_constant_s=lateral_tau_s,
                                          history_s=duration_s + 1.0)
    velocities = []
    for index in range(int(duration_s * IMU_RATE_HZ)):
        t = index / IMU_RATE_HZ
        position_filter.add_imu(t, np.eye(3), np.array([0.0, 0.0, GRAVITY])
                                + rng.normal(0.0, 0.3, 3), in_flight=in_flight)
        if index == 0:
            position_filter.add_mocap(0.0, np.zeros(3))
        velocities.append(position_filter.estimate(t)[1])
    return np.diff(velocities, axis=0) * IMU_RATE_HZ


def test_lateral_low_pass_removes_vibration_in_flight_only():
    raw = dead_reckoned_accelerations(0.0, True)
    low_passed = dead_reckoned_accelerations(1.0, True)
    on_the_ground = dead_reckoned_accelerations(1.0, False)
    rms = [np.sqrt(np.mean(a ** 2, axis=0)) for a in (raw, low_passed)]
    # x and y: the vibration falls at least 5x (tau 1 s against 150 Hz samples); z unfiltered
    assert (rms[1][:2] < rms[0][:2] / 5.0).all()
    assert rms[1][2] == pytest.approx(rms[0][2], rel=1e-9)
    # not in flight (disarmed, the hand-held calibration): the raw samples, bit for bit
    np.testing.assert_array_equal(on_the_ground, raw)


def test_lateral_low_pass_keeps_a_steady_force_and_refuses_bad_constants():
    # a steady body-x force (the side force of a tilted rotor axis) passes the low-pass: dead
    # reckoning from rest gives v = a t
    position_filter = InertialMocapFilter(lateral_force_time_constant_s=0.5)
    for index in range(1501):
        t = index / IMU_RATE_HZ
        position_filter.add_imu(t, np.eye(3), np.array([0.4, -0.2, GRAVITY]))
        if index == 0:
            position_filter.add_mocap(0.0, np.zeros(3))
    assert position_filter.estimate(10.0)[1][:2] == pytest.approx([4.0, -2.0], rel=1e-6)
    for value in (-0.5, math.nan, 'slow'):
        with pytest.raises(PositionFilterInputError, match='lateral_force_time_constant_s'):
            InertialMocapFilter(lateral_force_time_constant_s=value)


def gated_lateral_filter(gate, vibration_sigma, force_step_at_s, seed=3, duration_s=4.0,
                         gate_sigmas=0.0, push=1.0):
    """(times (K,) s, the body-x acceleration (K,) m/s^2 the dead-reckoned velocity shows from
    one IMU sample to the next, the gate's openings after the first 0.5 s (the restart from one
    raw sample may open it)) for a level vehicle at rest in flight with the
    FlightConfig default lateral
    low-pass (1 s, fast 0.02 s; its gate 0.8 m/s^2) or gate ``gate``
    m/s^2 (at least gate_sigmas RMS of the measured vibration), its IMU shaking with
    vibration_sigma m/s^2 white per sample and axis, and a ``push`` m/s^2 body-x push (1: a 2 N
    gust on platform F, half of it on A) from force_step_at_s on."""
    rng = np.random.default_rng(seed)
    position_filter = InertialMocapFilter(lateral_force_time_constant_s=1.0,
                                          lateral_force_fast_time_constant_s=0.02,
                                          lateral_force_gate=gate,
                                          lateral_force_gate_sigmas=gate_sigmas,
                                          history_s=duration_s + 1.0)
    times = np.arange(int(duration_s * IMU_RATE_HZ)) / IMU_RATE_HZ
    velocities = []
    for t in times:
        if t == 0.5:
            openings_at_start = position_filter.lateral_gate_openings
        force = push if t >= force_step_at_s else 0.0
        position_filter.add_imu(t, np.eye(3), np.array([force, 0.0, GRAVITY])
                                + rng.normal(0.0, vibration_sigma, 3))
        if t == 0.0:
            position_filter.add_mocap(0.0, np.zeros(3))
        velocities.append(position_filter.estimate(t)[1][0])
    return (times[1:], np.diff(velocities) * IMU_RATE_HZ,
            position_filter.lateral_gate_openings - openings_at_start)


def test_lateral_gate_passes_a_push_at_once():
    # without vibration: the gated low-pass shows 90 % of the push within 0.1 s of it; the
    # plain 1 s low-pass (no gate) 10 % at most then
    for gate, seen in ((0.8, 0.9), (math.inf, None)):
        times, acceleration, openings = gated_lateral_filter(gate, 0.0, 1.0)
        shown = acceleration[np.searchsorted(times, 1.1)]
        if seen is None:
            assert shown < 0.1
            assert openings == 0
        else:
            assert shown > seen
            assert openings == 1
            # the low-pass carries on from the push, not back towards 0
            assert acceleration[times > 1.5] == pytest.approx(1.0, abs=0.01)


def test_lateral_gate_stays_shut_on_the_vibration():
    # the hardware profile's /ufo/imu vibration (0.3 m/s^2 white per sample and axis at 2.4 N
    # per rotor) over 60 s opens no gate, so it is filtered as by the plain low-pass
    times, acceleration, openings = gated_lateral_filter(0.8, 0.3, math.inf, duration_s=60.0)
    assert openings == 0
    assert np.sqrt(np.mean(acceleration ** 2)) < 0.3 / 5.0
    # with the same vibration the push still passes within 0.1 s
    times, acceleration, openings = gated_lateral_filter(0.8, 0.3, 1.0)
    assert openings == 1
    assert acceleration[(times > 1.1) & (times < 1.3)].mean() == pytest.approx(1.0, abs=0.2)


def test_lateral_gate_follows_the_measured_vibration():
    # a vehicle whose rotors hover at twice A's thrust per rotor (the 0.12 kg scaled draw of
    # seed 3: 0.6 m/s^2 white): the fixed 0.8 m/s^2 gate opens on the vibration alone, the gate
    # of 4.5 RMS of the measured vibration does not, and the 0.3 m/s^2 of A keeps the 0.8 floor
    assert gated_lateral_filter(0.8, 0.6, math.inf, duration_s=30.0)[2] > 5
    times, acceleration, openings = gated_lateral_filter(0.8, 0.6, math.inf, duration_s=30.0,
                                                         gate_sigmas=4.5)
    assert openings == 0
    assert np.sqrt(np.mean(acceleration[times > 5.0] ** 2)) < 0.6 / 5.0
    for sigma, low, high in ((0.3, 0.8, 0.8), (0.6, 1.4, 1.75)):
        position_filter = InertialMocapFilter(lateral_force_time_constant_s=1.0,
                                              lateral_force_gate=0.8,
                                              lateral_force_gate_sigmas=4.5)
        rng = np.random.default_rng(5)
        for t in np.arange(1500) / IMU_RATE_HZ:
            position_filter.add_imu(t, np.eye(3), np.array([0.0, 0.0, GRAVITY])
                                    + rng.normal(0.0, sigma, 3))
        assert low <= position_filter.lateral_gate <= high, (sigma, position_filter.lateral_gate)
    # a 2 m/s^2 push still opens it at once and its step hardly moves the measurement
    times, acceleration, openings = gated_lateral_filter(0.8, 0.6, 5.0, duration_s=8.0,
                                                         gate_sigmas=4.5, push=2.0)
    assert openings == 1
    assert acceleration[(times > 5.1) & (times < 5.5)].mean() == pytest.approx(2.0, abs=0.3)
    for value in (-1.0, math.nan):
        with pytest.raises(PositionFilterInputError, match='lateral_force_gate_sigmas'):
            InertialMocapFilter(lateral_force_gate_sigmas=value)


def test_lateral_gate_keeps_its_vibration_while_not_measuring():
    # the failsafe landing by dead reckoning (flight stack: measure_vibration off): its force
    # changes are no vibration, and a gate raised by them kept the 1 s low-pass lagging
    # (dropout_permanent on D: 21 cm instead of 10 cm, docs/safety.md)
    def gate_after(measure_in_landing):
        position_filter = InertialMocapFilter(lateral_force_time_constant_s=1.0,
                                              lateral_force_gate=0.8,
                                              lateral_force_gate_sigmas=4.5)
        rng = np.random.default_rng(6)
        for t in np.arange(1500) / IMU_RATE_HZ:
            hover = t < 1000 / IMU_RATE_HZ
            sigma = 0.3 if hover else 1.2
            position_filter.add_imu(t, np.eye(3), np.array([0.0, 0.0, GRAVITY])
                                    + rng.normal(0.0, sigma, 3),
                                    measure_vibration=hover or measure_in_landing)
        return position_filter.lateral_gate
    assert gate_after(False) == pytest.approx(0.8)
    assert gate_after(True) > 2.0


def test_lateral_gate_refuses_bad_constants():
    for key, value in (('lateral_force_gate', 0.0), ('lateral_force_gate', math.nan),
                       ('lateral_force_fast_time_constant_s', 0.0),
                       ('lateral_force_fast_time_constant_s', math.inf)):
        with pytest.raises(PositionFilterInputError, match=key):
            InertialMocapFilter(lateral_force_time_constant_s=1.0, **{key: value})
