"""solve_calibration against analytic rigid-body recordings (test/synthetic.py)."""

from pathlib import Path

import numpy as np
import pytest

from ufo_estimation.core.calibration import (CalibrationInputError, CalibrationOptions,
                                             InsufficientExcitationError, Recording,
                                             polygon_inertia, solve_calibration)
from ufo_common.core.modules import load_modules

from . import synthetic

MODULES_FILE = Path(__file__).resolve().parents[2] / 'ufo_bringup' / 'config' / 'modules_paper.yaml'
MPU9250_WITH_ERRORS = synthetic.ImuErrors(
    gyro_noise_std=synthetic.MPU9250_GYRO_NOISE_STD,
    accel_noise_std=synthetic.MPU9250_ACCEL_NOISE_STD,
    gyro_bias=np.deg2rad(1.0), accel_bias=0.3, scale_factor=0.01)


@pytest.fixture(scope='module')
def modules():
    return load_modules(MODULES_FILE)


def alternating_spin(num_rotors):
    return ['cw' if k % 2 == 0 else 'ccw' for k in range(num_rotors)]


def position_rmse(estimate, truth):
    return float(np.sqrt((np.linalg.norm(estimate - truth, axis=1) ** 2).mean()))


def rotation_errors_deg(estimate, truth):
    cosine = (np.trace(np.swapaxes(estimate, 1, 2) @ truth, axis1=1, axis2=2) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))


def as_recording(synthetic_recording) -> Recording:
    return Recording(synthetic_recording.stamps, synthetic_recording.gyro,
                     synthetic_recording.accel)


def solve(recording, modules, **options):
    num_rotors = recording.gyro.shape[1] - 1
    return solve_calibration(as_recording(recording), modules, alternating_spin(num_rotors),
                             CalibrationOptions(**options))


@pytest.mark.parametrize('seed', [0, 1])
@pytest.mark.parametrize('estimate_biases', [True, False])
def test_ideal_imus_give_positions_to_a_millimetre_and_rotations_to_a_tenth_degree(
        modules, seed, estimate_biases):
    platform = synthetic.random_platform(np.random.default_rng(seed))
    recording = synthetic.simulate_recording(platform, np.random.default_rng(100 + seed),
                                             duration_s=40.0)
    result = solve(recording, modules, estimate_biases=estimate_biases)
    errors = np.linalg.norm(result.positions - platform.positions, axis=1)
    assert errors.max() < 1e-3
    assert rotation_errors_deg(result.rotations, platform.rotations).max() < 0.1
    np.testing.assert_array_equal(result.rotations[0], np.eye(3))
    assert abs(result.positions.sum(axis=0)).max() < 1e-12


def test_bias_extension_beats_the_plain_equations_on_mpu9250_class_imus(modules):
    platform = synthetic.random_platform(np.random.default_rng(7), num_propelling=6)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(8),
                                             errors=MPU9250_WITH_ERRORS)
    with_biases = position_rmse(solve(recording, modules).positions, platform.positions)
    plain = position_rmse(solve(recording, modules, estimate_biases=False).positions,
                          platform.positions)
    print(f'position RMSE: with biases {1e3 * with_biases:.2f} mm, '
          f'plain equations {1e3 * plain:.2f} mm')
    assert with_biases < 0.01
    assert plain > 3.0 * with_biases


def test_estimated_bias_differences_match_the_drawn_biases(modules):
    platform = synthetic.random_platform(np.random.default_rng(3), num_propelling=5)
    errors = synthetic.ImuErrors(gyro_noise_std=synthetic.MPU9250_GYRO_NOISE_STD,
                                 accel_noise_std=synthetic.MPU9250_ACCEL_NOISE_STD,
                                 gyro_bias=np.deg2rad(1.0), accel_bias=0.3)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(4),
                                             duration_s=60.0, errors=errors)
    result = solve(recording, modules)
    for estimate, drawn, tolerance in ((result.accel_biases, recording.accel_bias, 5e-3),
                                       (result.gyro_biases, recording.gyro_bias, 1e-4)):
        body = np.einsum('mij,mj->mi', platform.rotations, drawn)
        np.testing.assert_allclose(estimate, body - body.mean(axis=0), atol=tolerance)
    plain = solve(recording, modules, estimate_biases=False)
    assert not plain.accel_biases.any() and not plain.gyro_biases.any()


