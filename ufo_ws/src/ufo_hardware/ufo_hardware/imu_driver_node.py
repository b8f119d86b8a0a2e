"""imu_driver: reads the N+1 module MPU-9250s on the Pi and publishes /ufo/module_<i>/imu.

Thin node around ufo_hardware.core.mpu9250: at start it probes and configures every chip (a
chip that does not answer, is not an MPU-9250 or does not keep its settings stops the node with
one line naming the module and its bus); then one timer at ``sample_rate_hz`` reads every chip
in turn and publishes its sample in the module frame (sensor_msgs/Imu without orientation,
frame_id ``module_<i>``).

All samples of one poll carry one stamp, the poll's start: the chips run on their own clocks, so
each holds its newest sample, taken at most one period earlier, and one stamp lets the
imu_aggregator put the poll into one set. A chip with no new sample since the previous poll
republishes its newest one for up to ``max_repeated_polls`` polls (a sample-clock drift of a few
per mille makes that happen now and then) and is skipped after that. Read errors, repeats, skips
and saturated samples are counted per module on /diagnostics once a second.

Buses: ``bus:=i2c``: a TCA9548A on /dev/i2c-<i2c_bus> at ``mux_address``; module i at
``i2c_addresses[i]`` on mux channel ``i2c_channels[i]``. ``bus:=spi``: module i on
/dev/spidev<B>.<D> for ``spi_devices[i]`` = 'B.D'. smbus2 and spidev are imported only then.
"""

import time
from dataclasses import dataclass
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import Imu

from ufo_hardware.core.mpu9250 import (I2cMuxBus, Mpu9250, Mpu9250Config, Mpu9250Error,
                                         SpiBus, Tca9548a, open_smbus, open_spidev,
                                         parse_axis_map, parse_spi_device, per_module)
from ufo_common.core.parameters import parameter
from ufo_common.node_support import RELIABILITY, declare_config, run_node
from ufo_common.qos import topic_qos
from ufo_common.topics import DEFAULT_NAMESPACE, DIAGNOSTICS, module_imu

COUNTERS = ('read_errors', 'repeated', 'skipped', 'saturated')


_CHIP = Mpu9250Config()


@dataclass(frozen=True)
class ImuDriverConfig:
    """The imu_driver's parameters, read-only: the chips are probed and configured once at
    start-up (a runtime change is refused by name; restart the driver). The chip defaults are
    Mpu9250Config's."""
    num_propelling_modules: int = parameter(
        4, low=0, high=32, read_only=True,
        description='N: propelling modules; the driver reads N+1 chips (module 0 = control '
                    'module)')
    bus: str = parameter('i2c', read_only=True,
                         description='i2c (chips behind a TCA9548A multiplexer) or spi (one chip '
                                     'select each)')
    i2c_bus: int = parameter(1, low=0, high=31, read_only=True,
                             description="I2C bus number: /dev/i2c-<n> (the Pi's GPIO 2 / 3: 1)")
    mux_address: int = parameter(0x70, low=0x70, high=0x77, read_only=True,
                                 description='TCA9548A address (0x70..0x77 = 112..119; A2..A0 '
                                             'low: 112)')
    i2c_channels: tuple = parameter((0, 1, 2, 3, 4), read_only=True,
                                    description='mux channel 0..7 of module 0..N, one per module')
    i2c_addresses: tuple = parameter(
        (0x68,), read_only=True,
        description='I2C address of each module chip, 104 (0x68, AD0 low) or 105 (0x69, AD0 '
                    'high, two chips on one channel); one entry applies to all')
    spi_devices: tuple = parameter(('0.0', '0.1', '1.0', '1.1', '1.2'), read_only=True,
                                   description="'BUS.CS' of /dev/spidevBUS.CS for module 0..N, "
                                               "one per module")
    spi_speed_hz: int = parameter(
        1_000_000, unit='Hz', low=100_000, high=1_000_000, read_only=True,
        description='SPI clock (the MPU-9250 takes at most 1 MHz for its configuration '
                    'registers)')
    gyro_range_dps: int = parameter(_CHIP.gyro_range_dps, read_only=True,
                                    description='gyro full scale: 250, 500, 1000 or 2000 deg/s')
    accel_range_g: int = parameter(_CHIP.accel_range_g, read_only=True,
                                   description='accelerometer full scale: 2, 4, 8 or 16 g')
    dlpf_hz: int = parameter(
        _CHIP.dlpf_hz, read_only=True,
        description='gyro low-pass bandwidth: 184, 92, 41, 20, 10 or 5 Hz (the accelerometer '
                    'gets the matching 218.1, 99, 44.8, 21.2, 10.2 or 5.05 Hz)')
    sample_rate_hz: float = parameter(
        _CHIP.sample_rate_hz, unit='Hz', low=10.0, high=1000.0, read_only=True,
        description="sample and publish rate: 1000 / (1 + d) Hz, d integer, at least 2 x "
                    "dlpf_hz (the imu_aggregator's 10 ms tick)")
    axis_maps: tuple = parameter(
        ('+x+y+z',), read_only=True,
        description="chip axes that the module's x, y, z are, e.g. '-y+x+z' (a signed "
                    "permutation, det +1); one entry applies to all")
    max_repeated_polls: int = parameter(
        1, low=0, high=10, read_only=True,
        description='polls in a row a chip without a new sample republishes its newest one')
    reliability: str = parameter('best_effort', choices=tuple(RELIABILITY), read_only=True,
                                 description='QoS reliability of the publishers')


