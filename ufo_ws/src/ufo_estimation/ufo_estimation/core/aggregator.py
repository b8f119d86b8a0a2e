"""Time alignment of the module IMU streams into sets (the imu_aggregator's core).

Every module publishes its IMU on its own clock phase. :class:`ImuAligner` emits one
:class:`ImuSetSample` per tick of a fixed grid t_k = k * period_s whenever every module has a
sample within ``tolerance_s`` of t_k. Alignment is nearest-sample, not interpolation: each set
carries the modules' original samples untouched (no smoothing of the noise the calibration
models) together with their own stamps, so a consumer can see the residual misalignment, which
is at most ``tolerance_s``.

Units: s, rad/s, m/s^2; each module's sample in its own frame.
"""

from collections import deque
from dataclasses import dataclass

import numpy as np

from .arrays import checked_array

ACCEPTED = 'accepted'
DROP_REASONS = ('non_finite', 'duplicate', 'stale', 'unknown_module')


class ImuAlignerError(ValueError):
    """Bad aligner settings or a malformed sample (wrong shape); the message names the argument."""


@dataclass(frozen=True, eq=False)
class ImuSetSample:
    """One aligned set: stamp_s the tick time (s); stamps (M,) s, gyro (M, 3) rad/s and accel
    (M, 3) m/s^2 the chosen sample of each module i (0 = control module), in its own frame."""
    stamp_s: float
    stamps: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray


class ImuAligner:
    """Aligns samples of ``num_modules`` IMUs onto the tick grid k * period_s.

    A tick is decided once every module has a sample stamped at or after it (module streams are
    in order, so no nearer sample can still arrive); it is emitted if every module's nearest
    sample lies within tolerance_s, skipped otherwise. Memory is bounded: each module keeps
    only samples that a future tick can use, and at most ``max_age_s`` behind the newest stamp
    seen; unread sets beyond ``max_pending_sets`` discard the oldest (counted in
    ``discarded_sets``).
    """

    def __init__(self, num_modules: int, period_s: float = 0.01, tolerance_s: float = 0.005,
                 max_age_s: float = 0.1, max_pending_sets: int = 1000):
        if not isinstance(num_modules, (int, np.integer)) or num_modules < 1:
            raise ImuAlignerError(f'num_modules: must be a positive integer, got {num_modules!r}')
        if not (np.isfinite(period_s) and period_s > 0.0):
            raise ImuAlignerError(f'period_s: must be positive, got {period_s!r}')
        if not (np.isfinite(tolerance_s) and 0.0 < tolerance_s <= 0.5 * period_s):
            raise ImuAlignerError(f'tolerance_s: must be in (0, period_s / 2], got {tolerance_s!r}')
        if not (np.isfinite(max_age_s) and max_age_s >= period_s):
            raise ImuAlignerError(f'max_age_s: must be at least period_s, got {max_age_s!r}')
        if not isinstance(max_pending_sets, (int, np.integer)) or max_pending_sets < 1:
            raise ImuAlignerError(f'max_pending_sets: must be a positive integer, '
                                  f'got {max_pending_sets!r}')
        self.num_modules = int(num_modules)
        self.period_s = float(period_s)
        self.tolerance_s = float(tolerance_s)
        self.max_age_s = float(max_age_s)
        # Samples per module: enough for max_age_s at up to 4x the tick rate.
        capacity = 4 * int(np.ceil(max_age_s / period_s)) + 4
        self._buffers = [deque(maxlen=capacity) for _ in range(self.num_modules)]
        self._last_stamp = [-np.inf] * self.num_modules
        self._newest_stamp = -np.inf
        self._next_tick = None
        self._pending = deque(maxlen=int(max_pending_sets))
        self.drop_counts = {reason: 0 for reason in DROP_REASONS}
        self.emitted = 0
        self.discarded_sets = 0

    def add(self, module_id: int, stamp_s: float, gyro, accel) -> str:
        """Offer one sample: module_id in [0, num_modules), stamp_s s, gyro (3,) rad/s,
        accel (3,) m/s^2 (module frame). Returns 'accepted' or the drop reason: 'unknown_module',
        'non_finite', 'duplicate' (stamp <= the module's last accepted stamp) or 'stale' (too
        old for any future tick, or more than max_age_s behind the newest stamp seen)."""
        # Own copies (they are buffered); non-finite values are a drop reason, not an error.
        gyro = checked_array(gyro, 'gyro', (3,), ImuAlignerError, finite=False, copy=True)
        accel = checked_array(accel, 'accel', (3,), ImuAlignerError, finite=False, copy=True)
        reason = self._drop_reason(module_id, stamp_s, gyro, accel)
        if reason is not None:
            self.drop_counts[reason] += 1
            return reason
        stamp_s = float(stamp_s)
        self._buffers[module_id].append((stamp_s, gyro, accel))
        self._last_stamp[module_id] = stamp_s
        self._newest_stamp = max(self._newest_stamp, stamp_s)
        self._prune(self._newest_stamp - self.max_age_s)
        self._decide_ticks()
        return ACCEPTED

    @property
    def buffered_samples(self) -> int:
        """Samples currently held for future ticks, all modules together."""
        return sum(len(buffer) for buffer in self._buffers)

    def pop_sets(self) -> list:
        """The sets emitted since the last call, oldest first (list of ImuSetSample)."""
        sets = list(self._pending)
        self._pending.clear()
        return sets

    def _drop_reason(self, module_id, stamp_s, gyro, accel):
        if not isinstance(module_id, (int, np.integer)) or not 0 <= module_id < self.num_modules:
            return 'unknown_module'
        if not (np.isfinite(stamp_s) and np.all(np.isfinite(gyro))
                and np.all(np.isfinite(accel))):
            return 'non_finite'
        if stamp_s <= self._last_stamp[module_id]:
            return 'duplicate'
        if stamp_s < self._newest_stamp - self.max_age_s or (
                self._next_tick is not None
                and stamp_s < self._next_tick * self.period_s - self.tolerance_s):
            return 'stale'
        return None

    def _prune(self, oldest_useful_s: float):
        for buffer in self._buffers:
            while buffer and buffer[0][0] < oldest_useful_s:
                buffer.popleft()

    def _decide_ticks(self):
        if any(not buffer for buffer in self._buffers):
            return
        # Slack of a millionth of a tick so a stamp of k * period_s, after float round-off,
        # counts as reaching tick k.
        slack = 1e-6
        last_decidable = int(np.floor(min(self._last_stamp) / self.period_s + slack))
        # Before the latest module's oldest kept sample no tick can be complete.
        first_possible = int(np.ceil((max(buffer[0][0] for buffer in self._buffers)
                                      - self.tolerance_s) / self.period_s - slack))
        first = first_possible if self._next_tick is None else max(self._next_tick,
                                                                   first_possible)
        for tick in range(first, last_decidable + 1):
            self._emit_if_complete(tick)
        if self._next_tick is None or last_decidable >= self._next_tick:
            self._next_tick = last_decidable + 1
            self._prune(self._next_tick * self.period_s - self.tolerance_s)

    def _emit_if_complete(self, tick: int):
        tick_s = tick * self.period_s
        chosen = []
        for buffer in self._buffers:
            nearest = min(buffer, key=lambda sample: abs(sample[0] - tick_s))
            if abs(nearest[0] - tick_s) > self.tolerance_s:
                return
            chosen.append(nearest)
        stamps = np.array([sample[0] for sample in chosen])
        gyro = np.stack([sample[1] for sample in chosen])
        accel = np.stack([sample[2] for sample in chosen])
        for array in (stamps, gyro, accel):
            array.setflags(write=False)
        if len(self._pending) == self._pending.maxlen:
            self.discarded_sets += 1
        self._pending.append(ImuSetSample(tick_s, stamps, gyro, accel))
        self.emitted += 1