def test_position_sigma_predicts_the_noise_only_error(modules):
    platform = synthetic.random_platform(np.random.default_rng(11), num_propelling=8)
    errors = synthetic.ImuErrors(gyro_noise_std=synthetic.MPU9250_GYRO_NOISE_STD,
                                 accel_noise_std=synthetic.MPU9250_ACCEL_NOISE_STD)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(12), errors=errors)
    result = solve(recording, modules)
    predicted = float(np.sqrt((result.position_sigma ** 2).mean()))
    actual = position_rmse(result.positions, platform.positions)
    assert 0.33 < actual / predicted < 3.0


def test_plus_platform_configuration_matrix_matches_the_closed_form():
    arm, mount, cm, control_cm_z = 0.19, -0.115, -0.045, 0.02
    control_inertia = np.diag([2.7e-4, 2.4e-4, 2.3e-4])
    module_inertia = np.diag([5.0e-5, 3.85e-4, 3.86e-4])
    masses = {'control': 0.25, 'propelling': 0.13, 'payload': 0.05 * 4}
    modules = load_modules({
        'control_module': {'mass': masses['control'], 'inertia': control_inertia.tolist(),
                           'cm_offset': [0.0, 0.0, control_cm_z]},
        'propelling_module': {'mass': masses['propelling'], 'inertia': module_inertia.tolist(),
                              'cm_offset': [cm, 0.0, 0.0], 'mount_offset': [mount, 0.0, 0.0],
                              'drag_torque_ratio': 0.016, 'max_thrust': 6.5},
        'payload': {'mass_per_module': 0.05}})
    platform = synthetic.plus_platform(arm)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(5), duration_s=30.0)
    result = solve_calibration(as_recording(recording), modules, ['cw', 'ccw', 'cw', 'ccw'])
    # Arms along +-x keep the module axes, arms along +-y swap x and y; the payload is a square
    # with its corners on the axes at (arm + mount): I = m s^2/12 (x, y), m s^2/6 (z), s^2 = 2 q^2.
    cm_radius, corner = arm + cm, arm + mount
    roll, pitch = (control_inertia[axis, axis] + masses['control'] * control_cm_z ** 2
                   + 2.0 * (module_inertia[0, 0] + module_inertia[1, 1])
                   + 2.0 * masses['propelling'] * cm_radius ** 2
                   + masses['payload'] * corner ** 2 / 6.0 for axis in (0, 1))
    yaw = (control_inertia[2, 2] + 4.0 * (module_inertia[2, 2] + masses['propelling']
                                          * cm_radius ** 2)
           + masses['payload'] * corner ** 2 / 3.0)
    mass = masses['control'] + 4.0 * masses['propelling'] + masses['payload']
    drag = np.array([0.016, -0.016, 0.016, -0.016])
    expected = np.array([np.full(4, 1.0 / mass),
                         np.array([0.0, arm, 0.0, -arm]) / roll,
                         np.array([-arm, 0.0, arm, 0.0]) / pitch,
                         drag / yaw])
    np.testing.assert_allclose(result.config_matrix, expected, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(result.inertia, np.diag([roll, pitch, yaw]),
                               rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(result.drag_torque_ratios, drag)
    np.testing.assert_allclose(result.max_thrust, np.full(4, 6.5))


@pytest.mark.parametrize('num_rotors, paper_estimate', [(4, 0.970), (6, 1.330), (8, 1.690)])
def test_mass_follows_the_payload_per_module_rule(modules, num_rotors, paper_estimate):
    """Paper Table "The mass of all prototypes": estimates 0.970 / 1.330 / 1.690 kg."""
    platform = synthetic.random_platform(np.random.default_rng(num_rotors), num_rotors)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(1), duration_s=20.0)
    result = solve(recording, modules)
    assert result.mass == pytest.approx(paper_estimate, abs=1e-9)
    np.testing.assert_allclose(result.config_matrix[0], 1.0 / paper_estimate)


def test_weighed_payload_mass_replaces_the_rule(modules):
    weighed = load_modules({'control_module': vars(modules.control),
                            'propelling_module': vars(modules.propelling),
                            'payload': {'mass_guess': 0.208}})
    platform = synthetic.random_platform(np.random.default_rng(2), 4)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(2), duration_s=20.0)
    assert solve(recording, weighed).mass == pytest.approx(0.25 + 4 * 0.13 + 0.208)


