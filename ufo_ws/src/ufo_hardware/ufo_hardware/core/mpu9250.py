"""MPU-9250 accelerometer and gyroscope: register map, configuration, decoding and the buses.

ROS-free core of the imu_driver node. Register addresses, bit fields, reset values and
sensitivities are those of the InvenSense documents RM-MPU-9250A-00 ("MPU-9250 Register Map and
Descriptions", rev 1.6) and PS-MPU-9250A-01 ("MPU-9250 Product Specification", rev 1.1); section
numbers below refer to them. The magnetometer (AK8963) is not used.

Frames: the chip frame is the sensor's x, y, z as printed on the package; the module frame is the
module's IMU frame of docs/architecture.md (x from the mount to the rotor, z up along the rotor
axis). ``axis_map`` (3, 3) takes chip-frame vectors to the module frame: v_module = M v_chip.
Units: rad/s, m/s^2, degrees Celsius; the datasheet's g is standard gravity, 9.80665 m/s^2.

Buses: every bus object has ``read_registers(register, length) -> bytes``,
``write_register(register, value)``, ``interface`` ('i2c' or 'spi') and ``description`` (for
messages). :class:`I2cMuxBus` reaches a chip behind a TCA9548A multiplexer through an smbus2
``SMBus``-like object; :class:`SpiBus` reaches it through a ``spidev.SpiDev``-like object. Both
take the bus object from the caller, so tests pass a fake. smbus2 and spidev are imported only by
:func:`open_smbus` and :func:`open_spidev`, when a real bus is opened.
"""

import math
import struct
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from ufo_common.core.constants import STANDARD_GRAVITY

# Register addresses (RM-MPU-9250A-00, section 3, Table 1).
SMPLRT_DIV = 0x19
CONFIG = 0x1A
GYRO_CONFIG = 0x1B
ACCEL_CONFIG = 0x1C
ACCEL_CONFIG2 = 0x1D
INT_PIN_CFG = 0x37
INT_ENABLE = 0x38
INT_STATUS = 0x3A
ACCEL_XOUT_H = 0x3B
TEMP_OUT_H = 0x41
GYRO_XOUT_H = 0x43
USER_CTRL = 0x6A
PWR_MGMT_1 = 0x6B
PWR_MGMT_2 = 0x6C
WHO_AM_I = 0x75

REGISTER_NAMES = {SMPLRT_DIV: 'SMPLRT_DIV', CONFIG: 'CONFIG', GYRO_CONFIG: 'GYRO_CONFIG',
                  ACCEL_CONFIG: 'ACCEL_CONFIG', ACCEL_CONFIG2: 'ACCEL_CONFIG2',
                  USER_CTRL: 'USER_CTRL', PWR_MGMT_1: 'PWR_MGMT_1', PWR_MGMT_2: 'PWR_MGMT_2'}

WHO_AM_I_MPU9250 = 0x71                       # section 4.38
# Other answers seen in the field, named in the probe's message.
OTHER_DEVICE_IDS = {0x68: 'an MPU-6050/MPU-9150', 0x70: 'an MPU-6500', 0x73: 'an MPU-9255',
                    0x00: 'nothing (bus reads 0x00: check wiring and chip select)',
                    0xFF: 'nothing (bus reads 0xFF: check wiring and chip select)'}

PWR_MGMT_1_H_RESET = 0x80                     # section 4.34: reset all registers, self-clearing
PWR_MGMT_1_SLEEP = 0x40
PWR_MGMT_1_CLKSEL_AUTO = 0x01                 # best available clock (PLL once the gyro runs)
USER_CTRL_I2C_IF_DIS = 0x10                   # section 4.33: SPI only
INT_STATUS_RAW_DATA_RDY = 0x01                # section 4.19: cleared by reading INT_STATUS
RESET_SETTLE_S = 0.1                          # start-up time after a reset (PS, Table 1: 100 ms)

DATA_LENGTH = 14                              # ACCEL_XOUT_H (0x3B) .. GYRO_ZOUT_L (0x48)
BURST_LENGTH = 1 + DATA_LENGTH                # INT_STATUS (0x3A) and the data, one burst
RAW_MIN, RAW_MAX = -32768, 32767              # 16-bit two's complement: saturated at the edges

