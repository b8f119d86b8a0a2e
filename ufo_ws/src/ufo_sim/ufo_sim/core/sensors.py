"""Seeded sensor models: MEMS IMU errors (noise, bias, scale factor, read delay, sample jitter,
per-sensor sample phase, stamp noise) and the motion-capture link (rate, latency, drops, noise).

Every random draw comes from the np.random.Generator passed in, so a seed fixes every output.
"""

from collections import deque
from dataclasses import dataclass, fields
from typing import List, Tuple

import numpy as np
from ufo_common.core.rotation import quaternion_multiply
from ufo_common.core.arrays import checked_array
from ufo_common.core.constants import STANDARD_GRAVITY
from ufo_common.core.parameters import parameter

from ufo_sim.core.hand_motion import rotation_vector_quaternion


class SensorConfigError(ValueError):
    """A sensor parameter is out of range; the message names it."""


@dataclass(frozen=True)
class ImuErrorConfig:
    """Error model of one MEMS IMU (defaults: MPU9250-class part after the usual factory trim).

    gyro_noise_density: rad/s/sqrt(Hz); accel_noise_density: m/s^2/sqrt(Hz); gyro_bias_sigma:
    rad/s; accel_bias_sigma: m/s^2 (per axis, drawn once per sensor); scale_factor_sigma:
    fraction, per axis and sensor; time_jitter_sigma_s: s, per sample, between the stamp and the
    instant measured; read_delay_max_s: s, each sensor reads the state a constant delay, drawn
    uniformly in [0, max], before its stamp; sample_phase_max_s: s, each sensor samples on its
    own clock phase, drawn uniformly in [0, max] once: its stamps are k / rate + phase, so the
    modules' samples arrive at slightly different times (must be below the sample period);
    stamp_jitter_sigma_s: s, per sample, Gaussian noise on the stamp itself (a host reading the
    IMUs stamps them with its own scheduling jitter), clipped at 3 sigma, which must stay below a
    quarter of the sample period so stamps keep their order.

    Samples at the sensor's k-th tick: stamp = k / rate + phase + stamp noise, measured instant
    = k / rate + phase - read delay - time jitter. The fields are the sim node's parameters
    imu.* (names without the _s).
    """
    gyro_noise_density: float = parameter(float(np.radians(0.01)), unit='rad/s/sqrt(Hz)',
                                          low=0.0, high=1.0, description='gyro white noise')
    accel_noise_density: float = parameter(300e-6 * STANDARD_GRAVITY, unit='m/s^2/sqrt(Hz)',
                                           low=0.0, high=1.0, description='accel white noise')
    gyro_bias_sigma: float = parameter(float(np.radians(0.5)), unit='rad/s', low=0.0, high=1.0,
                                       description='gyro bias 1-sigma')
    accel_bias_sigma: float = parameter(0.05, unit='m/s^2', low=0.0, high=5.0,
                                        description='accel bias 1-sigma')
    scale_factor_sigma: float = parameter(0.005, unit='fraction', low=0.0, high=0.2,
                                          description='scale-factor error 1-sigma')
    time_jitter_sigma_s: float = parameter(0.0, name='time_jitter_sigma', unit='s', low=0.0,
                                           high=0.005,
                                           description='jitter of the sampled instant')
    read_delay_max_s: float = parameter(0.0, name='read_delay_max', unit='s', low=0.0, high=0.05,
                                        description='constant read delay per IMU, uniform up to')
    sample_phase_max_s: float = parameter(0.0, name='sample_phase_max', unit='s', low=0.0,
                                          high=0.05, description='sampling phase per IMU, '
                                                                 'uniform up to (below the '
                                                                 'sample period)')
    stamp_jitter_sigma_s: float = parameter(0.0, name='stamp_jitter_sigma', unit='s', low=0.0,
                                            high=0.005, description='noise on the stamps (3 '
                                                                    'sigma below a quarter '
                                                                    'period)')

    def __post_init__(self):
        for field in fields(self):
            value = getattr(self, field.name)
            if not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0.0:
                raise SensorConfigError(
                    f'{field.name}: must be a finite number >= 0, got {value!r}')

    @classmethod
    def ideal(cls) -> 'ImuErrorConfig':
        """No noise, bias, scale error, jitter or delay: measurements equal the truth."""
        return cls(**{field.name: 0.0 for field in fields(cls)})


