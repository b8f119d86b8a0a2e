"""imu_aggregator and calibration nodes in-process over real DDS, fed synthetic module IMUs."""

import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger
from ufo_msgs.msg import CalibrationProgress, ConfigurationMatrix, ImuSet

from ufo_common.qos import topic_qos
from ufo_common.topics import IMU_SET
from ufo_estimation.calibration_node import CalibrationNode
from ufo_estimation.core.calibration_io import read_calibration
from ufo_estimation.imu_aggregator_node import ImuAggregatorNode

sys.path.insert(0, str(Path(__file__).parent))
from synthetic import (MPU9250_ACCEL_NOISE_STD, MPU9250_GYRO_NOISE_STD, ImuErrors,  # noqa: E402
                       plus_platform, simulate_recording, swap_accelerometers)

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
SPIN = ['cw', 'ccw', 'cw', 'ccw']


class Harness(Node):
    def __init__(self):
        super().__init__('estimation_test_harness')
        self.imu_pubs = [self.create_publisher(Imu, f'/ufo/module_{i}/imu', 100) for i in range(5)]
        self.sets = []
        self.create_subscription(ImuSet, '/ufo/imu_set', self.sets.append, 500)
        self.progress = []
        self.create_subscription(CalibrationProgress, '/ufo/calibration/progress',
                                 self.progress.append, 500)
        self.clients_ = {name: self.create_client(Trigger, name)
                         for name in ('/ufo/calibration/start', '/ufo/calibration/finish')}


@pytest.fixture()
def graph(tmp_path):
    rclpy.init()
    output = tmp_path / 'calibration.yaml'
    calibration = CalibrationNode(parameter_overrides=[
        Parameter('spin', value=SPIN), Parameter('output_file', value=str(output))])
    aggregator = ImuAggregatorNode(parameter_overrides=[
        Parameter('num_propelling_modules', value=4)])
    harness = Harness()
    executor = SingleThreadedExecutor()
    for node in (calibration, aggregator, harness):
        executor.add_node(node)
    yield harness, executor, output, aggregator
    executor.shutdown()
    for node in (calibration, aggregator, harness):
        node.destroy_node()
    rclpy.shutdown()