def test_square_polygon_inertia_matches_the_closed_form():
    side, mass = 0.3, 0.2
    half = side / 2.0
    square = np.array([[half, half, 0.0], [-half, half, 0.0], [-half, -half, 0.0],
                       [half, -half, 0.0]])
    centroid, inertia = polygon_inertia(square, mass)
    np.testing.assert_allclose(centroid, 0.0, atol=1e-15)
    np.testing.assert_allclose(inertia, mass * side ** 2 * np.diag([1 / 12, 1 / 12, 1 / 6]),
                               atol=1e-15)
    # The same square tilted, shifted and started at another corner: I' = R I R^T.
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(0.4), -np.sin(0.4)],
                     [0.0, np.sin(0.4), np.cos(0.4)]]) @ synthetic.yaw_rotation(0.7)
    moved = np.roll(square, 1, axis=0) @ tilt.T + np.array([0.1, -0.2, 0.05])
    centroid, inertia = polygon_inertia(moved, mass)
    np.testing.assert_allclose(centroid, [0.1, -0.2, 0.05], atol=1e-15)
    np.testing.assert_allclose(inertia, tilt @ (mass * side ** 2 * np.diag(
        [1 / 12, 1 / 12, 1 / 6])) @ tilt.T, atol=1e-15)


def test_short_gaps_left_by_dropped_sets_are_interpolated_over(modules):
    platform = synthetic.random_platform(np.random.default_rng(21), 5)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(22), duration_s=40.0)
    keep = np.random.default_rng(23).random(recording.stamps.size) > 0.1
    keep[[0, -1]] = True
    gapped = Recording(recording.stamps[keep], recording.gyro[keep], recording.accel[keep])
    result = solve_calibration(gapped, modules, alternating_spin(5),
                               CalibrationOptions(sample_rate_hz=100.0))
    assert np.linalg.norm(result.positions - platform.positions, axis=1).max() < 1e-3
    assert result.segments == 1
    # 40 s on the grid less one 4 Hz period (0.25 s) at either end.
    assert result.kept_duration_s == pytest.approx(40.01 - 0.5, abs=1e-9)


def without_three_gaps(recording, rng: np.random.Generator):
    """The recording with three bursts of lost sets, 0.3-1.0 s each, one in each third of the
    first 81 s; returns the gapped (stamps, gyro, accel) and the gap durations (3,) s."""
    starts = 5.0 + 28.0 * np.arange(3) + rng.uniform(0.0, 20.0, 3)
    durations = rng.uniform(0.3, 1.0, 3)
    keep = np.ones(recording.stamps.size, dtype=bool)
    for start, duration in zip(starts, durations):
        keep &= ~((recording.stamps > start) & (recording.stamps < start + duration))
    return (recording.stamps[keep], recording.gyro[keep], recording.accel[keep]), durations


def test_long_gaps_split_the_recording_and_keep_the_mpu9250_accuracy(modules):
    platform = synthetic.random_platform(np.random.default_rng(7), num_propelling=6)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(8),
                                             errors=MPU9250_WITH_ERRORS)
    gapped, durations = without_three_gaps(recording, np.random.default_rng(9))
    assert np.diff(gapped[0]).max() > 0.3
    result = solve_calibration(Recording(*gapped), modules, alternating_spin(6))
    without_gaps = position_rmse(solve(recording, modules).positions, platform.positions)
    with_gaps = position_rmse(result.positions, platform.positions)
    print(f'position RMSE: without gaps {1e3 * without_gaps:.2f} mm, with gaps of '
          f'{durations.round(2)} s {1e3 * with_gaps:.2f} mm')
    assert with_gaps < 0.01
    assert abs(with_gaps - without_gaps) < 1e-3
    assert result.segments == 4
    # Each gap costs its own length (to a sample) plus one 4 Hz period on either side.
    assert result.kept_duration_s == pytest.approx(90.0 - durations.sum() - 3 * 0.5 - 0.5,
                                                   abs=0.03)


