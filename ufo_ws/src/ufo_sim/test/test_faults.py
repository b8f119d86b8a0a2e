"""Fault injection: the fault file's validation, each fault's effect on the engine's outputs, the
closed loop and the summary's fault fields."""

import re
from pathlib import Path

import numpy as np
import pytest
from ufo_control.core.flight import FlightConfig
from ufo_common.core.constants import GRAVITY
from ufo_estimation.core.calibration import ModuleFaultError
from ufo_common.core.modules import load_modules
from ufo_common.core.yaml_files import load_node_parameters

from ufo_sim import demo
from ufo_sim.core.closed_loop import Mission, fly_mission
from ufo_sim.core.engine import SimConfig, SimConfigError, SimulationEngine, \
    sim_config_from_parameters
from ufo_sim.core.faults import FaultFileError, MocapFaults, load_faults
from ufo_sim.core.metrics import fault_fields, max_error_cm, motors_stopped_s
from ufo_sim.core.platform import build_model, hover_thrust, load_platform, paper_platform_path
from ufo_sim.core.sensors import ImuErrorConfig, MocapSample

SRC = Path(__file__).resolve().parents[2]
MODULES = load_modules(SRC / 'ufo_bringup' / 'config' / 'modules_paper.yaml')
MODEL = build_model(load_platform(paper_platform_path('A')), MODULES)
IDEAL = SimConfig(imu_errors=ImuErrorConfig.ideal(), attitude_imu_errors=ImuErrorConfig.ideal(),
                  attitude_noise_rad=0.0, mocap_position_noise_m=0.0,
                  mocap_drop_probability=0.0)
EVERY_TYPE = [
    {'type': 'mocap_dropout', 'start': 40.0, 'duration': 2.0},
    {'type': 'mocap_freeze', 'start': 40.0, 'duration': 5.0},
    {'type': 'mocap_outlier', 'start': 40.0, 'duration': 1.0, 'rate': 10.0,
     'offset': [0.5, 0.0, 0.0]},
    {'type': 'rotor_degradation', 'start': 60.0, 'module': 1, 'factor': 0.7},
    {'type': 'payload_change', 'start': 40.0, 'mass_factor': 1.3},
    {'type': 'force', 'start': 40.0, 'duration': 3.0, 'force': [2.0, 0.0, 0.0]},
    {'type': 'torque', 'start': 40.0, 'duration': 0.2, 'torque': [0.5, 0.0, 0.0]},
    {'type': 'imu_stale', 'start': 40.0, 'duration': 0.3},
    {'type': 'module_imu', 'module': 2, 'mode': 'zeros'},
]


def schedule(*entries, num_rotors=4):
    return load_faults({'faults': list(entries)}, num_rotors)


def engine_with(*entries, config=IDEAL, seed=3):
    return SimulationEngine(MODEL, config, np.random.default_rng(seed),
                            faults=schedule(*entries), takeoff_s=0.0)


def ticks(engine, thrust, seconds):
    outputs = [engine.start()]
    outputs += [engine.advance(thrust) for _ in range(int(round(seconds / engine.tick_s)))]
    return outputs


# --- the file -------------------------------------------------------------------------------
def test_the_schema_example_loads_and_is_repeated_as_given(tmp_path):
    path = tmp_path / 'faults.yaml'
    path.write_text('faults:\n' + ''.join(f'  - {entry}\n' for entry in EVERY_TYPE))
    loaded = load_faults(path, 4)
    assert [f.type for f in loaded.faults] == [e['type'] for e in EVERY_TYPE]
    assert list(loaded.given) == EVERY_TYPE
    assert loaded.faults[3].duration_s is None          # permanent
    np.testing.assert_array_equal(loaded.thrust_factors(59.9), np.ones(4))
    np.testing.assert_array_equal(loaded.thrust_factors(1e4), [0.7, 1.0, 1.0, 1.0])
    assert loaded.mass_factor(39.9) == 1.0 and loaded.mass_factor(40.0) == 1.3
    np.testing.assert_array_equal(loaded.external_force(42.9), [2.0, 0.0, 0.0])
    np.testing.assert_array_equal(loaded.external_force(43.0), np.zeros(3))
    np.testing.assert_array_equal(loaded.external_torque(40.1), [0.5, 0.0, 0.0])
    np.testing.assert_array_equal(loaded.external_torque(40.2), np.zeros(3))
    assert loaded.attitude_missing(40.2) and not loaded.attitude_missing(40.3)
    assert loaded.module_imu_mode(2) == 'zeros' and loaded.module_imu_mode(1) is None