def spin_until(executor, condition, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    return condition()


def call(executor, harness, name):
    client = harness.clients_[name]
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    assert spin_until(executor, future.done, timeout=30.0)
    return future.result()


def imu_msg(module_id, t, gyro, accel):
    msg = Imu()
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
    msg.header.frame_id = f'module_{module_id}'
    msg.orientation_covariance[0] = -1.0
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = map(float, gyro)
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = \
        map(float, accel)
    return msg


def play(executor, harness, recording, offset_s=0.0):
    """Publish every module's samples (stamped ``offset_s`` s later than the recording's) and
    wait for the sets; harness.sets then holds this recording's sets only."""
    harness.sets.clear()
    for k, t in enumerate(recording.stamps + offset_s):
        for i in range(5):
            harness.imu_pubs[i].publish(imu_msg(i, t, recording.gyro[k, i], recording.accel[k, i]))
        # the aggregator's sensor-data subscriptions keep 5 samples: let it keep up
        spin_until(executor, lambda: len(harness.sets) >= k - 1, timeout=0.2)
    expected = recording.stamps.size - 2
    spin_until(executor, lambda: len(harness.sets) >= expected)


def test_calibration_over_dds_publishes_a_latched_a_hat_and_writes_the_file(graph):
    harness, executor, output, _ = graph
    platform = plus_platform(0.19)
    recording = simulate_recording(platform, np.random.default_rng(4), duration_s=30.0,
                                   errors=ImuErrors(
        gyro_noise_std=MPU9250_GYRO_NOISE_STD, accel_noise_std=MPU9250_ACCEL_NOISE_STD,
        gyro_bias=np.deg2rad(0.5), accel_bias=0.05, scale_factor=0.005))
    # refused windows first (logged as errors): rclpy once killed the node when the good
    # calibration after them logged at info from the same call site. One without sets, one with
    # a dead module 2 (zeros): named, and no LinAlgError escapes.
    assert call(executor, harness, '/ufo/calibration/start').success
    empty = call(executor, harness, '/ufo/calibration/finish')
    assert not empty.success and 'no /ufo/imu_set' in empty.message
    dead = simulate_recording(platform, np.random.default_rng(6), duration_s=3.0, still_s=0.5)
    dead.gyro[:, 2], dead.accel[:, 2] = 0.0, 0.0
    assert call(executor, harness, '/ufo/calibration/start').success
    play(executor, harness, dead)
    refused = call(executor, harness, '/ufo/calibration/finish')
    assert not refused.success and not output.exists()
    assert 'module 2: gyro and accelerometer read exactly zero' in refused.message, \
        refused.message
    # modules 1 and 3 with each other's accelerometers: the rigid-body model does not fit
    swapped = swap_accelerometers(simulate_recording(
        platform, np.random.default_rng(7), duration_s=6.0, still_s=0.5, errors=ImuErrors(
            gyro_noise_std=MPU9250_GYRO_NOISE_STD, accel_noise_std=MPU9250_ACCEL_NOISE_STD)),
        1, 3)
    assert call(executor, harness, '/ufo/calibration/start').success
    play(executor, harness, swapped, offset_s=4.0)
    refused = call(executor, harness, '/ufo/calibration/finish')
    assert not refused.success and not output.exists()
    assert 'poor fit: module' in refused.message and 'accept_poor_fit' in refused.message, \
        refused.message
    assert call(executor, harness, '/ufo/calibration/start').success
    play(executor, harness, recording, offset_s=11.0)
    assert len(harness.sets) > 0.95 * recording.stamps.size
    # one progress message per set taken, the newest naming the newest set and the excitation
    assert spin_until(executor, lambda: harness.progress
                      and harness.progress[-1].header.stamp == harness.sets[-1].header.stamp)
    newest = harness.progress[-1]
    assert newest.sets == len(harness.sets)
    assert newest.duration == pytest.approx(recording.stamps[-2] - recording.stamps[0], abs=0.02)
    assert np.all(np.array(newest.angular_rate_rms) > 0.3)
    # a repeated /start (a client that lost the answer asks again) keeps the window
    again = call(executor, harness, '/ufo/calibration/start')
    assert again.success and again.message.startswith('already collecting /ufo/imu_set (')
    assert int(again.message.split('(')[1].split()[0]) > 0.95 * recording.stamps.size
    response = call(executor, harness, '/ufo/calibration/finish')
    assert response.success, response.message
    written = output.stat().st_mtime_ns
    again = call(executor, harness, '/ufo/calibration/finish')   # a repeat: said again, no more
    assert again.success and again.message == f'already finished: {response.message}'
    assert output.stat().st_mtime_ns == written
    assert 'residual / noise floor per module' in response.message
    assert 'POOR FIT' not in response.message
    received = []
    late = harness.create_subscription(ConfigurationMatrix, '/ufo/config_matrix',
                                       received.append, LATCHED)
    assert spin_until(executor, lambda: received)
    harness.destroy_subscription(late)
    msg = received[0]
    positions = np.reshape(msg.module_positions, (5, 3))
    assert np.sqrt(np.mean(np.sum((positions - platform.positions) ** 2, axis=1))) < 0.01
    assert msg.num_rotors == 4 and len(msg.matrix) == 16 and np.all(np.isfinite(msg.matrix))
    assert output.is_file()
    assert read_calibration(output).metadata['poor_fit_accepted'] is False
    # a second window must not overwrite the file
    assert not call(executor, harness, '/ufo/calibration/start').success
    # the stored file flies again without calibrating: a node started with it publishes it
    replay = CalibrationNode(parameter_overrides=[Parameter('calibration_file', value=str(output)),
                                                  Parameter('output_file', value='unused.yaml')])
    stored = []

    def from_replay(m):
        if m.header.stamp != msg.header.stamp:    # not the first node's latched sample
            stored.append(m)
    executor.add_node(replay)
    late = harness.create_subscription(ConfigurationMatrix, '/ufo/config_matrix', from_replay,
                                       LATCHED)
    assert spin_until(executor, lambda: stored)
    assert np.allclose(stored[0].matrix, msg.matrix) and stored[0].num_rotors == 4
    executor.remove_node(replay)
    replay.destroy_node()
    harness.destroy_subscription(late)


def test_calibration_without_rotation_about_z_is_refused_and_nothing_published(graph):
    harness, executor, output, _ = graph
    recording = simulate_recording(plus_platform(0.19), np.random.default_rng(5),
                                   duration_s=20.0, rate_rms_rad_s=(1.0, 1.0, 0.02))
    assert call(executor, harness, '/ufo/calibration/start').success
    play(executor, harness, recording)
    response = call(executor, harness, '/ufo/calibration/finish')
    assert not response.success
    assert "'z'" in response.message or ' z' in response.message
    received = []
    harness.create_subscription(ConfigurationMatrix, '/ufo/config_matrix', received.append,
                                LATCHED)
    spin_until(executor, lambda: received, timeout=1.0)
    assert not received
    assert not output.exists()


def test_a_nan_and_a_silent_module_are_named_at_finish_and_a_retry_with_good_data_works(graph):
    harness, executor, output, aggregator = graph
    calibration = next(node for node in executor.get_nodes() if isinstance(node, CalibrationNode))
    platform = plus_platform(0.19)
    faulty = simulate_recording(platform, np.random.default_rng(8), duration_s=1.5, still_s=0.5)
    assert call(executor, harness, '/ufo/calibration/start').success
    for k, t in enumerate(faulty.stamps):
        for i in (0, 1, 2, 4):                          # module 3 silent, module 2 NaN
            gyro = np.full(3, np.nan) if i == 2 else faulty.gyro[k, i]
            harness.imu_pubs[i].publish(imu_msg(i, t, gyro, faulty.accel[k, i]))
        for _ in range(3):
            executor.spin_once(timeout_sec=0.005)
    # the aggregator made no set; the calibration node holds its status of all the samples
    assert spin_until(executor, lambda: aggregator._aligner.module_counts()[0].received
                      > 0.9 * faulty.stamps.size
                      and calibration._module_counts == aggregator._aligner.module_counts())
    nan = aggregator._aligner.module_counts()[2].received
    refused = call(executor, harness, '/ufo/calibration/finish')
    assert not refused.success and not output.exists()
    assert (f'module 2: 0 of {nan} samples usable ({nan} non-finite): no set can be made without '
            f'it; module 3: no sample received (a silent IMU or a wrong topic '
            f'module_3/imu?) (0 /ufo/imu_set received') in refused.message, refused.message
    # the next window counts from its own start: good data calibrates
    good = simulate_recording(platform, np.random.default_rng(9), duration_s=8.0, still_s=0.5,
                              errors=ImuErrors(gyro_noise_std=MPU9250_GYRO_NOISE_STD,
                                               accel_noise_std=MPU9250_ACCEL_NOISE_STD))
    assert call(executor, harness, '/ufo/calibration/start').success
    play(executor, harness, good, offset_s=3.0)
    response = call(executor, harness, '/ufo/calibration/finish')
    assert response.success and output.is_file(), response.message


def test_aggregator_drops_and_counts_non_finite_and_duplicate_samples(graph):
    harness, executor, _, aggregator = graph
    gyro, accel = np.zeros(3), np.array([0.0, 0.0, 9.81])
    for k in range(20):
        t = 1.0 + k * 0.01
        for i in range(5):
            bad_gyro = np.array([np.nan, 0.0, 0.0]) if (i == 2 and k == 5) else gyro
            harness.imu_pubs[i].publish(imu_msg(i, t, bad_gyro, accel))
        if k == 7:
            harness.imu_pubs[3].publish(imu_msg(3, t, gyro, accel))
        for _ in range(12):
            executor.spin_once(timeout_sec=0.01)
    spin_until(executor, lambda: len(harness.sets) >= 15)
    counts = aggregator._aligner.drop_counts
    assert counts['non_finite'] == 1
    assert counts['duplicate'] == 1
    assert all(len(s.stamps) == 5 and len(s.angular_velocity) == 15 for s in harness.sets)
    assert all(np.all(np.isfinite(s.angular_velocity)) for s in harness.sets)


@pytest.mark.parametrize('parameters, words', [
    ({'modules_file': '/nonexistent/MODULES.yaml'}, ('modules_file', '/nonexistent/MODULES.yaml')),
    ({'spin': ['cw', 'ccw', 'up', 'ccw']}, ("spin[2]", "'up'")),
    ({}, ('spin: not given', 'no spin list')),
])
def test_calibration_node_checks_modules_file_and_spin_when_it_starts(tmp_path, parameters,
                                                                      words):
    bad_modules = tmp_path / 'MODULES.yaml'
    bad_modules.write_text('control_module: {mass: 0.25}\n')
    rclpy.init()
    try:
        with pytest.raises(ValueError) as refusal:
            CalibrationNode(parameter_overrides=[
                Parameter(name, value=value) for name, value in parameters.items()])
    finally:
        rclpy.shutdown()
    for word in words:
        assert word in str(refusal.value)


def test_calibration_node_with_a_broken_modules_file_exits_with_one_line(tmp_path):
    import subprocess
    from ament_index_python.packages import get_package_share_directory
    paper = Path(get_package_share_directory('ufo_bringup')) / 'config' / 'modules_paper.yaml'
    bad_modules = tmp_path / 'MODULES.yaml'
    bad_modules.write_text(paper.read_text().replace('mass:', 'mas:', 1))   # a typo
    completed = subprocess.run(
        [sys.executable, '-m', 'ufo_estimation.calibration_node', '--ros-args', '-p',
         f'modules_file:={bad_modules}', '-p', 'spin:=[cw, ccw, cw, ccw]'],
        capture_output=True, text=True, timeout=60)
    assert completed.returncode == 2, completed.stderr
    lines = completed.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in completed.stderr
    assert str(bad_modules) in lines[0] and 'control_module.mass: missing' in lines[0], \
        lines[0]


def test_accept_poor_fit_publishes_a_poor_fit_with_a_warning(tmp_path):
    rclpy.init()
    output = tmp_path / 'calibration.yaml'
    calibration = CalibrationNode(parameter_overrides=[
        Parameter('spin', value=SPIN), Parameter('output_file', value=str(output)),
        Parameter('accept_poor_fit', value=True)])
    harness = Harness()
    set_pub = harness.create_publisher(ImuSet, '/ufo/imu_set', topic_qos(IMU_SET))
    executor = SingleThreadedExecutor()
    for node in (calibration, harness):
        executor.add_node(node)
    try:
        swapped = swap_accelerometers(simulate_recording(
            plus_platform(0.19), np.random.default_rng(8), duration_s=6.0, still_s=0.5,
            errors=ImuErrors(gyro_noise_std=MPU9250_GYRO_NOISE_STD,
                             accel_noise_std=MPU9250_ACCEL_NOISE_STD)), 2, 4)
        assert call(executor, harness, '/ufo/calibration/start').success
        assert spin_until(executor, lambda: set_pub.get_subscription_count() > 0)
        malformed = ImuSet()
        malformed.stamps, malformed.angular_velocity = [0.5] * 5, [0.0] * 12   # 4 rows of 5
        malformed.linear_acceleration = [0.0] * 15
        set_pub.publish(malformed)                                    # ignored, not a crash
        for k, t in enumerate(swapped.stamps + 1.0):
            msg = ImuSet()
            msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
            msg.stamps = [float(t)] * 5
            msg.angular_velocity = swapped.gyro[k].ravel().tolist()
            msg.linear_acceleration = swapped.accel[k].ravel().tolist()
            set_pub.publish(msg)
        assert spin_until(executor, lambda: harness.progress
                          and harness.progress[-1].sets == swapped.stamps.size)
        response = call(executor, harness, '/ufo/calibration/finish')
        assert response.success, response.message
        assert response.message.startswith('POOR FIT accepted (accept_poor_fit): poor fit: module')
        assert read_calibration(output).metadata['poor_fit_accepted'] is True
    finally:
        executor.shutdown()
        for node in (calibration, harness):
            node.destroy_node()
        rclpy.shutdown()