# Full-scale ranges and sensitivities (PS, Tables 1 and 2; RM sections 4.6 and 4.7).
GYRO_SENSITIVITY_LSB_PER_DPS = {250: 131.0, 500: 65.5, 1000: 32.8, 2000: 16.4}
ACCEL_SENSITIVITY_LSB_PER_G = {2: 16384.0, 4: 8192.0, 8: 4096.0, 16: 2048.0}
GYRO_FS_SEL = {250: 0, 500: 1, 1000: 2, 2000: 3}
ACCEL_FS_SEL = {2: 0, 4: 1, 8: 2, 16: 3}
TEMP_SENSITIVITY_LSB_PER_C = 333.87           # RM section 4.18: T = TEMP_OUT / 333.87 + 21
TEMP_OFFSET_C = 21.0

# Digital low-pass filters with FCHOICE = 0b11 (RM sections 4.5 and 4.8): DLPF_CFG 1..6 run at
# the 1 kHz internal rate, the only settings where SMPLRT_DIV applies. The accelerometer gets
# the same setting number (A_DLPF_CFG).
DLPF_CFG_BY_GYRO_HZ = {184: 1, 92: 2, 41: 3, 20: 4, 10: 5, 5: 6}
ACCEL_BANDWIDTH_HZ_BY_DLPF_CFG = {1: 218.1, 2: 99.0, 3: 44.8, 4: 21.2, 5: 10.2, 6: 5.05}
INTERNAL_SAMPLE_RATE_HZ = 1000.0              # sample rate = 1 kHz / (1 + SMPLRT_DIV)

# Noise spectral densities (PS, Tables 1 and 2): gyro 0.01 dps/sqrt(Hz), accel 300 ug/sqrt(Hz).
GYRO_NOISE_DENSITY_RAD_S = math.radians(0.01)
ACCEL_NOISE_DENSITY_M_S2 = 300e-6 * STANDARD_GRAVITY

TCA9548A_ADDRESSES = range(0x70, 0x78)        # A2..A0 strapping
MPU9250_I2C_ADDRESSES = (0x68, 0x69)          # AD0 low / high
SPI_READ = 0x80                               # SPI: bit 7 of the first byte set = read


class Mpu9250Error(ValueError):
    """A bad setting or a chip that cannot be used; the message names the parameter or module."""


class Mpu9250ConfigError(Mpu9250Error):
    """A configuration value the chip does not offer; the message lists the allowed values."""


class ImuProbeError(Mpu9250Error):
    """A module's chip does not answer, is not an MPU-9250 or does not keep its configuration."""


class ImuBusError(Mpu9250Error):
    """A bus cannot be opened (device file missing, no permission, library not installed)."""


def _allowed(values) -> str:
    return ', '.join(str(v) for v in values)


def _choose(table: dict, value, name: str, unit: str):
    """table[value] for a numeric value equal to a key, else Mpu9250ConfigError naming it."""
    for key, entry in table.items():
        if isinstance(value, (int, float, np.integer, np.floating)) and value == key:
            return entry
    raise Mpu9250ConfigError(f'{name}: one of {_allowed(table)} {unit}, got {value!r}')


