"""imu_driver in-process over real DDS, its buses replaced by the register-level MPU-9250 model."""

import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from ufo_msgs.msg import ImuSet

from ufo_hardware.core.mpu9250 import ImuProbeError, Mpu9250Error
from ufo_common.qos import topic_qos
from ufo_common.topics import IMU_SET
from ufo_estimation.imu_aggregator_node import ImuAggregatorNode
from ufo_hardware.imu_driver_node import ImuDriverNode

sys.path.insert(0, str(Path(__file__).parent))
from fake_mpu9250 import G, FakeI2cBus, FakeMpu9250, FakeSpiDev  # noqa: E402

NUM_MODULES = 5


def no_wait(seconds):
    pass


class Harness(Node):
    def __init__(self, num_modules=NUM_MODULES):
        super().__init__('imu_driver_test_harness')
        self.received = [[] for _ in range(num_modules)]
        for i in range(num_modules):
            self.create_subscription(Imu, f'/ufo/module_{i}/imu', self.received[i].append,
                                     qos_profile_sensor_data)
        self.diagnostics = []
        self.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics.append, 10)


@pytest.fixture()
def ros():
    rclpy.init()
    nodes = []
    executor = SingleThreadedExecutor()

    def add(node):
        nodes.append(node)
        executor.add_node(node)
        return node
    yield executor, add
    executor.shutdown()
    for node in nodes:
        node.destroy_node()
    rclpy.shutdown()


def spin_until(executor, condition, timeout=5.0, each_spin=lambda: None):
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        each_spin()
        executor.spin_once(timeout_sec=0.005)
    return condition()


