"""Time alignment of the module IMU streams into sets (the imu_aggregator's core).

Every module publishes its IMU on its own clock phase. :class:`ImuAligner` emits one
:class:`ImuSetSample` per tick of a grid t_k = k * period_s + offset whenever every module has a
sample within ``tolerance_s`` of t_k. The offset follows the modules' sampling phases
(:func:`grid_offset` of their recent stamps modulo period_s): on a grid fixed at k * period_s, a
module sampling near half a period off it flips between two ticks with its stamp jitter and
loses sets. Alignment is nearest-sample, not interpolation: each set carries the modules'
original samples untouched (no smoothing of the noise the calibration models) together with
their own stamps, so a consumer can see the residual misalignment, which is at most
``tolerance_s``. The online node, the ROS-free closed loop and the offline ``align_streams`` all
align with this class.

A set needs a sample of every module, so one silent or NaN module IMU stops them all: the
aligner counts each module's samples (:class:`ModuleSampleCounts`, by drop reason), the node
publishes the counts on /diagnostics (:func:`module_counts_to_pairs`, read back by
:func:`module_counts_from_pairs`), and :func:`missing_sets_error` turns them into the error that
names the module a calibration without sets is missing.

Units: s, rad/s, m/s^2; each module's sample in its own frame.
"""

import math
import re
from collections import deque
from dataclasses import dataclass
from itertools import islice
from typing import Mapping, Optional, Sequence

import numpy as np

from ufo_common.core.arrays import checked_array
from ufo_common.core.parameters import parameter
from ufo_common.topics import module_imu_topic
from .calibration import CalibrationInputError, ModuleFaultError, module_name

ACCEPTED = 'accepted'
# The reasons a sample of a known module is dropped (counted per module), and all of them.
MODULE_DROP_REASONS = ('non_finite', 'duplicate', 'stale')
DROP_REASONS = MODULE_DROP_REASONS + ('unknown_module',)
# A module whose usable samples are fewer than this fraction of the median module's makes that
# few sets: named when a window has too few of them (a module that drops one sample in ten is
# not named; one that stopped half-way, or loses most of its samples, is).
FEW_SAMPLES_FRACTION = 0.5
# The imu_aggregator node's status on /diagnostics, which carries module_counts_to_pairs.
AGGREGATOR_STATUS_NAME = 'ufo/imu_aggregator'
# A module whose newest sample is this much older than the other modules' newest stopped, s.
STOPPED_LAG_S = 1.0
# The grid is placed once every module has this many samples, so one late first sample (a
# driver's first poll) does not place it; the earlier samples are buffered, no set is lost.
WARMUP_SAMPLES = 4
# Per tick the grid moves at most this fraction of a period towards the phases' offset: a
# steady glide when a module's phase moves, no jump when the widest gap between the phases is
# ambiguous (two nearly equal gaps) and the offset flips between them.
MAX_SHIFT_PER_TICK = 0.05


class ImuAlignerError(ValueError):
    """Bad aligner settings or a malformed sample (wrong shape); the message names the argument."""


@dataclass(frozen=True)
class ModuleSampleCounts:
    """What one module's IMU delivered to an ImuAligner: ``accepted`` samples, ``dropped``
    ({reason: count} over MODULE_DROP_REASONS) and ``newest_stamp_s``, its newest accepted
    stamp, s (None before any)."""
    accepted: int
    dropped: Mapping[str, int]
    newest_stamp_s: Optional[float]

    @property
    def received(self) -> int:
        """Samples offered, accepted or dropped."""
        return self.accepted + sum(self.dropped.values())

    def since(self, earlier: 'ModuleSampleCounts') -> 'ModuleSampleCounts':
        """The counts of the samples after the snapshot ``earlier`` (a calibration window's);
        these counts unchanged if any count went down (the aggregator restarted since)."""
        counts = [self.accepted] + [self.dropped[r] for r in MODULE_DROP_REASONS]
        before = [earlier.accepted] + [earlier.dropped[r] for r in MODULE_DROP_REASONS]
        if any(now < then for now, then in zip(counts, before)):
            return self
        return ModuleSampleCounts(self.accepted - earlier.accepted,
                                  {r: self.dropped[r] - earlier.dropped[r]
                                   for r in MODULE_DROP_REASONS}, self.newest_stamp_s)


