"""solve_calibration on faulty recordings: dead, stuck, NaN or missing module IMUs are refused
naming the module, and the fit check refuses recordings the rigid-body model does not fit."""

from pathlib import Path

import numpy as np
import pytest

from ufo_estimation.core.calibration import (MAX_FIT_RATIO, CalibrationInputError,
                                             InsufficientExcitationError, ModuleFaultError,
                                             PoorFitError, Recording, check_fit,
                                             solve_calibration)
from ufo_common.core.modules import load_modules

from . import synthetic

MODULES_FILE = Path(__file__).resolve().parents[2] / 'ufo_bringup' / 'config' / 'modules_paper.yaml'
SPIN = ['cw', 'ccw', 'cw', 'ccw']
# What MPU9250-class modules on real mounts do: white noise, 1 deg/s and 0.4 m/s^2 biases,
# 1.5 % scale factors, read delays up to 5 ms.
HARDWARE_ERRORS = synthetic.ImuErrors(
    gyro_noise_std=synthetic.MPU9250_GYRO_NOISE_STD,
    accel_noise_std=synthetic.MPU9250_ACCEL_NOISE_STD,
    gyro_bias=np.deg2rad(1.0), accel_bias=0.4, scale_factor=0.015, max_delay_s=0.005)


@pytest.fixture(scope='module')
def modules():
    return load_modules(MODULES_FILE)


@pytest.fixture(scope='module')
def platform():
    return synthetic.random_platform(np.random.default_rng(61), 4)


@pytest.fixture(scope='module')
def recording(platform):
    return synthetic.simulate_recording(platform, np.random.default_rng(62), duration_s=20.0,
                                        errors=HARDWARE_ERRORS)


def solve(recording, modules, gyro=None, accel=None):
    recording = Recording(recording.stamps, recording.gyro if gyro is None else gyro,
                          recording.accel if accel is None else accel)
    return solve_calibration(recording, modules, SPIN)


def set_module(values, module, value, axes=slice(None)):
    changed = np.array(values)
    changed[:, module, axes] = value
    return changed


@pytest.mark.parametrize('module, change, words', [
    (2, lambda g, a: (set_module(g, 2, 0.0), set_module(a, 2, 0.0)),
     r'module 2: gyro and accelerometer read exactly zero in all 2001 sets \(a dead IMU\?\)'),
    (0, lambda g, a: (set_module(g, 0, 0.0), set_module(a, 0, 0.0)),
     r'module 0 \(control module\): gyro and accelerometer read exactly zero'),
    (4, lambda g, a: (set_module(g, 4, 0.0), a), r'module 4: gyro reads exactly zero'),
    (1, lambda g, a: (g, set_module(a, 1, 0.0)), r'module 1: accelerometer reads exactly zero'),
    (3, lambda g, a: (set_module(g, 3, g[0, 3]), set_module(a, 3, a[0, 3])),
     r'module 3: gyro and accelerometer read one constant value .* \(a stuck IMU\?\)'),
    (1, lambda g, a: (set_module(g, 1, np.nan), set_module(a, 1, np.nan)),
     r'module 1: no finite sample in any of the 2001 sets \(gyro, accelerometer non-finite'),
    (2, lambda g, a: (g, set_module(a, 2, np.nan, 1)),
     r'module 2: no finite sample in any of the 2001 sets \(accelerometer non-finite'),
    (4, lambda g, a: (np.where(np.arange(2001)[:, None, None] % 10 == 3,
                               set_module(g, 4, np.inf), g), a),
     r'module 4: non-finite gyro in 200 of 2001 sets \(first at set 3\)'),
    (0, lambda g, a: (set_module(g, 0, 0.01 * g[:, 0]), a),
     r'module 0 \(control module\): gyro varies by .* median'),
    (3, lambda g, a: (g, set_module(a, 3, 0.1 * a[:, 3])),
     r'module 3: accelerometer reads .* m/s\^2 on average'),
    # readings about one axis only: the input checks pass, the least squares are singular
    (2, lambda g, a: (set_module(g, 2, 0.0, slice(1, 3)), a), r'module 2: .*no unique solution'),
])
def test_a_faulty_module_imu_is_refused_naming_the_module_and_the_fault(
        modules, recording, module, change, words):
    gyro, accel = change(recording.gyro, recording.accel)
    with pytest.raises(ModuleFaultError, match=words) as refusal:
        solve(recording, modules, gyro, accel)
    assert refusal.value.module == module
    assert isinstance(refusal.value, CalibrationInputError)
    assert len(str(refusal.value).splitlines()) == 1


def test_a_motionless_recording_is_still_blamed_on_the_motion_not_a_module(modules, platform):
    still = synthetic.simulate_recording(platform, np.random.default_rng(63), duration_s=10.0,
                                         still_s=20.0, errors=HARDWARE_ERRORS)
    with pytest.raises(InsufficientExcitationError, match='x/y/z axis'):
        solve(still, modules)


def test_a_good_recording_fits_to_its_noise_floor(modules, platform, recording):
    result = solve(recording, modules)
    check_fit(result)
    print(f'good recording: residual / floor {np.round(result.fit_ratios, 2)}')
    # data-derived floors match the drawn noise through the 4 Hz low-pass
    assert np.all((result.fit_ratios > 0.7) & (result.fit_ratios < 0.5 * MAX_FIT_RATIO))
    assert result.module_gyro_residuals[0] == 0.0
    assert np.all(result.module_gyro_residuals[1:] > 0.0)


@pytest.fixture(scope='module')
def misfits(platform, recording):
    """(name, recording, the module the fault is in or None when every module has it)."""
    lever = synthetic.simulate_recording(platform, np.random.default_rng(62), duration_s=20.0,
                                         errors=HARDWARE_ERRORS, lever_arm_in_body_frame=True)
    return [
        ('lever arm in the body frame', lever, None),
        ('accelerometer axes turned 90 deg', synthetic.remap_accel_axes(
            recording, 2, [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), 2),
        ('accelerometers swapped', synthetic.swap_accelerometers(recording, 1, 3), (1, 3)),
        ('flexing mount', synthetic.flexing_mount(recording, 4, np.deg2rad(1.5), 2.0), None),
    ]


def test_recordings_the_rigid_body_model_does_not_fit_are_refused_naming_the_worst_module(
        modules, platform, misfits):
    lines = []
    for name, bad, module in misfits:
        result = solve(bad, modules)
        with pytest.raises(PoorFitError, match=r'poor fit: module \d.* x its noise floor') as err:
            check_fit(result)
        assert err.value.ratio > MAX_FIT_RATIO and err.value.result is result
        if module is not None:
            assert err.value.module in np.atleast_1d(module), (name, result.fit_ratios)
        error_mm = 1e3 * np.sqrt(np.mean(np.sum((result.positions - platform.positions) ** 2,
                                               axis=1)))
        lines.append(f'{name}: worst {err.value.ratio:.1f} x (module {err.value.module}), '
                     f'positions {error_mm:.1f} mm off')
    print('\n' + '\n'.join(lines))
