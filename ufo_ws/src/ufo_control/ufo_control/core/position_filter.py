"""Position and velocity of the reference point NOW from delayed mocap and the control-module IMU.

Why: the paper flew on raw mocap positions (75 Hz, ~100-300 ms wireless latency; sec.experiments,
"Experimental setup") and had no position filter. With the hover gains (ControllerGains.hover())
the horizontal loop is s^3 + 4 s^2 + 16 s + 32 (zeta ~0.21 at 3.6 rad/s); in our sim, feeding it
the delayed position of MocapTracker, it is stable at 50 ms of latency and diverges at 100 ms.
This filter is our extension: a delayed-measurement Kalman filter whose state lags at the newest
capture time and is pushed to t_now through the buffered IMU accelerations.

Model, per world axis (x, y, z of world ENU, decoupled), state [p, v, b]:
    p' = v,  v' = a_imu - b + w_a,  b' = w_b,
p the reference-point position (m), v its velocity (m/s), b the accelerometer bias expressed in
world axes (m/s^2), a_imu = R f + [0, 0, -g] the world acceleration from the control module's IMU
(R (3, 3) world-from-body, f (3,) specific force in body axes, m/s^2). w_a: white acceleration
error of density accel_noise (m/s^2/sqrt(Hz): sensor noise, attitude noise, the neglected lever
arm), w_b: bias random walk of density bias_walk (m/s^2/sqrt(s)). The IMU acceleration is a
zero-order hold: a sample holds from its stamp to the next one (the newest holds beyond), a lag of
half an IMU period (3.3 ms at 150 Hz) on the acceleration. The mocap
measures p (H = [1, 0, 0]) with white noise position_noise_m at its capture stamp.

Lateral low-pass (our extension, issue 9: rotor vibration). In flight the thrust acts along body
z, so the body x and y specific force is only the horizontal external force over the mass (rotor
drag in the wind, the side force of tilted rotor axes, a push). On a real vehicle (the hardware
sim profile: 0.3 m/s^2 white per sample and axis) the rotors' vibration is on top, and the
controller's horizontal observer differences the estimated velocity, which carries it. With
lateral_force_time_constant_s = tau > 0, body x and y pass a first-order low-pass (time constant
tau, over the stamps' intervals) before fusion; body z (the collective) is not filtered. The
vibration is white (the rotor tone aliases into the samples), so the band the position loop
answers (a few rad/s) holds as much of it as any other: a linear filter that keeps it out also
delays a push by about tau. Hence the gate: a second, fast low-pass (time constant
lateral_force_fast_time_constant_s = tau_f) runs beside it, and when the two differ by more than
lateral_force_gate (m/s^2, the norm over body x, y; several sigma of the fast one's vibration)
the slow one restarts from the fast one's value and its memory grows back: time constant
tau_f + (t - t_open) / 2, up to tau (about an average of the samples since the step, seeded
with the fast one's; a hand-over to the 1 s low-pass after a fixed hold instead started it
from one noisy value of the fast one, which opened the gate again and biased the force for a
second). A step of force (a gust, its end) passes within about tau_f, the vibration does not
open the gate. The gate holds for every vehicle with lateral_force_gate_sigmas = n > 0: it is
then max(lateral_force_gate, n sigma_f), sigma_f the RMS of the fast one's vibration (its norm
over body x, y) measured in flight: the vibration sigma per axis of the raw samples, from an
exponential mean (VIBRATION_WINDOW_S) of the squared sample-to-sample increments (a step of
force is one increment: it hardly moves it), times sqrt(2 alpha / (2 - alpha)), alpha the fast
one's weight per sample. The vibration goes as the rotors' thrust, and a vehicle whose rotors
hover at 75 % of their maximum shakes twice as hard as platform A (37 %): at the fixed 0.8 m/s^2
the gate opened on the vibration alone (18 times a minute on the 0.12 kg scaled vehicle of seed
3) and each opening restarted the slow one from a noisy value of the fast one. Only while
in_flight (add_imu; the flight stack passes "armed or flying"): the
hand-held calibration turns the vehicle, and gravity on body x and y is no force to filter (its
lag would be learnt as a bias). The low-pass restarts from the raw sample at each arming (the
gate may then open once: the fast one moves off that one sample's vibration).

A sample taken at capture time t_c arrives 100-300 ms later: the lagged state (at the previous
capture time t_L <= t_c) is propagated to t_c with the buffered IMU samples (exact double
integration of the held accelerations with the bias), its covariance with F(t_c - t_L) and
Q(t_c - t_L) (exact for the constant-coefficient model, whatever the IMU intervals), then the KF
update. estimate(t_now) pushes the lagged state on to t_now the same way without touching it.
With no mocap the lagged state keeps being propagated on the IMU alone (dead reckoning) whenever
its IMU samples are about to leave the history_s buffer, so the estimate never runs out of data.

F, Q, H and the noises are the same on the three axes and every mocap sample updates all three,
so one 3 x 3 covariance serves all axes and the state is a (3, 3) array: rows p, v, b; columns the
world axes x, y, z.

Limits. The bias is estimated in world axes, so it is constant only while the attitude is: fine
near hover (a yaw turn of the body rotates a body-axis bias; the bias walk absorbs slow turns).
The accelerometer sits on the control module, not at the reference point (GC of the IMUs): the
terms alpha x r + omega x (omega x r) of the offset r are neglected. For r = 3 cm, omega x
(omega x r) is 3 mm/s^2 at 0.3 rad/s, 0.03 m/s^2 at 1 rad/s and 0.27 m/s^2 at 3 rad/s; alpha x r is
0.03 m/s^2 per 1 rad/s^2 of angular acceleration (platform A: |r| = 8.5 mm). Out-of-order mocap
samples (older than the lagged state) are dropped rather than replayed.
"""

