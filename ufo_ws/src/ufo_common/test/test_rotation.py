"""Tests of the shared quaternion formulas (ufo_common.core.rotation) against scipy."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ufo_common.core.rotation import (matrix_to_quaternion, quaternion_multiply,
                                      quaternion_to_matrix, wrapped_angle)


def rotations(count, seed):
    """Random rotations and, to reach the branch off the trace, turns of 170-180 deg."""
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(count, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.r_[rng.uniform(0.0, math.pi, count // 2),
                   rng.uniform(math.radians(170.0), math.pi, count - count // 2)]
    return Rotation.from_rotvec(axes * angles[:, None])


def test_quaternion_to_matrix_is_scipy_s_and_normalises():
    for rotation in rotations(200, 1):
        x, y, z, w = rotation.as_quat()
        np.testing.assert_allclose(quaternion_to_matrix(x, y, z, w), rotation.as_matrix(),
                                   atol=1e-15)
        np.testing.assert_allclose(quaternion_to_matrix(3 * x, 3 * y, 3 * z, 3 * w),
                                   rotation.as_matrix(), atol=1e-15)


def test_without_normalising_a_unit_quaternion_gives_the_same_rotation():
    for rotation in rotations(50, 2):
        q = rotation.as_quat()
        np.testing.assert_allclose(quaternion_to_matrix(*q, normalise=False),
                                   quaternion_to_matrix(*q), atol=1e-15)
    # used as given: [1, 1, 1, 1] (norm 2) is no rotation unless normalised
    as_given = quaternion_to_matrix(1.0, 1.0, 1.0, 1.0, normalise=False)
    assert not np.allclose(as_given @ as_given.T, np.eye(3))
    normalised = quaternion_to_matrix(1.0, 1.0, 1.0, 1.0)
    np.testing.assert_allclose(normalised @ normalised.T, np.eye(3), atol=1e-15)


def test_matrix_to_quaternion_round_trips_with_w_not_negative():
    off_trace = 0
    for rotation in rotations(400, 3):
        matrix = rotation.as_matrix()
        q = matrix_to_quaternion(matrix)
        assert q[3] >= 0.0
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
        expected = rotation.as_quat()
        np.testing.assert_allclose(q, expected if expected[3] >= 0 else -expected, atol=1e-12)
        np.testing.assert_allclose(quaternion_to_matrix(*q), matrix, atol=1e-12)
        off_trace += q[3] <= 0.1
    assert off_trace > 50          # the branch off the largest diagonal entry is exercised


def test_quaternion_multiply_composes_as_the_matrices():
    a, b = rotations(2, 4)
    product = quaternion_multiply(a.as_quat(), b.as_quat())
    np.testing.assert_allclose(quaternion_to_matrix(*product),
                               a.as_matrix() @ b.as_matrix(), atol=1e-14)


def test_bad_input_raises_one_clear_error():
    with pytest.raises(ValueError, match='not a rotation'):
        quaternion_to_matrix(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match='not a rotation'):
        quaternion_to_matrix(math.nan, 0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match=r'rotation: expected shape \(3, 3\)'):
        matrix_to_quaternion(np.eye(4))


@pytest.mark.parametrize('angle, wrapped', [(0.0, 0.0), (3.0, 3.0), (-3.0, -3.0),
                                            (6.0, 6.0 - 2 * math.pi), (-6.1, -6.1 + 2 * math.pi),
                                            (math.pi, -math.pi), (7 * math.pi, -math.pi)])
def test_wrapped_angle_is_the_short_way_round(angle, wrapped):
    assert wrapped_angle(angle) == pytest.approx(wrapped)
    assert -math.pi <= wrapped_angle(angle) < math.pi
