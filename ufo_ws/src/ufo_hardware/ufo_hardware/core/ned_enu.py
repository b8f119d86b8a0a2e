"""Frame conversions between a PX4 flight controller (world NED, body FRD) and ROS (REP-103:
world ENU, body FLU), the same ones MAVROS uses (mavros ftf: NED_ENU_Q and AIRCRAFT_BASELINK_Q).

- world: ENU x = NED y (east), ENU y = NED x (north), ENU z = -NED z. The map is its own inverse.
- body: FLU = FRD rotated by pi about x: (x, y, z) -> (x, -y, -z), its own inverse too.
- attitude (world-from-body): R_enu_flu = P_world R_ned_frd P_body, with P_world the NED<->ENU
  swap and P_body = diag(1, -1, -1); as quaternions q_enu_flu = q_w * q_ned_frd * q_b with
  q_w = [1/sqrt2, 1/sqrt2, 0, 0] (pi about (1, 1, 0)/sqrt2) and q_b = [1, 0, 0, 0] (pi about x).

Quaternions here are [x, y, z, w] (ROS order) unless a name says wxyz (MAVLink's q1..q4 order).
"""

import math

import numpy as np
from ufo_common.core.arrays import checked_array

from ufo_common.core.rotation import quaternion_multiply


class FrameInputError(ValueError):
    """A vector or quaternion of the wrong shape, non-finite, or a zero quaternion."""


_SQRT_HALF = math.sqrt(0.5)
Q_WORLD_NED_ENU = np.array([_SQRT_HALF, _SQRT_HALF, 0.0, 0.0])   # [x, y, z, w]
Q_BODY_FRD_FLU = np.array([1.0, 0.0, 0.0, 0.0])
# Below this cos(pitch) roll and yaw are not separable in float64 (about 1e-5 deg from +-90).
_GIMBAL_LOCK_COS = 1e-7


def _vectors(value, name: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.ndim == 0 or array.shape[-1] != 3:
        raise FrameInputError(f'{name}: expected shape (..., 3), got {array.shape}')
    return checked_array(array, name, array.shape, FrameInputError)


def ned_to_enu(vector) -> np.ndarray:
    """World vector(s) (..., 3) from NED to ENU coordinates (same units). Also ENU -> NED."""
    v = _vectors(vector, 'vector')
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def enu_to_ned(vector) -> np.ndarray:
    """World vector(s) (..., 3) from ENU to NED coordinates (the same swap as ned_to_enu)."""
    return ned_to_enu(vector)


def frd_to_flu(vector) -> np.ndarray:
    """Body vector(s) (..., 3) from FRD to FLU axes (same units). Also FLU -> FRD."""
    v = _vectors(vector, 'vector')
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


def _unit_quaternion(value, name: str) -> np.ndarray:
    q = checked_array(value, name, (4,), FrameInputError)
    norm = float(np.linalg.norm(q))
    if norm < 1e-9:
        raise FrameInputError(f'{name}: zero quaternion {q.tolist()} is not a rotation')
    return q / norm


def _canonical(q: np.ndarray) -> np.ndarray:
    return q if q[3] >= 0.0 else -q


def attitude_ned_frd_to_enu_flu(q_ned_frd) -> np.ndarray:
    """World-from-body attitude [x, y, z, w] (4,), unit: NED/FRD (PX4) -> ENU/FLU (ROS), with
    w >= 0 (q and -q are the same rotation; the project's convention, as matrix_to_quaternion)."""
    q = _unit_quaternion(q_ned_frd, 'q_ned_frd')
    return _canonical(quaternion_multiply(quaternion_multiply(Q_WORLD_NED_ENU, q),
                                          Q_BODY_FRD_FLU))


def attitude_enu_flu_to_ned_frd(q_enu_flu) -> np.ndarray:
    """World-from-body attitude [x, y, z, w] (4,), unit: ENU/FLU (ROS) -> NED/FRD (PX4), with
    w >= 0. Both constant rotations are half-turns (their own inverses), so the formula is the
    same."""
    q = _unit_quaternion(q_enu_flu, 'q_enu_flu')
    return _canonical(quaternion_multiply(quaternion_multiply(Q_WORLD_NED_ENU, q),
                                          Q_BODY_FRD_FLU))


def wxyz_to_xyzw(q_wxyz) -> np.ndarray:
    """MAVLink quaternion order [w, x, y, z] (q1..q4) -> ROS order [x, y, z, w]."""
    q = checked_array(q_wxyz, 'q_wxyz', (4,), FrameInputError)
    return np.array([q[1], q[2], q[3], q[0]])


def euler_zyx(q_xyzw) -> np.ndarray:
    """[roll, pitch, yaw] (rad) of the unit quaternion [x, y, z, w], intrinsic z-y'-x''
    (yaw, then pitch, then roll: MAVLink's convention for VISION_POSITION_ESTIMATE). At pitch
    +-pi/2 roll and yaw turn about one axis: roll is 0 there and yaw carries the rotation."""
    x, y, z, w = _unit_quaternion(q_xyzw, 'q_xyzw')
    # R = Rz(yaw) Ry(pitch) Rx(roll); the entries used below
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r10 = 2.0 * (x * y + w * z)
    r20 = 2.0 * (x * z - w * y)
    cos_pitch = math.hypot(r00, r10)
    pitch = math.atan2(-r20, cos_pitch)
    if cos_pitch > _GIMBAL_LOCK_COS:
        roll = math.atan2(2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))
        yaw = math.atan2(r10, r00)
    else:
        roll = 0.0
        yaw = math.atan2(-2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z))   # -r01, r11
    return np.array([roll, pitch, yaw])