@dataclass(frozen=True, eq=False)
class ImuSetSample:
    """One aligned set: stamp_s the tick time (s); stamps (M,) s, gyro (M, 3) rad/s and accel
    (M, 3) m/s^2 the chosen sample of each module i (0 = control module), in its own frame."""
    stamp_s: float
    stamps: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray


def grid_offset(phases_s, period_s: float) -> float:
    """Grid offset, s in [0, period_s), for samples at phases_s (K,) s (their stamps; only the
    stamps modulo period_s count): the centre of the shortest arc of the circle of period_s that
    holds every phase. The farthest sample is then as near its tick as it can be: samples whose
    phases, jitter and scheduling delays included, span less than a period all lie within half a
    period of a tick."""
    phases = np.sort(np.mod(np.asarray(phases_s, dtype=float), period_s))
    # np.diff(phases, append=phases[0] + period_s)'s values, without its wrapper (per tick)
    gaps = np.empty_like(phases)
    np.subtract(phases[1:], phases[:-1], out=gaps[:-1])
    gaps[-1] = (phases[0] + period_s) - phases[-1]
    widest = int(np.argmax(gaps))
    start = phases[(widest + 1) % phases.size]
    return float(np.mod(start + 0.5 * (period_s - gaps[widest]), period_s))


@dataclass(frozen=True)
class AlignerConfig:
    """The ImuAligner's settings and their defaults (the imu_aggregator node's parameters
    period, tolerance, max_age; ImuAligner and the closed loop take these defaults).

    max_age_s is 10 s, not one period's worth: in the multi-process graph on a loaded machine
    the N+1 module streams arrive in bursts seconds apart (the scheduler runs one publisher
    after another), and a sample more than max_age_s behind the newest of any module is dropped
    as stale, losing the set of its tick. 10 s rides out any burst seen; the cost is memory,
    4 * (max_age_s / period_s) + 4 samples per module (about 4000 at 100 Hz). Streams that arrive
    in order (the closed loop, a bag) never come near it, so it does not change their sets."""
    period_s: float = parameter(0.01, name='period', unit='s', low=0.001, high=1.0, read_only=True,
                                description='aggregation tick (the module IMU sample period)')
    tolerance_s: float = parameter(0.005, name='tolerance', unit='s', low=0.0001, high=1.0,
                                   read_only=True,
                                   description='a sample belongs to a tick when within this of it')
    max_age_s: float = parameter(10.0, name='max_age', unit='s', low=0.001, high=60.0,
                                 read_only=True,
                                 description='samples older than this behind the newest are '
                                             'stale')


ALIGNER_DEFAULTS = AlignerConfig()