@pytest.mark.parametrize('entry, message', [
    ({'type': 'mocap_blackout', 'start': 1.0}, r'faults\[1\]\.type: unknown fault type'),
    ({'type': 'mocap_dropout', 'strat': 1.0}, r"faults\[1\]: unknown key\(s\) \['strat'\]"),
    ({'type': 'mocap_dropout'}, r'faults\[1\]\.start: missing'),
    ({'type': 'mocap_dropout', 'start': 1.0, 'duration': -2.0}, r'faults\[1\]\.duration: must'),
    ({'type': 'mocap_dropout', 'start': -1.0}, r'faults\[1\]\.start: must be >= 0'),
    ({'type': 'torque', 'start': 1.0, 'torque': [1.0, 0.0]},
     r'faults\[1\]\.torque: expected 3 numbers'),
    ({'type': 'torque', 'start': 1.0, 'torque': [1.0, float('nan'), 0.0]},
     r'faults\[1\]\.torque: must be finite'),
    ({'type': 'torque', 'start': 1.0, 'force': [1.0, 0.0, 0.0]},
     r"faults\[1\]: unknown key\(s\) \['force'\] for torque"),
    ({'type': 'imu_stale', 'start': 'soon'}, r'faults\[1\]\.start: expected a number'),
    ({'type': 'imu_stale', 'start': float('inf')}, r'faults\[1\]\.start: must be finite'),
    ({'type': 'rotor_degradation', 'start': 1.0, 'module': 5, 'factor': 0.7},
     r'faults\[1\]\.module: must be 1\.\.4'),
    ({'type': 'rotor_degradation', 'start': 1.0, 'module': 0, 'factor': 0.7},
     r'faults\[1\]\.module: must be 1\.\.4'),
    ({'type': 'rotor_degradation', 'start': 1.0, 'module': 1, 'factor': 1.5},
     r'faults\[1\]\.factor: must be >= 0 and <= 1'),
    ({'type': 'payload_change', 'start': 1.0, 'mass_factor': 0.0},
     r'faults\[1\]\.mass_factor: must be > 0'),
    ({'type': 'force', 'start': 1.0, 'force': [2.0, 0.0]}, r'faults\[1\]\.force: expected 3'),
    ({'type': 'force', 'start': 1.0, 'force': [float('nan'), 0.0, 0.0]},
     r'faults\[1\]\.force: must be finite'),
    ({'type': 'mocap_outlier', 'start': 1.0, 'rate': 0.0, 'offset': [0.5, 0.0, 0.0]},
     r'faults\[1\]\.rate: must be > 0'),
    ({'type': 'mocap_outlier', 'start': 1.0, 'rate': 10.0},
     r'faults\[1\]\.offset: missing'),
    ({'type': 'module_imu', 'module': 5, 'mode': 'zeros'},
     r'faults\[1\]\.module: must be 0 \(control module\) or 1\.\.4'),
    ({'type': 'module_imu', 'module': 1, 'mode': 'dead'}, r'faults\[1\]\.mode: must be one of'),
    ('mocap_dropout', r'faults\[1\]: expected a mapping'),
])
def test_a_bad_fault_is_refused_naming_the_file_entry_and_key(tmp_path, entry, message):
    path = tmp_path / 'bad.yaml'
    path.write_text(f'faults:\n  - {EVERY_TYPE[0]}\n  - {entry!r}\n'
                    if isinstance(entry, str) else f'faults:\n  - {EVERY_TYPE[0]}\n  - {entry}\n'
                    .replace('nan', '.nan').replace('inf', '.inf'))
    with pytest.raises(FaultFileError, match=re.escape(str(path)) + ': ' + message):
        load_faults(path, 4)


