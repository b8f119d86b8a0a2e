"""Kinematic trajectory of a platform turned by hand for the IMU calibration (Section IV).

Still for ``still_s``, then smooth random rotations about all three axes and a few centimetres of
translation, ending at rest at the start pose at ``duration_s``. Every derivative is analytic, so
the simulated IMUs see exactly the motion the truth reports.

The attitude is parameterised by Z-Y-X Euler angles (R = Rz(yaw) Ry(pitch) Rx(roll)), each a
windowed sum of random sinusoids (0.1-1 Hz). Euler angles rather than sinusoids on a rotation
vector: they give the same excitation with closed-form body rates and accelerations (the rotation
vector's Jacobian needs series expansions near zero angle), and at <= 60 deg per angle they stay
far from the gimbal singularity at 90 deg pitch.
"""

from typing import NamedTuple, Tuple

import math

import numpy as np

FREQUENCY_BANDS_HZ = ((0.1, 0.55), (0.55, 1.0))   # one sinusoid per band and axis
TRANSLATION_BANDS_HZ = ((0.1, 0.3), (0.3, 0.6))
_SCALING_ITERATIONS = 4   # the Euler-to-body-rate map mixes axes: rescale a few times
_SCALING_GRID_HZ = 100.0


class HandMotionError(ValueError):
    """Bad HandMotion arguments; the message names the argument."""


class KinematicSample(NamedTuple):
    """The motion at one time. position (3,) m, world ENU; quaternion (4,) xyzw world-from-body;
    velocity (3,) m/s and acceleration (3,) m/s^2, world; angular_velocity (3,) rad/s and
    angular_acceleration (3,) rad/s^2, body axes."""
    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    angular_velocity: np.ndarray
    angular_acceleration: np.ndarray


def _smootherstep(x: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S, S', S'' of 10x^3 - 15x^4 + 6x^5: 0 -> 1 with zero slope and curvature at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return (x ** 3 * (10.0 - 15.0 * x + 6.0 * x ** 2),
            30.0 * x ** 2 * (1.0 - x) ** 2,
            60.0 * x * (1.0 - x) * (1.0 - 2.0 * x))


def euler_zyx_quaternion(roll, pitch, yaw) -> np.ndarray:
    """(..., 4) xyzw quaternion of R = Rz(yaw) Ry(pitch) Rx(roll); angles in rad, any shape."""
    cr, sr = np.cos(np.asarray(roll) / 2.0), np.sin(np.asarray(roll) / 2.0)
    cp, sp = np.cos(np.asarray(pitch) / 2.0), np.sin(np.asarray(pitch) / 2.0)
    cy, sy = np.cos(np.asarray(yaw) / 2.0), np.sin(np.asarray(yaw) / 2.0)
    return np.stack([cy * cp * sr - sy * sp * cr,
                     cy * sp * cr + sy * cp * sr,
                     sy * cp * cr - cy * sp * sr,
                     cy * cp * cr + sy * sp * sr], axis=-1)


def rotation_vector_quaternion(rotation_vector: np.ndarray) -> np.ndarray:
    """(4,) xyzw quaternion of a rotation vector (3,), rad."""
    rotation_vector = np.asarray(rotation_vector, dtype=float).ravel()
    # np.linalg.norm's value (sqrt of x . x), without its wrapper: once per tick and sample
    angle = math.sqrt(rotation_vector.dot(rotation_vector))
    if angle < 1e-12:
        return np.array([*(0.5 * rotation_vector), 1.0])
    # np.append, not np.r_: the same values without np.r_'s parsing, once per control tick
    return np.append(np.sin(angle / 2.0) / angle * rotation_vector, np.cos(angle / 2.0))


