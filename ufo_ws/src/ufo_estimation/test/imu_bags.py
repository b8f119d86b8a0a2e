"""Real rosbag2 recordings of module IMU streams for the calibrate_bag tests (rosbags' Writer)."""

from pathlib import Path
from typing import Sequence

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

IMU_TYPE = 'sensor_msgs/msg/Imu'
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}


def recording_streams(recording, stamp_offsets_s=None):
    """(stamps (K,), gyro (K, 3), accel (K, 3)) per module of a synthetic recording; module i's
    stamps shifted by stamp_offsets_s[i] s (samples taken at different times per module)."""
    num_imus = recording.gyro.shape[1]
    offsets = np.zeros(num_imus) if stamp_offsets_s is None else np.asarray(stamp_offsets_s)
    return [(recording.stamps + offsets[i], recording.gyro[:, i], recording.accel[:, i])
            for i in range(num_imus)]


def write_imu_bag(path: Path, streams: Sequence, storage: str = 'mcap', module_ids=None,
                  silent_ids=()) -> Path:
    """Write /ufo/module_<id>/imu (sensor_msgs/msg/Imu) for each (stamps s, gyro (K, 3) rad/s,
    accel (K, 3) m/s^2) stream; module_ids default 0..len-1; silent_ids get a topic and no
    message. Header stamps are the sample stamps; bag times (receive times) follow each stream's
    sample order, 2 ms after its nominal sample time."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    imu, header = typestore.types[IMU_TYPE], typestore.types['std_msgs/msg/Header']
    time, vector = typestore.types['builtin_interfaces/msg/Time'], \
        typestore.types['geometry_msgs/msg/Vector3']
    quaternion = typestore.types['geometry_msgs/msg/Quaternion']
    module_ids = list(range(len(streams))) if module_ids is None else list(module_ids)
    covariance = np.zeros(9)
    with Writer(path, version=9, storage_plugin=STORAGES[storage]) as writer:
        connections = {i: writer.add_connection(f'/ufo/module_{i}/imu', IMU_TYPE,
                                                typestore=typestore)
                       for i in sorted(set(module_ids) | set(silent_ids))}
        events = []
        for module_id, (stamps, gyro, accel) in zip(module_ids, streams):
            # Received in sample order: a stamp edited to go backwards stays where it was.
            received = stamps[0] + np.arange(len(stamps)) * np.median(np.diff(stamps))
            for receive_s, stamp, w, a in zip(received, stamps, gyro, accel):
                events.append((float(receive_s), module_id, float(stamp), w, a))
        for receive_s, module_id, stamp, w, a in sorted(events, key=lambda event: event[:2]):
            nanoseconds = int(round(stamp * 1e9))
            sec, nanosec = divmod(nanoseconds, 1_000_000_000)
            msg = imu(header=header(stamp=time(sec=sec, nanosec=nanosec),
                                    frame_id=f'module_{module_id}'),
                      orientation=quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                      orientation_covariance=np.r_[-1.0, np.zeros(8)],
                      angular_velocity=vector(x=float(w[0]), y=float(w[1]), z=float(w[2])),
                      angular_velocity_covariance=covariance,
                      linear_acceleration=vector(x=float(a[0]), y=float(a[1]), z=float(a[2])),
                      linear_acceleration_covariance=covariance)
            writer.write(connections[module_id], int(round(receive_s * 1e9)) + 2_000_000,
                         typestore.serialize_cdr(msg, IMU_TYPE))
    return path
