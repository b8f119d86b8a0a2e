"""Seeded calibrations whose results are stored bit for bit (calibration_golden.npz).

The .npz was written by ``python ufo_ws/src/ufo_estimation/test/calibration_golden.py`` from the
single-module calibration.py before it was split into the ``core/calibration`` package;
test_calibration_golden.py solves the same recordings and asserts every result field equal, so
a refactoring of the calibration cannot change a single bit of its output. Rewrite the file only
for a deliberate change of the results (and say so in the commit).

Cases: a random 6-rotor platform with MPU9250-class errors (noise, biases, 1 % scale factors,
up to 20 ms read delays) solved with the default options and with
``CalibrationOptions.paper()``; the same with three bursts of lost sets and per-module stamps
off their ticks (the aggregator's sets); a noise-free 4-rotor recording with the defaults.
BLAS runs on one thread, so its summation order (and the bits) do not depend on the host.
"""

from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ufo_common.core.modules import load_modules
from ufo_estimation.core.calibration import CalibrationOptions, Recording, solve_calibration

try:
    from . import synthetic
except ImportError:   # run as a script
    import synthetic

GOLDEN_FILE = Path(__file__).resolve().with_name('calibration_golden.npz')
MODULES_FILE = (Path(__file__).resolve().parents[2] / 'ufo_bringup' / 'config'
                / 'modules_paper.yaml')
FIELDS = ('positions', 'rotations', 'mass', 'inertia', 'config_matrix', 'drag_torque_ratios',
          'max_thrust', 'excitation_rad_s', 'position_sigma', 'accel_biases', 'gyro_biases',
          'accel_residual_rms', 'gyro_residual_rms', 'segments', 'kept_duration_s',
          'time_offsets_s', 'accel_scale_errors', 'rate_scale_error', 'module_accel_residuals',
          'module_accel_floors', 'module_gyro_residuals')
MPU9250_WITH_ERRORS = synthetic.ImuErrors(
    gyro_noise_std=synthetic.MPU9250_GYRO_NOISE_STD,
    accel_noise_std=synthetic.MPU9250_ACCEL_NOISE_STD,
    gyro_bias=np.deg2rad(1.0), accel_bias=0.3, scale_factor=0.01, max_delay_s=0.02)
CASES = ('errors_default', 'errors_paper', 'gaps_offsets_default', 'gaps_offsets_paper',
         'ideal_default')


def alternating_spin(num_rotors):
    return ['cw' if k % 2 == 0 else 'ccw' for k in range(num_rotors)]


def case_recording(case: str):
    """(stamps (K,), gyro (K, M, 3), accel (K, M, 3), module_stamps (K, M) or None) of a case."""
    if case.startswith('ideal'):
        platform = synthetic.random_platform(np.random.default_rng(31), num_propelling=4)
        recording = synthetic.simulate_recording(platform, np.random.default_rng(32),
                                                 duration_s=30.0)
        return recording.stamps, recording.gyro, recording.accel, None
    platform = synthetic.random_platform(np.random.default_rng(11), num_propelling=6)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(12),
                                             duration_s=40.0, errors=MPU9250_WITH_ERRORS)
    if case.startswith('errors'):
        return recording.stamps, recording.gyro, recording.accel, None
    rng = np.random.default_rng(13)
    keep = np.ones(recording.stamps.size, dtype=bool)
    for start in (6.0, 17.0, 29.0):
        keep &= ~((recording.stamps > start) & (recording.stamps < start + rng.uniform(0.3, 1.0)))
    # Each module's sample up to 3 ms off its set's tick, as the aggregator's sets hold them.
    stamps = recording.stamps[keep]
    module_stamps = stamps[:, None] + rng.uniform(-0.003, 0.003, (stamps.size, 7))
    return stamps, recording.gyro[keep], recording.accel[keep], module_stamps


def solve_case(case: str, modules):
    stamps, gyro, accel, module_stamps = case_recording(case)
    options = CalibrationOptions.paper() if case.endswith('paper') else CalibrationOptions()
    with threadpool_limits(limits=1, user_api='blas'):
        return solve_calibration(Recording(stamps, gyro, accel, module_stamps), modules,
                                 alternating_spin(gyro.shape[1] - 1), options)


def main():
    modules = load_modules(MODULES_FILE)
    arrays = {}
    for case in CASES:
        result = solve_case(case, modules)
        for field in FIELDS:
            arrays[f'{case}/{field}'] = np.asarray(getattr(result, field))
    np.savez(GOLDEN_FILE, **arrays)
    print(f'{GOLDEN_FILE}: {len(CASES)} cases, {len(arrays)} arrays')


if __name__ == '__main__':
    main()