import math

import numpy as np
from ufo_common.core.arrays import checked_array
from ufo_common.core.constants import GRAVITY

# s: the window of the lateral gate's vibration measurement (module docstring; a few hundred
# samples, short against a battery's drain of the thrust)
VIBRATION_WINDOW_S = 2.0


class PositionFilterInputError(ValueError):
    """A filter argument is malformed (type, shape, range, non-finite); the message names it."""


class NoMocapError(RuntimeError):
    """An estimate or age was asked for before the first accepted mocap sample."""


def _number(value, name: str) -> float:
    if isinstance(value, bool):
        raise PositionFilterInputError(f'{name}: not a number: {value!r}')
    try:
        return float(value)
    except (TypeError, ValueError):
        raise PositionFilterInputError(f'{name}: not a number: {value!r}') from None


def _positive(value, name: str) -> float:
    number = _number(value, name)
    if not math.isfinite(number) or number <= 0.0:
        raise PositionFilterInputError(f'{name}: must be finite and > 0, got {number}')
    return number


def _transition(duration_s: float) -> np.ndarray:
    """F (3, 3) of [p, v, b] over duration_s with v' = a - b (b constant)."""
    return np.array([[1.0, duration_s, -0.5 * duration_s * duration_s],
                     [0.0, 1.0, -duration_s],
                     [0.0, 0.0, 1.0]])


