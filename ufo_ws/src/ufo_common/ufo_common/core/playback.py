"""What a bag player publishes when: the timing of a rosbag2 replay (ROS-free).

A recording's messages carry their bag times (ns, the recorder's clock: sim time in the demo).
Played at ``rate`` (bag seconds per wall second), the message of bag time t in pass p (0 = the
first, p > 0 only with loop) is due ``((t - start) + p * pass length) / rate`` wall seconds
after playback began, start being the bag's first message time, or that plus a start offset. With
a clock rate, /clock ticks are due every 1 / clock_hz wall seconds and carry the bag time of that
instant (what ``ros2 bag play --clock HZ`` does), and one last tick carries the bag's end time.

Also here: which topics play (the --topics filter) and the publishing QoS of each, from what the
bag's metadata says the recorded publishers offered.
"""

import math
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator, Optional, Sequence, Tuple

NS_PER_S = 1_000_000_000
DEFAULT_CLOCK_HZ = 40.0       # ros2 bag play --clock's default
MAX_RATE = 1000.0
MAX_CLOCK_HZ = 10000.0
# A bag whose messages share one time would loop with no pause at all: a pass lasts at least
# this much bag time.
MIN_PASS_NS = 100_000_000
# Volatile topics get a deep writer history: a reliable subscriber that falls behind the bag
# (a busy CPU) is then not overwritten, it only lags. Latched topics keep what their recorded
# publishers kept (a late subscriber gets that many), else LATCHED_DEPTH.
STREAM_DEPTH = 1000
LATCHED_DEPTH = 100
# The contract's latched topics (reliable, transient local: a late subscriber gets the last
# messages), by their name relative to the graph's namespace: played so when the bag has no
# offered QoS for them.
LATCHED_TOPICS = ('config_matrix', 'flight_events')

MESSAGE = 'message'
CLOCK = 'clock'


class PlaybackError(ValueError):
    """A bad playback request (rate, start offset, clock rate, topic); the message names it."""


@dataclass(frozen=True)
class Event:
    """One thing to publish: ``kind`` MESSAGE or CLOCK, due ``due_s`` wall seconds after
    playback began, at bag time ``bag_time_ns`` (ns); ``item``: the message's payload (None for
    CLOCK); ``pass_index``: 0 for the first pass through the bag."""
    due_s: float
    kind: str
    bag_time_ns: int
    item: object
    pass_index: int


def check_rate(rate: float, option: str = '--rate') -> float:
    """``rate`` as a float in (0, MAX_RATE]; PlaybackError naming ``option`` otherwise."""
    try:
        value = float(rate)
    except (TypeError, ValueError):
        raise PlaybackError(f'{option}: must be a number, got {rate!r}') from None
    if not (math.isfinite(value) and 0.0 < value <= MAX_RATE):
        raise PlaybackError(f'{option}: must be in (0, {MAX_RATE:g}], got {rate!r}')
    return value


def check_clock_hz(clock_hz: float) -> float:
    """``clock_hz`` in (0, MAX_CLOCK_HZ]; PlaybackError naming --clock otherwise."""
    try:
        value = float(clock_hz)
    except (TypeError, ValueError):
        raise PlaybackError(f'--clock: must be a frequency in Hz, got {clock_hz!r}') from None
    if not (math.isfinite(value) and 0.0 < value <= MAX_CLOCK_HZ):
        raise PlaybackError(f'--clock: must be in (0, {MAX_CLOCK_HZ:g}] Hz, got {clock_hz!r}')
    return value


@dataclass(frozen=True)
class Playback:
    """The timing of one replay: the bag's messages from ``start_ns`` to ``end_ns`` (ns, bag
    time, the first and last played), at ``rate`` bag seconds per wall second, repeated when
    ``loop``. Build it with :meth:`of_bag`."""
    start_ns: int
    end_ns: int
    rate: float
    loop: bool

    @classmethod
    def of_bag(cls, first_ns: int, last_ns: int, rate: float = 1.0, loop: bool = False,
               start_offset_s: float = 0.0) -> 'Playback':
        """The playback of a bag whose messages span [first_ns, last_ns] (ns), from
        ``start_offset_s`` s after its first message. PlaybackError for a bad rate or an offset
        outside the bag."""
        rate = check_rate(rate)
        duration_s = (last_ns - first_ns) / NS_PER_S
        if not (math.isfinite(start_offset_s) and 0.0 <= start_offset_s <= duration_s):
            raise PlaybackError(f'--start-offset: must be in [0, {duration_s:.3f}] s (the '
                                f'bag\'s length), got {start_offset_s!r}')
        return cls(first_ns + int(round(start_offset_s * NS_PER_S)), int(last_ns), rate,
                   bool(loop))

    @property
    def pass_ns(self) -> int:
        """Bag time of one pass, ns (at least MIN_PASS_NS)."""
        return max(self.end_ns - self.start_ns, MIN_PASS_NS)

    @property
    def duration_s(self) -> float:
        """Bag time of one pass, s (the messages' span, without MIN_PASS_NS)."""
        return (self.end_ns - self.start_ns) / NS_PER_S

    def due_s(self, bag_time_ns: int, pass_index: int = 0) -> float:
        """Wall seconds after playback began at which the message of ``bag_time_ns`` (ns) in
        pass ``pass_index`` is due."""
        return ((bag_time_ns - self.start_ns) + pass_index * self.pass_ns) / self.rate / NS_PER_S

    def bag_time_at(self, elapsed_s: float) -> Tuple[int, int]:
        """(pass index, bag time ns) that ``elapsed_s`` wall seconds of playback have reached;
        without loop the bag time stops at end_ns."""
        played_ns = int(round(elapsed_s * self.rate * NS_PER_S))
        if not self.loop:
            return 0, min(self.start_ns + played_ns, self.end_ns)
        pass_index, within = divmod(played_ns, self.pass_ns)
        return pass_index, self.start_ns + min(within, self.end_ns - self.start_ns)

    def eta_s(self, elapsed_s: float) -> Optional[float]:
        """Wall seconds left to the end of the pass under way (None with loop: no end)."""
        if self.loop:
            return None
        return max(self.due_s(self.end_ns) - elapsed_s, 0.0)


