#!/usr/bin/env python3
"""What one message costs the process that handles it, in CPU time (time.process_time), for the
sim graph's message types: the per-message figures behind the one-process graph's CPU per tick
(docs/architecture.md, "One process").

1. publish, with one subscriber in this process (Fast DDS delivers in-process without the
   transport) and with one in another process (the transport's send: what every publication
   costs the sim_graph process once a reader of it lives elsewhere, e.g. a recorder);
2. a take and its (empty) callback on the EventsExecutor: the message built as a Python object
   (what a node gets), raw CDR bytes (what the recorder takes), and raw bytes decoded by rosbags'
   generated deserialiser;
3. the recorder's work per message on top of its raw take: the clock read that stamps it and the
   MCAP write (ufo_common.bag.BagRecorder).

Each operation runs thousands of times in a row here, hot in the caches: in the graph, where
each comes once per tick between the engine's and the nodes' code, the same operations cost 2-4
times more (docs/architecture.md gives both). Compare them with each other, not with a tick.

Run: . scripts/env.sh && ROS_DOMAIN_ID=<id> python scripts/bench_messages.py [--count K]
"""

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu
from ufo_common.bag import BagRecorder, ufo_typestore
from ufo_msgs.msg import RotorThrusts

TYPES = {'sensor_msgs/msg/Imu': Imu, 'geometry_msgs/msg/PoseStamped': PoseStamped,
         'nav_msgs/msg/Odometry': Odometry, 'ufo_msgs/msg/RotorThrusts': RotorThrusts}
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
# The reader in another process: subscribes to every type's topic and spins until killed.
REMOTE_READER = """
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu
from ufo_msgs.msg import RotorThrusts
rclpy.init()
node = Node('bench_messages_remote_reader')
for cls in (Imu, PoseStamped, Odometry, RotorThrusts):
    node.create_subscription(cls, '/bench_messages/remote/' + cls.__name__, lambda msg: None,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
executor = EventsExecutor()
executor.add_node(node)
while rclpy.ok():
    executor.spin_once(timeout_sec=0.1)
"""


def cpu_us(action, count: int) -> float:
    """Mean CPU time of ``action()``, us, over ``count`` calls."""
    start = time.process_time()
    for _ in range(count):
        action()
    return (time.process_time() - start) / count * 1e6


def wait_for_match(executor, publisher, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while publisher.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            raise RuntimeError(f'{publisher.topic_name}: no subscriber matched')
        executor.spin_once(timeout_sec=0.05)
    for _ in range(20):                 # let the match settle on both sides
        executor.spin_once(timeout_sec=0.01)


def bench_type(node, executor, type_name: str, cls, count: int, typestore) -> dict:
    msg = cls()
    name = cls.__name__
    local = node.create_publisher(cls, f'/bench_messages/local/{name}', QOS)
    node.create_subscription(cls, local.topic_name, lambda m: None, QOS)
    remote = node.create_publisher(cls, f'/bench_messages/remote/{name}', QOS)
    wait_for_match(executor, local)
    wait_for_match(executor, remote)

    def publish_time(publisher) -> float:
        """Mean CPU time of publisher.publish, us; the executor drained between calls (untimed)."""
        total = 0.0
        for _ in range(count):
            start = time.process_time()
            publisher.publish(msg)
            total += time.process_time() - start
            executor.spin_once(timeout_sec=0.0)
        return total / count * 1e6
    row = {'publish, in process': publish_time(local)}
    row['publish, other process'] = publish_time(remote)
    for label, raw, callback in (
            ('take as object', False, lambda m: None),
            ('take raw', True, lambda m: None),
            ('take raw + rosbags', True, lambda m: typestore.deserialize_cdr(m, type_name))):
        publisher = node.create_publisher(cls, f'/bench_messages/take/{name}_{len(row)}',
                                          QOS)
        reader = Node(f'bench_messages_reader_{len(row)}')
        reader.create_subscription(cls, publisher.topic_name, callback, QOS, raw=raw)
        executor.add_node(reader)
        wait_for_match(executor, publisher)
        total = 0.0
        for _ in range(count):
            publisher.publish(msg)
            start = time.process_time()
            executor.spin_once(timeout_sec=0.0)
            total += time.process_time() - start
        row[label] = total / count * 1e6
        executor.remove_node(reader)
        reader.destroy_node()
    return row


def bench_recorder(count: int) -> dict:
    node = Node('bench_messages_clock', parameter_overrides=[
        Parameter('use_sim_time', value=True)])
    clock = node.get_clock()
    raw = serialize_message(Odometry())
    with tempfile.TemporaryDirectory() as tmp:
        bag = BagRecorder(Path(tmp) / 'bag', {'/odom': 'nav_msgs/msg/Odometry'})
        row = {'clock now': cpu_us(lambda: clock.now().nanoseconds, count),
               'MCAP write (Odometry)': cpu_us(lambda: bag.write('/odom', 1, raw), count)}
        bag.close()
    node.destroy_node()
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--count', type=int, default=3000, help='calls per figure')
    args = parser.parse_args()
    reader = subprocess.Popen([sys.executable, '-c', REMOTE_READER])
    rclpy.init()
    node = Node('bench_messages')
    executor = EventsExecutor()
    executor.add_node(node)
    typestore = ufo_typestore()
    try:
        rows = {type_name.split('/')[-1]: bench_type(node, executor, type_name, cls, args.count,
                                                     typestore)
                for type_name, cls in TYPES.items()}
        recorder = bench_recorder(args.count)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        reader.terminate()
        reader.wait(timeout=10)
    columns = list(next(iter(rows.values())))
    print(f'\nCPU per message, us (mean of {args.count}; '
          f'load average {open("/proc/loadavg").read().split()[0]})')
    print(f'{"type":<14}' + ''.join(f'{c:>24}' for c in columns))
    for name, row in rows.items():
        print(f'{name:<14}' + ''.join(f'{row[c]:>24.1f}' for c in columns))
    print('recorder, per message: ' + ', '.join(f'{k} {v:.1f} us' for k, v in recorder.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
