"""Tests of the shared array checks of the cores (ufo_common.core.arrays)."""

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import pytest

from ufo_common.core.arrays import (checked_array, float64_field, freeze_array_fields,
                                    read_only_copy)


class FieldError(ValueError):
    """Stands for a caller's own error class."""


def test_valid_input_becomes_a_float_array_of_the_shape():
    array = checked_array([[1, 2, 3]], 'row', (1, 3), FieldError)
    assert array.dtype == float
    assert array.shape == (1, 3)
    np.testing.assert_array_equal(array, [[1.0, 2.0, 3.0]])
    assert checked_array(2, 'scalar', ()).shape == ()


@pytest.mark.parametrize('value, shape, options, message', [
    ('fast', (3,), {}, r"^speed: not numeric: 'fast'$"),
    ([[1.0, 2.0], [3.0]], (2, 2), {}, r'^speed: not numeric: '),
    ([1.0, 2.0], (3,), {}, r'^speed: expected shape \(3,\), got \(2,\)$'),
    ([1.0, math.nan, 3.0], (3,), {}, r'^speed: must be finite, got \[1\.0, nan, 3\.0\]$'),
    ([1.0, -math.inf, 3.0], (3,), {}, r'^speed: must be finite'),
    ([1.0, 0.0, 3.0], (3,), {'positive': True}, r'^speed: must be positive, got \[1\.0, 0\.0, 3'),
    (math.nan, (), {'finite': False, 'positive': True}, r'^speed: must be positive, got nan$'),
])
def test_bad_input_raises_the_callers_error_naming_it(value, shape, options, message):
    with pytest.raises(FieldError, match=message):
        checked_array(value, 'speed', shape, FieldError, **options)


def test_the_checks_run_in_order_not_numeric_shape_finite_positive():
    with pytest.raises(FieldError, match='expected shape'):
        checked_array([math.nan, -1.0], 'speed', (3,), FieldError, positive=True)
    with pytest.raises(FieldError, match='must be finite'):
        checked_array([math.nan, -1.0], 'speed', (2,), FieldError, positive=True)


def test_finite_false_lets_nan_and_inf_through():
    array = checked_array([math.nan, math.inf, 1.0], 'sample', (3,), finite=False)
    assert math.isnan(array[0]) and math.isinf(array[1])


def test_without_copy_a_float_array_is_not_copied_but_with_copy_it_is():
    source = np.array([1.0, 2.0, 3.0])
    assert np.shares_memory(checked_array(source, 'v', (3,)), source)
    copied = checked_array(source, 'v', (3,), copy=True)
    assert not np.shares_memory(copied, source)
    assert copied.flags.writeable


def test_read_only_gives_an_own_copy_and_leaves_the_callers_array_writable():
    source = np.array([1.0, 2.0, 3.0])
    frozen = checked_array(source, 'v', (3,), read_only=True)
    assert not frozen.flags.writeable
    assert source.flags.writeable
    source[0] = 9.0
    assert frozen[0] == 1.0
    with pytest.raises(ValueError):
        frozen[1] = 0.0


def test_read_only_copy_keeps_any_shape():
    source = np.arange(24).reshape(2, 3, 4)
    frozen = read_only_copy(source)
    assert frozen.shape == (2, 3, 4) and frozen.dtype == float
    assert not frozen.flags.writeable and not np.shares_memory(frozen, source)


@dataclass(frozen=True, eq=False)
class Holder:
    matrix: np.ndarray
    count: int
    optional: Optional[np.ndarray] = None
    label: str = 'x'

    def __post_init__(self):
        freeze_array_fields(self)


def test_freeze_array_fields_replaces_only_the_ndarrays_by_read_only_float_copies():
    matrix = np.eye(2, dtype=int)
    holder = Holder(matrix, 3, np.zeros(4))
    assert holder.matrix.dtype == float and not holder.matrix.flags.writeable
    assert not holder.optional.flags.writeable
    matrix[0, 0] = 5
    assert holder.matrix[0, 0] == 1.0
    assert matrix.flags.writeable
    assert holder.count == 3 and holder.label == 'x'
    assert Holder(matrix, 1).optional is None


def test_a_float64_field_holds_the_same_doubles_in_c_order():
    values = np.array([[0.1, -2.5e-300], [np.pi, 7.0]])
    field = float64_field(values)
    assert field.typecode == 'd'
    assert list(field) == [0.1, -2.5e-300, math.pi, 7.0]
    assert list(float64_field(values.T)) == [0.1, math.pi, -2.5e-300, 7.0]
    assert list(float64_field([1, 2])) == [1.0, 2.0]