@dataclass(frozen=True)
class Mpu9250Config:
    """Measurement settings of one chip.

    gyro_range_dps: full scale, one of 250, 500, 1000, 2000 deg/s.
    accel_range_g: full scale, one of 2, 4, 8, 16 g.
    dlpf_hz: gyro low-pass bandwidth, one of 184, 92, 41, 20, 10, 5 Hz; the accelerometer's
        filter gets the same setting number (bandwidth ``accel_dlpf_hz``).
    sample_rate_hz: 1000 / (1 + d) Hz for an integer d in 0..255, at least twice dlpf_hz (a
        lower rate aliases what the filter passes).
    Raises Mpu9250ConfigError naming the field and the allowed values.
    """
    gyro_range_dps: int = 1000
    accel_range_g: int = 8
    dlpf_hz: int = 41
    sample_rate_hz: float = 100.0

    def __post_init__(self):
        # each of these raises on a value the chip does not offer
        _register_fields = (self.gyro_fs_sel, self.accel_fs_sel, self.dlpf_cfg,
                            self.sample_rate_divider)
        if self.sample_rate_hz < 2.0 * self.dlpf_hz:
            passing = [hz for hz in DLPF_CFG_BY_GYRO_HZ if 2 * hz <= self.sample_rate_hz]
            fix = (f'at most half the rate: one of {_allowed(passing)}' if passing else
                   f'raise sample_rate_hz to at least {2 * min(DLPF_CFG_BY_GYRO_HZ)} Hz')
            raise Mpu9250ConfigError(f'dlpf_hz: {self.dlpf_hz} Hz aliases at sample_rate_hz '
                                     f'{self.sample_rate_hz} Hz ({fix})')

    @property
    def gyro_fs_sel(self) -> int:
        """GYRO_FS_SEL, bits 4:3 of GYRO_CONFIG."""
        return _choose(GYRO_FS_SEL, self.gyro_range_dps, 'gyro_range_dps', 'deg/s')

    @property
    def accel_fs_sel(self) -> int:
        """ACCEL_FS_SEL, bits 4:3 of ACCEL_CONFIG."""
        return _choose(ACCEL_FS_SEL, self.accel_range_g, 'accel_range_g', 'g')

    @property
    def dlpf_cfg(self) -> int:
        """DLPF_CFG of CONFIG (and A_DLPF_CFG of ACCEL_CONFIG2)."""
        return _choose(DLPF_CFG_BY_GYRO_HZ, self.dlpf_hz, 'dlpf_hz', 'Hz')

    @property
    def sample_rate_divider(self) -> int:
        """SMPLRT_DIV d with sample_rate_hz = 1000 / (1 + d)."""
        rate = self.sample_rate_hz
        if isinstance(rate, (int, float, np.integer, np.floating)) and math.isfinite(rate) \
                and rate > 0.0:
            divider = round(INTERNAL_SAMPLE_RATE_HZ / rate) - 1
            if 0 <= divider <= 255 and math.isclose(
                    INTERNAL_SAMPLE_RATE_HZ / (1 + divider), rate, rel_tol=1e-9):
                return divider
        raise Mpu9250ConfigError(
            f'sample_rate_hz: 1000 / (1 + d) Hz for an integer d in 0..255 (e.g. 1000, 500, '
            f'250, 200, 125, 100, 50), got {rate!r}')

    @property
    def accel_dlpf_hz(self) -> float:
        """Accelerometer low-pass bandwidth, Hz."""
        return ACCEL_BANDWIDTH_HZ_BY_DLPF_CFG[self.dlpf_cfg]

    @property
    def gyro_scale(self) -> float:
        """rad/s per LSB."""
        return math.radians(1.0 / GYRO_SENSITIVITY_LSB_PER_DPS[self.gyro_range_dps])

    @property
    def accel_scale(self) -> float:
        """m/s^2 per LSB."""
        return STANDARD_GRAVITY / ACCEL_SENSITIVITY_LSB_PER_G[self.accel_range_g]

    def noise_variances(self) -> tuple:
        """(gyro (rad/s)^2, accel (m/s^2)^2) per sample and axis: the datasheet's noise
        densities squared times the filter bandwidths."""
        return (GYRO_NOISE_DENSITY_RAD_S ** 2 * self.dlpf_hz,
                ACCEL_NOISE_DENSITY_M_S2 ** 2 * self.accel_dlpf_hz)

    def registers(self) -> tuple:
        """((register, value), ...) to write after a reset, in order; the chip keeps FCHOICE
        0b11 (GYRO_CONFIG bits 1:0 and ACCEL_CONFIG2 bit 3 zero) so both filters apply."""
        return ((PWR_MGMT_1, PWR_MGMT_1_CLKSEL_AUTO),   # awake, PLL clock
                (PWR_MGMT_2, 0x00),                      # every axis on
                (CONFIG, self.dlpf_cfg),
                (GYRO_CONFIG, self.gyro_fs_sel << 3),
                (ACCEL_CONFIG, self.accel_fs_sel << 3),
                (ACCEL_CONFIG2, self.dlpf_cfg),
                (SMPLRT_DIV, self.sample_rate_divider))