class ImuAligner:
    """Aligns samples of ``num_modules`` IMUs onto the tick grid k * period_s + offset.

    The offset is :func:`grid_offset` of the last ``phase_window`` stamps of every module: the
    middle of their spread, not their mean, so a host's late readings (a poll the scheduler
    delayed by most of a period) stay within the tolerance too; and the grid follows a phase
    that drifts (a module clock a little off period_s) or moves (a restarted driver). The grid
    is placed at the offset of every module's first WARMUP_SAMPLES stamps; after each tick it
    moves at most MAX_SHIFT_PER_TICK of a period towards the offset of each module's stamps up
    to its first at or after that tick. Those are the stamps every interleaving of the module
    streams has delivered when the tick is decided, so the sets depend on the samples alone, not
    on their order of arrival across modules: the node, the closed loop and ``align_streams``
    make the same sets of the same samples.

    A tick is decided once every module has a sample stamped at or after it (module streams are
    in order, so no nearer sample can still arrive); it is emitted if every module's nearest
    sample lies within tolerance_s, skipped otherwise. A sample is in one set at most (it and
    its module's older samples leave the buffer with the set), so each module's stamps in the
    sets increase strictly. Memory is bounded: each module keeps only samples that a future tick
    can use, and at most ``max_age_s`` behind the newest stamp seen; unread sets beyond
    ``max_pending_sets`` discard the oldest (counted in ``discarded_sets``).
    """

    def __init__(self, num_modules: int, period_s: float = ALIGNER_DEFAULTS.period_s,
                 tolerance_s: float = ALIGNER_DEFAULTS.tolerance_s,
                 max_age_s: float = ALIGNER_DEFAULTS.max_age_s, max_pending_sets: int = 1000,
                 phase_window: int = 100):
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
        if not isinstance(phase_window, (int, np.integer)) or phase_window < 1:
            raise ImuAlignerError(f'phase_window: must be a positive integer, '
                                  f'got {phase_window!r}')
        self.num_modules = int(num_modules)
        self.period_s = float(period_s)
        self.tolerance_s = float(tolerance_s)
        self.max_age_s = float(max_age_s)
        # Samples per module: enough for max_age_s at up to 4x the tick rate.
        capacity = 4 * int(np.ceil(max_age_s / period_s)) + 4
        self._buffers = [deque(maxlen=capacity) for _ in range(self.num_modules)]
        self._last_stamp = [-np.inf] * self.num_modules
        self._newest_stamp = -np.inf
        self.phase_window = int(phase_window)
        # Per module: its last phase_window stamps up to its first after the last decided tick,
        # and those after, s (the bound only matters while a module is silent: then no tick is
        # decided).
        self._phase_stamps = [deque(maxlen=self.phase_window + capacity)
                              for _ in range(self.num_modules)]
        # The next undecided tick is _next_tick * period_s + _grid_shift_s, _grid_shift_s in
        # [0, period_s): an integer count and a small shift keep the tick time exact to the
        # stamps' round-off however long the grid has run (no sum of periods accumulating).
        self._next_tick = None
        self._grid_shift_s = 0.0
        self._pending = deque(maxlen=int(max_pending_sets))
        self.drop_counts = {reason: 0 for reason in DROP_REASONS}
        self._accepted = [0] * self.num_modules
        self._module_drops = [{reason: 0 for reason in MODULE_DROP_REASONS}
                              for _ in range(self.num_modules)]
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
            if reason != 'unknown_module':
                self._module_drops[module_id][reason] += 1
            return reason
        self._accepted[module_id] += 1
        stamp_s = float(stamp_s)
        self._buffers[module_id].append((stamp_s, gyro, accel))
        self._last_stamp[module_id] = stamp_s
        self._phase_stamps[module_id].append(stamp_s)
        self._newest_stamp = max(self._newest_stamp, stamp_s)
        self._prune(self._newest_stamp - self.max_age_s)
        self._decide_ticks()
        return ACCEPTED

    @property
    def buffered_samples(self) -> int:
        """Samples currently held for future ticks, all modules together."""
        return sum(len(buffer) for buffer in self._buffers)

    @property
    def next_tick_s(self):
        """The time of the next undecided tick, s; None before the grid is placed."""
        return None if self._next_tick is None else self._tick_time(self._next_tick)

    def module_counts(self) -> tuple:
        """Each module's ModuleSampleCounts since the aligner was made, module 0 first."""
        return tuple(ModuleSampleCounts(accepted, dict(drops),
                                        stamp if np.isfinite(stamp) else None)
                     for accepted, drops, stamp in zip(self._accepted, self._module_drops,
                                                       self._last_stamp))

    def pop_sets(self) -> list:
        """The sets emitted since the last call, oldest first (list of ImuSetSample)."""
        sets = list(self._pending)
        self._pending.clear()
        return sets

    def _drop_reason(self, module_id, stamp_s, gyro, accel):
        if not isinstance(module_id, (int, np.integer)) or not 0 <= module_id < self.num_modules:
            return 'unknown_module'
        # math.isfinite on the 6 values: np.isfinite(...).all()'s verdict without its two
        # numpy calls per vector (3.3 samples per calibration tick in the graph)
        if not (math.isfinite(stamp_s) and all(map(math.isfinite, gyro.tolist()))
                and all(map(math.isfinite, accel.tolist()))):
            return 'non_finite'
        if stamp_s <= self._last_stamp[module_id]:
            return 'duplicate'
        if stamp_s < self._newest_stamp - self.max_age_s or (
                self._next_tick is not None
                and stamp_s < self.next_tick_s - self.tolerance_s):
            return 'stale'
        return None

    def _offset(self, until_s=None) -> float:
        """The grid offset of the modules' phases, s in [0, period_s): of each module's last
        phase_window stamps up to its first at or after until_s (s), or of its first
        WARMUP_SAMPLES (until_s None)."""
        counted = []
        for history in self._phase_stamps:
            if until_s is None:
                end = WARMUP_SAMPLES
            else:
                # After _forget_phases(until_s) the counted stamps start the history; the ones
                # after them are few (a module ahead of the others), so count from the end.
                end = len(history)
                while end > 1 and history[end - 2] >= until_s:
                    end -= 1
            counted.extend(islice(history, end))
        # Modulo first: stamps since the epoch (1e9 s) lose the phase's digits in arithmetic.
        phases = np.mod(np.array(counted), self.period_s)
        return grid_offset(phases, self.period_s)

    def _forget_phases(self, until_s: float):
        """Drop the stamps that no longer count for ticks from until_s (s) on: those before the
        last phase_window up to the first at or after until_s."""
        for history in self._phase_stamps:
            while len(history) >= self.phase_window and history[self.phase_window - 1] < until_s:
                history.popleft()

    def _tick_time(self, tick: int) -> float:
        return tick * self.period_s + self._grid_shift_s

    def _place_grid(self, offset_s: float):
        """Set the next tick's shift towards offset_s (s, [0, period_s)): at once when the grid is
        first placed, by at most MAX_SHIFT_PER_TICK of a period after."""
        if self._next_tick is None:
            self._grid_shift_s = offset_s
            return
        period = self.period_s
        error = np.mod(offset_s - self._grid_shift_s + 0.5 * period, period) - 0.5 * period
        limit = MAX_SHIFT_PER_TICK * period
        shift = self._grid_shift_s + float(np.clip(error, -limit, limit))
        # Keep the shift in [0, period): the tick count takes the whole periods.
        whole = int(np.floor(shift / period))
        self._next_tick += whole
        self._grid_shift_s = shift - whole * period

    def _prune(self, oldest_useful_s: float):
        for buffer in self._buffers:
            while buffer and buffer[0][0] < oldest_useful_s:
                buffer.popleft()

    def _decide_ticks(self):
        if not all(self._buffers):      # a module without a sample
            return
        if self._next_tick is None and min(map(len, self._phase_stamps)) < WARMUP_SAMPLES:
            return
        # Slack of a millionth of a tick so a stamp at a tick, after float round-off, counts as
        # reaching it.
        slack = 1e-6 * self.period_s
        decided_until = min(self._last_stamp) + slack
        if self._next_tick is not None and self.next_tick_s > decided_until:
            return
        # Before the latest module's oldest kept sample no tick can be complete (after a silent
        # module, or at the start); the grid jumps there in whole periods.
        earliest_s = max(buffer[0][0] for buffer in self._buffers) - self.tolerance_s - slack
        if self._next_tick is None:
            self._place_grid(self._offset())
            self._next_tick = int(np.ceil((earliest_s - self._grid_shift_s) / self.period_s))
        elif self.next_tick_s < earliest_s:
            self._next_tick += int(np.ceil((earliest_s - self.next_tick_s) / self.period_s))
        # The next tick moves only once the one before is decided: the stale check and the
        # pruning below rely on where it is.
        while self.next_tick_s <= decided_until:
            tick_s = self.next_tick_s
            self._emit_if_complete(tick_s)
            self._next_tick += 1
            # Every module has delivered its stamps up to its first at or after the decided
            # tick (less the slack): that is what decided it.
            self._forget_phases(tick_s - slack)
            self._place_grid(self._offset(tick_s - slack))
        self._prune(self.next_tick_s - self.tolerance_s)

    def _emit_if_complete(self, tick_s: float):
        chosen = []
        for buffer in self._buffers:
            nearest = min(range(len(buffer)), key=lambda k: abs(buffer[k][0] - tick_s))
            if abs(buffer[nearest][0] - tick_s) > self.tolerance_s:
                return
            chosen.append(nearest)
        # The chosen samples and their modules' older ones leave the buffers: no sample is in
        # two sets (a module whose neighbouring sample was lost would offer it to the next tick).
        samples = []
        for buffer, index in zip(self._buffers, chosen):
            for _ in range(index):
                buffer.popleft()
            samples.append(buffer.popleft())
        stamps = np.array([sample[0] for sample in samples])
        gyro = np.array([sample[1] for sample in samples])      # (M, 3): np.stack's, faster
        accel = np.array([sample[2] for sample in samples])
        for array in (stamps, gyro, accel):
            array.setflags(write=False)
        if len(self._pending) == self._pending.maxlen:
            self.discarded_sets += 1
        self._pending.append(ImuSetSample(tick_s, stamps, gyro, accel))
        self.emitted += 1


