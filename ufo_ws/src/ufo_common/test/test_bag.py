"""BagRecorder (ufo_common.bag): its MCAP writes, a fast path through rosbags' writer, give the
files of rosbags' own Writer.write byte for byte."""

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

from ufo_common.bag import BagRecorder, read_messages, ufo_typestore

TOPICS = {'/ufo/rotor_thrusts': 'ufo_msgs/msg/RotorThrusts', '/ufo/imu': 'sensor_msgs/msg/Imu',
          '/ufo/mocap/pose': 'geometry_msgs/msg/PoseStamped'}


def _messages(rng, count: int) -> list:
    """(topic, log time ns, raw) in recording order: random CDR-sized payloads, times rising
    with a few repeats and steps back, enough bytes for two MCAP chunks (1 MiB each)."""
    names = list(TOPICS)
    times = np.cumsum(rng.integers(-2_000_000, 7_000_000, count)) + 10**9
    return [(names[rng.integers(len(names))], int(t), rng.bytes(int(rng.integers(4, 700))))
            for t in times]


def test_the_recorder_writes_the_bytes_of_rosbags_own_writer(tmp_path):
    messages = _messages(np.random.default_rng(3), 6000)
    recorder = BagRecorder(tmp_path / 'fast' / 'bag', TOPICS)
    for topic, stamp_ns, raw in messages:
        recorder.write(topic, stamp_ns, raw)
    recorder.close()
    reference = Writer(tmp_path / 'reference' / 'bag', version=9, storage_plugin=StoragePlugin.MCAP)
    reference.open()
    typestore = ufo_typestore()
    connections = {topic: reference.add_connection(topic, msgtype, typestore=typestore)
                   for topic, msgtype in TOPICS.items()}
    for topic, stamp_ns, raw in messages:
        reference.write(connections[topic], stamp_ns, raw)
    reference.close()
    for name in ('bag.mcap', 'metadata.yaml'):
        assert ((tmp_path / 'fast' / 'bag' / name).read_bytes()
                == (tmp_path / 'reference' / 'bag' / name).read_bytes())
    assert (tmp_path / 'fast' / 'bag' / 'bag.mcap').stat().st_size > 2 * 2**20   # 3 chunks
    assert recorder.counts == {topic: sum(t == topic for t, _, _ in messages) for topic in TOPICS}


def test_a_recording_reads_back_message_by_message(tmp_path):
    """Real messages through the recorder read back with their log times, in order."""
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from ufo_msgs.msg import RotorThrusts

    recorder = BagRecorder(tmp_path / 'bag', {'/ufo/rotor_thrusts': TOPICS['/ufo/rotor_thrusts']})
    for k in range(300):
        msg = RotorThrusts(thrust=[0.1 * k, 1.0, 2.0, 3.0])
        msg.header.stamp = Time(sec=k, nanosec=5)
        recorder.write('/ufo/rotor_thrusts', k * 1_000_000, serialize_message(msg))
    recorder.close()
    read = read_messages(tmp_path / 'bag', ['/ufo/rotor_thrusts'])['/ufo/rotor_thrusts']
    assert [t for t, _ in read] == [k * 1_000_000 for k in range(300)]
    assert [msg.thrust[0] for _, msg in read] == [0.1 * k for k in range(300)]
    assert [msg.header.stamp.sec for _, msg in read] == list(range(300))
