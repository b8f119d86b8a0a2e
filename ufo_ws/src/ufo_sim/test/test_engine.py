"""The simulation core: PyBullet force semantics, hover, IMUs at rest and during the hand motion
(eqn.modulerationmatrix, eqn.imu0), mocap timing, IMU error statistics, determinism."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ufo_common.core.constants import GRAVITY
from ufo_common.core.modules import load_modules
from ufo_sim.core.engine import (PHASE_CALIBRATION, PHASE_FLIGHT, EngineStateError, SimConfig,
                                 SimConfigError, SimulationEngine, ThrustCommandError)
from ufo_common.core.rotation import quaternion_multiply, quaternion_to_matrix

from ufo_sim.core.hand_motion import HandMotion, HandMotionError
from ufo_sim.core.physics import RigidBodySim
from ufo_sim.core.platform import build_model, hover_thrust, load_platform, paper_platform_path
from ufo_sim.core.profiles import load_sim_profile
from ufo_sim.core.sensors import ImuErrorConfig, ImuSensor, MocapModel, SensorConfigError

MODULES = load_modules(Path(__file__).resolve().parents[2]
                       / 'ufo_bringup/config/modules_paper.yaml')
MODELS = {name: build_model(load_platform(paper_platform_path(name)), MODULES)
          for name in 'ACDEF'}
IDEAL = SimConfig(imu_errors=ImuErrorConfig.ideal(), attitude_imu_errors=ImuErrorConfig.ideal(),
                  attitude_noise_rad=0.0, mocap_position_noise_m=0.0)
G_WORLD = np.array([0.0, 0.0, -GRAVITY])


def run(engine, thrust, seconds):
    """Advance ``engine`` for ``seconds`` with a fixed command; the outputs of every tick."""
    return [engine.advance(thrust) for _ in range(int(round(seconds / engine.tick_s)))]


def tilt_rad(quaternion):
    return float(np.arccos(np.clip(quaternion_to_matrix(*quaternion)[2, 2], -1.0, 1.0)))


@pytest.mark.parametrize('name, rotor', [('A', 1), ('D', 3), ('F', 5)])
def test_an_off_centre_thrust_gives_the_expected_angular_acceleration(name, rotor):
    model = MODELS[name]
    attitude = np.array([0.2, -0.3, 0.5, 0.8]) / np.linalg.norm([0.2, -0.3, 0.5, 0.8])
    thrust = np.zeros(model.num_rotors)
    thrust[rotor] = 3.0
    with RigidBodySim(model) as sim:
        sim.set_kinematic([0.0, 0.0, 2.0], attitude)       # at rest: no gyroscopic term
        sim.reset_motors(thrust)
        sim.step(thrust)
        state = sim.state()
    arm = model.rotor_positions_cm[rotor]
    torque = np.cross(arm, [0.0, 0.0, 3.0]) + [0.0, 0.0, model.drag_torque_ratios[rotor] * 3.0]
    np.testing.assert_allclose(state.angular_acceleration, np.linalg.solve(model.inertia, torque),
                               rtol=1e-4, atol=1e-3)
    expected = quaternion_to_matrix(*attitude) @ [0.0, 0.0, 3.0 / model.mass] + G_WORLD
    np.testing.assert_allclose(state.acceleration, expected, atol=2e-3)


@pytest.mark.parametrize('name', ['C', 'D'])
def test_hover_thrust_holds_the_platform_at_rest_in_the_air(name):
    model = MODELS[name]
    thrust = hover_thrust(model)
    with RigidBodySim(model) as sim:
        sim.set_kinematic([0.3, -0.2, 1.0], [0.0, 0.0, 0.0, 1.0])
        sim.reset_motors(thrust)
        sim.step(thrust, 2400)                              # 2 s
        state = sim.state()
    np.testing.assert_allclose(state.position, [0.3, -0.2, 1.0], atol=1e-4)
    np.testing.assert_allclose(state.velocity, 0.0, atol=1e-4)
    np.testing.assert_allclose(state.angular_velocity, 0.0, atol=1e-4)
    assert tilt_rad(state.quaternion) < 1e-4


def test_the_motors_lag_the_command_with_the_time_constant():
    model = MODELS['A']
    command = np.full(4, 4.0)
    with RigidBodySim(model, motor_time_constant_s=0.03) as sim:
        sim.step(command, 36)                               # 0.03 s
        np.testing.assert_allclose(sim.applied_thrust, 4.0 * (1.0 - np.exp(-1.0)), rtol=1e-9)
        sim.step(np.full(4, 100.0), 2400)                   # clipped to the max thrust
        np.testing.assert_allclose(sim.applied_thrust, model.max_thrust, rtol=1e-9)


def test_an_engine_lifts_off_level_with_more_than_hover_thrust():
    model = MODELS['D']
    with SimulationEngine(model, IDEAL, np.random.default_rng(1)) as engine:
        start = engine.start()
        assert start.phase == PHASE_FLIGHT
        still = run(engine, hover_thrust(model), 2.0)[-1]
        np.testing.assert_allclose(still.truth.position, start.truth.position, atol=2e-3)
        climbed = run(engine, 1.2 * hover_thrust(model), 1.0)[-1]
    assert climbed.truth.position[2] > start.truth.position[2] + 0.5
    assert tilt_rad(climbed.truth.quaternion) < np.radians(1.0)
    np.testing.assert_allclose(climbed.applied_thrust, 1.2 * hover_thrust(model), rtol=1e-6)


@pytest.mark.parametrize('name', ['A', 'E'])
def test_module_imus_read_gravity_at_rest_on_the_ground(name):
    model = MODELS[name]
    with SimulationEngine(model, IDEAL, np.random.default_rng(2)) as engine:
        engine.start()
        ticks = run(engine, np.zeros(model.num_rotors), 1.0)
    rest = ticks[-1].truth
    samples = [s for tick in ticks[30:] for s in tick.module_imu]
    assert {s.module_id for s in samples} == set(range(model.num_rotors + 1))
    np.testing.assert_allclose([s.gyro for s in samples], 0.0, atol=1e-3)
    # Specific force points up in the world: R R_i a_i = -g.
    to_world = quaternion_to_matrix(*rest.quaternion)
    up = [to_world @ model.imu_rotations[s.module_id] @ s.accel for s in samples]
    np.testing.assert_allclose(up, np.tile(-G_WORLD, (len(samples), 1)), atol=0.01)
    if name == 'A':   # modules at one height: it rests level, module z reads +g
        np.testing.assert_allclose([s.accel for s in samples],
                                   np.tile(-G_WORLD, (len(samples), 1)), atol=0.01)
        np.testing.assert_allclose(ticks[-1].attitude.accel, -G_WORLD, atol=0.01)
        assert rest.position[2] == pytest.approx(rest.cm_position[2] + model.gc_from_cm[2],
                                                 abs=1e-5)
    else:             # E's lower modules differ by 2 mm in height: it settles on three of them
        assert tilt_rad(rest.quaternion) < np.radians(1.5)
    np.testing.assert_allclose(rest.position[:2], 0.0, atol=2e-3)
    np.testing.assert_allclose(rest.velocity, 0.0, atol=1e-3)


@pytest.fixture(scope='module')
def hand_run():
    """Platform E turned by hand for 5 s (1 s still) with ideal IMUs, then put down."""
    model = MODELS['E']
    config = SimConfig(calibration_seconds=5.0, calibration_still_seconds=1.0,
                       imu_errors=ImuErrorConfig.ideal(), mocap_drop_probability=0.0)
    with SimulationEngine(model, config, np.random.default_rng(3)) as engine:
        ticks = [engine.start()] + run(engine, np.full(model.num_rotors, 6.5), 6.0)
        yield model, engine, ticks


def test_the_hand_motion_phase_hands_over_to_flight_on_the_ground(hand_run):
    model, engine, ticks = hand_run
    assert engine.calibration_end_s == pytest.approx(5.0)
    phases = [(tick.time_s, tick.phase) for tick in ticks]
    assert all(phase == PHASE_CALIBRATION for t, phase in phases if t <= 5.0 + 1e-9)
    assert all(phase == PHASE_FLIGHT for t, phase in phases if t > 5.0 + 1e-9)
    for tick in ticks:
        if tick.phase == PHASE_CALIBRATION:
            np.testing.assert_array_equal(tick.applied_thrust, 0.0)   # commands ignored
    put_down = next(tick for tick in ticks if tick.phase == PHASE_FLIGHT)
    assert put_down.truth.position[2] < 0.2
    held = [tick for tick in ticks if tick.phase == PHASE_CALIBRATION]
    assert max(np.linalg.norm(t.truth.angular_velocity) for t in held) > 1.0
    assert np.linalg.norm(held[-1].truth.angular_velocity) < 1e-9      # at rest at the end
    assert held[-1].truth.cm_position[2] == pytest.approx(1.0, abs=1e-9)


def test_hand_motion_imus_satisfy_eqn_modulerationmatrix_and_eqn_imu0(hand_run):
    model, engine, ticks = hand_run
    hand = engine.hand_motion
    by_stamp = {}
    for tick in ticks:
        if tick.phase == PHASE_CALIBRATION:
            for sample in tick.module_imu:
                by_stamp.setdefault(sample.stamp_s, {})[sample.module_id] = sample
    stamps = [t for t, samples in by_stamp.items() if 1.0 < t < 5.0]
    assert len(stamps) == 399 and all(len(by_stamp[t]) == model.num_rotors + 1 for t in stamps)
    h = 1e-4
    worst_gyro = worst_accel = 0.0
    for t in stamps[::7]:
        samples = by_stamp[t]
        omega = samples[0].gyro
        # eqn.modulerationmatrix: R_i omega_i = omega_0
        for i, rotation in enumerate(model.imu_rotations):
            worst_gyro = max(worst_gyro, np.abs(rotation @ samples[i].gyro - omega).max())
        # eqn.imu0 with R'' and P_gc'' by central differences of the pose (independent of the
        # engine's angular-acceleration formula).
        poses = [hand.sample(t + d) for d in (-h, 0.0, h)]
        rotations = [quaternion_to_matrix(*p.quaternion) for p in poses]
        gc = [p.position + r @ model.gc_from_cm for p, r in zip(poses, rotations)]
        gc_accel = (gc[0] - 2 * gc[1] + gc[2]) / h ** 2
        rotation_accel = (rotations[0] - 2 * rotations[1] + rotations[2]) / h ** 2
        for i, r_gc in enumerate(model.imu_positions_body):
            left = rotations[1] @ model.imu_rotations[i] @ samples[i].accel + G_WORLD
            worst_accel = max(worst_accel, np.abs(left - gc_accel - rotation_accel @ r_gc).max())
    assert worst_gyro < 1e-12
    assert worst_accel < 1e-4


def test_read_delays_shift_each_imu_to_an_earlier_instant():
    model = MODELS['A']
    errors = ImuErrorConfig(**{**vars(ImuErrorConfig.ideal()), 'read_delay_max_s': 0.006})
    config = SimConfig(calibration_seconds=4.0, calibration_still_seconds=0.5, imu_errors=errors)
    with SimulationEngine(model, config, np.random.default_rng(4)) as engine:
        ticks = [engine.start()] + run(engine, np.zeros(4), 4.0)
        hand = engine.hand_motion
    samples = [s for tick in ticks for s in tick.module_imu if 1.0 < s.stamp_s < 3.5]
    assert all(abs(s.stamp_s * 100.0 - round(s.stamp_s * 100.0)) < 1e-6 for s in samples)
    delays = np.linspace(0.0, 0.008, 161)
    found = []
    for module in range(model.num_rotors + 1):
        own = [s for s in samples if s.module_id == module]
        stamps = np.array([s.stamp_s for s in own])
        gyro = np.array([model.imu_rotations[module] @ s.gyro for s in own])
        errors_by_delay = [np.abs(hand.body_rates(stamps - d).T - gyro).max() for d in delays]
        best = int(np.argmin(errors_by_delay))
        assert errors_by_delay[best] < 2e-3
        found.append(delays[best])
    assert all(0.0 <= d <= 0.006 for d in found) and np.ptp(found) > 1e-3


def test_mocap_arrives_late_in_order_at_its_rate():
    model = MODELS['A']
    with SimulationEngine(model, SimConfig(), np.random.default_rng(5)) as engine:
        ticks = [engine.start()] + run(engine, np.zeros(4), 8.0)
        captured, dropped = engine.mocap_stats
    deliveries = [(tick.time_s, sample) for tick in ticks for sample in tick.mocap]
    latency = np.array([t - sample.stamp_s for t, sample in deliveries])
    assert latency.min() >= 0.1 - 1e-9 and latency.max() <= 0.3 + engine.tick_s + 1e-9
    stamps = np.array([sample.stamp_s for _, sample in deliveries])
    assert np.all(np.diff(stamps) > 0.0)                    # never overtakes an older sample
    gaps = np.diff(stamps)
    assert np.median(gaps) == pytest.approx(1.0 / 75.0, abs=1.0 / 1200.0)
    assert captured == pytest.approx(75 * 8.0, abs=2)
    assert 0 < dropped < 0.06 * captured
    in_flight = captured - dropped - len(deliveries)        # still on the link at the end
    assert 0 <= in_flight <= 0.3 * 75 + 1
    # The pose is the reference point's (GC, body axes) at the capture time, to the noise level.
    truth_at = {round(tick.time_s, 9): tick.truth for tick in ticks}
    for _, sample in deliveries:
        truth = truth_at[round(sample.stamp_s, 9)]          # 75 Hz captures land on ticks
        np.testing.assert_allclose(sample.position, truth.position, atol=0.003)
        np.testing.assert_allclose(sample.quaternion, truth.quaternion, atol=1e-9)


def test_mocap_model_keeps_delivery_order_under_random_latency():
    mocap = MocapModel(100.0, (0.0, 0.5), 0.0, 0.0, rng=np.random.default_rng(6))
    for k in range(300):
        t = k / 100.0
        assert mocap.due_times(t) == [pytest.approx(t)]
        mocap.capture(t, [t, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    delivered = mocap.deliveries(10.0)
    assert [s.stamp_s for s in delivered] == sorted(s.stamp_s for s in delivered)
    assert len(delivered) == 300 and mocap.deliveries(10.0) == []
    with pytest.raises(SensorConfigError, match='not due'):
        mocap.capture(2.995, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])


def test_imu_errors_have_the_configured_statistics():
    config = ImuErrorConfig(read_delay_max_s=0.004)
    rng = np.random.default_rng(7)
    sensors = [ImuSensor(config, 100.0, rng.spawn(1)[0]) for _ in range(400)]
    biases = np.array([s.gyro_bias for s in sensors])
    assert np.std(biases) == pytest.approx(config.gyro_bias_sigma, rel=0.1)
    scales = np.array([s.accel_scale for s in sensors])
    assert np.std(scales) == pytest.approx(config.scale_factor_sigma, rel=0.1)
    assert all(0.0 <= s.read_delay_s <= 0.004 for s in sensors)
    sensor = sensors[0]
    readings = np.array([sensor.measure(np.zeros(3), [0.0, 0.0, GRAVITY]) for _ in range(4000)])
    gyro, accel = readings[:, 0], readings[:, 1]
    np.testing.assert_allclose(gyro.mean(axis=0), sensor.gyro_bias, atol=4 * sensor.gyro_sigma / 60)
    np.testing.assert_allclose(gyro.std(axis=0), config.gyro_noise_density * 10.0, rtol=0.06)
    np.testing.assert_allclose(accel.std(axis=0), config.accel_noise_density * 10.0, rtol=0.06)
    np.testing.assert_allclose(accel.mean(axis=0),
                               sensor.accel_scale * [0.0, 0.0, GRAVITY] + sensor.accel_bias,
                               atol=4 * sensor.accel_sigma / 60)
    ideal = ImuSensor(ImuErrorConfig.ideal(), 100.0, np.random.default_rng(8))
    truth = np.array([0.1, -0.2, 0.3]), np.array([1.0, 2.0, 9.0])
    np.testing.assert_array_equal(ideal.measure(*truth)[0], truth[0])
    np.testing.assert_array_equal(ideal.measure(*truth)[1], truth[1])
    with pytest.raises(SensorConfigError, match='accel_bias_sigma'):
        ImuErrorConfig(accel_bias_sigma=-0.1)


def test_hand_motion_derivatives_match_finite_differences():
    hand = HandMotion(30.0, 2.0, rng=np.random.default_rng(9))
    h = 1e-5
    for t in np.linspace(2.5, 29.5, 23):
        before, now, after = (hand.sample(t + d) for d in (-h, 0.0, h))
        np.testing.assert_allclose(now.velocity, (after.position - before.position) / (2 * h),
                                   atol=1e-7)
        np.testing.assert_allclose(now.acceleration,
                                   (after.velocity - before.velocity) / (2 * h), atol=1e-6)
        # Body rate from the quaternion: omega = 2 vec(q^-1 dq/dt).
        q_dot = (after.quaternion - before.quaternion) / (2 * h)
        conjugate = now.quaternion * [-1.0, -1.0, -1.0, 1.0]
        np.testing.assert_allclose(now.angular_velocity,
                                   2.0 * quaternion_multiply(conjugate, q_dot)[:3], atol=1e-6)
        np.testing.assert_allclose(now.angular_acceleration,
                                   (after.angular_velocity - before.angular_velocity) / (2 * h),
                                   atol=1e-5)


def test_hand_motion_is_still_then_excites_every_axis_and_ends_at_the_start_pose():
    for seed in range(3):
        hand = HandMotion(60.0, 3.0, rng=np.random.default_rng(seed))
        for t in (0.0, 2.9, 60.0, 75.0):
            sample = hand.sample(t)
            np.testing.assert_allclose(sample.position, [0.0, 0.0, 1.0], atol=1e-12)
            np.testing.assert_allclose(sample.quaternion, [0.0, 0.0, 0.0, 1.0], atol=1e-12)
            for rate in (sample.velocity, sample.acceleration, sample.angular_velocity,
                         sample.angular_acceleration):
                np.testing.assert_allclose(rate, 0.0, atol=1e-12)
        times = np.arange(3.0, 60.0, 0.01)
        rates = hand.body_rates(times)
        rms = np.sqrt(np.mean(rates ** 2, axis=1))
        assert np.all((rms > 0.9) & (rms < 2.0)), rms
        assert np.abs(rates).max() < 3.0 + 0.05
        assert np.abs(hand.euler_angles(times)).max() <= np.radians(60.0) + 1e-9
        offsets = np.array([hand.sample(t).position for t in times[::50]]) - [0.0, 0.0, 1.0]
        assert 0.005 < np.abs(offsets).max() <= 0.03 + 1e-12
    with pytest.raises(HandMotionError, match='still_s'):
        HandMotion(5.0, 6.0, rng=np.random.default_rng(0))


def _flatten(tick):
    values = [tick.time_s, tick.attitude.quaternion, tick.attitude.gyro, tick.attitude.accel,
              tick.truth.position, tick.truth.quaternion, tick.applied_thrust]
    values += [np.r_[s.module_id, s.stamp_s, s.gyro, s.accel] for s in tick.module_imu]
    values += [np.r_[s.stamp_s, s.position, s.quaternion] for s in tick.mocap]
    return np.concatenate([np.ravel(v) for v in values])


def test_the_same_seed_gives_identical_outputs():
    model = MODELS['C']
    config = SimConfig(calibration_seconds=1.0, calibration_still_seconds=0.2,
                       imu_errors=ImuErrorConfig(time_jitter_sigma_s=0.0005))

    def outputs(seed):
        with SimulationEngine(model, config, np.random.default_rng(seed)) as engine:
            ticks = [engine.start()] + run(engine, 1.1 * hover_thrust(model), 2.0)
        return [_flatten(tick) for tick in ticks]

    first, again, other = outputs(11), outputs(11), outputs(12)
    assert len(first) == len(again)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    assert any(a.shape != b.shape or not np.array_equal(a, b) for a, b in zip(first, other))


@pytest.mark.parametrize('profile', [None, 'hardware'])
def test_without_module_imus_in_flight_the_rest_of_a_run_is_the_same(profile):
    """module_imus_in_flight off (the sim node's default) drops exactly the module samples
    released in flight; the calibration's samples, /ufo/imu, mocap and truth are bit for bit
    those of a run that computes them all (under the hardware profile too, whose module and
    /ufo/imu vibration share a stream)."""
    model = MODELS['C']
    config = SimConfig(calibration_seconds=1.0, calibration_still_seconds=0.2,
                       imu_errors=ImuErrorConfig(read_delay_max_s=0.004),
                       profile=load_sim_profile(profile) if profile else None)

    def outputs(module_imus_in_flight):
        with SimulationEngine(model, config, np.random.default_rng(3)) as engine:
            engine.module_imus_in_flight = module_imus_in_flight
            ticks = [engine.start()] + run(engine, 1.1 * hover_thrust(model), 1.5)
        return ticks

    every, calibration_only = outputs(True), outputs(False)
    assert sum(len(t.module_imu) for t in every if t.phase == PHASE_FLIGHT) > 0
    for full, lean in zip(every, calibration_only, strict=True):
        if full.phase == PHASE_FLIGHT:
            assert lean.module_imu == ()
            full = replace(full, module_imu=())
        np.testing.assert_array_equal(_flatten(full), _flatten(lean))


def test_bad_commands_and_configs_are_named():
    model = MODELS['A']
    with SimulationEngine(model, SimConfig(), np.random.default_rng(0)) as engine:
        with pytest.raises(EngineStateError, match='start'):
            engine.advance(np.zeros(4))
        engine.start()
        with pytest.raises(ThrustCommandError, match=r'shape \(4,\)'):
            engine.advance(np.zeros(5))
        with pytest.raises(ThrustCommandError, match=r'thrust\[2\]'):
            engine.advance([1.0, 1.0, np.nan, 1.0])
        with pytest.raises(EngineStateError, match='already started'):
            engine.start()
    with pytest.raises(SimConfigError, match='module_imu_rate_hz'):
        SimConfig(module_imu_rate_hz=70.0)
    with pytest.raises(SimConfigError, match='mocap_latency_s'):
        SimConfig(mocap_latency_s=(0.3, 0.1))
    with pytest.raises(SimConfigError, match='calibration_still_seconds'):
        SimConfig(calibration_seconds=2.0, calibration_still_seconds=3.0)