@pytest.mark.parametrize('text, message', [
    ('faults: {type: imu_stale}\n', 'faults: expected a list'),
    ('fault:\n  - {type: imu_stale, start: 1.0}\n', 'expected one key faults'),
    ('faults: [\n', 'not valid YAML'),
])
def test_a_malformed_file_is_refused_naming_it(tmp_path, text, message):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(FaultFileError, match=message) as raised:
        load_faults(path, 4)
    assert str(path) in str(raised.value)


def test_the_engine_refuses_a_schedule_for_another_platform_or_without_a_takeoff_time():
    with pytest.raises(SimConfigError, match='faults'):
        SimulationEngine(MODEL, IDEAL, np.random.default_rng(0),
                         faults=schedule(num_rotors=6), takeoff_s=0.0)
    with pytest.raises(SimConfigError, match='takeoff_s'):
        SimulationEngine(MODEL, IDEAL, np.random.default_rng(0),
                         faults=schedule({'type': 'imu_stale', 'start': 1.0}))


# --- mocap ----------------------------------------------------------------------------------
def test_mocap_faults_drop_freeze_and_offset_by_capture_stamp():
    faults = MocapFaults(schedule(
        {'type': 'mocap_dropout', 'start': 1.0, 'duration': 0.5},
        {'type': 'mocap_freeze', 'start': 2.0, 'duration': 0.5},
        {'type': 'mocap_outlier', 'start': 3.0, 'duration': 1.0, 'rate': 4.0,
         'offset': [0.5, 0.0, -0.1]}), origin_s=10.0)
    stamps = 10.0 + np.arange(0, 300) / 75.0
    samples = [MocapSample(float(t), np.array([t, 0.0, 1.0]), np.array([0.0, 0.0, 0.0, 1.0]))
               for t in stamps]
    out = faults.apply(samples[:100]) + faults.apply(samples[100:])   # state kept across calls
    flight = np.array([s.stamp_s for s in out]) - 10.0
    assert not np.any((flight >= 1.0 - 1e-9) & (flight < 1.5 - 1e-9))
    assert len(out) == len(samples) - round(0.5 * 75)
    frozen = [s for s, t in zip(out, flight) if 2.0 - 1e-9 <= t < 2.5 - 1e-9]
    before = [s for s, t in zip(out, flight) if t < 2.0 - 1e-9][-1]
    assert len(frozen) == round(0.5 * 75)
    assert all(s.position is before.position and s.quaternion is before.quaternion
               for s in frozen)
    assert len({s.stamp_s for s in frozen}) == len(frozen)            # fresh stamps
    offset = [t for s, t in zip(out, flight) if s.position[0] - (s.stamp_s) > 0.4]
    np.testing.assert_allclose(offset, [3.0, 3.25, 3.5, 3.75], atol=1.0 / 75.0)


def test_engine_mocap_dropout_and_freeze_change_only_the_delivered_mocap():
    healthy = ticks(SimulationEngine(MODEL, IDEAL, np.random.default_rng(3)), np.zeros(4), 2.0)
    faulty = ticks(engine_with({'type': 'mocap_dropout', 'start': 0.5, 'duration': 0.4},
                               {'type': 'mocap_freeze', 'start': 1.2}), np.zeros(4), 2.0)
    assert all(np.array_equal(a.truth.position, b.truth.position)
               and np.array_equal(a.attitude.gyro, b.attitude.gyro)
               for a, b in zip(healthy, faulty))
    delivered = [s for out in faulty for s in out.mocap]
    stamps = np.array([s.stamp_s for s in delivered])
    assert not np.any((stamps >= 0.5) & (stamps < 0.9 - 1e-9))
    frozen = [s for s in delivered if s.stamp_s >= 1.2 - 1e-9]
    last = [s for s in delivered if s.stamp_s < 1.2 - 1e-9][-1]
    assert len(frozen) > 20
    assert all(np.array_equal(s.position, last.position) for s in frozen)


