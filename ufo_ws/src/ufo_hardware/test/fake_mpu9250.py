"""A register-level model of the MPU-9250 and fake I2C (with a TCA9548A) and SPI buses for it.

The model follows InvenSense RM-MPU-9250A-00 ("MPU-9250 Register Map and Descriptions", rev
1.6) on its own, with its own tables, so the driver's scaling is checked against the datasheet
and not against itself:
- 128 registers, reset value 0x00 except PWR_MGMT_1 (0x6B) = 0x01 and WHO_AM_I (0x75) = 0x71
  (section 3, below Table 1); H_RESET (PWR_MGMT_1 bit 7) restores them and clears itself;
- a new sample (:meth:`FakeMpu9250.sample`) encodes the true rate and specific force with the
  full scale of GYRO_CONFIG / ACCEL_CONFIG bits 4:3 as big-endian two's complement, clipped to
  16 bits, into 0x3B..0x48, and sets INT_STATUS bit 0, which a read of INT_STATUS clears;
  with SLEEP (PWR_MGMT_1 bit 6) set the chip takes no samples;
- reads and writes auto-increment; data registers, INT_STATUS and WHO_AM_I are read-only.
The buses behave as smbus2 and spidev do: a chip that does not acknowledge raises
OSError(EREMOTEIO), and an SPI bus with no chip reads 0x00.
"""

import errno
import math
import struct

import numpy as np
from ufo_common.core.constants import STANDARD_GRAVITY

RESET_VALUES = {0x6B: 0x01, 0x75: 0x71}
READ_ONLY = set(range(0x3A, 0x49)) | {0x75}
GYRO_LSB_PER_DPS = (131.0, 65.5, 32.8, 16.4)          # by GYRO_FS_SEL
ACCEL_LSB_PER_G = (16384.0, 8192.0, 4096.0, 2048.0)   # by ACCEL_FS_SEL
G = STANDARD_GRAVITY                                  # m/s^2 per g, the datasheet's unit


def _nack() -> OSError:
    return OSError(errno.EREMOTEIO, 'Remote I/O error')


class FakeMpu9250:
    """One chip. ``registers`` is its register file; ``writes`` logs every (register, value)
    written. Set the truth with :meth:`sample` (chip frame: rad/s, m/s^2, deg C)."""

    def __init__(self, who_am_i: int = 0x71):
        self.who_am_i = who_am_i
        self.writes = []
        self.registers = bytearray(128)
        self.reset()

    def reset(self) -> None:
        self.registers[:] = bytes(128)
        for register, value in RESET_VALUES.items():
            self.registers[register] = value
        self.registers[0x75] = self.who_am_i

    @property
    def asleep(self) -> bool:
        return bool(self.registers[0x6B] & 0x40)

    def sample(self, gyro_rad_s=(0.0, 0.0, 0.0), accel_m_s2=(0.0, 0.0, G),
               temperature_c: float = 21.0) -> None:
        """Take one sample of the given truth into the data registers (not while asleep)."""
        if self.asleep:
            return
        gyro_lsb = GYRO_LSB_PER_DPS[(self.registers[0x1B] >> 3) & 0x3]
        accel_lsb = ACCEL_LSB_PER_G[(self.registers[0x1C] >> 3) & 0x3]
        accel = [a / G * accel_lsb for a in accel_m_s2]
        temp = [(temperature_c - 21.0) * 333.87]
        gyro = [math.degrees(w) * gyro_lsb for w in gyro_rad_s]
        raw = [int(np.clip(round(v), -32768, 32767)) for v in accel + temp + gyro]
        self.registers[0x3B:0x49] = struct.pack('>7h', *raw)
        self.registers[0x3A] |= 0x01

    def read(self, register: int, length: int) -> bytes:
        if not (0 <= register and register + length <= 128):
            raise OSError(errno.EIO, f'read past the register file: 0x{register:02x}+{length}')
        data = bytes(self.registers[register:register + length])
        if register <= 0x3A < register + length:
            self.registers[0x3A] &= ~0x01 & 0xFF
        return data

    def write(self, register: int, values) -> None:
        for offset, value in enumerate(values):
            address = register + offset
            self.writes.append((address, value))
            if address == 0x6B and value & 0x80:
                self.reset()
            elif address not in READ_ONLY:
                self.registers[address] = value


class FakeI2cBus:
    """An smbus2 SMBus stand-in with a TCA9548A at ``mux_address``: ``channels`` maps a mux
    channel to {I2C address: FakeMpu9250}. Only chips on a selected channel acknowledge.
    ``fail_reads``: the next reads that raise OSError (a glitch), counted down."""

    def __init__(self, channels: dict, mux_address: int = 0x70):
        self.channels = channels
        self.mux_address = mux_address
        self.mux_mask = 0
        self.mux_writes = 0
        self.fail_reads = 0

    def _chip(self, address: int) -> FakeMpu9250:
        found = [chips[address] for channel, chips in self.channels.items()
                 if self.mux_mask & (1 << channel) and address in chips]
        if len(found) != 1:      # none: no ACK; two: both drive the bus
            raise _nack() if not found else OSError(errno.EIO, 'bus contention')
        return found[0]

    def write_byte(self, address: int, value: int) -> None:
        if address != self.mux_address:
            raise _nack()
        self.mux_mask = value
        self.mux_writes += 1

    def read_i2c_block_data(self, address: int, register: int, length: int) -> list:
        if length > 32:
            raise ValueError('Desired block length over 32 bytes')
        if self.fail_reads:
            self.fail_reads -= 1
            raise _nack()
        return list(self._chip(address).read(register, length))

    def write_byte_data(self, address: int, register: int, value: int) -> None:
        self._chip(address).write(register, [value])


class FakeSpiDev:
    """A spidev SpiDev stand-in with ``chip`` on its chip select (None: nothing connected, MISO
    reads 0x00). The first byte of a transfer is the register, bit 7 set for a read."""

    def __init__(self, chip=None):
        self.chip = chip
        self.mode = 0
        self.max_speed_hz = 0
        self.transfers = 0

    def xfer2(self, data: list) -> list:
        self.transfers += 1
        register, payload = data[0] & 0x7F, data[1:]
        if self.chip is None:
            return [0] * len(data)
        if data[0] & 0x80:
            return [0] + list(self.chip.read(register, len(payload)))
        self.chip.write(register, payload)
        return [0] * len(data)