def parse_axis_map(text: str, name: str = 'axis_map') -> np.ndarray:
    """The (3, 3) signed permutation M (v_module = M v_chip) written as the chip axes that the
    module's x, y and z are, e.g. '+x+y+z' (identity) or '-y+x+z' (module x = chip -y, module
    y = chip x). It must be a rotation (det +1: both frames are right-handed). Mpu9250Error
    naming ``name`` otherwise."""
    if not isinstance(text, str) or len(text) != 6:
        raise Mpu9250Error(f"{name}: three signed chip axes such as '+x+y+z', got {text!r}")
    matrix = np.zeros((3, 3))
    for row in range(3):
        sign, axis = text[2 * row], text[2 * row + 1].lower()
        if sign not in '+-' or axis not in 'xyz':
            raise Mpu9250Error(f"{name}: three signed chip axes such as '+x+y+z', got {text!r}")
        matrix[row, 'xyz'.index(axis)] = 1.0 if sign == '+' else -1.0
    if sorted(np.flatnonzero(matrix) % 3) != [0, 1, 2]:
        raise Mpu9250Error(f'{name}: each chip axis once, got {text!r}')
    if np.linalg.det(matrix) < 0.0:
        raise Mpu9250Error(f'{name}: {text!r} mirrors the frame (det -1); flip one sign')
    return matrix


@dataclass(frozen=True, eq=False)
class ImuSample:
    """One reading, module frame: gyro (3,) rad/s, accel (3,) m/s^2 (specific force, about +9.81
    on the up axis at rest), temperature_c deg C; gyro_saturated and accel_saturated (3,) bool,
    per module axis, true where the raw value sat at the end of the range (the value is then a
    lower bound); fresh: the chip had a new sample since the previous read (RAW_DATA_RDY)."""
    gyro: np.ndarray
    accel: np.ndarray
    temperature_c: float
    gyro_saturated: np.ndarray
    accel_saturated: np.ndarray
    fresh: bool

    @property
    def saturated(self) -> bool:
        """Any axis of either sensor at the end of its range."""
        return bool(self.gyro_saturated.any() or self.accel_saturated.any())


def decode_burst(data: bytes, config: Mpu9250Config, axis_map: np.ndarray,
                 fresh: bool = True) -> ImuSample:
    """ImuSample from the 14 bytes ACCEL_XOUT_H .. GYRO_ZOUT_L (big-endian two's complement:
    accel x, y, z, temperature, gyro x, y, z), scaled by ``config``'s ranges and mapped to the
    module frame by ``axis_map`` (3, 3). Mpu9250Error on a wrong length."""
    if len(data) != DATA_LENGTH:
        raise Mpu9250Error(f'data: {DATA_LENGTH} bytes from ACCEL_XOUT_H, got {len(data)}')
    raw = np.array(struct.unpack('>7h', bytes(data)), dtype=float)
    raw_accel, raw_temp, raw_gyro = raw[0:3], raw[3], raw[4:7]
    permutation = np.abs(axis_map) > 0.5
    return ImuSample(
        gyro=axis_map @ (raw_gyro * config.gyro_scale),
        accel=axis_map @ (raw_accel * config.accel_scale),
        temperature_c=float(raw_temp / TEMP_SENSITIVITY_LSB_PER_C + TEMP_OFFSET_C),
        gyro_saturated=permutation @ _at_edge(raw_gyro),
        accel_saturated=permutation @ _at_edge(raw_accel),
        fresh=fresh)


def _at_edge(raw: np.ndarray) -> np.ndarray:
    return (raw <= RAW_MIN) | (raw >= RAW_MAX)


class Tca9548a:
    """TCA9548A I2C multiplexer at ``address`` (0x70..0x77) on an smbus2 ``SMBus``-like ``smbus``.
    Its one control register is written with a plain byte: bit k connects channel k. The last
    selection is remembered, so reading one chip after another on one channel costs nothing."""

    def __init__(self, smbus, address: int = 0x70, bus_name: str = 'i2c'):
        if address not in TCA9548A_ADDRESSES:
            raise Mpu9250Error(f'mux_address: 0x70..0x77 (112..119), got {address!r}')
        self.smbus = smbus
        self.address = int(address)
        self.bus_name = bus_name
        self._selected = None

    def select(self, channel: int) -> None:
        """Connect channel 0..7 alone; OSError from the bus if the mux does not answer."""
        if channel == self._selected:
            return
        self._selected = None
        self.smbus.write_byte(self.address, 1 << channel)
        self._selected = channel