# --- dynamics -------------------------------------------------------------------------------
def test_a_degraded_rotor_gives_its_factor_of_the_thrust():
    thrust = hover_thrust(MODEL) * 0.5          # stays on the ground
    out = ticks(engine_with({'type': 'rotor_degradation', 'start': 0.5, 'module': 2,
                             'factor': 0.6}), thrust, 1.0)
    np.testing.assert_allclose(out[70].applied_thrust, thrust, rtol=1e-3)       # 0.47 s
    expected = thrust * [1.0, 0.6, 1.0, 1.0]
    np.testing.assert_allclose(out[-1].applied_thrust, expected, rtol=1e-3)


def test_a_payload_change_keeps_a_lift_off_thrust_on_the_ground():
    thrust = hover_thrust(MODEL) * 1.2
    healthy = ticks(SimulationEngine(MODEL, IDEAL, np.random.default_rng(3)), thrust, 1.0)
    heavy = ticks(engine_with({'type': 'payload_change', 'start': 0.0, 'mass_factor': 1.3}),
                  thrust, 1.0)
    assert healthy[-1].truth.position[2] > healthy[0].truth.position[2] + 0.3
    assert abs(heavy[-1].truth.position[2] - heavy[0].truth.position[2]) < 0.002


def test_a_force_accelerates_the_cm_by_f_over_m():
    mass = MODEL.mass
    force = [mass * 1.0, 0.0, 2.0 * mass * GRAVITY]     # 1 m/s^2 along x, g net upwards
    out = ticks(engine_with({'type': 'force', 'start': 0.0, 'duration': 0.6, 'force': force}),
                np.zeros(4), 1.0)
    start, at = out[0].truth.cm_position, out[round(0.6 * 150)].truth.cm_position
    np.testing.assert_allclose(at - start, [0.5 * 0.36, 0.0, 0.5 * GRAVITY * 0.36],
                               rtol=0.03, atol=0.002)
    velocity = out[round(0.8 * 150)].truth.velocity - out[round(0.7 * 150)].truth.velocity
    np.testing.assert_allclose(velocity / 0.1, [0.0, 0.0, -GRAVITY], atol=0.05)  # gone: falls


def test_a_torque_spins_the_body_by_inertia_inverse_times_the_impulse_in_body_axes():
    """Lifted clear of the ground (2 m g through the CM), a body torque I alpha for 0.3 s gives
    omega = alpha 0.3 s in body axes (small angles: the gyroscopic term is second order); after
    it the rate stays and the CM never felt it."""
    alpha = np.array([2.0, -1.0, 0.5])                     # rad/s^2, body
    lift = {'type': 'force', 'start': 0.0, 'duration': 0.6,
            'force': [0.0, 0.0, 2.0 * MODEL.mass * GRAVITY]}
    knock = {'type': 'torque', 'start': 0.1, 'duration': 0.3,
             'torque': (MODEL.inertia @ alpha).tolist()}
    out = ticks(engine_with(lift, knock), np.zeros(4), 0.6)
    np.testing.assert_allclose(out[round(0.1 * 150)].truth.angular_velocity, np.zeros(3),
                               atol=1e-6)
    for at in (0.4, 0.55):
        np.testing.assert_allclose(out[round(at * 150)].truth.angular_velocity, alpha * 0.3,
                                   rtol=0.03, atol=0.01)
    lifted = ticks(engine_with(lift), np.zeros(4), 0.6)
    np.testing.assert_allclose(out[-1].truth.cm_position, lifted[-1].truth.cm_position,
                               atol=1e-6)


