"""Analytic rigid-body IMU recordings for the calibration tests (no physics engine).

The platform is a rigid body. Its reference point is the geometric centre (GC) of the IMUs and its
body axes are those of module 0, so the true IMU positions (body axes, relative to the GC) and the
true rotations R_i (module i frame -> body) are known exactly. The body rate w(t) is an analytic
sum of sinusoids per body axis behind a C2 ramp that follows a few still seconds, so w and its
derivative alpha are exact; the attitude R(t) (world-from-body) is integrated from w with a
fourth-order Magnus step, accurate to ~1e-9 rad over 90 s. Each IMU measures

    gyro_i  = R_i^T w
    accel_i = R_i^T (R^T (a_gc - g) + alpha x r_i + w x (w x r_i))   (specific force, m/s^2)

with g = [0, 0, -9.81] m/s^2 (ENU) and a_gc the analytic acceleration of the GC (hand translation).
Optional IMU errors: white noise, constant biases, scale factors and a per-IMU delay. Recordings
that the rigid-body model does not fit (for the fit check): :func:`flexing_mount`,
:func:`remap_accel_axes`, :func:`swap_accelerometers`, and ``lever_arm_in_body_frame`` of
:func:`simulate_recording` (an IMU model with the lever arm in the wrong frame).
Nothing here imports ufo_estimation, so a bug there cannot hide in the truth.
"""

from dataclasses import dataclass, replace
from typing import Optional, Sequence

import numpy as np
from ufo_common.core.constants import GRAVITY

GRAVITY_WORLD = np.array([0.0, 0.0, -GRAVITY])
# MPU9250 datasheet noise densities (0.01 deg/s/sqrt(Hz), 300 ug/sqrt(Hz)) over a 50 Hz band.
MPU9250_GYRO_NOISE_STD = np.deg2rad(0.01) * np.sqrt(50.0)   # rad/s per sample
MPU9250_ACCEL_NOISE_STD = 300e-6 * GRAVITY * np.sqrt(50.0)  # m/s^2 per sample


@dataclass(frozen=True)
class SyntheticPlatform:
    """True geometry: positions (M, 3) m of the IMUs relative to their GC, body axes;
    rotations (M, 3, 3) module i frame -> body frame, rotations[0] = I."""
    positions: np.ndarray
    rotations: np.ndarray


@dataclass(frozen=True)
class ImuErrors:
    """IMU error model, drawn per IMU and per axis from the generator.

    Biases are +-magnitude with a random sign per axis (module frame); scale factors are
    1 +- scale_factor; delays uniform in [0, max_delay_s] (the reading stamped t is the motion at
    t - delay). Noise is white, given as the per-sample standard deviation.
    """
    gyro_noise_std: float = 0.0    # rad/s
    accel_noise_std: float = 0.0   # m/s^2
    gyro_bias: float = 0.0         # rad/s
    accel_bias: float = 0.0        # m/s^2
    scale_factor: float = 0.0      # dimensionless, e.g. 0.01 = 1 %
    max_delay_s: float = 0.0       # s


@dataclass(frozen=True)
class SyntheticRecording:
    """Samples on a uniform grid and the truth behind them.

    stamps (K,) s; gyro (K, M, 3) rad/s and accel (K, M, 3) m/s^2 in each module's frame;
    body_rate and body_angular_accel (K, 3) true w and alpha of the body at the stamps, body axes;
    gyro_bias, accel_bias, gyro_scale, accel_scale (M, 3) and delays (M,) s the drawn IMU errors
    (module frames).
    """
    stamps: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    body_rate: np.ndarray
    body_angular_accel: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    gyro_scale: np.ndarray
    accel_scale: np.ndarray
    delays: np.ndarray


def yaw_rotation(yaw: float) -> np.ndarray:
    """(3, 3) rotation about z by ``yaw`` rad."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _platform(positions: np.ndarray, yaws: np.ndarray) -> SyntheticPlatform:
    """Re-centre on the GC and express everything in module 0's axes (the body frame)."""
    to_body = yaw_rotation(yaws[0]).T
    body_positions = (positions - positions.mean(axis=0)) @ to_body.T
    rotations = np.stack([to_body @ yaw_rotation(yaw) for yaw in yaws])
    rotations[0] = np.eye(3)
    return SyntheticPlatform(body_positions, rotations)


def random_platform(rng: np.random.Generator,
                    num_propelling: Optional[int] = None) -> SyntheticPlatform:
    """A random platform: 4-8 propelling modules on a 0.15-0.30 m ring at different heights
    (+-4 cm), a control module near the centre, random yaws for every module."""
    num = int(rng.integers(4, 9)) if num_propelling is None else num_propelling
    angles = 2.0 * np.pi * np.arange(num) / num + rng.uniform(-0.3, 0.3, num) * np.pi / num
    radii = rng.uniform(0.15, 0.30, num)
    ring = np.column_stack([radii * np.cos(angles), radii * np.sin(angles),
                            rng.uniform(-0.04, 0.04, num)])
    control = np.array([*rng.uniform(-0.03, 0.03, 2), rng.uniform(0.0, 0.05)])
    yaws = rng.uniform(-np.pi, np.pi, num + 1)
    return _platform(np.vstack([control, ring]), yaws)


