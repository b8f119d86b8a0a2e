"""rosbag2 recording through `rosbags` (ros2 bag's CLI is not installable from the wheels).

Bags are MCAP rosbag2 directories that `ros2 bag info/play` on a full Jazzy install reads. Messages
are written as the CDR bytes rclpy received (raw subscriptions), so nothing is re-encoded.
"""

import struct
from pathlib import Path
from typing import Dict, Mapping, Sequence

from ament_index_python.packages import get_package_share_directory
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.rosbag2.writer import CompressionMode
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

# An MCAP Message record's opcode, length and fixed fields (channel id, sequence, log time,
# publish time), little-endian, unaligned: the bytes rosbags' McapWriter.write puts before the data.
_MESSAGE_RECORD = struct.Struct('<BQHIQQ')
_MESSAGE_FIELDS_SIZE = 2 + 4 + 8 + 8
_CHUNK_SIZE = 2**20         # rosbags' McapWriter closes a chunk once it is larger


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
        # The fast path below is rosbags' Writer.write and McapWriter.write (0.11) without their
        # checks (a connection of our own, no per-message compression) and with the record
        # packed in one call: about 15 Python calls per message fewer, a recorder's callback in
        # the lockstep graph (test_bag.py compares its files with rosbags' own path byte for
        # byte, so a rosbags that changes its writer fails there).
        if (type(self._writer.storage) is not McapWriter
                or self._writer.compression_mode != CompressionMode.NONE):
            raise TypeError('BagRecorder: expected rosbags\' uncompressed MCAP writer')

    def write(self, topic: str, timestamp_ns: int, raw: bytes) -> None:
        """Appends one message: ``raw`` its CDR bytes, ``timestamp_ns`` its log time (ns)."""
        connection_id = self._connections[topic].id
        writer = self._writer
        writer.counts[connection_id] += 1
        writer.min_timestamp = min(timestamp_ns, writer.min_timestamp)
        writer.max_timestamp = max(timestamp_ns, writer.max_timestamp)
        storage = writer.storage
        storage.message_start_time = min(timestamp_ns, storage.message_start_time)
        storage.message_end_time = max(timestamp_ns, storage.message_end_time)
        storage.channel_stats[connection_id] += 1
        chunk = storage.chunk
        chunk.message_start_time = min(timestamp_ns, chunk.message_start_time)
        chunk.message_end_time = max(timestamp_ns, chunk.message_end_time)
        bio = chunk.bio
        chunk.msgs[connection_id].append((timestamp_ns, bio.tell()))
        bio.write(_MESSAGE_RECORD.pack(0x05, _MESSAGE_FIELDS_SIZE + len(raw), connection_id, 0,
                                       timestamp_ns, timestamp_ns))
        bio.write(raw)
        if bio.tell() > _CHUNK_SIZE:
            storage.close_chunk()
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