def test_imu_stale_withholds_the_attitude_samples_of_its_window():
    out = ticks(engine_with({'type': 'imu_stale', 'start': 0.5, 'duration': 0.3}),
                np.zeros(4), 1.0)
    missing = np.array([o.time_s for o in out if o.attitude is None])
    assert missing.size == round(0.3 * 150)
    assert missing.min() == pytest.approx(0.5) and missing.max() < 0.8


@pytest.mark.parametrize('mode', ['zeros', 'nan', 'missing'])
def test_a_dead_module_imu_spoils_only_its_calibration_samples(mode):
    config = SimConfig(calibration_seconds=1.0, calibration_still_seconds=0.5)
    out = ticks(SimulationEngine(MODEL, config, np.random.default_rng(2),
                                 faults=schedule({'type': 'module_imu', 'module': 2,
                                                  'mode': mode})), np.zeros(4), 1.5)
    samples = [s for o in out for s in o.module_imu]
    calibration = [s for s in samples if s.stamp_s <= 1.0]
    dead = [s for s in calibration if s.module_id == 2]
    others = [s for s in calibration if s.module_id == 1]
    assert len(others) > 90 and np.all(np.isfinite([s.gyro for s in others]))
    assert np.any(np.abs([s.accel for s in others]) > 1.0)
    if mode == 'missing':
        assert dead == []
    else:
        fill = 0.0 if mode == 'zeros' else np.nan
        assert len(dead) == len(others)
        np.testing.assert_array_equal([np.r_[s.gyro, s.accel] for s in dead],
                                      np.full((len(dead), 6), fill))
    flight = [s for s in samples if s.stamp_s > 1.05 and s.module_id == 2]
    assert flight and np.all(np.isfinite([s.accel for s in flight]))


# --- the closed loop and the summary --------------------------------------------------------
@pytest.mark.parametrize('mode, problem', [
    ('nan', 'module 2: 0 of 1201 samples usable (1201 non-finite): no set can be made without '
            'it (0 IMU sets in the 12.0 s calibration window)'),
    ('missing', 'module 2: no sample received (a silent IMU or a wrong topic module_2/imu?) '
                '(0 IMU sets in the 12.0 s calibration window)'),
    ('zeros', 'module 2: gyro and accelerometer read exactly zero in all'),
])
def test_a_dead_module_imu_refuses_the_calibration_naming_the_module(mode, problem):
    mission = Mission(calibration_s=12.0, flight_s=10.0, landing_reserve_s=1.0)
    with pytest.raises(ModuleFaultError) as refused:
        fly_mission(MODEL, MODULES, mission, np.random.default_rng(1), faults=schedule(
            {'type': 'module_imu', 'module': 2, 'mode': mode}))
    assert refused.value.module == 2
    assert str(refused.value).startswith(problem), str(refused.value)


def shipped_configs():
    """The sim's and the controller's settings from their shipped config files, under the
    ideal profile (the fault campaign's, whose outcomes these tests check)."""
    return (sim_config_from_parameters({**load_node_parameters(
                SRC / 'ufo_bringup' / 'config' / 'sim.yaml', 'sim'), 'profile': 'ideal'}),
            FlightConfig.from_parameters(load_node_parameters(
                SRC / 'ufo_bringup' / 'config' / 'controller.yaml', 'controller')))


