"""Small rotation helpers for the 150 Hz path (explicit formulas: scipy's Rotation costs ~20 us)."""

import math

import numpy as np


def wrapped_angle(angle_rad: float) -> float:
    """``angle_rad`` (rad) wrapped into [-pi, pi) (a yaw error the short way round)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def quaternion_to_matrix(x: float, y: float, z: float, w: float, *,
                         normalise: bool = True) -> np.ndarray:
    """Rotation matrix (3, 3) of the quaternion [x, y, z, w] (Hamilton, scalar last).

    normalise: divide by the norm first (a message's quaternion is unit only to its rounding);
    False uses the quaternion as it is, for one unit by construction (the sim's analytic truth,
    whose bits the sim keeps). Raises ValueError for a zero or non-finite quaternion.
    """
    if normalise:
        norm = math.sqrt(x * x + y * y + z * z + w * w)
        if not math.isfinite(norm) or norm < 1e-9:
            raise ValueError(f'quaternion [{x}, {y}, {z}, {w}] is not a rotation')
        x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion [x, y, z, w] (4,), w >= 0, of a proper rotation matrix (3, 3).

    From the trace while |w| > 0.1, else from the largest diagonal entry (no division by a
    small number). Raises ValueError for another shape.
    """
    m = np.asarray(rotation, dtype=float)
    if m.shape != (3, 3):
        raise ValueError(f'rotation: expected shape (3, 3), got {m.shape}')
    w = math.sqrt(max(0.0, 1.0 + np.trace(m))) / 2.0
    if w > 0.1:
        return np.array([(m[2, 1] - m[1, 2]) / (4 * w), (m[0, 2] - m[2, 0]) / (4 * w),
                         (m[1, 0] - m[0, 1]) / (4 * w), w])
    k = int(np.argmax(np.diag(m)))
    i, j = (k + 1) % 3, (k + 2) % 3
    s = math.sqrt(1.0 + m[k, k] - m[i, i] - m[j, j]) * 2.0
    q = np.empty(4)
    q[k] = s / 4.0
    q[i] = (m[i, k] + m[k, i]) / s
    q[j] = (m[j, k] + m[k, j]) / s
    q[3] = (m[j, i] - m[i, j]) / s
    return q if q[3] >= 0 else -q


def quaternion_multiply(a, b) -> np.ndarray:
    """Hamilton product a * b of quaternions [x, y, z, w] (4,) -> (4,): the rotation b, then a."""
    # an array's elements as Python floats: the same products, at a fraction of numpy
    # scalars' cost (the sim and the controller multiply quaternions every tick)
    ax, ay, az, aw = a.tolist() if isinstance(a, np.ndarray) else a
    bx, by, bz, bw = b.tolist() if isinstance(b, np.ndarray) else b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])
