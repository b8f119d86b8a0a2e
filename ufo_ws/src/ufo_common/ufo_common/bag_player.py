"""play: publishes a rosbag2 recording on its topics (``ros2 bag play`` for this environment).

    ./scripts/run ufo_common play BAG [--rate R] [--clock [HZ]] [--topics T [T ...]] [--loop]
        [--start-offset S] [--wait-for-subscribers S] [--ros-args ...]

BAG is a rosbag2 directory (MCAP or sqlite3 storage), as ``ros2 bag record``, the demo and the
recorder node write it; ``ros2 bag play`` on a full ROS install plays the same bags with the same
options (rosbag2's CLI is not installable from the wheels). Each message is published as the CDR
bytes recorded (nothing is decoded or re-encoded), at its recorded time scaled by --rate (bag
seconds per wall second; the timing is ufo_common.core.playback). --clock publishes /clock
(rosgraph_msgs/msg/Clock) from the bag's time at HZ (default 40) for nodes with use_sim_time;
--topics plays only those; --loop repeats until Ctrl-C; --start-offset skips the bag's first S
seconds. Our addition: --wait-for-subscribers S holds the first message until every played topic
has a subscriber (at most S seconds), so a graph that starts with the player misses nothing.

QoS per topic: what the recorded publishers offered (the bag's metadata) when they agree, else
reliable, transient local for the contract's latched topics (``*/config_matrix``,
``*/flight_events``) and volatile for the rest (playback_qos). Before exiting, the player waits
(up to 10 s) until reliable subscribers have acknowledged everything. A bad bag, topic or option is
one line on stderr and exit code 2; progress (bag time / total, ETA) goes to stderr.
"""

import argparse
import importlib
import struct
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rosbags.rosbag2 import Reader, ReaderError

from ufo_common.bag import BagReadError, check_bag_dir
from ufo_common.core.playback import (CLOCK, DEFAULT_CLOCK_HZ, NS_PER_S, Playback,
                                      PlaybackError, check_clock_hz, events,
                                      offered_qos_from_names, playback_qos, progress_text,
                                      select_topics)
from ufo_common.node_support import run_node, sensor_qos

CLOCK_TOPIC = '/clock'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
EXIT_BAD_INPUT = 2
ACK_TIMEOUT_S = 10.0
# Sleep in slices this long at most, so Ctrl-C and a shut-down context stop a long wait.
MAX_SLEEP_S = 0.1
PROGRESS_PERIOD_S = {True: 0.5, False: 5.0}     # terminal (rewritten line), log file
# What a damaged storage file makes rosbags raise while reading records.
STORAGE_ERRORS = (ReaderError, OSError, ValueError, KeyError, struct.error, OverflowError)


@dataclass(frozen=True)
class BagContents:
    """What the player needs of a bag: topics {name: type} and message counts in the
    metadata's order, the recorded offers per topic (list of OfferedQos), the first and last
    message times, ns."""
    path: Path
    types: Dict[str, str]
    counts: Dict[str, int]
    offered: Dict[str, list]
    first_ns: int
    last_ns: int


def read_contents(path: Path) -> BagContents:
    """The metadata of the rosbag2 directory ``path``; BagReadError (one line) for a missing,
    non-bag, empty or unreadable directory."""
    path = Path(path)
    check_bag_dir(path)
    try:
        with Reader(path) as reader:
            types = {c.topic: c.msgtype for c in reader.connections}
            counts = {topic: reader.topics[topic].msgcount for topic in types}
            offered = {topic: [] for topic in types}
            for connection in reader.connections:
                offered[connection.topic] += offered_qos_from_names(
                    (qos.reliability.name.lower(), qos.durability.name.lower(), qos.depth)
                    for qos in getattr(connection.ext, 'offered_qos_profiles', []))
            # rosbags' end_time is 1 ns after the last message.
            first_ns, last_ns = reader.start_time, reader.end_time - 1
            total = reader.message_count
    except STORAGE_ERRORS as err:
        raise BagReadError(f'{path}: unreadable, truncated or corrupted bag: {err}') from None
    if total == 0:
        raise BagReadError(f'{path}: the bag has no messages')
    return BagContents(path, types, counts, offered, first_ns, last_ns)