class I2cMuxBus:
    """One MPU-9250 at I2C ``address`` (0x68 or 0x69) on ``channel`` (0..7) of ``mux``."""
    interface = 'i2c'

    def __init__(self, mux: Tca9548a, channel: int, address: int = 0x68):
        if not isinstance(channel, (int, np.integer)) or not 0 <= channel <= 7:
            raise Mpu9250Error(f'i2c_channels: 0..7 (TCA9548A), got {channel!r}')
        if address not in MPU9250_I2C_ADDRESSES:
            raise Mpu9250Error(f'i2c_addresses: 0x68 or 0x69 (104 or 105), got {address!r}')
        self.mux = mux
        self.channel = int(channel)
        self.address = int(address)
        self.description = (f'{mux.bus_name}, mux 0x{mux.address:02x} channel {channel}, '
                            f'address 0x{address:02x}')

    def read_registers(self, register: int, length: int) -> bytes:
        """``length`` (<= 32) bytes from ``register`` on, auto-incrementing."""
        self.mux.select(self.channel)
        return bytes(self.mux.smbus.read_i2c_block_data(self.address, register, length))

    def write_register(self, register: int, value: int) -> None:
        self.mux.select(self.channel)
        self.mux.smbus.write_byte_data(self.address, register, value)


class SpiBus:
    """One MPU-9250 on an opened spidev ``SpiDev``-like ``spi`` (mode 0 or 3, <= 1 MHz for the
    configuration registers). A transfer's first byte is the register, with bit 7 set to read."""
    interface = 'spi'

    def __init__(self, spi, description: str = 'spi'):
        self.spi = spi
        self.description = description

    def read_registers(self, register: int, length: int) -> bytes:
        """``length`` bytes from ``register`` on, auto-incrementing."""
        reply = self.spi.xfer2([register | SPI_READ] + [0] * length)
        return bytes(reply[1:])

    def write_register(self, register: int, value: int) -> None:
        self.spi.xfer2([register & 0x7F, value])


class Mpu9250:
    """One module's MPU-9250 on ``bus``: :meth:`probe`, :meth:`configure`, then
    :meth:`read_sample` at the sample rate.

    config: Mpu9250Config. axis_map: (3, 3) chip -> module frame (see :func:`parse_axis_map`).
    name: how messages name the module, e.g. 'module_3'. sleep: called with seconds to wait
    after the reset. Counters: ``samples``, ``stale_reads`` (no new data since the previous read),
    ``saturated_samples``; ``stale_polls`` is the current run of stale reads.
    """

    def __init__(self, bus, config: Mpu9250Config, axis_map=None, name: str = 'imu',
                 sleep: Callable = time.sleep):
        self.bus = bus
        self.config = config
        self.axis_map = np.eye(3) if axis_map is None else np.array(axis_map, dtype=float)
        if self.axis_map.shape != (3, 3):
            raise Mpu9250Error(f'{name}: axis_map must be 3x3, got shape {self.axis_map.shape}')
        self.name = name
        self._sleep = sleep
        self.samples = 0
        self.stale_reads = 0
        self.saturated_samples = 0
        self.stale_polls = 0

    def _where(self) -> str:
        return f'{self.name} ({self.bus.description})'

    def probe(self) -> None:
        """Check WHO_AM_I; ImuProbeError naming the module and its bus if the chip does not
        answer (OSError from the bus) or answers with another id."""
        try:
            who_am_i = self.bus.read_registers(WHO_AM_I, 1)[0]
        except OSError as err:
            raise ImuProbeError(f'{self._where()}: no answer ({err}); check the wiring, the '
                                f'channel and the address') from None
        if who_am_i != WHO_AM_I_MPU9250:
            seen = OTHER_DEVICE_IDS.get(who_am_i, 'an unknown device')
            raise ImuProbeError(f'{self._where()}: WHO_AM_I reads 0x{who_am_i:02x}, expected '
                                f'0x{WHO_AM_I_MPU9250:02x} (MPU-9250); that is {seen}')

    def configure(self) -> None:
        """Reset the chip, write ``config`` (and I2C_IF_DIS on SPI), read every register back.
        ImuProbeError naming the module and the register if the chip does not keep a value."""
        try:
            self.bus.write_register(PWR_MGMT_1, PWR_MGMT_1_H_RESET)
            self._sleep(RESET_SETTLE_S)
            writes = self.config.registers()
            if self.bus.interface == 'spi':
                writes += ((USER_CTRL, USER_CTRL_I2C_IF_DIS),)
            for register, value in writes:
                self.bus.write_register(register, value)
            for register, value in writes:
                read = self.bus.read_registers(register, 1)[0]
                if read != value:
                    raise ImuProbeError(
                        f'{self._where()}: {REGISTER_NAMES[register]} reads 0x{read:02x} after '
                        f'writing 0x{value:02x}')
        except OSError as err:
            raise ImuProbeError(f'{self._where()}: lost while configuring ({err})') from None

    def read_sample(self) -> ImuSample:
        """INT_STATUS and the data registers in one burst -> ImuSample (module frame). OSError
        from the bus passes through (a glitch on a running bus is the caller's to count)."""
        burst = self.bus.read_registers(INT_STATUS, BURST_LENGTH)
        fresh = bool(burst[0] & INT_STATUS_RAW_DATA_RDY)
        sample = decode_burst(burst[1:], self.config, self.axis_map, fresh)
        self.samples += 1
        if fresh:
            self.stale_polls = 0
        else:
            self.stale_reads += 1
            self.stale_polls += 1
        if sample.saturated:
            self.saturated_samples += 1
        return sample


