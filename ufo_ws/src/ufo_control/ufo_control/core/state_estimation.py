"""Position and velocity feedback from motion capture (75 Hz, 100-300 ms latency, drops).

The paper flies on raw mocap positions ("no position filter on board"); the controller also needs
a velocity, so the minimal differentiator here is a least-squares line through the newest samples.
Frames: world ENU, metres; stamps are capture times in seconds of the controller's clock.
"""

import math
from collections import deque

import numpy as np
from ufo_common.core.arrays import checked_array


class MocapInputError(ValueError):
    """A tracker argument is malformed (shape, type); the message names it."""


class NoMocapSampleError(RuntimeError):
    """An estimate was asked for before any valid mocap sample arrived."""


def _number(value, name: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise MocapInputError(f'{name}: not a number: {value!r}') from None


class MocapTracker:
    """Keeps the newest mocap samples; gives position, velocity and the age of the newest sample.

    window: samples (>= 2) in the velocity line fit. max_age_s: samples older than this relative to
    the newest one are left out of the fit, so it never spans a drop-out (s, > 0).
    latency_compensation: if True, the position is extrapolated from the newest capture time to
    t_now with the fitted velocity (our extension, off by default: the paper used the delayed
    position as it came).

    Samples with a non-finite stamp, position or quaternion, or a zero quaternion, are dropped and
    counted in ``dropped_non_finite``; samples not newer than the newest kept one are dropped and
    counted in ``dropped_out_of_order``. Wrong shapes raise MocapInputError.
    """

    def __init__(self, window: int = 5, max_age_s: float = 0.5,
                 latency_compensation: bool = False):
        if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 2:
            raise MocapInputError(f'window: must be an integer >= 2, got {window!r}')
        max_age_s = _number(max_age_s, 'max_age_s')
        if not math.isfinite(max_age_s) or max_age_s <= 0.0:
            raise MocapInputError(f'max_age_s: must be finite and > 0, got {max_age_s}')
        if not isinstance(latency_compensation, (bool, np.bool_)):
            raise MocapInputError(
                f'latency_compensation: expected a bool, got {latency_compensation!r}')
        self._max_age_s = max_age_s
        self._latency_compensation = bool(latency_compensation)
        self._stamps = deque(maxlen=int(window))
        self._positions = deque(maxlen=int(window))
        self._quaternion = None
        self._velocity = None  # fit of the current samples, recomputed after each add
        self.dropped_non_finite = 0
        self.dropped_out_of_order = 0

    def add(self, stamp_s: float, position, quaternion) -> bool:
        """Add a sample: capture time s, position (3,) m world ENU, quaternion (4,) [x, y, z, w]
        world-from-body. Returns whether it was kept."""
        stamp = _number(stamp_s, 'stamp_s')
        # Own copies (positions are kept); a non-finite sample is dropped and counted, not refused.
        position = checked_array(position, 'position', (3,), MocapInputError, finite=False,
                                 copy=True)
        quaternion = checked_array(quaternion, 'quaternion', (4,), MocapInputError, finite=False,
                                   copy=True)
        norm = float(np.linalg.norm(quaternion))
        if not (math.isfinite(stamp) and np.isfinite(position).all() and math.isfinite(norm)
                and norm > 1e-9):
            self.dropped_non_finite += 1
            return False
        if self._stamps and stamp <= self._stamps[-1]:
            self.dropped_out_of_order += 1
            return False
        self._stamps.append(stamp)
        self._positions.append(position)
        self._quaternion = quaternion / norm
        self._velocity = None
        return True

    def _fitted_velocity(self) -> np.ndarray:
        """Slope (3,) m/s of the least-squares line through the recent samples (0 with one)."""
        newest = self._stamps[-1]
        recent = [k for k, stamp in enumerate(self._stamps) if newest - stamp <= self._max_age_s]
        if len(recent) < 2:
            return np.zeros(3)
        times = np.array([self._stamps[k] - newest for k in recent])
        positions = np.array([self._positions[k] for k in recent])
        centred = times - times.mean()
        return centred @ (positions - positions.mean(axis=0)) / (centred @ centred)

    def estimate(self, t_now: float) -> tuple:
        """(position (3,) m, velocity (3,) m/s, age_s) at time ``t_now`` s.

        position is the newest sample (extrapolated to t_now with latency_compensation); velocity
        the line-fit slope; age_s = t_now - newest capture time. NoMocapSampleError if none yet.
        """
        t_now = _number(t_now, 't_now')
        if not math.isfinite(t_now):
            raise MocapInputError(f't_now: not finite: {t_now}')
        if not self._stamps:
            raise NoMocapSampleError('estimate: no valid mocap sample received yet')
        if self._velocity is None:
            self._velocity = self._fitted_velocity()
        age_s = t_now - self._stamps[-1]
        position = self._positions[-1]
        if self._latency_compensation:
            position = position + self._velocity * age_s
        return position.copy(), self._velocity.copy(), age_s

    def latest_quaternion(self) -> np.ndarray:
        """The newest orientation (4,) [x, y, z, w], unit norm, world-from-body."""
        if self._quaternion is None:
            raise NoMocapSampleError('latest_quaternion: no valid mocap sample received yet')
        return self._quaternion.copy()

    def is_stale(self, t_now: float, timeout_s: float) -> bool:
        """Whether the newest sample is older than ``timeout_s`` s at ``t_now`` (True if none)."""
        return not self._stamps or \
            _number(t_now, 't_now') - self._stamps[-1] > _number(timeout_s, 'timeout_s')