def test_ideal_imus_stay_exact_across_gaps_that_interpolation_would_bridge(modules):
    platform = synthetic.random_platform(np.random.default_rng(61), num_propelling=5)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(62))
    gapped, _ = without_three_gaps(recording, np.random.default_rng(63))
    split = solve_calibration(Recording(*gapped), modules, alternating_spin(5))
    bridged = solve_calibration(Recording(*gapped), modules, alternating_spin(5),
                                CalibrationOptions(max_gap_s=1.5))
    assert (split.segments, bridged.segments) == (4, 1)
    assert np.linalg.norm(split.positions - platform.positions, axis=1).max() < 1e-5
    # Interpolating 1 rad/s hand motion over the gaps corrupts the rows around them.
    assert np.linalg.norm(bridged.positions - platform.positions, axis=1).max() > 3e-4


def test_motion_without_rotation_about_y_is_refused_naming_y(modules):
    platform = synthetic.random_platform(np.random.default_rng(31), 4)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(32),
                                             duration_s=30.0, rate_rms_rad_s=(1.0, 0.05, 1.0))
    with pytest.raises(InsufficientExcitationError, match=r'\by axis') as refusal:
        solve(recording, modules)
    assert refusal.value.axes == ('y',)
    assert refusal.value.excitation_rad_s[1] < 0.1 < refusal.value.excitation_rad_s[0]


def test_a_motionless_recording_is_refused_naming_every_axis(modules):
    platform = synthetic.random_platform(np.random.default_rng(33), 4)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(34),
                                             duration_s=10.0, still_s=20.0)
    with pytest.raises(InsufficientExcitationError, match='x/y/z axis') as refusal:
        solve(recording, modules)
    assert refusal.value.axes == ('x', 'y', 'z')


@pytest.fixture(scope='module')
def short_recording():
    platform = synthetic.random_platform(np.random.default_rng(41), 4)
    return synthetic.simulate_recording(platform, np.random.default_rng(42), duration_s=20.0)


def with_value(array, index, value):
    changed = np.array(array)
    changed[index] = value
    return changed


@pytest.mark.parametrize('change, message', [
    (lambda r: (r.stamps, r.gyro[:, :4], r.accel[:, :4], alternating_spin(3)), 'at least 5'),
    (lambda r: (r.stamps, with_value(r.gyro, (100, 2, 1), np.nan), r.accel,
                alternating_spin(4)),
     r'module 2: non-finite gyro in 1 of 2001 sets \(first at set 100'),
    (lambda r: (r.stamps, r.gyro, with_value(r.accel, (7, 0, 2), np.inf),
                alternating_spin(4)),
     r'module 0 \(control module\): non-finite accelerometer'),
    (lambda r: (with_value(r.stamps, 50, r.stamps[49]), r.gyro, r.accel, alternating_spin(4)),
     'stamps: not strictly increasing'),
    (lambda r: (r.stamps[::-1], r.gyro, r.accel, alternating_spin(4)),
     'stamps: not strictly increasing'),
    (lambda r: (r.stamps, r.gyro, r.accel, alternating_spin(3)), 'spin: 3 entries'),
    (lambda r: (r.stamps, r.gyro, r.accel, ['cw', 'ccw', 'cw', 'up']), r'spin\[3\]'),
    (lambda r: (r.stamps[:150], r.gyro[:150], r.accel[:150], alternating_spin(4)),
     'min_samples'),
    (lambda r: (r.stamps, r.gyro, r.accel[..., :2], alternating_spin(4)), 'accel: expected'),
    (lambda r: (r.stamps[:-1], r.gyro, r.accel, alternating_spin(4)), 'gyro: expected'),
    (lambda r: (20.0 * r.stamps, r.gyro, r.accel, alternating_spin(4)),
     r'stamps: all 2000 steps are gaps .* 0\.00 s'),
])
def test_unusable_input_is_refused_naming_the_argument(modules, short_recording, change,
                                                       message):
    stamps, gyro, accel, spin = change(short_recording)
    with pytest.raises(CalibrationInputError, match=message):
        solve_calibration(Recording(stamps, gyro, accel), modules, spin)