def open_smbus(bus_number: int):
    """smbus2.SMBus(bus_number) (/dev/i2c-<n>); ImuBusError with the fix if it cannot open."""
    try:
        import smbus2
    except ImportError:
        raise ImuBusError('bus i2c: smbus2 is not installed (pip install smbus2)') from None
    try:
        return smbus2.SMBus(bus_number)
    except (FileNotFoundError, PermissionError) as err:
        raise ImuBusError(f'i2c_bus {bus_number}: cannot open /dev/i2c-{bus_number} ({err}); '
                          f'enable I2C (dtparam=i2c_arm=on) and, in docker, pass '
                          f'--device /dev/i2c-{bus_number}') from None


def open_spidev(bus: int, device: int, speed_hz: int):
    """spidev.SpiDev opened on /dev/spidev<bus>.<device>, mode 3 at ``speed_hz``; ImuBusError
    with the fix if it cannot open."""
    try:
        import spidev
    except ImportError:
        raise ImuBusError('bus spi: spidev is not installed (pip install spidev; it builds a C '
                          'extension, Linux only)') from None
    spi = spidev.SpiDev()
    try:
        spi.open(bus, device)
    except (FileNotFoundError, PermissionError) as err:
        raise ImuBusError(f'spi_devices: cannot open /dev/spidev{bus}.{device} ({err}); enable '
                          f'SPI (dtparam=spi=on) and, in docker, pass '
                          f'--device /dev/spidev{bus}.{device}') from None
    spi.mode = 3
    spi.max_speed_hz = int(speed_hz)
    return spi


def per_module(values, count: int, name: str) -> list:
    """``values`` as a list of ``count`` entries (one per module 0..count-1); a single entry
    applies to every module. Mpu9250Error naming ``name`` for another length."""
    values = list(values)
    if len(values) == 1:
        return values * count
    if len(values) != count:
        raise Mpu9250Error(f'{name}: one entry, or one per module ({count}: modules 0..'
                           f'{count - 1}), got {len(values)}')
    return values


def parse_spi_device(text: str, name: str = 'spi_devices') -> tuple:
    """'B.D' -> (bus B, chip select D) of /dev/spidevB.D; Mpu9250Error naming ``name``."""
    bus, dot, device = str(text).partition('.')
    if not (dot and bus.isdigit() and device.isdigit()):
        raise Mpu9250Error(f"{name}: 'BUS.CS' as in /dev/spidevBUS.CS, e.g. '0.1', got {text!r}")
    return int(bus), int(device)