def test_the_watchdog_holds_the_hover_trim_while_imu_is_briefly_stale_and_the_fields():
    sim, flight = shipped_configs()
    mission = Mission(calibration_s=12.0, flight_s=22.0)
    faults = schedule({'type': 'imu_stale', 'start': 8.0, 'duration': 0.3})
    run = fly_mission(MODEL, MODULES, mission, np.random.default_rng(5), sim, flight,
                      faults=faults)
    missing = np.array(run.attitude_missing) - mission.takeoff_s
    assert missing.size == 45 and missing.min() == pytest.approx(8.0, abs=1e-6)
    rows = np.isin(run.thrust[:, 0], run.attitude_missing).nonzero()[0]
    held = run.thrust[rows[0], 1:]
    assert held.min() > 0.5
    np.testing.assert_array_equal(run.thrust[rows, 1:], np.tile(held, (rows.size, 1)))
    assert not np.array_equal(run.thrust[rows[0] - 1, 1:], held)     # not the last command
    assert not np.array_equal(run.thrust[rows[-1] + 1, 1:], held)
    # the last command held open loop kicked A 52 cm off its setpoint (docs/safety.md)
    t = run.truth[:, 0] - mission.takeoff_s
    assert max_error_cm(t, run.truth[:, 1:4], run.setpoints[:, 0] - mission.takeoff_s,
                        run.setpoints[:, 1:], 8.0, 12.0) < 8.0
    summary = run.summary()
    assert summary['faults'] == [{'type': 'imu_stale', 'start': 8.0, 'duration': 0.3}]
    assert {'t': 5.0, 'kind': 'mode', 'message': 'takeoff -> hover'} in summary['events']
    assert [e['kind'] for e in summary['events'] if 8.0 <= e['t'] < 8.35] == ['watchdog'] * 2
    stopped = summary['motors_stopped_s']
    assert stopped is not None and 12.0 < stopped <= 22.0
    assert not run.thrust[run.thrust[:, 0] >= mission.takeoff_s + stopped - 1e-9, 1:].any()


def test_imu_stale_beyond_the_watchdog_timeout_stops_the_motors():
    sim, flight = shipped_configs()
    mission = Mission(calibration_s=12.0, flight_s=14.0)
    run = fly_mission(MODEL, MODULES, mission, np.random.default_rng(5), sim, flight,
                      faults=schedule({'type': 'imu_stale', 'start': 8.0, 'duration': 1.0}))
    summary = run.summary()
    limit = flight.supervisor.imu_timeout_s
    assert 8.0 + limit <= summary['motors_stopped_s'] <= 8.0 + limit + 0.02
    assert any(e['kind'] == 'failsafe' and 'no imu for' in e['message']
               for e in summary['events'])


def test_motors_stopped_is_the_start_of_the_last_all_zero_run():
    t = np.arange(10) * 0.5 - 1.0
    thrust = np.ones((10, 2))
    thrust[:2] = 0.0          # before take-off: not counted
    thrust[4] = 0.0           # a zero command in flight, the motors run again after it
    thrust[7:] = 0.0
    assert motors_stopped_s(t, thrust) == 2.5
    assert motors_stopped_s(t, np.ones((10, 2))) is None
    assert motors_stopped_s(t, np.zeros((10, 2))) == 0.0
    fields = fault_fields([{'type': 'imu_stale', 'start': 1.0}], [(12.5, 'failsafe', 'x')],
                          t + 10.0, thrust, 10.0)
    assert fields == {'faults': [{'type': 'imu_stale', 'start': 1.0}],
                      'events': [{'t': 2.5, 'kind': 'failsafe', 'message': 'x'}],
                      'motors_stopped_s': 2.5}


def test_the_demo_refuses_a_bad_fault_file_in_one_line_before_it_starts(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('faults:\n  - {type: rotor_degradation, start: 1.0, module: 9, factor: 0.5}\n')
    with pytest.raises(SystemExit) as raised:
        demo.main(['--faults', str(bad), '--out', str(tmp_path / 'run')])
    assert raised.value.code == 1
    error = capsys.readouterr().err.strip()
    assert error.startswith(f'demo: --faults {bad}: faults[0].module: must be 1..4')
    assert '\n' not in error
    assert not (tmp_path / 'run').exists()
