"""calibration_replay: one calibration window of the live nodes fed from a bag (what
``scripts/replay_calibration.sh`` runs once it has started the imu_aggregator and the calibration
node).

    ./scripts/run ufo_estimation calibration_replay modules BAG
    ./scripts/run ufo_estimation calibration_replay run BAG [--rate R]

``modules`` prints N, the bag's propelling modules (its /ufo/module_<i>/imu topics, checked as
calibrate_bag checks them). ``run`` waits for the calibration services, calls
/ufo/calibration/start, plays the bag's module IMU topics with ``play`` (ufo_common) once the
aggregator subscribes to them, waits until the imu_aggregator has taken every recorded sample (its
per-module counts on /diagnostics) and the calibration node every set the aggregator made (the
sets count on /ufo/calibration/progress), then calls /ufo/calibration/finish and prints its
answer. So the window holds every set of the bag, which is what calibrate_bag solves: the two
give the same A-hat. Nodes on wall time are fine: the aggregator aligns by the samples' header
stamps (the bag's time), not by when they arrive. Exit code 0 when the calibration was written,
1 with one line when it failed, 2 for a bad bag.
"""

import argparse
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Optional, Sequence

import rclpy
from ament_index_python.packages import get_package_prefix
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosbags.rosbag2 import Reader, ReaderError
from std_srvs.srv import Trigger
from ufo_msgs.msg import CalibrationProgress

from ufo_common.node_support import call_trigger
from ufo_common.topics import absolute, module_imu_topic
from ufo_estimation.calibrate_bag import module_topics
from ufo_estimation.core.aggregator import (AGGREGATOR_STATUS_NAME, ImuAlignerError,
                                            module_counts_from_pairs)

START = absolute('calibration/start')
FINISH = absolute('calibration/finish')
PROGRESS = absolute('calibration/progress')
DIAGNOSTICS = '/diagnostics'
PROGRESS_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
SERVICE_TIMEOUT_S = 30.0
SUBSCRIBER_TIMEOUT_S = 30.0
# The aggregator reports its counts once a second: the delivery counts as stalled when nothing
# moved for this long after the bag was played.
STALL_TIMEOUT_S = 10.0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2


class ReplayError(Exception):
    """A failed replay step; the message is the one line the user reads."""


def undelivered(bag_counts: Sequence[int], aggregator_counts, sets_emitted: Optional[int],
                sets_taken: int) -> Optional[str]:
    """What of the bag has not reached the calibration node yet, or None when everything has.

    bag_counts: each module's recorded samples, module 0 first; aggregator_counts: the
    imu_aggregator's ModuleSampleCounts (None before its first status); sets_emitted: its sets
    in that status; sets_taken: the sets the calibration node counted since /start."""
    if aggregator_counts is None or sets_emitted is None:
        return 'no imu_aggregator status on /diagnostics yet'
    if len(aggregator_counts) != len(bag_counts):
        return (f'the imu_aggregator counts {len(aggregator_counts)} modules, the bag has '
                f'{len(bag_counts)}')
    for i, (recorded, counts) in enumerate(zip(bag_counts, aggregator_counts)):
        if counts.received < recorded:
            return (f'the imu_aggregator took {counts.received} of the {recorded} samples of '
                    f'{absolute(module_imu_topic(i))}')
    if sets_taken < sets_emitted:
        return f'the calibration node took {sets_taken} of the {sets_emitted} sets'
    return None


class ReplayNode(Node):
    """Calls the calibration services and follows the aggregator's and the node's counts."""

    def __init__(self):
        super().__init__('calibration_replay')
        self._lock = threading.Lock()
        self.aggregator_counts = None
        self.sets_emitted = None
        self.sets_taken = 0
        self.changed_at = time.monotonic()
        self.create_subscription(CalibrationProgress, PROGRESS, self._on_progress, PROGRESS_QOS)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS, self._on_diagnostics,
                                 DIAGNOSTICS_QOS)
        self._triggers = {name: self.create_client(Trigger, name) for name in (START, FINISH)}

    def call(self, name: str) -> str:
        """Call a Trigger service; ReplayError with its answer when it fails."""
        return call_trigger(self._triggers[name], name, SERVICE_TIMEOUT_S, ReplayError,
                            unavailable_hint=' (is the calibration node running?)')

    def wait_for_aggregator(self, topics: Sequence[str]) -> None:
        deadline = time.monotonic() + SUBSCRIBER_TIMEOUT_S
        for topic in topics:
            while self.count_subscribers(topic) == 0:
                if time.monotonic() > deadline:
                    raise ReplayError(f'nothing subscribed to {topic} after '
                                      f'{SUBSCRIBER_TIMEOUT_S:.0f} s (is the imu_aggregator '
                                      f'running with num_propelling_modules = '
                                      f'{len(topics) - 1}?)')
                time.sleep(0.05)

    def undelivered(self, bag_counts: Sequence[int]) -> Optional[str]:
        with self._lock:
            return undelivered(bag_counts, self.aggregator_counts, self.sets_emitted,
                               self.sets_taken)

    def _on_progress(self, msg: CalibrationProgress) -> None:
        with self._lock:
            if msg.sets != self.sets_taken:
                self.sets_taken = msg.sets
                self.changed_at = time.monotonic()

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name != AGGREGATOR_STATUS_NAME:
                continue
            pairs = {pair.key: pair.value for pair in status.values}
            try:
                counts = module_counts_from_pairs(pairs)
                emitted = int(pairs['sets_emitted'])
            except (ImuAlignerError, KeyError, ValueError):
                continue
            with self._lock:
                if (counts, emitted) != (self.aggregator_counts, self.sets_emitted):
                    self.aggregator_counts, self.sets_emitted = counts, emitted
                    self.changed_at = time.monotonic()


