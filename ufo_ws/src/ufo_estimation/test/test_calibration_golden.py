"""solve_calibration reproduces the stored seeded results bit for bit (calibration_golden.py)."""

import numpy as np
import pytest

from ufo_common.core.modules import load_modules

from . import calibration_golden as golden


@pytest.fixture(scope='module')
def stored():
    with np.load(golden.GOLDEN_FILE) as arrays:
        return dict(arrays)


@pytest.mark.parametrize('case', golden.CASES)
def test_the_seeded_results_are_reproduced_bit_for_bit(stored, case):
    result = golden.solve_case(case, load_modules(golden.MODULES_FILE))
    for field in golden.FIELDS:
        value = np.asarray(getattr(result, field))
        expected = stored[f'{case}/{field}']
        assert value.dtype == expected.dtype and value.shape == expected.shape, field
        assert np.array_equal(value, expected), (
            f'{case}: {field} differs by up to {np.abs(value - expected).max():.3g}')