def plus_platform(arm_m: float) -> SyntheticPlatform:
    """Symmetric plus: control module at the centre (yaw 0), four propelling modules at
    ``arm_m`` along +x, +y, -x, -y, each with its x axis pointing outboard, all at one height."""
    angles = np.pi / 2.0 * np.arange(4)
    ring = np.column_stack([arm_m * np.cos(angles), arm_m * np.sin(angles), np.zeros(4)])
    return _platform(np.vstack([np.zeros(3), ring]), np.concatenate([[0.0], angles]))


def _skew(vectors: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    x, y, z = vectors[..., 0], vectors[..., 1], vectors[..., 2]
    zero = np.zeros_like(x)
    return np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1),
                     np.stack([-y, x, zero], -1)], -2)


def _expm_so3(rotation_vectors: np.ndarray) -> np.ndarray:
    """Rodrigues' formula, (..., 3) -> (..., 3, 3)."""
    angle = np.linalg.norm(rotation_vectors, axis=-1)[..., None, None]
    small = angle < 1e-8
    safe = np.where(small, 1.0, angle)
    sin_term = np.where(small, 1.0 - angle ** 2 / 6.0, np.sin(safe) / safe)
    cos_term = np.where(small, 0.5 - angle ** 2 / 24.0, (1.0 - np.cos(safe)) / safe ** 2)
    k = _skew(rotation_vectors)
    return np.eye(3) + sin_term * k + cos_term * (k @ k)


def _ramp(times: np.ndarray, start: float, duration: float):
    """Quintic smoothstep 0 -> 1 on [start, start + duration] and its first two derivatives."""
    s = np.clip((times - start) / duration, 0.0, 1.0)
    value = s ** 3 * (10.0 - 15.0 * s + 6.0 * s ** 2)
    first = 30.0 * s ** 2 * (1.0 - s) ** 2 / duration
    second = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / duration ** 2
    return value, first, second


class _SumOfSines:
    """Per-axis sum of sinusoids with a ramped envelope: value and two time derivatives."""

    def __init__(self, rng: np.random.Generator, rms: Sequence[float], freq_range_hz,
                 start_s: float, ramp_s: float, num_terms: int = 4):
        self.omega = 2.0 * np.pi * rng.uniform(*freq_range_hz, (3, num_terms))
        self.phase = rng.uniform(0.0, 2.0 * np.pi, (3, num_terms))
        amplitude = rng.uniform(0.5, 1.0, (3, num_terms))
        # RMS of a sum of sines with distinct frequencies: sqrt(sum(A^2) / 2).
        norm = np.sqrt((amplitude ** 2).sum(axis=1) / 2.0)
        self.amplitude = amplitude * (np.asarray(rms, dtype=float) / norm)[:, None]
        self.start_s, self.ramp_s = start_s, ramp_s

    def __call__(self, times: np.ndarray):
        arg = times[:, None, None] * self.omega + self.phase            # (T, 3, terms)
        s0 = (self.amplitude * np.sin(arg)).sum(-1)
        s1 = (self.amplitude * self.omega * np.cos(arg)).sum(-1)
        s2 = -(self.amplitude * self.omega ** 2 * np.sin(arg)).sum(-1)
        e0, e1, e2 = (v[:, None] for v in _ramp(times, self.start_s, self.ramp_s))
        return e0 * s0, e1 * s0 + e0 * s1, e2 * s0 + 2.0 * e1 * s1 + e0 * s2