def message_class(type_name: str, topic: str):
    """The installed Python class of ``type_name`` ('pkg/msg/Name'); PlaybackError naming the
    topic when it is not installed."""
    package, _, name = type_name.partition('/msg/')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError, ValueError):
        raise PlaybackError(f'{topic}: message type {type_name} is not installed (build the '
                            f'package that defines it, or leave the topic out with '
                            f'--topics)') from None


class BagPlayer(Node):
    """Publishes ``topics`` of a bag (their recorded CDR bytes) and /clock when ``clock``."""

    def __init__(self, contents: BagContents, topics: Sequence[str], clock: bool, **kwargs):
        super().__init__('play', **kwargs)
        self._contents = contents
        self._topic_publishers = {}
        for topic in topics:
            qos = playback_qos(topic, contents.offered[topic])
            self._topic_publishers[topic] = self.create_publisher(
                message_class(contents.types[topic], topic), topic,
                sensor_qos(qos.reliability, qos.depth, qos.durability))
        self._clock_pub = None
        if clock:
            clock_class = message_class(CLOCK_TYPE, CLOCK_TOPIC)
            self._clock_pub = self.create_publisher(clock_class, CLOCK_TOPIC, 1)
            self._clock_msg = clock_class()

    def wait_for_subscribers(self, timeout_s: float) -> List[str]:
        """Wait until every played topic has a subscriber, at most ``timeout_s`` s; the topics
        still without one."""
        deadline = time.monotonic() + timeout_s
        while True:
            lonely = [topic for topic, pub in self._topic_publishers.items()
                      if pub.get_subscription_count() == 0]
            if not lonely or time.monotonic() >= deadline or not rclpy.ok():
                return lonely
            time.sleep(0.05)

    def play(self, playback: Playback, clock_hz: Optional[float], progress=None) -> int:
        """Play the bag (every pass with playback.loop, until the context shuts down); the
        number of messages published. ``progress(text)`` gets a progress line now and then."""
        published = 0
        period_s = PROGRESS_PERIOD_S[sys.stderr.isatty()]
        began = time.monotonic()
        next_progress = 0.0
        for event in events(self._read_pass(playback.start_ns), playback, clock_hz):
            while True:
                now = time.monotonic() - began
                if progress is not None and now >= next_progress:
                    progress(progress_text(playback, now, published))
                    next_progress = now + period_s
                wait = event.due_s - now
                if wait <= 0.0:
                    break
                time.sleep(min(wait, MAX_SLEEP_S, max(next_progress - now, 0.0) + 1e-3))
                if not rclpy.ok():
                    return published
            if event.kind == CLOCK:
                self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(
                    event.bag_time_ns, NS_PER_S)
                self._clock_pub.publish(self._clock_msg)
            else:
                topic, raw = event.item
                self._topic_publishers[topic].publish(raw)
                published += 1
        if progress is not None:
            progress(progress_text(playback, time.monotonic() - began, published))
        return published

    def wait_for_acks(self, timeout_s: float) -> None:
        """Until reliable subscribers acknowledged what was published (at most ``timeout_s``
        s per topic): exiting earlier would lose the tail of the bag to them."""
        for pub in self._topic_publishers.values():
            pub.wait_for_all_acked(Duration(seconds=timeout_s))

    def _read_pass(self, start_ns: int):
        path, topics = self._contents.path, set(self._topic_publishers)

        def read_pass():
            try:
                with Reader(path) as reader:
                    connections = [c for c in reader.connections if c.topic in topics]
                    for connection, timestamp, raw in reader.messages(connections=connections,
                                                                      start=start_ns):
                        # rclpy publishes bytes as a serialized message (Publisher.publish);
                        # a storage plugin may hand out a memoryview.
                        yield timestamp, (connection.topic, bytes(raw))
            except STORAGE_ERRORS as err:
                raise BagReadError(f'{path}: unreadable, truncated or corrupted bag while '
                                   f'playing: {err}') from None
        return read_pass


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='play', description='Publish a rosbag2 recording (MCAP or sqlite3) on its topics '
        'with its recorded timing (ros2 bag play for this environment).')
    parser.add_argument('bag', type=Path, help='rosbag2 directory')
    parser.add_argument('--rate', default=1.0, help='bag seconds per wall second (default 1)')
    parser.add_argument('--clock', nargs='?', const=DEFAULT_CLOCK_HZ, default=None,
                        metavar='HZ', help=f'publish /clock from the bag time at HZ (default '
                        f'{DEFAULT_CLOCK_HZ:g})')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics')
    parser.add_argument('--loop', action='store_true', help='repeat until Ctrl-C')
    parser.add_argument('--start-offset', default=0.0, metavar='S',
                        help="start S seconds after the bag's first message")
    parser.add_argument('--wait-for-subscribers', default=0.0, metavar='S',
                        help='before the first message, wait up to S seconds until every '
                        'played topic has a subscriber')
    return parser


