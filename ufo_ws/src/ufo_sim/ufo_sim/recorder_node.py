"""recorder: writes topics to an MCAP rosbag2 directory (what `ros2 bag record` does on a full
ROS install; rosbag2's CLI is not installable from the wheels).

    ./scripts/run ufo_sim recorder --ros-args -p output:=flight.mcap \
        -p topics:="['/ufo/mocap/pose geometry_msgs/msg/PoseStamped']"

Each entry of ``topics`` is "NAME TYPE". Messages are stored as the CDR bytes received, stamped
with the node's clock (sim time with use_sim_time). The bag is closed (metadata.yaml written) on
SIGINT; a bag without metadata.yaml reads as truncated.
"""

from dataclasses import dataclass
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ufo_common.bag import BagRecorder
from ufo_common.core.parameters import parameter
from ufo_common.node_support import declare_config, run_node

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
# The controller keeps its last 100 flight events for late readers: a recorder matched late
# still records every one.
EVENTS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
STREAM = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
TOPIC_QOS = {'/ufo/config_matrix': LATCHED, '/ufo/flight_events': EVENTS}   # others: STREAM


class RecorderError(ValueError):
    """A parameter of the recorder is wrong; the message names it."""


def parse_topics(entries) -> dict:
    """["NAME TYPE", ...] -> {NAME: TYPE}; RecorderError naming a malformed entry."""
    topics = {}
    for entry in entries:
        parts = entry.split()
        if len(parts) != 2 or not parts[0].startswith('/') or parts[1].count('/') != 2:
            raise RecorderError(f"topics: entry {entry!r} is not 'NAME TYPE' "
                                f"(e.g. '/ufo/imu sensor_msgs/msg/Imu')")
        topics[parts[0]] = parts[1]
    if not topics:
        raise RecorderError('topics: no topic to record')
    return topics


def message_class(type_name: str):
    package, _, name = type_name.split('/')
    try:
        return getattr(__import__(f'{package}.msg', fromlist=[name]), name)
    except (ImportError, AttributeError):
        raise RecorderError(f'topics: unknown message type {type_name}') from None


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's parameters, read-only: the bag and its topics are fixed at start-up."""
    output: str = parameter('', read_only=True,
                            description='bag directory to create (must not exist)')
    topics: tuple = parameter(('',), read_only=True,
                              description="topics to record, each 'NAME TYPE'")


class RecorderNode(Node):

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        config = declare_config(self, RecorderConfig)
        output = config.output
        if not output:
            raise RecorderError('output: no bag directory given')
        topics = parse_topics(e for e in config.topics if e)
        classes = {topic: message_class(type_name) for topic, type_name in topics.items()}
        try:
            self.bag = BagRecorder(Path(output), topics)
        except FileExistsError as err:
            raise RecorderError(f'output: {err}') from None
        for topic, msg_class in classes.items():
            self.create_subscription(msg_class, topic, self._writer(topic),
                                     TOPIC_QOS.get(topic, STREAM), raw=True)
        self.get_logger().info(f'recording {len(topics)} topics to {output}')

    def destroy_node(self):
        self.bag.close()
        counts = ', '.join(f'{t} {c}' for t, c in self.bag.counts.items())
        self.get_logger().info(f'closed {self.bag.path}: {counts}')
        super().destroy_node()

    def _writer(self, topic: str):
        def write(raw: bytes) -> None:
            self.bag.write(topic, self.get_clock().now().nanoseconds, raw)
        return write


def main(args=None):
    run_node('recorder', RecorderNode, args)


if __name__ == '__main__':
    main()