class InertialMocapFilter:
    """Delayed-measurement Kalman filter of the reference point's position and velocity (module
    docstring: model, frames, limits). World ENU, metres, seconds; stamps on the controller's
    clock (IMU stamps and mocap capture stamps must share it).

    position_noise_m: mocap position noise sigma per axis, m. accel_noise: white acceleration
    error density, m/s^2/sqrt(Hz). bias_walk: accelerometer-bias random walk, m/s^2/sqrt(s).
    history_s: IMU history kept, s: mocap captured earlier than it is dropped (must exceed the
    mocap latency). gravity: g, m/s^2. initial_velocity_sigma (m/s) and initial_bias_sigma
    (m/s^2): the prior of the first mocap sample, which sets p (v = b = 0). max_imu_rate_hz:
    sizes the preallocated buffer, ceil(history_s * max_imu_rate_hz) + 1 samples; a faster IMU
    just shortens the history. lateral_force_time_constant_s (s, >= 0; 0: off),
    lateral_force_fast_time_constant_s (s, > 0), lateral_force_gate (m/s^2, > 0; inf: no
    gate) and lateral_force_gate_sigmas (>= 0; 0: the gate is lateral_force_gate): the lateral
    low-pass and its gate of the module docstring. Bad arguments raise
    PositionFilterInputError naming them.

    Counters: dropped_imu_out_of_order (stamp not after the newest), dropped_mocap_non_finite,
    dropped_mocap_out_of_order (capture not after the lagged state's time),
    dropped_mocap_outside_history (captured before the oldest buffered IMU sample), mocap_used,
    rejected_mocap_gate (failed the innovation gate of :meth:`add_mocap`), position_resets,
    lateral_gate_openings (the lateral low-pass's gate opened); lateral_gate (m/s^2): the gate
    in force now.
    """

    def __init__(self, position_noise_m: float = 0.002, accel_noise: float = 0.3,
                 bias_walk: float = 0.01, history_s: float = 1.0, gravity: float = GRAVITY,
                 initial_velocity_sigma: float = 1.0, initial_bias_sigma: float = 0.5,
                 max_imu_rate_hz: float = 400.0, lateral_force_time_constant_s: float = 0.0,
                 lateral_force_fast_time_constant_s: float = 0.02,
                 lateral_force_gate: float = math.inf,
                 lateral_force_gate_sigmas: float = 0.0):
        self._measurement_variance = _positive(position_noise_m, 'position_noise_m') ** 2
        self._accel_density2 = _positive(accel_noise, 'accel_noise') ** 2
        self._bias_density2 = _positive(bias_walk, 'bias_walk') ** 2
        self._history_s = _positive(history_s, 'history_s')
        self._lateral_tau = _number(lateral_force_time_constant_s,
                                    'lateral_force_time_constant_s')
        if not math.isfinite(self._lateral_tau) or self._lateral_tau < 0.0:
            raise PositionFilterInputError(f'lateral_force_time_constant_s: must be finite and '
                                           f'>= 0, got {self._lateral_tau}')
        self._lateral_fast_tau = _positive(lateral_force_fast_time_constant_s,
                                           'lateral_force_fast_time_constant_s')
        self._lateral_gate = _number(lateral_force_gate, 'lateral_force_gate')
        if not self._lateral_gate > 0.0:    # inf allowed: no gate
            raise PositionFilterInputError(f'lateral_force_gate: must be > 0 (inf: no gate), '
                                           f'got {self._lateral_gate}')
        self._lateral_gate_sigmas = _number(lateral_force_gate_sigmas,
                                            'lateral_force_gate_sigmas')
        if not math.isfinite(self._lateral_gate_sigmas) or self._lateral_gate_sigmas < 0.0:
            raise PositionFilterInputError(f'lateral_force_gate_sigmas: must be finite and >= 0, '
                                           f'got {self._lateral_gate_sigmas}')
        self._vibration_variance = 0.0    # (m/s^2)^2 per body axis, of the raw samples
        self._lateral_raw = None          # the previous raw body x, y specific force (2,) m/s^2
        self._lateral_force = None     # low-passed body x, y specific force (2,) m/s^2
        self._lateral_fast_force = None    # the same through the fast low-pass (2,) m/s^2
        self._lateral_gate_opened = -math.inf   # s: stamp of the gate's last opening
        self.lateral_gate_openings = 0
        self.lateral_gate = self._lateral_gate   # m/s^2, the gate in force
        self._gravity = np.array([0.0, 0.0, -_positive(gravity, 'gravity')])
        self._initial_covariance = np.diag([
            self._measurement_variance,
            _positive(initial_velocity_sigma, 'initial_velocity_sigma') ** 2,
            _positive(initial_bias_sigma, 'initial_bias_sigma') ** 2])
        self._capacity = math.ceil(self._history_s * _positive(max_imu_rate_hz,
                                                               'max_imu_rate_hz')) + 1
        # Live samples are [head, tail) of twice the capacity; when tail reaches the end they are
        # moved to the front, so every window is a contiguous view (amortised O(1) appends).
        # Stamps from tail on are +inf: the sentinel that ends every search.
        self._stamps = np.full(2 * self._capacity + 1, np.inf)
        self._accels = np.zeros((2 * self._capacity, 3))   # world acceleration, m/s^2
        self._head = 0
        self._tail = 0
        self._state = np.zeros((3, 3))        # rows p, v, b; columns world x, y, z
        self._covariance = np.zeros((3, 3))   # of [p, v, b], shared by the three axes
        self._lagged_time = None              # s, time of _state; None before the first mocap
        self._newest_capture = None
        self.dropped_imu_out_of_order = 0
        self.dropped_mocap_non_finite = 0
        self.dropped_mocap_out_of_order = 0
        self.dropped_mocap_outside_history = 0
        self.mocap_used = 0
        self.rejected_mocap_gate = 0
        self.position_resets = 0
        self.last_gate_distance = math.nan    # SD, of the newest sample the gate judged

    # --- inputs -------------------------------------------------------------------------------
    def add_imu(self, stamp_s: float, rotation, specific_force, in_flight: bool = True,
                measure_vibration: bool = True) -> bool:
        """Buffer one control-module IMU sample: stamp_s, s; rotation (3, 3) world-from-body;
        specific_force (3,) m/s^2, body axes (about +g on the up axis at rest); in_flight: the
        rotors carry the vehicle (the lateral low-pass applies only then); measure_vibration: the
        sample counts for the lateral gate's vibration (the flight stack: not in the failsafe
        landing by dead reckoning, whose force changes are no vibration; the gate keeps the
        vibration measured before). Returns False
        (and counts it) if stamp_s is not after the newest buffered stamp.
        PositionFilterInputError naming the field for a wrong shape or a non-finite value."""
        stamp = _number(stamp_s, 'stamp_s')
        rotation = checked_array(rotation, 'rotation', (3, 3), PositionFilterInputError)
        specific_force = checked_array(specific_force, 'specific_force', (3,),
                                       PositionFilterInputError)
        if not math.isfinite(stamp):
            raise PositionFilterInputError(f'stamp_s: must be finite, got {stamp}')
        if self._tail > self._head and stamp <= self._stamps[self._tail - 1]:
            self.dropped_imu_out_of_order += 1
            return False
        if self._tail == self._accels.shape[0]:
            count = self._tail - self._head
            self._stamps[:count] = self._stamps[self._head:self._tail]
            self._stamps[count:] = np.inf
            self._accels[:count] = self._accels[self._head:self._tail]
            self._head, self._tail = 0, count
        if self._lateral_tau > 0.0 and in_flight:
            specific_force = self._low_passed(stamp, specific_force, measure_vibration)
        else:
            self._lateral_force = self._lateral_fast_force = self._lateral_raw = None
        self._stamps[self._tail] = stamp
        self._accels[self._tail] = rotation @ specific_force + self._gravity
        self._tail += 1
        self._evict(stamp)
        return True

    def _low_passed(self, stamp: float, specific_force: np.ndarray,
                    measure_vibration: bool) -> np.ndarray:
        """specific_force (3,) m/s^2 with its body x and y replaced by their gated first-order
        low-pass (module docstring: time constant lateral_force_time_constant_s, the fast one
        lateral_force_fast_time_constant_s, gate lateral_force_gate; over the stamps'
        intervals)."""
        if self._lateral_force is None:
            self._lateral_force = specific_force[:2].copy()
            self._lateral_fast_force = specific_force[:2].copy()
            self._lateral_gate_opened = -math.inf
        else:
            interval = stamp - self._stamps[self._tail - 1]
            alpha = -math.expm1(-interval / self._lateral_fast_tau)
            self._lateral_fast_force += alpha * (specific_force[:2] - self._lateral_fast_force)
            if self._lateral_gate_sigmas > 0.0 and measure_vibration:
                self._measure_vibration(interval, specific_force[:2], alpha)
            if math.hypot(*(self._lateral_fast_force - self._lateral_force)) > self.lateral_gate:
                # a step: restart the average from the fast one's
                self._lateral_force[:] = self._lateral_fast_force
                self._lateral_gate_opened = stamp
                self.lateral_gate_openings += 1
            else:
                # the memory grows back from the fast one's to tau: half the time since the
                # gate opened, the lag of an average of the samples since then
                tau = min(self._lateral_fast_tau + 0.5 * (stamp - self._lateral_gate_opened),
                          self._lateral_tau)
                self._lateral_force += -math.expm1(-interval / tau) * (
                    specific_force[:2] - self._lateral_force)
        return np.array([self._lateral_force[0], self._lateral_force[1], specific_force[2]])

    def _measure_vibration(self, interval: float, lateral: np.ndarray, alpha: float) -> None:
        """Update the vibration variance per body axis ((m/s^2)^2) from the increment of the
        raw body x, y specific force ``lateral`` (2,) m/s^2 over ``interval`` s (white noise:
        E|increment|^2 = 4 sigma^2 over two axes), and the gate: lateral_force_gate_sigmas
        times the RMS norm of the fast low-pass's vibration (weight ``alpha`` per sample:
        variance alpha / (2 - alpha) sigma^2 per axis), at least lateral_force_gate."""
        if self._lateral_raw is not None:
            increment = lateral - self._lateral_raw
            weight = -math.expm1(-interval / VIBRATION_WINDOW_S)
            self._vibration_variance += weight * (0.25 * float(increment @ increment)
                                                  - self._vibration_variance)
            self.lateral_gate = max(self._lateral_gate, self._lateral_gate_sigmas * math.sqrt(
                2.0 * alpha / (2.0 - alpha) * self._vibration_variance))
        self._lateral_raw = lateral.copy()

    def _evict(self, newest_stamp: float) -> None:
        """Drop the oldest samples until the buffer spans just history_s (and fits); the lagged
        state is first predicted past a sample it still needs (dead reckoning without mocap)."""
        while self._tail - self._head >= 2 and (
                self._stamps[self._head + 1] <= newest_stamp - self._history_s
                or self._tail - self._head > self._capacity):
            next_stamp = self._stamps[self._head + 1]
            if self._lagged_time is not None and self._lagged_time < next_stamp:
                self._predict(next_stamp)
            self._head += 1

    def add_mocap(self, capture_stamp_s: float, position, gate_sigma: float = math.inf,
                  gate_floor_m: float = 0.0) -> bool:
        """Fuse one mocap position (3,) m, world ENU, captured at capture_stamp_s s (it arrives
        later). Returns whether it was used; a non-finite sample, one not after the lagged
        state's time or one captured before the IMU history is dropped and counted. The first
        used sample initialises p (v = b = 0). PositionFilterInputError for a wrong shape.

        Innovation gate (as PX4 EKF2's EKF2_EV_GATE): with the innovation nu = z - p (3,) m at
        the capture time and its variance S = P_pp + R per axis (the axes are independent and
        alike, so nu^T S^-1 nu = |nu|^2 / S is chi-square with 3 degrees of freedom), a sample
        with |nu| / sqrt(S) > gate_sigma (SD) and |nu| > gate_floor_m (m) is not fused and
        counted in rejected_mocap_gate; the state is still predicted to its stamp (as dead
        reckoning would). S grows while nothing is fused, so the gate widens over a gap.
        last_gate_distance is |nu| / sqrt(S) of the sample judged. inf: no gate."""
        stamp = _number(capture_stamp_s, 'capture_stamp_s')
        # A non-finite sample is dropped and counted below, not refused.
        position = checked_array(position, 'position', (3,), PositionFilterInputError,
                                 finite=False)
        if not (math.isfinite(stamp) and np.isfinite(position).all()):
            self.dropped_mocap_non_finite += 1
            return False
        if self._tail == self._head or stamp < self._stamps[self._head]:
            self.dropped_mocap_outside_history += 1
            return False
        if self._lagged_time is None:
            self._state[:] = 0.0
            self._state[0] = position
            self._covariance = self._initial_covariance.copy()
            self._lagged_time = stamp
        elif stamp <= self._lagged_time:
            self.dropped_mocap_out_of_order += 1
            return False
        else:
            self._predict(stamp)
            innovation = position - self._state[0]
            distance = float(np.linalg.norm(innovation))
            self.last_gate_distance = distance / math.sqrt(self._covariance[0, 0]
                                                           + self._measurement_variance)
            if self.last_gate_distance > gate_sigma and distance > gate_floor_m:
                self.rejected_mocap_gate += 1
                return False
            self._correct(position)
        self._newest_capture = stamp
        self.mocap_used += 1
        return True

    def reset_position(self, capture_stamp_s: float, position) -> bool:
        """Take one mocap position (3,) m captured at capture_stamp_s s as the truth, ungated:
        the lagged state is predicted to the stamp, p set to it (v and b kept), p's variance set
        to the measurement's, v's to its initial prior, correlations cleared (as EKF2 resets to
        external vision after repeated rejections). Returns whether it was used (the drops of
        add_mocap)."""
        stamp = _number(capture_stamp_s, 'capture_stamp_s')
        position = checked_array(position, 'position', (3,), PositionFilterInputError)
        # add_mocap's gate has already predicted the state to a rejected sample's stamp.
        if self._lagged_time is None or not math.isfinite(stamp) or stamp < self._lagged_time \
                or stamp < self._stamps[self._head]:
            return self.add_mocap(stamp, position)
        self._predict(stamp)
        self._state[0] = position
        # v is what let p drift away: back to its prior spread, so the next samples correct it
        # (and widen the gate while they do); b's variance is kept.
        bias_variance = self._covariance[2, 2]
        self._covariance = self._initial_covariance.copy()
        self._covariance[2, 2] = bias_variance
        self._newest_capture = stamp
        self.mocap_used += 1
        self.position_resets += 1
        return True

    # --- filter -------------------------------------------------------------------------------
    def _imu_increments(self, t_from: float, t_to: float):
        """(dp (3,) m, dv (3,) m/s): double integral of the held IMU acceleration over
        [t_from, t_to], t_from at or after the oldest buffered stamp: the bias-free part of the
        propagation. With r(s) = t_to - s, segment j = [tau_j, tau_j+1) holding a_j adds
            dv_j = a_j (r_j - r_j+1),  dp_j = a_j (r_j^2 - r_j+1^2) / 2."""
        stamps = self._stamps[self._head:self._tail + 1]       # ends with the +inf sentinel
        first, end = stamps.searchsorted((t_from, t_to), side='right')
        first -= 1
        # r at the segment bounds: t_from, the stamps in (t_from, t_to], then one at or past
        # t_to (0 remaining); a stamp equal to t_to makes an empty last segment.
        remaining = np.empty((2, end - first + 1))
        np.maximum(t_to - stamps[first:end + 1], 0.0, out=remaining[0])
        remaining[0, 0] = t_to - t_from
        np.multiply(remaining[0], remaining[0], out=remaining[1])
        remaining[1] *= 0.5
        increments = (remaining[:, :-1] - remaining[:, 1:]) @ self._accels[
            self._head + first:self._head + end]
        return increments[1], increments[0]

    def _propagated(self, t_to: float):
        """(position (3,) m, velocity (3,) m/s) of the lagged state pushed to t_to (>= its
        time) with the buffered IMU: F(t_to - t_L) [p; v; b] plus the IMU increments."""
        duration = t_to - self._lagged_time
        position_increment, velocity_increment = self._imu_increments(self._lagged_time, t_to)
        position, velocity, bias = self._state
        return (position + duration * velocity - (0.5 * duration * duration) * bias
                + position_increment,
                velocity - duration * bias + velocity_increment)

    def _predict(self, t_to: float) -> None:
        """Move the lagged state and its covariance to t_to (F P F^T + Q, exact over the span)."""
        duration = t_to - self._lagged_time
        self._state[0], self._state[1] = self._propagated(t_to)
        transition = _transition(duration)
        d2, d3 = duration * duration, duration ** 3
        d4, d5 = d2 * d2, d2 * d3
        qa, qb = self._accel_density2, self._bias_density2
        # Q of white w_a on v' and random-walk w_b on b' (b enters v' with a minus sign).
        process = np.array([
            [qa * d3 / 3.0 + qb * d5 / 20.0, qa * d2 / 2.0 - qb * d4 / 8.0, qb * d3 / 6.0],
            [qa * d2 / 2.0 - qb * d4 / 8.0, qa * duration + qb * d3 / 3.0, -qb * d2 / 2.0],
            [qb * d3 / 6.0, -qb * d2 / 2.0, qb * duration]])
        self._covariance = transition @ self._covariance @ transition.T + process
        self._lagged_time = t_to

    def _correct(self, position: np.ndarray) -> None:
        """KF update with H = [1, 0, 0] on all three axes (Joseph form keeps P symmetric PSD)."""
        innovation_variance = self._covariance[0, 0] + self._measurement_variance
        gain = self._covariance[:, 0] / innovation_variance                # (3,)
        self._state += np.outer(gain, position - self._state[0])
        keep = np.eye(3)
        keep[:, 0] -= gain
        self._covariance = (keep @ self._covariance @ keep.T
                            + self._measurement_variance * np.outer(gain, gain))

    # --- outputs ------------------------------------------------------------------------------
    def estimate(self, t_now: float):
        """(position (3,) m, velocity (3,) m/s) of the reference point at t_now s, world ENU.

        t_now must be finite and not before lagged_time_s (PositionFilterInputError); beyond
        the newest IMU sample its acceleration is held. NoMocapError before any mocap."""
        t_now = _number(t_now, 't_now')
        if self._lagged_time is None:
            raise NoMocapError('estimate: no mocap sample used yet')
        if not (math.isfinite(t_now) and t_now >= self._lagged_time):
            raise PositionFilterInputError(
                f't_now: must be finite and not before the filter state at '
                f'{self._lagged_time} s, got {t_now}')
        return self._propagated(t_now)

    def age(self, t_now: float) -> float:
        """t_now - the newest used capture stamp, s. NoMocapError before any mocap."""
        if self._newest_capture is None:
            raise NoMocapError('age: no mocap sample used yet')
        return _number(t_now, 't_now') - self._newest_capture

    def is_stale(self, t_now: float, timeout_s: float) -> bool:
        """Whether the newest used mocap sample is older than timeout_s s at t_now (True if
        none): the estimate is then dead reckoning."""
        return self._newest_capture is None or \
            _number(t_now, 't_now') - self._newest_capture > _number(timeout_s, 'timeout_s')

    @property
    def bias(self) -> np.ndarray:
        """Estimated accelerometer bias (3,) m/s^2, world axes (a_imu = a_true + bias)."""
        return self._state[2].copy()

    @property
    def covariance(self) -> np.ndarray:
        """Covariance (3, 3) of [p, v, b] at the lagged time (m, m/s, m/s^2), every axis."""
        return self._covariance.copy()

    @property
    def lagged_time_s(self) -> float:
        """Time of the lagged state, s (the newest capture, or later when dead reckoning)."""
        if self._lagged_time is None:
            raise NoMocapError('lagged_time_s: no mocap sample used yet')
        return self._lagged_time

    @property
    def buffered_imu_samples(self) -> int:
        """IMU samples in the buffer (at most ceil(history_s * max_imu_rate_hz) + 1)."""
        return self._tail - self._head
