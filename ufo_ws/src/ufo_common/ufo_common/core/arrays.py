"""Checked float arrays for the cores (estimation, control, sim): one implementation of the input
checks that turn a malformed value into the caller's own ValueError subclass naming it, and of the
read-only copies that frozen results and configs hold.

Units, frames and shapes are the caller's: these helpers know only the shape tuple they are given.
"""

import array

import numpy as np


def checked_array(value, name: str, shape: tuple, error: type = ValueError, *,
                  finite: bool = True, positive: bool = False, copy: bool = False,
                  read_only: bool = False) -> np.ndarray:
    """``value`` as a float array of exactly ``shape``, else ``error(f'{name}: ...')``.

    value: anything np.asarray(value, dtype=float) accepts (list, array, number, numeric string).
    name: the argument, field or file key the message starts with. shape: the required shape,
    () for a scalar. error: the exception class raised, e.g. the caller's ValueError subclass.
    finite: refuse NaN and +-inf. positive: refuse any element <= 0 (or NaN). copy: return an own
    copy; without it the result may share memory with ``value``. read_only: return an own copy
    that cannot be written (it implies copy, so the caller's array is never write-protected).

    Messages, in the order checked: '{name}: not numeric: {value!r}', '{name}: expected shape
    {shape}, got {actual}', '{name}: must be finite, got {values}', '{name}: must be positive,
    got {values}'.
    """
    try:
        if copy or read_only:
            array = np.array(value, dtype=float)
        else:
            array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise error(f'{name}: not numeric: {value!r}') from None
    if array.shape != shape:
        raise error(f'{name}: expected shape {shape}, got {array.shape}')
    if finite and not np.isfinite(array).all():
        raise error(f'{name}: must be finite, got {array.tolist()}')
    if positive and not (array > 0.0).all():
        raise error(f'{name}: must be positive, got {array.tolist()}')
    if read_only:
        array.setflags(write=False)
    return array


def read_only_copy(value) -> np.ndarray:
    """An own float copy of ``value`` (any shape) that cannot be written; no other checks."""
    array = np.array(value, dtype=float)
    array.setflags(write=False)
    return array


def freeze_array_fields(instance) -> None:
    """Replace every ndarray attribute of ``instance`` by :func:`read_only_copy` of it.

    For the __post_init__ of a frozen dataclass, so that neither the caller's arrays nor the
    instance can change later; other attributes (floats, None, dicts) are left as they are.
    """
    for name, value in list(vars(instance).items()):
        if isinstance(value, np.ndarray):
            object.__setattr__(instance, name, read_only_copy(value))


def float64_field(values) -> array.array:
    """``values`` (any shape, flattened in C order) as the array.array('d') that a ROS float64[]
    message field holds: assigned so, the generated setter keeps it as it is, where a list costs
    a Python check of each element (and imports) at every assignment. The same doubles, bit for
    bit."""
    return array.array('d', np.asarray(values, dtype=float).tobytes())
