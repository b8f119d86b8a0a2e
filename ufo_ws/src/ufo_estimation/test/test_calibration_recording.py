"""Recording (ufo_estimation.core.calibration), the calibration's one input type."""

import numpy as np
import pytest

from ufo_estimation.core.aggregator import ImuSetSample
from ufo_estimation.core.calibration import CalibrationInputError, Recording, solve_calibration
from ufo_common.core.modules import load_modules

from .calibration_golden import MODULES_FILE


def arrays(count=8, num_imus=5, seed=0):
    rng = np.random.default_rng(seed)
    stamps = 0.01 * np.arange(count)
    return (stamps, rng.standard_normal((count, num_imus, 3)),
            rng.standard_normal((count, num_imus, 3)),
            stamps[:, None] + rng.uniform(-0.004, 0.004, (count, num_imus)))


def test_without_module_stamps_every_module_is_stamped_with_the_ticks():
    stamps, gyro, accel, _ = arrays()
    recording = Recording(stamps, gyro, accel)
    np.testing.assert_array_equal(recording.module_stamps, np.repeat(stamps[:, None], 5, axis=1))
    assert recording.num_imus == 5


def test_the_arrays_are_read_only_float_copies():
    stamps, gyro, accel, module_stamps = arrays()
    recording = Recording(np.arange(8), gyro, accel, module_stamps)
    assert recording.stamps.dtype == float
    gyro[0, 0, 0] = 99.0
    assert recording.gyro[0, 0, 0] != 99.0
    with pytest.raises(ValueError):
        recording.accel[0, 0, 0] = 1.0


@pytest.mark.parametrize('change, message', [
    (lambda s, g, a, m: (s[:, None], g, a, m), r'stamps: expected shape \(K,\)'),
    (lambda s, g, a, m: (s, g[:-1], a, m), r'gyro: expected shape \(K=8, M, 3\), got \(7, 5, 3\)'),
    (lambda s, g, a, m: (s, g, a[..., :2], m), 'accel: expected the shape of gyro'),
    (lambda s, g, a, m: (s, g, a, m[:, :4]), r'module_stamps: expected shape \(8, 5\)'),
])
def test_arrays_that_do_not_fit_each_other_are_refused_naming_the_array(change, message):
    with pytest.raises(CalibrationInputError, match=message):
        Recording(*change(*arrays()))


def test_from_sets_stacks_the_aggregator_s_sets_in_order():
    stamps, gyro, accel, module_stamps = arrays()
    sets = [ImuSetSample(stamps[k], module_stamps[k], gyro[k], accel[k]) for k in range(8)]
    recording = Recording.from_sets(sets)
    for name, expected in (('stamps', stamps), ('gyro', gyro), ('accel', accel),
                           ('module_stamps', module_stamps)):
        np.testing.assert_array_equal(getattr(recording, name), expected)
    with pytest.raises(CalibrationInputError, match='sets: no IMU set'):
        Recording.from_sets([])


def test_solve_calibration_takes_a_recording_not_loose_arrays():
    stamps, gyro, accel, _ = arrays()
    with pytest.raises(TypeError, match='recording: expected a Recording, got ndarray'):
        solve_calibration(stamps, load_modules(MODULES_FILE))