def _magnus_step(rate, t: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Rotation increments exp(Omega x) over [t, t + step] for R_dot = R [w]x, 4th order
    (two Gauss points): Omega = h/2 (w1 + w2) + sqrt(3)/12 h^2 (w1 x w2)."""
    offset = np.sqrt(3.0) / 6.0
    w1 = rate(t + (0.5 - offset) * step)[0]
    w2 = rate(t + (0.5 + offset) * step)[0]
    h = step[:, None]
    omega = 0.5 * h * (w1 + w2) + np.sqrt(3.0) / 12.0 * h ** 2 * np.cross(w1, w2)
    return _expm_so3(omega)


def simulate_recording(platform: SyntheticPlatform, rng: np.random.Generator, *,
                       duration_s: float = 90.0, rate_hz: float = 100.0, still_s: float = 3.0,
                       rate_rms_rad_s: Sequence[float] = (1.0, 1.0, 1.0),
                       rate_band_hz: Sequence[float] = (0.05, 0.8),
                       translation_rms_m: float = 0.05,
                       errors: ImuErrors = ImuErrors(),
                       lever_arm_in_body_frame: bool = False) -> SyntheticRecording:
    """Hand calibration: still for ``still_s``, a 2 s ramp, then smooth random rotations with the
    given RMS body rate per body axis (rad/s, frequencies drawn from ``rate_band_hz``) and GC
    translations (m, 0.1-0.6 Hz). ``lever_arm_in_body_frame``: a wrong IMU model that adds the
    lever-arm terms alpha x r_i + w x (w x r_i) in body axes to a module-frame reading (not a
    rigid body: what a sim with that bug records)."""
    num_imus = platform.positions.shape[0]
    rate = _SumOfSines(rng, rate_rms_rad_s, rate_band_hz, still_s, 2.0)
    translation = _SumOfSines(rng, [translation_rms_m] * 3, (0.1, 0.6), still_s, 2.0)
    stamps = np.arange(int(round(duration_s * rate_hz)) + 1) / rate_hz
    # Attitude at the stamps: level with a random heading, then Magnus steps chained in order.
    increments = _magnus_step(rate, stamps[:-1], np.diff(stamps))
    attitude = np.empty((stamps.size, 3, 3))
    attitude[0] = yaw_rotation(rng.uniform(-np.pi, np.pi))
    for k, increment in enumerate(increments):
        attitude[k + 1] = attitude[k] @ increment

    scale = 1.0 + errors.scale_factor * rng.choice([-1.0, 1.0], (2, num_imus, 3))
    gyro_bias = errors.gyro_bias * rng.choice([-1.0, 1.0], (num_imus, 3))
    accel_bias = errors.accel_bias * rng.choice([-1.0, 1.0], (num_imus, 3))
    delays = rng.uniform(0.0, errors.max_delay_s, num_imus)
    gyro = np.empty((stamps.size, num_imus, 3))
    accel = np.empty((stamps.size, num_imus, 3))
    for i in range(num_imus):
        times = stamps - delays[i]
        w, alpha, _ = rate(times)
        world_accel = translation(times)[2]
        # Attitude at the delayed times: one Magnus step back from the stamps.
        rotation = attitude @ _magnus_step(rate, stamps, times - stamps)
        specific_force = np.einsum('kji,kj->ki', rotation, world_accel - GRAVITY_WORLD)
        r = platform.positions[i]
        lever = np.cross(alpha, r) + np.cross(w, np.cross(w, r))
        to_module = platform.rotations[i].T
        gyro[:, i] = scale[0, i] * (w @ to_module.T) + gyro_bias[i]
        if lever_arm_in_body_frame:
            module_force = specific_force @ to_module.T + lever
        else:
            module_force = (specific_force + lever) @ to_module.T
        accel[:, i] = scale[1, i] * module_force + accel_bias[i]
    gyro += errors.gyro_noise_std * rng.standard_normal(gyro.shape)
    accel += errors.accel_noise_std * rng.standard_normal(accel.shape)
    body_rate, body_angular_accel, _ = rate(stamps)
    return SyntheticRecording(stamps, gyro, accel, body_rate, body_angular_accel,
                              gyro_bias, accel_bias, scale[0], scale[1], delays)


def flexing_mount(recording: SyntheticRecording, module: int, amplitude_rad: float,
                  frequency_hz: float, axis=(1.0, 0.0, 0.0)) -> SyntheticRecording:
    """``module`` on a compliant mount: it rocks against the body by
    theta(t) = amplitude_rad sin(2 pi frequency_hz t) about ``axis`` (module frame), so its
    gyro reads R_f^T w_i + theta_dot n and its accelerometer R_f^T a_i (the lever arm of the
    rocking itself left out: the IMU sits on the hinge)."""
    n = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    phase = 2.0 * np.pi * frequency_hz * recording.stamps
    theta = amplitude_rad * np.sin(phase)
    theta_rate = amplitude_rad * 2.0 * np.pi * frequency_hz * np.cos(phase)
    flex = _expm_so3(theta[:, None] * n)                                   # (K, 3, 3)
    gyro, accel = recording.gyro.copy(), recording.accel.copy()
    gyro[:, module] = np.einsum('kji,kj->ki', flex, gyro[:, module]) + theta_rate[:, None] * n
    accel[:, module] = np.einsum('kji,kj->ki', flex, accel[:, module])
    return replace(recording, gyro=gyro, accel=accel)


def remap_accel_axes(recording: SyntheticRecording, module: int,
                     axis_map: np.ndarray) -> SyntheticRecording:
    """A wrong axis map of ``module``'s accelerometer alone: it reads axis_map @ a_i (3, 3)
    while its gyro is mapped right (a driver that maps the two sensors differently)."""
    accel = recording.accel.copy()
    accel[:, module] = accel[:, module] @ np.asarray(axis_map, dtype=float).T
    return replace(recording, accel=accel)


def swap_accelerometers(recording: SyntheticRecording, first: int,
                        second: int) -> SyntheticRecording:
    """The accelerometer streams of two modules exchanged, their gyros not (a swapped cable or
    bus address on a board that reads gyro and accelerometer separately)."""
    accel = recording.accel.copy()
    accel[:, [first, second]] = accel[:, [second, first]]
    return replace(recording, accel=accel)
