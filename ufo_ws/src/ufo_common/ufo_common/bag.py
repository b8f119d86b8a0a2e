"""rosbag2 recording through `rosbags` (ros2 bag's CLI is not installable from the wheels).

Bags are MCAP rosbag2 directories that `ros2 bag info/play` on a full Jazzy install reads. Messages
are written as the CDR bytes rclpy received (raw subscriptions), so nothing is re-encoded.
"""

from pathlib import Path
from typing import Dict, Mapping, Sequence

from ament_index_python.packages import get_package_share_directory
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg


def ufo_typestore():
    """The Jazzy typestore with the ufo_msgs types registered from their installed .msg files."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    msg_dir = Path(get_package_share_directory('ufo_msgs')) / 'msg'
    types = {}
    for msg_file in sorted(msg_dir.glob('*.msg')):
        types.update(get_types_from_msg(msg_file.read_text(), f'ufo_msgs/msg/{msg_file.stem}'))
    typestore.register(types)
    return typestore


class BagRecorder:
    """Writes raw CDR messages of fixed topics to a new MCAP rosbag2 directory.

    ``topics`` maps topic name -> ROS type name ('sensor_msgs/msg/Imu'). Timestamps are integer
    nanoseconds (the recording clock; sim time in the demo). The directory must not exist yet.
    """

    def __init__(self, path: Path, topics: Mapping[str, str]):
        path = Path(path)
        if path.exists():
            raise FileExistsError(f'{path}: bag directory exists; refusing to overwrite')
        self._typestore = ufo_typestore()
        self._writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: Dict[str, object] = {
            topic: self._writer.add_connection(topic, msgtype, typestore=self._typestore)
            for topic, msgtype in topics.items()}
        self.path = path
        self.counts: Dict[str, int] = {topic: 0 for topic in topics}

    def write(self, topic: str, timestamp_ns: int, raw: bytes) -> None:
        self._writer.write(self._connections[topic], timestamp_ns, raw)
        self.counts[topic] += 1

    def close(self) -> None:
        """Finishes the bag (writes metadata.yaml); a bag without it reads as truncated."""
        self._writer.close()


class BagReadError(ValueError):
    """A bag directory that cannot be read: the message says why (missing, truncated, ...)."""


def check_bag_dir(path: Path) -> None:
    """BagReadError (one line naming ``path``) unless it is a directory with a metadata.yaml:
    missing, a file, empty, or a recording cut off before it was closed."""
    if not path.exists():
        raise BagReadError(f'{path}: no such bag directory')
    if not path.is_dir():
        raise BagReadError(f'{path}: not a directory (a rosbag2 recording is a directory with '
                           f'metadata.yaml)')
    if not any(path.iterdir()):
        raise BagReadError(f'{path}: empty directory, not a rosbag2 recording')
    if not (path / 'metadata.yaml').is_file():
        raise BagReadError(f'{path}: no metadata.yaml: not a rosbag2 directory, or the recording '
                           f'was cut off before it was closed (truncated)')


def read_messages(path: Path, topics: Sequence[str]) -> Dict[str, list]:
    """All messages of ``topics`` in a rosbag2 directory (MCAP or sqlite3), deserialised.

    Returns topic -> list of (timestamp_ns, message) in recording order; a topic absent from the
    bag maps to an empty list. A bag without its metadata (the recorder did not finish) or with a
    damaged storage file raises BagReadError saying so.
    """
    path = Path(path)
    if not (path / 'metadata.yaml').is_file():
        raise BagReadError(f'{path}: no metadata.yaml: not a rosbag2 directory, or the recording '
                           f'was cut off before it was closed (truncated)')
    typestore = ufo_typestore()
    result: Dict[str, list] = {topic: [] for topic in topics}
    try:
        with Reader(path) as reader:
            connections = [c for c in reader.connections if c.topic in result]
            for connection, timestamp, raw in reader.messages(connections=connections):
                result[connection.topic].append(
                    (timestamp, typestore.deserialize_cdr(raw, connection.msgtype)))
    except (ReaderError, OSError, ValueError, KeyError) as err:
        raise BagReadError(f'{path}: unreadable or truncated bag: {err}') from None
    return result