def test_a_recording_that_is_mostly_gaps_is_refused_naming_the_kept_duration(
        modules, short_recording):
    r = short_recording
    # 0.6 s of sets, then 0.5 s lost, over 20 s: 18 whole chunks and a 0.21 s tail (dropped).
    # Each whole chunk keeps 0.1 s after trimming 0.25 s (one 4 Hz period) at both ends.
    keep = np.arange(r.stamps.size) % 110 < 60
    assert keep.sum() > 1000
    gapped = Recording(r.stamps[keep], r.gyro[keep], r.accel[keep])
    with pytest.raises(CalibrationInputError,
                       match=r'stamps: 1\.80 s \(180 samples .* 18 of 19 segments split at 18 '
                             r'gaps .* options\.min_samples = 200'):
        solve_calibration(gapped, modules, alternating_spin(4))
    accepted = solve_calibration(gapped, modules, alternating_spin(4),
                                 CalibrationOptions(min_samples=180))
    assert accepted.segments == 18
    assert accepted.kept_duration_s == pytest.approx(1.8)


def test_options_are_validated():
    with pytest.raises(CalibrationInputError, match='gyro_lowpass_hz'):
        CalibrationOptions(gyro_lowpass_hz=-1.0)
    with pytest.raises(CalibrationInputError, match='filter_order'):
        CalibrationOptions(filter_order=0)


def test_cutoff_above_nyquist_is_refused(modules, short_recording):
    r = short_recording
    with pytest.raises(CalibrationInputError, match='accel_lowpass_hz'):
        solve_calibration(as_recording(r), modules, alternating_spin(4),
                          CalibrationOptions(accel_lowpass_hz=60.0))


def test_scale_factors_are_estimated_up_to_their_common_part(modules):
    """2 % scale factors on every accelerometer axis, their mean over all IMUs and axes zero:
    the part the relative measurements can see. (The common part scales the geometry, and so
    does the gyros' mean scale error per body axis, which W inherits: docs/calibration.md.)"""
    platform = synthetic.random_platform(np.random.default_rng(61), num_propelling=6)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(62),
                                             duration_s=60.0)
    draws = np.random.default_rng(63).normal(0.0, 0.02, recording.gyro.shape[1:])
    draws -= draws.mean()
    gyro, accel = recording.gyro, recording.accel * (1.0 + draws)
    errors = {}
    for name, estimate in (('with', True), ('without', False)):
        result = solve_calibration(Recording(recording.stamps, gyro, accel), modules,
                                   alternating_spin(6),
                                   CalibrationOptions(estimate_scale_factors=estimate))
        errors[name] = position_rmse(result.positions, platform.positions)
        if estimate:
            np.testing.assert_allclose(result.accel_scale_errors, draws, atol=0.003)
    print(f'2 % scale factors: {1e3 * errors["with"]:.2f} mm estimated, '
          f'{1e3 * errors["without"]:.2f} mm not')
    assert errors['with'] < 0.0005 and errors['without'] > 5.0 * errors['with']


def test_time_offsets_of_tens_of_ms_are_found_and_the_rotations_keep_them_out(modules):
    platform = synthetic.random_platform(np.random.default_rng(63), num_propelling=5)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(64),
                                             duration_s=40.0,
                                             errors=synthetic.ImuErrors(max_delay_s=0.03))
    result = solve(recording, modules)
    np.testing.assert_allclose(result.time_offsets_s, recording.delays - recording.delays[0],
                               atol=2e-5)
    plain = solve(recording, modules, estimate_time_offsets=False)
    assert rotation_errors_deg(result.rotations, platform.rotations).max() < 0.01
    assert rotation_errors_deg(plain.rotations, platform.rotations).max() > 0.1
    assert position_rmse(result.positions, platform.positions) < 2e-4


def test_paper_options_turn_every_extension_off(modules):
    options = CalibrationOptions.paper(gyro_lowpass_hz=3.0)
    assert not (options.estimate_biases or options.estimate_scale_factors
                or options.estimate_time_offsets)
    assert options.gyro_lowpass_hz == 3.0
    platform = synthetic.random_platform(np.random.default_rng(65), num_propelling=4)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(66),
                                             duration_s=20.0)
    result = solve_calibration(as_recording(recording), modules, alternating_spin(4), options)
    assert not result.time_offsets_s.any() and not result.accel_scale_errors.any()