def i2c_rig(num_modules=NUM_MODULES):
    """Module i on mux channel i // 2 at 0x68 + i % 2: two chips share each channel."""
    chips = [FakeMpu9250() for _ in range(num_modules)]
    channels = {}
    for i, chip in enumerate(chips):
        channels.setdefault(i // 2, {})[0x68 + i % 2] = chip
    return chips, FakeI2cBus(channels, mux_address=0x71)


def i2c_parameters(num_modules=NUM_MODULES, **extra):
    values = dict(num_propelling_modules=num_modules - 1, mux_address=0x71, i2c_bus=3,
                  i2c_channels=[i // 2 for i in range(num_modules)],
                  i2c_addresses=[0x68 + i % 2 for i in range(num_modules)], **extra)
    return [Parameter(name, value=value) for name, value in values.items()]


def truth(i):
    """A distinct chip-frame rate (rad/s) and specific force (m/s^2) for module i."""
    return (np.array([0.5, -1.0, 2.0]) * (i + 1) / 5.0,
            np.array([1.0 * i, -2.0, G + 0.5 * i]))


def test_modules_publish_their_scaled_samples_in_their_frames(ros):
    executor, add = ros
    chips, bus = i2c_rig()
    opened = []

    def open_smbus(number):
        opened.append(number)
        return bus
    add(ImuDriverNode(open_smbus=open_smbus, sleep=no_wait, parameter_overrides=i2c_parameters(
        gyro_range_dps=2000, accel_range_g=16, dlpf_hz=92, sample_rate_hz=200.0,
        axis_maps=['+x+y+z', '+x+y+z', '-y+x+z', '+x+y+z', '+x+y+z'])))
    harness = add(Harness())
    assert opened == [3]
    for chip in chips:     # the parameters reached the registers
        assert (chip.registers[0x1B], chip.registers[0x1C]) == (3 << 3, 3 << 3)
        assert (chip.registers[0x1A], chip.registers[0x19]) == (2, 4)

    def new_samples():
        for i, chip in enumerate(chips):
            chip.sample(*truth(i))
    assert spin_until(executor, lambda: all(len(r) >= 5 for r in harness.received),
                      each_spin=new_samples)
    gyro_lsb, accel_lsb = math.radians(1 / 16.4), G / 2048
    for i, received in enumerate(harness.received):
        msg = received[-1]
        gyro, accel = truth(i)
        if i == 2:          # module x = chip -y, module y = chip x
            gyro, accel = (np.array([-v[1], v[0], v[2]]) for v in (gyro, accel))
        w, a = msg.angular_velocity, msg.linear_acceleration
        np.testing.assert_allclose([w.x, w.y, w.z], gyro, atol=0.51 * gyro_lsb, rtol=0)
        np.testing.assert_allclose([a.x, a.y, a.z], accel, atol=0.51 * accel_lsb, rtol=0)
        assert msg.header.frame_id == f'module_{i}'
        assert msg.orientation_covariance[0] == -1.0
        assert msg.angular_velocity_covariance[0] == pytest.approx(math.radians(0.01) ** 2 * 92)
        assert msg.linear_acceleration_covariance[8] == pytest.approx((300e-6 * G) ** 2 * 99.0)
    # one stamp per poll: the first message of every module came from the same polls
    stamps = [[(m.header.stamp.sec, m.header.stamp.nanosec) for m in r] for r in harness.received]
    common = set(stamps[0]).intersection(*stamps[1:])
    assert len(common) >= 3


def test_the_aggregator_makes_one_set_of_every_poll(ros):
    """The driver on sim time, its polls stamped half a period off the grid k * 10 ms with
    +-1.5 ms of jitter: every poll becomes a set. On sim time the stamps are the clock the test
    steps, not the wall time a loaded executor happens to run the poll at."""
    executor, add = ros
    chips, bus = i2c_rig()
    add(ImuAggregatorNode(parameter_overrides=[Parameter('num_propelling_modules', value=4)]))
    driver = add(ImuDriverNode(open_smbus=lambda number: bus, sleep=no_wait,
                               parameter_overrides=i2c_parameters(use_sim_time=True)))
    harness = add(Harness())
    sets = []
    harness.create_subscription(ImuSet, '/ufo/imu_set', sets.append, topic_qos(IMU_SET))
    clock = harness.create_publisher(Clock, '/clock', 10)
    # Discovery first: a poll published before the aggregator matched the driver is lost.
    module_pubs = [pub for pub in driver.publishers if pub.topic_name.startswith('/ufo/module_')]
    assert spin_until(executor, lambda: clock.get_subscription_count() >= 1 and all(
        pub.get_subscription_count() >= 2 for pub in module_pubs))
    rng = np.random.default_rng(8)
    count = 40
    for k in range(count):
        for i, chip in enumerate(chips):
            chip.sample(*truth(i))
        # Each step passes exactly one of the poll timer's calls (every 10 ms of sim time).
        stamp_ns = 100_000_000_000 + 10_000_000 * k + 5_000_000 + int(rng.integers(-1500_000,
                                                                                  1500_000))
        clock.publish(Clock(clock=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)))
        assert spin_until(executor, lambda: all(len(r) > k for r in harness.received))
    polls = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in harness.received[0]]
    assert len(polls) == count
    remainders = np.mod(np.array(polls) - 100.0, 0.01)       # the test can fail: on both sides
    assert np.any(remainders < 0.0045) and np.any(remainders > 0.0055)    # of the ticks' middle
    # The last poll's tick waits for the next poll.
    spin_until(executor, lambda: len(sets) >= count - 1)
    assert [s.stamps[0] for s in sets] == polls[:-1]
    assert all(len(set(s.stamps)) == 1 for s in sets)          # one poll, one stamp
    accel = np.reshape(sets[-1].linear_acceleration, (NUM_MODULES, 3))
    np.testing.assert_allclose(accel, [truth(i)[1] for i in range(NUM_MODULES)], atol=G / 4096)


def test_a_sleeping_chip_is_skipped_after_its_repeats_and_counted(ros):
    executor, add = ros
    chips, bus = i2c_rig(NUM_MODULES)
    driver = add(ImuDriverNode(open_smbus=lambda number: bus, sleep=no_wait,
                               parameter_overrides=i2c_parameters(max_repeated_polls=1)))
    harness = add(Harness())
    chips[4].write(0x6B, [0x41])       # SLEEP: no more samples from module 4

    def awake_samples():
        for chip in chips[:4]:
            chip.sample()
    assert spin_until(executor, lambda: len(harness.received[0]) >= 20, each_spin=awake_samples)
    counts = driver.counts[4]
    assert len(harness.received[4]) <= 1        # its last sample once more (repeated), then none
    assert counts['repeated'] == 1 and counts['skipped'] >= 15
    assert driver.counts[0]['skipped'] == 0
    assert spin_until(executor, lambda: harness.diagnostics, timeout=3.0,
                      each_spin=awake_samples)
    status = {s.name: s for s in harness.diagnostics[-1].status}
    values = {kv.key: kv.value for kv in status['ufo/imu_driver/module_4'].values}
    assert status['ufo/imu_driver/module_4'].level == DiagnosticStatus.WARN
    assert status['ufo/imu_driver/module_0'].level == DiagnosticStatus.OK
    assert int(values['skipped']) >= 15
    assert status['ufo/imu_driver/module_4'].hardware_id == 'i2c-3, mux 0x71 channel 2, ' \
                                                            'address 0x68'