def events(read_pass: Callable[[], Iterable[Tuple[int, object]]], playback: Playback,
           clock_hz: Optional[float] = None) -> Iterator[Event]:
    """The events of a replay, in due order.

    read_pass: returns an iterable of (bag time ns, payload) in bag-time order, the bag's
    messages from playback.start_ns on; it is called once per pass (so a loop reads the bag
    again instead of holding it in memory). clock_hz: /clock ticks per wall second (None: no
    /clock). Endless with playback.loop; the caller stops reading.
    """
    clock_period_s = None if clock_hz is None else 1.0 / check_clock_hz(clock_hz)
    tick = 0
    pass_index = 0
    last_due_s = 0.0
    while True:
        for bag_time_ns, item in read_pass():
            due_s = playback.due_s(bag_time_ns, pass_index)
            while clock_period_s is not None and tick * clock_period_s <= due_s:
                yield _clock_event(playback, tick * clock_period_s)
                tick += 1
            yield Event(due_s, MESSAGE, bag_time_ns, item, pass_index)
            last_due_s = due_s
        if not playback.loop:
            break
        pass_index += 1
    if clock_period_s is not None:
        yield Event(last_due_s, CLOCK, playback.end_ns, None, pass_index)


def _clock_event(playback: Playback, due_s: float) -> Event:
    pass_index, bag_time_ns = playback.bag_time_at(due_s)
    return Event(due_s, CLOCK, bag_time_ns, None, pass_index)


def select_topics(bag_topics: Sequence[str], requested: Optional[Sequence[str]]) -> list:
    """The topics to play: all of ``bag_topics`` (requested None or empty), else ``requested``
    in the bag's order. PlaybackError naming the first requested topic the bag lacks, with the
    bag's topics."""
    if not requested:
        return list(bag_topics)
    missing = [topic for topic in requested if topic not in bag_topics]
    if missing:
        listed = ', '.join(bag_topics) or 'none'
        raise PlaybackError(f'--topics: {missing[0]} is not in the bag (its topics: {listed})')
    return [topic for topic in bag_topics if topic in requested]


@dataclass(frozen=True)
class OfferedQos:
    """What one recorded publisher offered: reliability 'reliable' or 'best_effort', durability
    'volatile' or 'transient_local', history depth (0: keep all or unknown)."""
    reliability: str
    durability: str
    depth: int


@dataclass(frozen=True)
class PlaybackQos:
    """How the player publishes a topic: reliability and durability names as in OfferedQos,
    keep-last ``depth``."""
    reliability: str
    durability: str
    depth: int


def is_latched(topic: str) -> bool:
    """Whether ``topic`` (absolute, any namespace) is one of the contract's LATCHED_TOPICS."""
    return topic.rsplit('/', 1)[-1] in LATCHED_TOPICS


def playback_qos(topic: str, offered: Sequence[OfferedQos]) -> PlaybackQos:
    """The QoS to publish ``topic`` with. The recorded offers, when every one agrees on
    reliability and durability (as ``ros2 bag play`` adapts to them); without offers, or when
    they disagree: reliable, and transient local for a latched topic (is_latched), else
    volatile. Depth: STREAM_DEPTH for a volatile topic; for a transient-local one the largest
    recorded depth, else LATCHED_DEPTH."""
    reliabilities = {qos.reliability for qos in offered}
    durabilities = {qos.durability for qos in offered}
    if len(reliabilities) == 1 and len(durabilities) == 1:
        reliability, durability = reliabilities.pop(), durabilities.pop()
    else:
        reliability = 'reliable'
        durability = 'transient_local' if is_latched(topic) else 'volatile'
    if durability == 'volatile':
        return PlaybackQos(reliability, durability, STREAM_DEPTH)
    depth = max((qos.depth for qos in offered), default=0)
    return PlaybackQos(reliability, durability, depth if depth > 0 else LATCHED_DEPTH)


def progress_text(playback: Playback, elapsed_s: float, published: int) -> str:
    """One progress line: bag time played / total (s), the pass, the rate, the ETA (wall s)."""
    pass_index, bag_time_ns = playback.bag_time_at(elapsed_s)
    played_s = (bag_time_ns - playback.start_ns) / NS_PER_S
    eta = playback.eta_s(elapsed_s)
    tail = f'ETA {eta:.1f} s' if eta is not None else f'pass {pass_index + 1} (loop)'
    return (f'bag time {played_s:7.1f} / {playback.duration_s:.1f} s  x{playback.rate:g}  '
            f'{published} messages  {tail}')


def offered_qos_from_names(profiles: Iterable[Tuple[str, str, int]]) -> list:
    """OfferedQos of (reliability, durability, depth) triples; entries whose reliability or
    durability is not one of the names above (system default, unknown, best available) are
    left out: they say nothing to adapt to."""
    return [OfferedQos(reliability, durability, int(depth))
            for reliability, durability, depth in profiles
            if reliability in ('reliable', 'best_effort')
            and durability in ('volatile', 'transient_local')]