def euler_zyx_body_rates(angles, rates, accels) -> Tuple[np.ndarray, np.ndarray]:
    """Body angular velocity and acceleration of Z-Y-X Euler angles.

    angles, rates, accels: (3, ...) [roll, pitch, yaw] in rad, rad/s, rad/s^2. Returns two
    (3, ...) arrays, rad/s and rad/s^2, body axes.
    """
    (roll, pitch, _), (droll, dpitch, dyaw), (ddroll, ddpitch, ddyaw) = angles, rates, accels
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    omega = np.stack([droll - dyaw * sp,
                      dpitch * cr + dyaw * cp * sr,
                      -dpitch * sr + dyaw * cp * cr])
    alpha = np.stack([
        ddroll - ddyaw * sp - dyaw * dpitch * cp,
        ddpitch * cr - dpitch * droll * sr + ddyaw * cp * sr - dyaw * dpitch * sp * sr
        + dyaw * droll * cp * cr,
        -ddpitch * sr - dpitch * droll * cr + ddyaw * cp * cr - dyaw * dpitch * sp * cr
        - dyaw * droll * cp * sr])
    return omega, alpha


class HandMotion:
    """Smooth random hand rotation of the platform about all three axes, analytic derivatives.

    duration_s: total length, s (at rest at the start pose from then on); still_s: initial still
    period, s; rng: np.random.Generator (drawn once, here); max_rate_rad_s: peak body rate per
    axis; target_rate_rms_rad_s: aimed body-rate RMS per axis over the moving part (reached
    unless the peak or angle bound binds); max_angle_rad: bound on each Euler angle;
    translation_m: amplitude bound per world axis, m; ramp_s: fade-in/out time, s;
    origin: (3,) start position, m, world.
    """

    def __init__(self, duration_s: float = 60.0, still_s: float = 3.0, *, rng: np.random.Generator,
                 max_rate_rad_s: float = 3.0, target_rate_rms_rad_s: float = 1.3,
                 max_angle_rad: float = np.radians(60.0), translation_m: float = 0.03,
                 ramp_s: float = 3.0, origin=(0.0, 0.0, 1.0)):
        if not isinstance(rng, np.random.Generator):
            raise HandMotionError('rng: a np.random.Generator is required')
        for key, value in (('duration_s', duration_s), ('max_rate_rad_s', max_rate_rad_s),
                           ('target_rate_rms_rad_s', target_rate_rms_rad_s),
                           ('max_angle_rad', max_angle_rad), ('ramp_s', ramp_s)):
            if not np.isfinite(value) or value <= 0.0:
                raise HandMotionError(f'{key}: must be a positive number, got {value}')
        if not np.isfinite(translation_m) or translation_m < 0.0:
            raise HandMotionError(f'translation_m: must be >= 0, got {translation_m}')
        if not np.isfinite(still_s) or not 0.0 <= still_s < duration_s:
            raise HandMotionError(f'still_s: must be in [0, duration_s), got {still_s}')
        self.origin = np.asarray(origin, dtype=float)
        if self.origin.shape != (3,) or not np.all(np.isfinite(self.origin)):
            raise HandMotionError(f'origin: expected 3 finite numbers, got {origin!r}')
        self.duration_s = float(duration_s)
        self.still_s = float(still_s)
        self.moving_s = self.duration_s - self.still_s
        self.ramp_s = min(float(ramp_s), self.moving_s / 4.0)
        self._angle_freq, self._angle_phase, self._angle_amp = self._draw(
            rng, FREQUENCY_BANDS_HZ, max_angle_rad)
        self._pos_freq, self._pos_phase, self._pos_amp = self._draw(
            rng, TRANSLATION_BANDS_HZ, translation_m)
        self._scale_rates(max_rate_rad_s, target_rate_rms_rad_s)

    @staticmethod
    def _draw(rng, bands, amplitude_bound):
        """Per axis one sinusoid per band: frequencies (3,K) Hz, phases (3,K), amplitudes (3,K)
        with sum over K equal to the bound, so |value| <= bound."""
        freq = np.stack([rng.uniform(low, high, 3) for low, high in bands], axis=1)
        phase = rng.uniform(0.0, 2.0 * np.pi, freq.shape)
        weights = rng.uniform(0.5, 1.0, freq.shape)
        return freq, phase, amplitude_bound * weights / weights.sum(axis=1, keepdims=True)

    def _scale_rates(self, max_rate: float, target_rms: float) -> None:
        """Scale each Euler angle's amplitudes towards the target body-rate RMS, never above the
        peak rate nor the angle bound (amplitudes only shrink from the angle-bound draw). The
        Euler-to-body-rate map mixes axes, so it iterates and then shrinks all axes together
        until no peak exceeds max_rate."""
        grid = self.still_s + np.arange(0.0, self.moving_s, 1.0 / _SCALING_GRID_HZ)
        window = self._window(grid)
        bound = self._angle_amp.copy()
        for _ in range(_SCALING_ITERATIONS):
            omega = self._attitude(window)[3]
            rms = np.sqrt(np.mean(omega ** 2, axis=1))
            peak = np.max(np.abs(omega), axis=1)
            scale = np.minimum(target_rms / rms, max_rate / peak)
            self._angle_amp = np.minimum(self._angle_amp * scale[:, None], bound)
        peak = np.abs(self._attitude(window)[3]).max()
        while peak > max_rate:
            self._angle_amp = self._angle_amp * (0.99 * max_rate / peak)
            peak = np.abs(self._attitude(window)[3]).max()

    def _window(self, t: np.ndarray):
        """Fade w and its two time derivatives, (T,) each, and tau = t - still_s, for t (T,) s."""
        tau = t - self.still_s
        up = _smootherstep(tau / self.ramp_s)
        down = _smootherstep((self.moving_s - tau) / self.ramp_s)
        in_up = tau < self.ramp_s
        in_down = tau > self.moving_s - self.ramp_s
        moving = (tau > 0.0) & (tau < self.moving_s)
        w = np.where(in_up, up[0], np.where(in_down, down[0], 1.0))
        dw = np.where(in_up, up[1], np.where(in_down, -down[1], 0.0)) / self.ramp_s
        ddw = np.where(in_up, up[2], np.where(in_down, down[2], 0.0)) / self.ramp_s ** 2
        return tau, w * moving, dw * moving, ddw * moving

    @staticmethod
    def _signal(window, freq, phase, amp):
        """Windowed sum of sinusoids per axis and its two time derivatives, (3, T) each;
        window = self._window(times)."""
        tau, w, dw, ddw = window
        omega = 2.0 * np.pi * freq[..., None]
        arg = omega * tau + phase[..., None]
        a = amp[..., None]
        s = np.sum(a * np.sin(arg), axis=1)
        ds = np.sum(a * omega * np.cos(arg), axis=1)
        dds = -np.sum(a * omega ** 2 * np.sin(arg), axis=1)
        return w * s, dw * s + w * ds, ddw * s + 2.0 * dw * ds + w * dds

    def _attitude(self, window):
        angles, rates, accels = self._signal(window, self._angle_freq, self._angle_phase,
                                             self._angle_amp)
        omega, alpha = euler_zyx_body_rates(angles, rates, accels)
        return angles, rates, accels, omega, alpha

    def euler_angles(self, times) -> np.ndarray:
        """(3, T) [roll, pitch, yaw] in rad at ``times`` (T,) s."""
        return self._attitude(self._window(np.atleast_1d(np.asarray(times, dtype=float))))[0]

    def body_rates(self, times) -> np.ndarray:
        """(3, T) body angular velocity in rad/s at ``times`` (T,) s."""
        return self._attitude(self._window(np.atleast_1d(np.asarray(times, dtype=float))))[3]

    def sample_many(self, times) -> KinematicSample:
        """The motion at ``times`` (T,) s: a :class:`KinematicSample` of (T,3) / (T,4) arrays."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        if times.ndim != 1 or not np.all(np.isfinite(times)):
            raise HandMotionError(f'times: expected finite times of shape (T,), got {times!r}')
        window = self._window(times)
        angles, _, _, omega, alpha = self._attitude(window)
        offset, velocity, acceleration = self._signal(window, self._pos_freq, self._pos_phase,
                                                      self._pos_amp)
        return KinematicSample(self.origin + offset.T, euler_zyx_quaternion(*angles), velocity.T,
                               acceleration.T, omega.T, alpha.T)

    def sample(self, t: float) -> KinematicSample:
        """The motion at time ``t`` (s): a :class:`KinematicSample` (analytic derivatives)."""
        return KinematicSample(*(value[0] for value in self.sample_many([t])))