def bag_module_counts(bag: Path, topics: Sequence[str]) -> list:
    """Recorded messages per module topic (the bag's metadata)."""
    try:
        with Reader(bag) as reader:
            return [reader.topics[topic].msgcount for topic in topics]
    except (ReaderError, OSError, KeyError) as err:
        raise ValueError(f'{bag}: unreadable bag: {err}') from None


def play_command(bag: Path, topics: Sequence[str], rate: str) -> list:
    """The ``play`` command line that feeds ``topics`` of ``bag`` to the aggregator."""
    player = Path(get_package_prefix('ufo_common')) / 'lib' / 'ufo_common' / 'play'
    return [str(player), str(bag), '--rate', str(rate), '--wait-for-subscribers',
            f'{SUBSCRIBER_TIMEOUT_S:g}', '--topics', *topics]


def replay(node: ReplayNode, bag: Path, topics: Sequence[str], rate: str) -> str:
    """The window over the module IMU ``topics`` of ``bag``: start, play, wait for every set,
    finish; finish's answer."""
    bag_counts = bag_module_counts(bag, topics)
    node.wait_for_aggregator(topics)
    print(f'calibration_replay: {START}: {node.call(START)}', flush=True)
    player = subprocess.Popen(play_command(bag, topics, rate))
    try:
        code = player.wait()
    finally:
        if player.poll() is None:
            player.terminate()
            player.wait()
    if code != 0:
        raise ReplayError(f'play {bag} failed (exit code {code})')
    while True:
        missing = node.undelivered(bag_counts)
        if missing is None:
            break
        if time.monotonic() - node.changed_at > STALL_TIMEOUT_S:
            print(f'calibration_replay: WARNING: {missing} (nothing moved for '
                  f'{STALL_TIMEOUT_S:.0f} s); finishing with what arrived, the result may differ '
                  f'from calibrate_bag on this bag', file=sys.stderr, flush=True)
            break
        time.sleep(0.05)
    return node.call(FINISH)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='calibration_replay', description='Feed a recorded calibration to the live '
        'imu_aggregator and calibration nodes and run their calibration window over it.')
    commands = parser.add_subparsers(dest='command', required=True)
    modules = commands.add_parser('modules', help="print N, the bag's propelling modules")
    modules.add_argument('bag', type=Path)
    run = commands.add_parser('run', help='start, play the bag, finish')
    run.add_argument('bag', type=Path)
    run.add_argument('--rate', default='1.0', help='playback rate (default 1)')
    run.add_argument('--logs', type=Path, help='where the nodes log: named in a failure')
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = _parser().parse_args(argv)
    try:
        topics = module_topics(args.bag)
    except ValueError as err:
        print(f'calibration_replay: {err}', file=sys.stderr, flush=True)
        return EXIT_BAD_INPUT
    if args.command == 'modules':
        print(len(topics) - 1)
        return 0
    # SIGTERM (the script's cleanup) ends the run as Ctrl-C does, the player with it.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    node = ReplayNode()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        answer = replay(node, args.bag, topics, args.rate)
    except (ReplayError, ValueError) as err:
        logs = f' (node logs: {args.logs})' if args.logs else ''
        print(f'calibration_replay: {err}{logs}', file=sys.stderr, flush=True)
        return EXIT_FAILED
    except KeyboardInterrupt:
        return EXIT_FAILED
    finally:
        executor.shutdown()
        spinner.join(timeout=5.0)
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'calibration_replay: {FINISH}: {answer}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