class ImuDriverNode(Node):
    """``open_smbus(bus_number)`` and ``open_spidev(bus, device, speed_hz)`` open the real buses;
    tests pass fakes. ``sleep(seconds)`` waits after each chip's reset."""

    def __init__(self, open_smbus: Callable = open_smbus, open_spidev: Callable = open_spidev,
                 sleep: Callable = time.sleep, **kwargs):
        super().__init__('imu_driver', namespace=kwargs.pop('namespace', DEFAULT_NAMESPACE),
                         **kwargs)
        declare_config(self, ImuDriverConfig)

        def value(name):
            return self.get_parameter(name).value

        num_modules = value('num_propelling_modules') + 1
        config = Mpu9250Config(value('gyro_range_dps'), value('accel_range_g'), value('dlpf_hz'),
                               value('sample_rate_hz'))
        axis_maps = [parse_axis_map(text, f'axis_maps[{i}]') for i, text in
                     enumerate(per_module(value('axis_maps'), num_modules, 'axis_maps'))]
        buses = self._open_buses(value, num_modules, open_smbus, open_spidev)
        self._drivers = [Mpu9250(bus, config, axis_map, f'module_{i}', sleep)
                         for i, (bus, axis_map) in enumerate(zip(buses, axis_maps))]
        for driver in self._drivers:
            driver.probe()
            driver.configure()
        self._max_repeated = value('max_repeated_polls')
        gyro_variance, accel_variance = config.noise_variances()
        self._template = Imu()
        self._template.orientation_covariance[0] = -1.0    # no orientation
        self._template.angular_velocity_covariance[0::4] = [gyro_variance] * 3
        self._template.linear_acceleration_covariance[0::4] = [accel_variance] * 3
        self._pubs = [self.create_publisher(Imu, module_imu(i).name,
                                            topic_qos(module_imu(i), value('reliability')))
                      for i in range(num_modules)]
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS.name,
                                               topic_qos(DIAGNOSTICS))
        self.counts = [dict.fromkeys(COUNTERS, 0) for _ in range(num_modules)]
        self._temperatures = [float('nan')] * num_modules
        self.create_timer(1.0 / config.sample_rate_hz, self._poll)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f'{num_modules} MPU-9250s on {value("bus")}: {config.gyro_range_dps} deg/s, '
            f'{config.accel_range_g} g, DLPF {config.dlpf_hz} Hz, {config.sample_rate_hz} Hz')

    def _open_buses(self, value, num_modules, open_smbus, open_spidev) -> list:
        if value('bus') == 'i2c':
            channels = per_module(value('i2c_channels'), num_modules, 'i2c_channels')
            addresses = per_module(value('i2c_addresses'), num_modules, 'i2c_addresses')
            places = list(zip(channels, addresses))
            for module_id, place in enumerate(places):
                if places.index(place) != module_id:     # two chips would answer at once
                    raise Mpu9250Error(
                        f'i2c_channels, i2c_addresses: modules {places.index(place)} and '
                        f'{module_id} are both at channel {place[0]}, address 0x{place[1]:02x}')
            mux = Tca9548a(open_smbus(value('i2c_bus')), value('mux_address'),
                           f'i2c-{value("i2c_bus")}')
            return [I2cMuxBus(mux, channel, address)
                    for channel, address in zip(channels, addresses)]
        if value('bus') == 'spi':
            devices = [parse_spi_device(text, f'spi_devices[{i}]') for i, text in
                       enumerate(per_module(value('spi_devices'), num_modules, 'spi_devices'))]
            if len(set(devices)) < len(devices):
                raise Mpu9250Error(f'spi_devices: one chip select per module, got '
                                   f'{value("spi_devices")}')
            return [SpiBus(open_spidev(bus, device, value('spi_speed_hz')),
                           f'spidev{bus}.{device}') for bus, device in devices]
        raise Mpu9250Error(f"bus: 'i2c' or 'spi', got {value('bus')!r}")

    def _poll(self) -> None:
        stamp = self.get_clock().now().to_msg()
        for module_id, driver in enumerate(self._drivers):
            counts = self.counts[module_id]
            try:
                sample = driver.read_sample()
            except OSError as err:
                counts['read_errors'] += 1
                self.get_logger().warning(f'module_{module_id}: read failed ({err})',
                                          throttle_duration_sec=2.0)
                continue
            self._temperatures[module_id] = sample.temperature_c
            if sample.saturated:
                counts['saturated'] += 1
                self.get_logger().warning(f'module_{module_id}: at the end of its range (raise '
                                          f'gyro_range_dps or accel_range_g)',
                                          throttle_duration_sec=2.0)
            if driver.stale_polls > self._max_repeated:
                counts['skipped'] += 1
                self.get_logger().warning(f'module_{module_id}: no new sample for '
                                          f'{driver.stale_polls} polls (chip asleep or reset?)',
                                          throttle_duration_sec=2.0)
                continue
            if not sample.fresh:
                counts['repeated'] += 1
            msg = Imu(orientation_covariance=self._template.orientation_covariance,
                      angular_velocity_covariance=self._template.angular_velocity_covariance,
                      linear_acceleration_covariance=(
                          self._template.linear_acceleration_covariance))
            msg.header.stamp = stamp
            msg.header.frame_id = f'module_{module_id}'
            msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = \
                sample.gyro.tolist()
            msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = \
                sample.accel.tolist()
            self._pubs[module_id].publish(msg)

    def _publish_diagnostics(self) -> None:
        diag = DiagnosticArray()
        diag.header.stamp = self.get_clock().now().to_msg()
        for module_id, (driver, counts) in enumerate(zip(self._drivers, self.counts)):
            troubled = counts['read_errors'] or counts['skipped'] or counts['saturated']
            status = DiagnosticStatus(
                level=DiagnosticStatus.WARN if troubled else DiagnosticStatus.OK,
                name=f'ufo/imu_driver/module_{module_id}', hardware_id=driver.bus.description,
                message=f'{driver.samples} reads, ' + ', '.join(
                    f'{count} {name}' for name, count in counts.items()))
            status.values = [KeyValue(key='reads', value=str(driver.samples)),
                             KeyValue(key='temperature_c',
                                      value=f'{self._temperatures[module_id]:.1f}')] + [
                KeyValue(key=name, value=str(count)) for name, count in counts.items()]
            diag.status.append(status)
        self._diag_pub.publish(diag)


def main(args=None):
    run_node('imu_driver', ImuDriverNode, args)


if __name__ == '__main__':
    main()
