"""play: the bag player node in-process over real DDS, and its command line as a process (bags
written by rosbags in tmp_path)."""

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from ufo_common.bag_player import BagPlayer, read_contents
from ufo_common.core.playback import NS_PER_S, Playback

REPO = Path(__file__).resolve().parents[4]
START_NS = 1000 * NS_PER_S
STRING = 'std_msgs/msg/String'
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def _qos(durability):
    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, durability, zero, zero,
               QosLiveliness.AUTOMATIC, zero, False)


def write_bag(path: Path, storage=StoragePlugin.MCAP) -> Path:
    """/a: 'a0'..'a9' every 0.1 s; /b: 'b0'..'b4' every 0.2 s; /ufo/config_matrix (a String
    here) 'latched' once, recorded as offered transient local. From START_NS."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    string = typestore.types[STRING]
    with Writer(path, version=9, storage_plugin=storage) as writer:
        a = writer.add_connection('/a', STRING, typestore=typestore)
        b = writer.add_connection('/b', STRING, typestore=typestore)
        latched = writer.add_connection('/ufo/config_matrix', STRING, typestore=typestore,
                                        offered_qos_profiles=[_qos(QosDurability.TRANSIENT_LOCAL)])
        records = [(START_NS + k * NS_PER_S // 10, a, f'a{k}') for k in range(10)]
        records += [(START_NS + k * NS_PER_S // 5, b, f'b{k}') for k in range(5)]
        records.append((START_NS + NS_PER_S // 20, latched, 'latched'))
        for stamp, connection, text in sorted(records, key=lambda r: r[0]):
            writer.write(connection, stamp, typestore.serialize_cdr(string(data=text), STRING))
    return path


class Listener(Node):
    def __init__(self, topics, clock=False):
        super().__init__('play_test_listener')
        self.received = {topic: [] for topic in topics}
        for topic in topics:
            self.create_subscription(String, topic, self._append(topic), RELIABLE)
        self.clock = []
        if clock:
            self.create_subscription(Clock, '/clock', self.clock.append, 100)

    def _append(self, topic):
        return lambda msg: self.received[topic].append(msg.data)


@pytest.fixture()
def ros():
    rclpy.init()
    yield
    rclpy.shutdown()


def play_in_process(bag, topics, listen, rate=20.0, clock_hz=None):
    """Play ``topics`` of ``bag`` to a listener of ``listen``: the listener, once everything
    played has arrived (the bag's last /clock too, with clock_hz) or 30 s passed."""
    contents = read_contents(bag)
    player = BagPlayer(contents, topics, clock_hz is not None)
    listener = Listener(listen, clock=clock_hz is not None)
    executor = SingleThreadedExecutor()
    executor.add_node(listener)
    assert player.wait_for_subscribers(10.0) == []
    playback = Playback.of_bag(contents.first_ns, contents.last_ns, rate)
    expected = sum(contents.counts[topic] for topic in topics)

    def complete():
        clock_done = clock_hz is None or (listener.clock and _clock_ns(
            listener.clock[-1]) == contents.last_ns)
        return sum(map(len, listener.received.values())) >= expected and clock_done

    thread = threading.Thread(target=lambda: player.play(playback, clock_hz))
    thread.start()
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and (thread.is_alive() or not complete()):
        executor.spin_once(timeout_sec=0.05)
    thread.join()
    for node in (player, listener):
        node.destroy_node()
    executor.shutdown()
    return listener


def _clock_ns(msg) -> int:
    return msg.clock.sec * NS_PER_S + msg.clock.nanosec


def test_every_message_arrives_in_order_and_the_filter_plays_only_its_topics(ros, tmp_path):
    bag = write_bag(tmp_path / 'bag')
    listener = play_in_process(bag, ['/a'], ['/a', '/b'])
    assert listener.received['/a'] == [f'a{k}' for k in range(10)]
    assert listener.received['/b'] == []


def test_a_sqlite3_bag_plays_the_same(ros, tmp_path):
    bag = write_bag(tmp_path / 'bag', StoragePlugin.SQLITE3)
    listener = play_in_process(bag, ['/a', '/b'], ['/a', '/b'])
    assert listener.received == {'/a': [f'a{k}' for k in range(10)],
                                 '/b': [f'b{k}' for k in range(5)]}


def test_clock_carries_the_bag_time_from_its_start_to_its_end(ros, tmp_path):
    bag = write_bag(tmp_path / 'bag')
    listener = play_in_process(bag, ['/a'], ['/a'], rate=5.0, clock_hz=50.0)
    stamps = [_clock_ns(msg) for msg in listener.clock]
    assert stamps[0] == START_NS and stamps[-1] == START_NS + 9 * NS_PER_S // 10
    assert stamps == sorted(stamps) and len(stamps) > 3


def test_a_latched_topic_reaches_a_subscriber_that_comes_after_it_was_played(ros, tmp_path):
    bag = write_bag(tmp_path / 'bag')
    contents = read_contents(bag)
    player = BagPlayer(contents, ['/ufo/config_matrix'], clock=False)
    player.play(Playback.of_bag(contents.first_ns, contents.last_ns, 50.0), None)
    late = Node('late_listener')
    received = []
    late.create_subscription(String, '/ufo/config_matrix', received.append, LATCHED)
    deadline = time.monotonic() + 10.0
    while not received and time.monotonic() < deadline:
        rclpy.spin_once(late, timeout_sec=0.05)
    assert [msg.data for msg in received] == ['latched']
    for node in (player, late):
        node.destroy_node()


def run_play(*args, timeout=60):
    return subprocess.run([str(REPO / 'scripts' / 'run'), 'ufo_common', 'play', *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def test_loop_plays_the_bag_again_until_interrupted(tmp_path):
    """The console script: --loop replays until SIGINT, then exits 0 without a traceback."""
    bag = write_bag(tmp_path / 'bag')
    rclpy.init()
    listener = Listener(['/b'])
    process = subprocess.Popen([str(REPO / 'scripts' / 'run'), 'ufo_common', 'play', str(bag),
                                '--topics', '/b', '--loop', '--rate', '4',
                                '--wait-for-subscribers', '20'],
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60.0
        while len(listener.received['/b']) < 12 and time.monotonic() < deadline:
            rclpy.spin_once(listener, timeout_sec=0.05)
        os.killpg(process.pid, signal.SIGINT)
        _, stderr = process.communicate(timeout=20)
    finally:
        listener.destroy_node()
        rclpy.shutdown()
    assert listener.received['/b'][:12] == [f'b{k % 5}' for k in range(12)]
    assert process.returncode == 0 and 'Traceback' not in stderr, stderr


def test_bad_input_is_one_line_and_exit_code_2(tmp_path):
    bag = write_bag(tmp_path / 'bag')
    (tmp_path / 'empty').mkdir()
    (tmp_path / 'file').write_text('x')
    cases = [
        ((tmp_path / 'missing',), 'no such bag directory'),
        ((tmp_path / 'empty',), 'empty directory, not a rosbag2 recording'),
        ((tmp_path / 'file',), 'not a directory'),
        ((bag, '--topics', '/c'), '--topics: /c is not in the bag (its topics: /a, /b, '
                                  '/ufo/config_matrix)'),
        ((bag, '--rate', '0'), "--rate: must be in (0, 1000], got '0'"),
        ((bag, '--rate', 'fast'), "--rate: must be a number, got 'fast'"),
        ((bag, '--clock', '-1'), "--clock: must be in (0, 10000] Hz, got '-1'"),
        ((bag, '--start-offset', '5'), '--start-offset: must be in [0, 0.900] s'),
    ]
    for args, expected in cases:
        result = run_play(*args)
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1, (args, result.stderr)
        assert lines[0].startswith('play: ') and expected in lines[0], (args, lines)