def module_counts_to_pairs(counts: Sequence[ModuleSampleCounts]) -> list:
    """The counts as (key, value) strings, as /diagnostics carries them: module_<i>_accepted,
    module_<i>_dropped_<reason>, module_<i>_newest_stamp (s, or 'none')."""
    pairs = []
    for i, module in enumerate(counts):
        pairs.append((f'module_{i}_accepted', str(module.accepted)))
        pairs += [(f'module_{i}_dropped_{reason}', str(module.dropped[reason]))
                  for reason in MODULE_DROP_REASONS]
        stamp = module.newest_stamp_s
        pairs.append((f'module_{i}_newest_stamp', 'none' if stamp is None else repr(stamp)))
    return pairs


def module_counts_from_pairs(pairs: Mapping[str, str]) -> tuple:
    """The ModuleSampleCounts of modules 0..M-1 read back from :func:`module_counts_to_pairs`'s
    keys ({key: value}; other keys ignored). ImuAlignerError naming the key when one of a
    module's keys is missing or malformed."""
    num_modules = sum(1 for key in pairs if re.fullmatch(r'module_\d+_accepted', key))
    return tuple(ModuleSampleCounts(
        _pair(pairs, f'module_{i}_accepted', _count),
        {reason: _pair(pairs, f'module_{i}_dropped_{reason}', _count)
         for reason in MODULE_DROP_REASONS},
        _pair(pairs, f'module_{i}_newest_stamp', _stamp)) for i in range(num_modules))