def test_read_errors_are_counted_and_the_node_keeps_going(ros):
    executor, add = ros
    chips, bus = i2c_rig(NUM_MODULES)
    driver = add(ImuDriverNode(open_smbus=lambda number: bus, sleep=no_wait,
                               parameter_overrides=i2c_parameters()))
    harness = add(Harness())
    bus.fail_reads = 3

    def new_samples():
        for chip in chips:
            chip.sample()
    assert spin_until(executor, lambda: len(harness.received[4]) >= 5, each_spin=new_samples)
    assert sum(counts['read_errors'] for counts in driver.counts) == 3


def test_spi_modules_on_their_chip_selects(ros):
    executor, add = ros
    chips = [FakeMpu9250() for _ in range(NUM_MODULES)]
    devices = ['0.0', '0.1', '1.0', '1.1', '1.2']
    spis = {(int(d[0]), int(d[2])): FakeSpiDev(chip) for d, chip in zip(devices, chips)}
    opened = []

    def open_spidev(bus, device, speed_hz):
        opened.append((bus, device, speed_hz))
        return spis[(bus, device)]
    add(ImuDriverNode(open_spidev=open_spidev, sleep=no_wait, parameter_overrides=[
        Parameter('bus', value='spi'), Parameter('spi_devices', value=devices),
        Parameter('spi_speed_hz', value=500_000)]))
    harness = add(Harness())
    assert opened == [(0, 0, 500_000), (0, 1, 500_000), (1, 0, 500_000), (1, 1, 500_000),
                      (1, 2, 500_000)]
    assert all(chip.registers[0x6A] == 0x10 for chip in chips)    # I2C interface disabled

    def new_samples():
        for i, chip in enumerate(chips):
            chip.sample(*truth(i))
    assert spin_until(executor, lambda: all(r for r in harness.received), each_spin=new_samples)
    a = harness.received[3][-1].linear_acceleration
    np.testing.assert_allclose([a.x, a.y, a.z], truth(3)[1], atol=G / 4096)


def test_a_missing_chip_stops_the_node_naming_the_module(ros):
    _, add = ros
    chips, bus = i2c_rig(NUM_MODULES)
    del bus.channels[1][0x69]               # module 3 is not there
    with pytest.raises(ImuProbeError, match=r'module_3 \(i2c-3, mux 0x71 channel 1, address '
                                            r'0x69\): no answer'):
        ImuDriverNode(open_smbus=lambda number: bus, sleep=no_wait,
                      parameter_overrides=i2c_parameters())


@pytest.mark.parametrize('overrides, message', [
    ([Parameter('i2c_channels', value=[0, 1, 2])], r'i2c_channels: one entry, or one per '
                                                   r'module \(5: modules 0..4\), got 3'),
    ([Parameter('axis_maps', value=['+x+y+z', '+y+x+z', '+x+y+z', '+x+y+z', '+x+y+z'])],
     r'axis_maps\[1\]: .*mirrors'),
    ([Parameter('dlpf_hz', value=184)], 'dlpf_hz: 184 Hz aliases at sample_rate_hz 100.0'),
    ([Parameter('bus', value='can')], "bus: 'i2c' or 'spi', got 'can'"),
    ([Parameter('i2c_channels', value=[0, 1, 2, 1, 3]), Parameter('i2c_addresses', value=[0x68])],
     'i2c_channels, i2c_addresses: modules 1 and 3 are both at channel 1, address 0x68'),
    ([Parameter('bus', value='spi'), Parameter('spi_devices', value=['0.0', '0.0', '1.0',
                                                                     '1.1', '1.2'])],
     'spi_devices: one chip select per module'),
])
def test_bad_parameters_are_refused_naming_them(ros, overrides, message):
    _, add = ros
    _, bus = i2c_rig(NUM_MODULES)
    with pytest.raises(Mpu9250Error, match=message):
        ImuDriverNode(open_smbus=lambda number: bus, open_spidev=lambda *args: FakeSpiDev(),
                      sleep=no_wait, parameter_overrides=i2c_parameters()[:1] + overrides)