def _seconds(text, option: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise PlaybackError(f'{option}: must be a number of seconds, got {text!r}') from None
    if not value >= 0.0 or value == float('inf'):
        raise PlaybackError(f'{option}: must be a finite number of seconds >= 0, got {text!r}')
    return value


def _progress(text: str) -> None:
    end = '\r' if sys.stderr.isatty() else '\n'
    print(f'play: {text}', end=end, file=sys.stderr, flush=True)


def _end_progress() -> None:
    """End a progress line rewritten in place on a terminal."""
    if sys.stderr.isatty():
        print(file=sys.stderr, flush=True)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Console entry point: 0 when the bag was played (or Ctrl-C), 2 with one line on stderr
    for a bad bag, topic or option. Arguments after --ros-args go to rclpy (remaps, ...)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    args = _parser().parse_args(argv[:len(argv) - len(ros_args)])
    try:
        contents = read_contents(args.bag)
        topics = select_topics(list(contents.types), args.topics)
        playback = Playback.of_bag(contents.first_ns, contents.last_ns, args.rate, args.loop,
                                   _seconds(args.start_offset, '--start-offset'))
        clock_hz = None if args.clock is None else check_clock_hz(args.clock)
        wait_s = _seconds(args.wait_for_subscribers, '--wait-for-subscribers')
        for topic in topics:
            message_class(contents.types[topic], topic)
    except ValueError as err:
        print(f'play: {err}', file=sys.stderr, flush=True)
        return EXIT_BAD_INPUT
    total = sum(contents.counts[topic] for topic in topics)
    print(f'play: {args.bag}: {total} messages on {len(topics)} '
          f'topic{"s" if len(topics) > 1 else ""} over '
          f'{playback.duration_s:.1f} s at x{playback.rate:g}'
          f'{", looping" if playback.loop else ""}', file=sys.stderr, flush=True)

    def spin(node: BagPlayer, _executor) -> None:
        if wait_s > 0.0:
            lonely = node.wait_for_subscribers(wait_s)
            if lonely:
                print(f'play: {lonely[0]}: no subscriber after {wait_s:g} s '
                      f'(--wait-for-subscribers); playing anyway', file=sys.stderr, flush=True)
        try:
            published = node.play(playback, clock_hz, _progress)
        except BagReadError as err:
            _end_progress()
            print(f'play: {err}', file=sys.stderr, flush=True)
            raise SystemExit(EXIT_BAD_INPUT) from None
        if rclpy.ok():
            node.wait_for_acks(ACK_TIMEOUT_S)
        _end_progress()
        print(f'play: done, {published} messages published', file=sys.stderr, flush=True)

    run_node('play', lambda: BagPlayer(contents, topics, clock_hz is not None),
             [sys.argv[0], *ros_args], spin=spin)
    return 0


if __name__ == '__main__':
    sys.exit(main())
