"""recorder: writes topics to an MCAP rosbag2 directory (what `ros2 bag record` does on a full
ROS install; rosbag2's CLI is not installable from the wheels).

    ./scripts/run ufo_sim recorder --ros-args -p output:=flight.mcap \
        -p topics:="['mocap/pose geometry_msgs/msg/PoseStamped']"

Each entry of ``topics`` is "NAME TYPE"; a relative NAME is resolved under the node's namespace
(``/ufo`` unless remapped), and the bag holds the resolved names. The default is the contract's
flight recording (ufo_common.topics.FLIGHT_RECORDING). A latched topic of the contract is read
with its own profile (a recorder matched late still gets its history), every other one reliable
with STREAM_DEPTH. Messages are stored as the CDR bytes received, stamped
with the node's clock (sim time with use_sim_time). The bag is closed (metadata.yaml written) on
SIGINT; a bag without metadata.yaml reads as truncated.
"""

from dataclasses import dataclass
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import QoSProfile
from ufo_common.bag import BagRecorder
from ufo_common.core.parameters import parameter
from ufo_common.node_support import declare_config, run_node, sensor_qos
from ufo_common.qos import topic_qos
from ufo_common.topics import ALL_TOPICS, DEFAULT_NAMESPACE, FLIGHT_RECORDING, absolute

STREAM_DEPTH = 200      # 1.3 s at 150 Hz: a reliable writer drops what a slow reader missed
DEFAULT_TOPICS = [f'{topic.name} {topic.type}' for topic in FLIGHT_RECORDING]


class RecorderError(ValueError):
    """A parameter of the recorder is wrong; the message names it."""


def parse_topics(entries) -> dict:
    """["NAME TYPE", ...] -> {NAME: TYPE}; RecorderError naming a malformed entry."""
    topics = {}
    for entry in entries:
        parts = entry.split()
        if len(parts) != 2 or parts[1].count('/') != 2:
            raise RecorderError(f"topics: entry {entry!r} is not 'NAME TYPE' "
                                f"(e.g. {DEFAULT_TOPICS[0]!r})")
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


def recording_qos(topic_name: str, namespace: str) -> QoSProfile:
    """The profile the recorder reads ``topic_name`` (resolved) with: a latched contract topic's
    own (its history reaches a late recorder), else reliable, volatile, STREAM_DEPTH."""
    for topic in ALL_TOPICS:
        if topic.qos == 'latched' and absolute(topic.name, namespace) == topic_name:
            return topic_qos(topic)
    return sensor_qos('reliable', STREAM_DEPTH)


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's parameters, read-only: the bag and its topics are fixed at start-up."""
    output: str = parameter('', read_only=True,
                            description='bag directory to create (must not exist)')
    topics: tuple = parameter(tuple(DEFAULT_TOPICS), read_only=True,
                              description="topics to record, each 'NAME TYPE' (relative: under "
                                          "the node's namespace)")


class RecorderNode(Node):

    def __init__(self, **kwargs):
        super().__init__('recorder', namespace=kwargs.pop('namespace', DEFAULT_NAMESPACE),
                         **kwargs)
        config = declare_config(self, RecorderConfig)
        output = config.output
        if not output:
            raise RecorderError('output: no bag directory given')
        topics = {self.resolve_topic_name(name): type_name for name, type_name in
                  parse_topics(e for e in config.topics if e).items()}
        classes = {topic: message_class(type_name) for topic, type_name in topics.items()}
        try:
            self.bag = BagRecorder(Path(output), topics)
        except FileExistsError as err:
            raise RecorderError(f'output: {err}') from None
        for topic, msg_class in classes.items():
            self.create_subscription(msg_class, topic, self._writer(topic),
                                     recording_qos(topic, self.get_namespace()), raw=True)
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