class ImuSensor:
    """One IMU: draws its biases, scale factors and read delay once from ``rng``.

    config: ImuErrorConfig; sample_rate_hz: sample rate, Hz (sets the white-noise sigma =
    density * sqrt(rate)); rng: np.random.Generator owned by this sensor from here on.
    """

    def __init__(self, config: ImuErrorConfig, sample_rate_hz: float, rng: np.random.Generator):
        if not isinstance(config, ImuErrorConfig):
            raise SensorConfigError('config: expected an ImuErrorConfig')
        if not np.isfinite(sample_rate_hz) or sample_rate_hz <= 0.0:
            raise SensorConfigError(f'sample_rate_hz: must be positive, got {sample_rate_hz}')
        if not isinstance(rng, np.random.Generator):
            raise SensorConfigError('rng: a np.random.Generator is required')
        period_s = 1.0 / sample_rate_hz
        if config.sample_phase_max_s >= period_s:
            raise SensorConfigError(f'sample_phase_max_s: must be below the sample period '
                                    f'{period_s} s, got {config.sample_phase_max_s}')
        if 3.0 * config.stamp_jitter_sigma_s >= 0.25 * period_s:
            raise SensorConfigError(f'stamp_jitter_sigma_s: 3 sigma must stay below a quarter '
                                    f'of the sample period {period_s} s, got '
                                    f'{config.stamp_jitter_sigma_s}')
        self.config = config
        self._rng = rng
        self.gyro_bias = rng.normal(0.0, config.gyro_bias_sigma, 3)          # rad/s
        self.accel_bias = rng.normal(0.0, config.accel_bias_sigma, 3)        # m/s^2
        self.gyro_scale = 1.0 + rng.normal(0.0, config.scale_factor_sigma, 3)
        self.accel_scale = 1.0 + rng.normal(0.0, config.scale_factor_sigma, 3)
        self.read_delay_s = float(rng.uniform(0.0, config.read_delay_max_s))
        # Drawn only when enabled, so the default model's random stream (and every seeded run
        # made before these errors existed) stays the same.
        self.sample_phase_s = (float(rng.uniform(0.0, config.sample_phase_max_s))
                               if config.sample_phase_max_s > 0.0 else 0.0)
        self.gyro_sigma = config.gyro_noise_density * np.sqrt(sample_rate_hz)    # rad/s
        self.accel_sigma = config.accel_noise_density * np.sqrt(sample_rate_hz)  # m/s^2
        self._noisy = self.gyro_sigma > 0.0 or self.accel_sigma > 0.0

    def time_offset_s(self) -> float:
        """Stamp minus measured instant for the next sample, s: read delay + jitter draw (no
        phase, no stamp noise)."""
        if self.config.time_jitter_sigma_s == 0.0:
            return self.read_delay_s
        return self.read_delay_s + float(self._rng.normal(0.0, self.config.time_jitter_sigma_s))

    def sample_times(self, nominal_s: float) -> Tuple[float, float]:
        """(measured instant, stamp), s, of the sample of the tick at ``nominal_s`` (k / rate):
        the sensor's phase added to both, the read delay and time jitter before the stamp, the
        stamp noise on the stamp."""
        tick_s = nominal_s + self.sample_phase_s
        measured_s = tick_s - self.time_offset_s()
        sigma = self.config.stamp_jitter_sigma_s
        if sigma == 0.0:
            return measured_s, tick_s
        return measured_s, tick_s + float(np.clip(self._rng.normal(0.0, sigma), -3.0 * sigma,
                                                  3.0 * sigma))

    def measure(self, gyro_true: np.ndarray,
                accel_true: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(gyro rad/s, accel m/s^2) readings of true (3,) angular velocity and specific force,
        both in the sensor's frame: scale factor, bias and white noise applied."""
        gyro_true = checked_array(gyro_true, 'gyro_true', (3,), SensorConfigError, finite=False)
        accel_true = checked_array(accel_true, 'accel_true', (3,), SensorConfigError,
                                   finite=False)
        return self.measure_unchecked(gyro_true, accel_true)

    def measure_unchecked(self, gyro_true: np.ndarray,
                          accel_true: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """measure without its checks, for the engine's (3,) float arrays (the checks cost as
        much as the readings)."""
        gyro = self.gyro_scale * gyro_true + self.gyro_bias
        accel = self.accel_scale * accel_true + self.accel_bias
        if self._noisy:
            noise = self._rng.standard_normal(6)
            gyro = gyro + self.gyro_sigma * noise[:3]
            accel = accel + self.accel_sigma * noise[3:]
        return gyro, accel


@dataclass(frozen=True, eq=False)
class MocapSample:
    """One motion-capture pose: stamp_s = capture time (s); position (3,) m, world ENU;
    quaternion (4,) xyzw world-from-body."""
    stamp_s: float
    position: np.ndarray
    quaternion: np.ndarray


class MocapModel:
    """Motion capture over a delayed wireless link.

    rate_hz: capture rate, Hz (captures due at k / rate_hz); latency_s: (low, high) s, drawn
    uniformly per sample; drop_probability: chance a capture is never delivered;
    position_noise_m: white noise sigma per axis, m; orientation_noise_rad: white rotation-vector
    noise sigma per axis, rad; rng: np.random.Generator owned by this model. Deliveries keep
    stamp order: a sample whose drawn latency would overtake an older one waits for it.
    """

    def __init__(self, rate_hz: float = 75.0, latency_s: Tuple[float, float] = (0.1, 0.3),
                 drop_probability: float = 0.02, position_noise_m: float = 0.0005,
                 orientation_noise_rad: float = 0.0, *, rng: np.random.Generator):
        if not np.isfinite(rate_hz) or rate_hz <= 0.0:
            raise SensorConfigError(f'rate_hz: must be positive, got {rate_hz}')
        low, high = (float(v) for v in latency_s)
        if not (np.isfinite(low) and np.isfinite(high) and 0.0 <= low <= high):
            raise SensorConfigError(f'latency_s: expected 0 <= low <= high, got {latency_s!r}')
        if not 0.0 <= drop_probability < 1.0:
            raise SensorConfigError(f'drop_probability: must be in [0, 1), got {drop_probability}')
        for key, value in (('position_noise_m', position_noise_m),
                           ('orientation_noise_rad', orientation_noise_rad)):
            if not np.isfinite(value) or value < 0.0:
                raise SensorConfigError(f'{key}: must be >= 0, got {value}')
        if not isinstance(rng, np.random.Generator):
            raise SensorConfigError('rng: a np.random.Generator is required')
        self.rate_hz = float(rate_hz)
        self.latency_s = (low, high)
        self.drop_probability = float(drop_probability)
        self.position_noise_m = float(position_noise_m)
        self.orientation_noise_rad = float(orientation_noise_rad)
        self._rng = rng
        self._next_index = 0
        self._queue = deque()           # (delivery time, MocapSample), delivery times ascending
        self._last_delivery_s = -np.inf
        self.captured = 0
        self.dropped = 0

    @property
    def next_capture_s(self) -> float:
        """Time (s) at or after which the next capture is due."""
        return self._next_index / self.rate_hz

    def due_times(self, until_s: float) -> List[float]:
        """Capture instants k / rate_hz (s) from the next due one up to ``until_s``."""
        last = int(np.floor(until_s * self.rate_hz + 1e-6))
        return [k / self.rate_hz for k in range(self._next_index, last + 1)]

    def capture(self, t: float, position: np.ndarray, quaternion: np.ndarray) -> None:
        """Capture the true pose at time t (s, >= next_capture_s): position (3,) m world,
        quaternion (4,) xyzw world-from-body. The sample is queued for delivery, or dropped."""
        position = checked_array(position, 'position', (3,), SensorConfigError, finite=False)
        quaternion = checked_array(quaternion, 'quaternion', (4,), SensorConfigError, finite=False)
        if t < self.next_capture_s - 1e-9:
            raise SensorConfigError(
                f't: capture at {t} s is not due before {self.next_capture_s} s')
        # Index-based schedule: no drift from summing periods, skipped slots stay skipped.
        self._next_index = int(np.floor(t * self.rate_hz + 1e-6)) + 1
        self.captured += 1
        if self._is_dropped():
            self.dropped += 1
            return
        delivery = max(t + self._latency(), self._last_delivery_s)
        self._last_delivery_s = delivery
        if self.position_noise_m > 0.0:
            position = position + self._rng.normal(0.0, self.position_noise_m, 3)
        if self.orientation_noise_rad > 0.0:
            quaternion = quaternion_multiply(quaternion, rotation_vector_quaternion(
                self._rng.normal(0.0, self.orientation_noise_rad, 3)))
        self._queue.append((delivery, MocapSample(float(t), position, quaternion)))

    def _is_dropped(self) -> bool:
        """Whether the capture being made is lost (independent, drop_probability)."""
        return self._rng.random() < self.drop_probability

    def _latency(self) -> float:
        """The delay (s) drawn for the capture being made: uniform in latency_s."""
        return self._rng.uniform(*self.latency_s)

    def deliveries(self, t: float) -> List[MocapSample]:
        """Samples whose latency has elapsed by time t (s), oldest first; each delivered once."""
        delivered = []
        while self._queue and self._queue[0][0] <= t:
            delivered.append(self._queue.popleft()[1])
        return delivered


class MocapLinkModel(MocapModel):
    """Motion capture over a serial radio link (the hardware profile's mocap link): a latency
    drawn once per run, small per-sample jitter, in-order delivery, drops in bursts.

    latency_s: (low, high) s, the run's latency L drawn uniformly once (the first draw of
    ``rng``); jitter_s: each sample's delay is L + U(0, jitter_s), s, and a sample never
    overtakes an older one (a FIFO link); burst_start_probability: per capture, the chance that
    a loss burst starts (a Gilbert-Elliott channel: good -> lost); burst_mean_samples: the mean
    burst length in captures (>= 1; after a lost capture the next is lost too with
    1 - 1 / burst_mean_samples: geometric lengths), so the long-run loss fraction is
    p L_b / (1 + p L_b) with p the start probability and L_b the mean length. rate_hz, noise
    and rng as MocapModel; the bursts are the only drops. ``flight_latency_s``: the drawn L, s.
    """

    def __init__(self, rate_hz: float, latency_s: Tuple[float, float], jitter_s: float,
                 burst_start_probability: float, burst_mean_samples: float,
                 position_noise_m: float = 0.0005, orientation_noise_rad: float = 0.0, *,
                 rng: np.random.Generator):
        super().__init__(rate_hz, latency_s, 0.0, position_noise_m, orientation_noise_rad,
                         rng=rng)
        if not np.isfinite(jitter_s) or jitter_s < 0.0:
            raise SensorConfigError(f'jitter_s: must be >= 0, got {jitter_s}')
        if not 0.0 <= burst_start_probability < 1.0:
            raise SensorConfigError(f'burst_start_probability: must be in [0, 1), got '
                                    f'{burst_start_probability}')
        if not np.isfinite(burst_mean_samples) or burst_mean_samples < 1.0:
            raise SensorConfigError(f'burst_mean_samples: must be >= 1, got '
                                    f'{burst_mean_samples}')
        self.jitter_s = float(jitter_s)
        self.burst_start_probability = float(burst_start_probability)
        self.burst_mean_samples = float(burst_mean_samples)
        self.flight_latency_s = float(rng.uniform(*self.latency_s))
        self._in_burst = False

    def _is_dropped(self) -> bool:
        """Gilbert-Elliott: a burst starts with burst_start_probability and, once on, ends at
        each capture with 1 / burst_mean_samples (geometric burst lengths of that mean)."""
        if self._in_burst:
            self._in_burst = self._rng.random() >= 1.0 / self.burst_mean_samples
        else:
            self._in_burst = self._rng.random() < self.burst_start_probability
        return self._in_burst

    def _latency(self) -> float:
        """The run's latency plus this sample's jitter, s."""
        return self.flight_latency_s + self._rng.uniform(0.0, self.jitter_s)


class VibrationNoise:
    """Rotor vibration on an IMU (the hardware profile): white noise per axis with 1-sigma
    accel_sigma, m/s^2, and gyro_sigma, rad/s, at ``reference_thrust`` N of the rotor that
    shakes it, proportional to that rotor's thrust (unbalance forces go as omega^2 ~ T). The
    rotor tone (150-250 Hz) aliases into the 100-150 Hz samples as broadband noise, so white
    noise is the sampled signal's model. rng: np.random.Generator owned from here on."""

    def __init__(self, accel_sigma: float, gyro_sigma: float, reference_thrust: float,
                 rng: np.random.Generator):
        for key, value in (('accel_sigma', accel_sigma), ('gyro_sigma', gyro_sigma)):
            if not np.isfinite(value) or value < 0.0:
                raise SensorConfigError(f'{key}: must be >= 0, got {value}')
        if not np.isfinite(reference_thrust) or reference_thrust <= 0.0:
            raise SensorConfigError(f'reference_thrust: must be > 0, got {reference_thrust}')
        if not isinstance(rng, np.random.Generator):
            raise SensorConfigError('rng: a np.random.Generator is required')
        self.accel_sigma = float(accel_sigma)
        self.gyro_sigma = float(gyro_sigma)
        self.reference_thrust = float(reference_thrust)
        self._rng = rng

    def sample(self, thrust: float) -> Tuple[np.ndarray, np.ndarray]:
        """(gyro (3,) rad/s, accel (3,) m/s^2) vibration added to one sample while the rotor
        gives ``thrust`` N (>= 0; none at 0)."""
        scale = max(float(thrust), 0.0) / self.reference_thrust
        noise = self._rng.standard_normal(6)
        return self.gyro_sigma * scale * noise[:3], self.accel_sigma * scale * noise[3:]