def _pair(pairs: Mapping[str, str], key: str, parse):
    if key not in pairs:
        raise ImuAlignerError(f'{key}: missing')
    try:
        return parse(pairs[key])
    except ValueError:
        raise ImuAlignerError(f'{key}: malformed value {pairs[key]!r}') from None


def _count(text: str) -> int:
    number = int(text)
    if number < 0:
        raise ValueError(text)
    return number


def _stamp(text: str) -> Optional[float]:
    return None if text == 'none' else float(text)


def missing_sets_error(counts: Sequence[ModuleSampleCounts],
                       context: str = '') -> Optional[CalibrationInputError]:
    """Why a window with no or too few sets had them, from its modules' sample counts (modules
    0..M-1): a ModuleFaultError for the first module that delivered no usable sample or far
    fewer (FEW_SAMPLES_FRACTION) than the median module with usable samples, its message naming
    every such module and what became of its samples, ``context`` appended; None when no module
    stands out (none sent anything, or all alike: the cause is elsewhere)."""
    if not any(module.received for module in counts):
        return None
    # Of the modules with usable samples: two dead ones out of five must not hide a third.
    usable = [module.accepted for module in counts if module.accepted]
    median = float(np.median(usable)) if usable else 0.0
    newest = [module.newest_stamp_s for module in counts]
    problems = []
    for i, module in enumerate(counts):
        drops = ', '.join(f'{count} {reason.replace("_", "-")}'
                          for reason, count in module.dropped.items() if count)
        of_received = f'{module.accepted} of {module.received} samples usable' + (
            f' ({drops})' if drops else '')
        if not module.received:
            problems.append((i, f'no sample received (a silent IMU or a wrong topic '
                                f'{module_imu_topic(i)}?)'))
        elif not module.accepted:
            problems.append((i, f'{of_received}: no set can be made without it'))
        elif module.accepted < FEW_SAMPLES_FRACTION * median:
            others = [stamp for k, stamp in enumerate(newest) if k != i and stamp is not None]
            lag = max(others) - module.newest_stamp_s if others else 0.0
            stopped = (f' (its newest sample is {lag:.1f} s older than the others\': it '
                       f'stopped?)' if lag > STOPPED_LAG_S else '')
            problems.append((i, f'{of_received}, far fewer than the median module\'s '
                                f'{median:.0f}{stopped}: a set needs a sample of every module'))
    if not problems:
        return None
    first, problem = problems[0]
    rest = ''.join(f'; {module_name(i)}: {text}' for i, text in problems[1:])
    return ModuleFaultError(first, f'{problem}{rest}{context}')
