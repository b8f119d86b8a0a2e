"""The sim's module IMU error model: per-sensor sample phase, stamp noise, read delay and jitter,
and the engine's use of them (ufo_sim.core.sensors, ufo_sim.core.engine)."""

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_directory
from ufo_common.core.modules import load_modules

from ufo_sim.core.engine import SimConfig, SimulationEngine
from ufo_sim.core.platform import build_model, load_platform, paper_platform_path
from ufo_sim.core.sensors import ImuErrorConfig, ImuSensor, SensorConfigError

IDEAL = vars(ImuErrorConfig.ideal())
MODULES = load_modules(f'{get_package_share_directory("ufo_bringup")}/config/'
                       f'modules_paper.yaml')


@pytest.fixture(scope='module')
def model():
    return build_model(load_platform(paper_platform_path('A')), MODULES)


def test_sample_times_add_the_phase_to_both_and_the_noise_to_the_stamp_only():
    config = ImuErrorConfig(**{**IDEAL, 'sample_phase_max_s': 0.004,
                               'stamp_jitter_sigma_s': 0.0005, 'read_delay_max_s': 0.003})
    sensors = [ImuSensor(config, 100.0, np.random.default_rng(seed)) for seed in range(200)]
    phases = np.array([s.sample_phase_s for s in sensors])
    assert phases.min() >= 0.0 and phases.max() <= 0.004 and np.ptp(phases) > 0.003
    sensor = sensors[0]
    nominal = np.arange(5000) / 100.0
    measured, stamps = np.array([sensor.sample_times(t) for t in nominal]).T
    np.testing.assert_allclose(measured, nominal + sensor.sample_phase_s - sensor.read_delay_s,
                               atol=1e-12)
    noise = stamps - nominal - sensor.sample_phase_s
    assert np.std(noise) == pytest.approx(0.0005, rel=0.05)
    assert np.abs(noise).max() <= 3.0 * 0.0005 + 1e-12
    assert np.all(np.diff(stamps) > 0.0)


def test_defaults_keep_stamps_on_the_grid_and_the_random_stream_unchanged():
    default, before = ImuErrorConfig(), np.random.default_rng(3)
    sensor = ImuSensor(default, 100.0, np.random.default_rng(3))
    # The draws of the model before sample phases existed: biases, scales, delay, nothing more.
    expected = [before.normal(0.0, default.gyro_bias_sigma, 3),
                before.normal(0.0, default.accel_bias_sigma, 3)]
    np.testing.assert_array_equal(sensor.gyro_bias, expected[0])
    np.testing.assert_array_equal(sensor.accel_bias, expected[1])
    before.normal(0.0, 1.0, 6)
    before.uniform(0.0, 0.0)
    assert sensor.sample_phase_s == 0.0
    assert sensor.sample_times(0.37) == (0.37, 0.37)
    assert sensor._rng.bit_generator.state == before.bit_generator.state


def test_bad_phase_or_stamp_noise_is_named():
    with pytest.raises(SensorConfigError, match='sample_phase_max_s'):
        ImuSensor(ImuErrorConfig(sample_phase_max_s=0.01), 100.0, np.random.default_rng(0))
    with pytest.raises(SensorConfigError, match='stamp_jitter_sigma_s'):
        ImuSensor(ImuErrorConfig(stamp_jitter_sigma_s=0.001), 100.0, np.random.default_rng(0))
    with pytest.raises(SensorConfigError, match='sample_phase_max_s'):
        ImuErrorConfig(sample_phase_max_s=-0.001)


def test_engine_streams_sample_each_module_at_its_own_phase(model):
    errors = ImuErrorConfig(**{**IDEAL, 'sample_phase_max_s': 0.006, 'read_delay_max_s': 0.004})
    config = SimConfig(calibration_seconds=4.0, calibration_still_seconds=0.5, imu_errors=errors)
    with SimulationEngine(model, config, np.random.default_rng(4)) as engine:
        ticks = [engine.start()]
        while engine.time_s < 4.0:
            ticks.append(engine.advance(np.zeros(model.num_rotors)))
        hand = engine.hand_motion
        sensors = engine._imus
    samples = [s for tick in ticks for s in tick.module_imu if 1.0 < s.stamp_s < 3.5]
    phases = []
    for module in range(model.num_rotors + 1):
        own = [s for s in samples if s.module_id == module]
        stamps = np.array([s.stamp_s for s in own])
        phase = np.mod(stamps, 0.01)
        assert np.ptp(phase) < 1e-9
        np.testing.assert_allclose(phase[0], sensors[module].sample_phase_s, atol=1e-9)
        phases.append(phase[0])
        # The reading is the rate at stamp - read delay (the phase is in the stamp).
        gyro = np.array([model.imu_rotations[module] @ s.gyro for s in own])
        truth = hand.body_rates(stamps - sensors[module].read_delay_s).T
        np.testing.assert_allclose(gyro, truth, atol=1e-9)
    assert np.ptp(phases) > 0.002
    assert len(samples) == (model.num_rotors + 1) * 250
    for module in range(model.num_rotors + 1):
        stream = [s.stamp_s for tick in ticks for s in tick.module_imu if s.module_id == module]
        assert np.all(np.diff(stream) > 0.0)


def test_a_sim_recording_with_every_error_calibrates_to_millimetres(model):
    """The sim's errors at hardware size, through the aggregator's core and the solver."""
    from ufo_estimation.core.calibration import CalibrationOptions, solve_calibration
    from ufo_estimation.core.recording import ModuleStream, align_streams
    from ufo_sim.core.metrics import calibration_errors

    errors = ImuErrorConfig(gyro_bias_sigma=float(np.radians(1.0)), accel_bias_sigma=0.25,
                            scale_factor_sigma=0.015, read_delay_max_s=0.005,
                            time_jitter_sigma_s=0.0003, sample_phase_max_s=0.005,
                            stamp_jitter_sigma_s=0.0005)
    config = SimConfig(calibration_seconds=30.0, imu_errors=errors)
    samples = []
    with SimulationEngine(model, config, np.random.default_rng(9)) as engine:
        samples.extend(engine.start().module_imu)
        while engine.phase == 'calibration':
            tick = engine.advance(np.zeros(model.num_rotors))
            if tick.phase == 'calibration':
                samples.extend(tick.module_imu)
    streams = [ModuleStream(str(i), *(np.array([getattr(s, key) for s in samples
                                                if s.module_id == i])
                                      for key in ('stamp_s', 'gyro', 'accel')))
               for i in range(model.num_rotors + 1)]
    recording = align_streams(streams)
    assert recording.stamps.size >= 2990
    figures = {}
    for name, options in (('ours', CalibrationOptions()), ('paper', CalibrationOptions.paper())):
        result = solve_calibration(recording, MODULES, model.spins, options)
        figures[name] = calibration_errors(result.positions, model.imu_positions_body,
                                           result.rotations, model.imu_rotations)
    print(figures)
    assert figures['ours']['position_rmse_cm'] < 0.4
    assert figures['ours']['rotation_rmse_deg'] < 0.05
    assert figures['paper']['position_rmse_cm'] > 4.0 * figures['ours']['position_rmse_cm']
