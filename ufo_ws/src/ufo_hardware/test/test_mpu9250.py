"""The MPU-9250 driver core against the register-level model of fake_mpu9250 (I2C via a
TCA9548A, and SPI)."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from ufo_hardware.core import mpu9250 as reg
from ufo_hardware.core.mpu9250 import (ImuProbeError, I2cMuxBus, Mpu9250, Mpu9250Config,
                                         Mpu9250ConfigError, Mpu9250Error, SpiBus, Tca9548a,
                                         decode_burst, parse_axis_map)

sys.path.insert(0, str(Path(__file__).parent))
from fake_mpu9250 import G, FakeI2cBus, FakeMpu9250, FakeSpiDev  # noqa: E402


def no_wait(seconds):
    pass


def i2c_chip(config=Mpu9250Config(), axis_map=None, who_am_i=0x71, channel=3, address=0x68):
    chip = FakeMpu9250(who_am_i)
    bus = FakeI2cBus({channel: {address: chip}})
    driver = Mpu9250(I2cMuxBus(Tca9548a(bus, 0x70, 'i2c-1'), channel, address), config,
                     axis_map, name='module_2', sleep=no_wait)
    return chip, bus, driver


def test_reset_values_are_the_datasheets():
    chip = FakeMpu9250()
    assert chip.registers[0x6B] == 0x01 and chip.registers[0x75] == 0x71
    assert sum(chip.registers) == 0x01 + 0x71


def test_probe_and_configure_write_the_registers_of_the_settings():
    config = Mpu9250Config(gyro_range_dps=500, accel_range_g=4, dlpf_hz=20, sample_rate_hz=200)
    chip, bus, driver = i2c_chip(config)
    other = FakeMpu9250()
    bus.channels[5] = {0x68: other}
    driver.probe()
    driver.configure()
    assert bus.mux_mask == 1 << 3
    assert chip.writes[0] == (0x6B, 0x80)          # reset first
    assert chip.registers[0x6B] == 0x01            # awake, auto clock
    assert chip.registers[0x1A] == 4               # DLPF_CFG 4: gyro 20 Hz
    assert chip.registers[0x1B] == 1 << 3          # GYRO_FS_SEL 1: 500 dps, FCHOICE_b 0
    assert chip.registers[0x1C] == 1 << 3          # ACCEL_FS_SEL 1: 4 g
    assert chip.registers[0x1D] == 4               # A_DLPF_CFG 4: 21.2 Hz
    assert chip.registers[0x19] == 4               # 1 kHz / (1 + 4) = 200 Hz
    assert chip.registers[0x6A] == 0               # I2C stays enabled on I2C
    assert other.writes == []                      # the chip on another channel is untouched
    assert config.accel_dlpf_hz == 21.2


@pytest.mark.parametrize('gyro_range_dps', [250, 500, 1000, 2000])
@pytest.mark.parametrize('accel_range_g', [2, 4, 8, 16])
def test_scaling_round_trips_in_every_full_scale_range(gyro_range_dps, accel_range_g):
    chip, _, driver = i2c_chip(Mpu9250Config(gyro_range_dps, accel_range_g))
    driver.probe()
    driver.configure()
    gyro = np.radians(gyro_range_dps) * np.array([0.9, -0.5, 0.013])
    accel = accel_range_g * G * np.array([-0.97, 0.31, 0.6])
    chip.sample(gyro, accel, temperature_c=36.5)
    sample = driver.read_sample()
    gyro_lsb = math.radians(1.0 / {250: 131.0, 500: 65.5, 1000: 32.8, 2000: 16.4}[gyro_range_dps])
    accel_lsb = G / {2: 16384, 4: 8192, 8: 4096, 16: 2048}[accel_range_g]
    np.testing.assert_allclose(sample.gyro, gyro, atol=0.51 * gyro_lsb, rtol=0)
    np.testing.assert_allclose(sample.accel, accel, atol=0.51 * accel_lsb, rtol=0)
    assert sample.temperature_c == pytest.approx(36.5, abs=0.5 / 333.87)
    assert sample.fresh and not sample.saturated


def test_the_datasheet_sensitivities_exactly():
    data = bytes.fromhex('4000' 'c000' '0000'       # accel x, y, z: +-16384 LSB = +-1 g at 2 g
                         '1168'                     # temperature: 4456 / 333.87 + 21
                         '0ccb' 'f335' '0083')      # gyro: +-3275 and 131 LSB at 250 dps
    sample = decode_burst(data, Mpu9250Config(250, 2), np.eye(3))
    np.testing.assert_allclose(sample.accel, [G, -G, 0.0])
    np.testing.assert_allclose(np.degrees(sample.gyro), [25.0, -25.0, 1.0])
    assert sample.temperature_c == pytest.approx(4456 / 333.87 + 21.0)


def test_saturation_at_the_range_edge_is_flagged_per_module_axis_and_counted():
    chip, _, driver = i2c_chip(Mpu9250Config(250, 2), axis_map=parse_axis_map('-y+x+z'))
    driver.configure()
    chip.sample(gyro_rad_s=(0.0, np.radians(400.0), 0.0), accel_m_s2=(0.0, 0.0, 3.0 * G))
    sample = driver.read_sample()
    # chip y is module -x: the module x gyro is clipped at -250 dps
    assert sample.gyro_saturated.tolist() == [True, False, False]
    assert sample.accel_saturated.tolist() == [False, False, True]
    assert np.degrees(sample.gyro[0]) == pytest.approx(-32767 / 131.0)
    assert sample.accel[2] == pytest.approx(32767 / 16384.0 * G)
    chip.sample(accel_m_s2=(0.0, 0.0, 1.999 * G))
    assert not driver.read_sample().saturated
    assert driver.saturated_samples == 1 and driver.samples == 2


def test_axis_map_takes_chip_axes_to_the_module_frame():
    chip, _, driver = i2c_chip(axis_map=parse_axis_map('-y+x+z'))
    driver.configure()
    chip.sample(gyro_rad_s=(0.1, 0.2, 0.3), accel_m_s2=(1.0, 2.0, 9.0))
    sample = driver.read_sample()
    np.testing.assert_allclose(sample.gyro, [-0.2, 0.1, 0.3], atol=1e-3)
    np.testing.assert_allclose(sample.accel, [-2.0, 1.0, 9.0], atol=5e-3)


@pytest.mark.parametrize('text, message', [('+x+x+z', 'each chip axis once'),
                                           ('+y+x+z', 'mirrors'), ('x y z', 'signed chip axes'),
                                           ('+x+y+w', 'signed chip axes')])
def test_bad_axis_maps_are_refused_naming_the_parameter(text, message):
    with pytest.raises(Mpu9250Error, match=f'axis_maps\\[1\\]: .*{message}'):
        parse_axis_map(text, 'axis_maps[1]')


def test_identity_and_a_half_turn_parse():
    np.testing.assert_array_equal(parse_axis_map('+x+y+z'), np.eye(3))
    np.testing.assert_array_equal(parse_axis_map('-x-y+z'), np.diag([-1.0, -1.0, 1.0]))


def test_a_sample_is_fresh_once_and_a_sleeping_chip_gives_no_new_data():
    chip, _, driver = i2c_chip()
    driver.configure()
    chip.sample(accel_m_s2=(0.0, 0.0, G))
    assert driver.read_sample().fresh
    assert not driver.read_sample().fresh          # INT_STATUS was cleared by the first read
    chip.write(0x6B, [0x41])                       # SLEEP
    chip.sample(accel_m_s2=(5.0, 0.0, 0.0))
    stale = driver.read_sample()
    assert not stale.fresh and stale.accel[0] == 0.0
    assert driver.stale_polls == 2 and driver.stale_reads == 2
    chip.write(0x6B, [0x01])
    chip.sample(accel_m_s2=(5.0, 0.0, 0.0))
    assert driver.read_sample().fresh and driver.stale_polls == 0


def test_wrong_who_am_i_is_refused_naming_the_module_and_what_answered():
    _, _, driver = i2c_chip(who_am_i=0x70)
    with pytest.raises(ImuProbeError, match=r'module_2 \(i2c-1, mux 0x70 channel 3, address '
                                            r'0x68\): WHO_AM_I reads 0x70, expected 0x71.*'
                                            r'MPU-6500'):
        driver.probe()


def test_a_missing_chip_is_refused_naming_the_module_and_its_channel():
    bus = FakeI2cBus({0: {0x68: FakeMpu9250()}})
    driver = Mpu9250(I2cMuxBus(Tca9548a(bus, 0x70, 'i2c-1'), 4, 0x68), Mpu9250Config(),
                     name='module_4', sleep=no_wait)
    with pytest.raises(ImuProbeError, match=r'module_4 \(.*channel 4.*\): no answer \(.*Remote '
                                            r'I/O error\)'):
        driver.probe()


def test_a_chip_that_does_not_keep_its_configuration_is_refused():
    class DeafGyroConfig(FakeMpu9250):
        def write(self, register, values):
            if register != 0x1B:
                super().write(register, values)

    chip = DeafGyroConfig()
    driver = Mpu9250(I2cMuxBus(Tca9548a(FakeI2cBus({0: {0x69: chip}})), 0, 0x69),
                     Mpu9250Config(gyro_range_dps=2000), name='module_1', sleep=no_wait)
    with pytest.raises(ImuProbeError, match='module_1 .*GYRO_CONFIG reads 0x00 after writing '
                                            '0x18'):
        driver.configure()


def test_the_mux_is_written_only_when_the_channel_changes():
    chip_a, chip_b = FakeMpu9250(), FakeMpu9250()
    bus = FakeI2cBus({0: {0x68: chip_a}, 1: {0x68: chip_b}})
    mux = Tca9548a(bus)
    a, b = (Mpu9250(I2cMuxBus(mux, ch, 0x68), Mpu9250Config(), name=f'module_{ch}',
                    sleep=no_wait) for ch in (0, 1))
    a.read_sample()
    a.read_sample()
    assert bus.mux_writes == 1
    b.read_sample()
    a.read_sample()
    assert bus.mux_writes == 3


def test_two_chips_on_one_channel_by_their_addresses():
    low, high = FakeMpu9250(), FakeMpu9250()
    mux = Tca9548a(FakeI2cBus({2: {0x68: low, 0x69: high}}))
    drivers = [Mpu9250(I2cMuxBus(mux, 2, address), Mpu9250Config(), name=f'module_{k}',
                       sleep=no_wait) for k, address in enumerate((0x68, 0x69))]
    for driver in drivers:
        driver.probe()
        driver.configure()
    low.sample(accel_m_s2=(1.0, 0.0, 0.0))
    high.sample(accel_m_s2=(-1.0, 0.0, 0.0))
    assert [round(d.read_sample().accel[0], 2) for d in drivers] == [1.0, -1.0]


def test_spi_reads_with_bit_7_and_disables_the_i2c_interface():
    chip = FakeMpu9250()
    driver = Mpu9250(SpiBus(FakeSpiDev(chip), 'spidev0.1'), Mpu9250Config(accel_range_g=16),
                     name='module_1', sleep=no_wait)
    driver.probe()
    driver.configure()
    assert chip.registers[0x6A] == 0x10            # I2C_IF_DIS
    assert chip.registers[0x1C] == 3 << 3
    chip.sample(accel_m_s2=(0.0, 0.0, 12.0 * G))
    assert driver.read_sample().accel[2] == pytest.approx(12.0 * G, abs=0.01)


def test_an_empty_spi_chip_select_is_refused_naming_the_module():
    driver = Mpu9250(SpiBus(FakeSpiDev(None), 'spidev1.2'), Mpu9250Config(), name='module_6',
                     sleep=no_wait)
    with pytest.raises(ImuProbeError, match=r'module_6 \(spidev1.2\): WHO_AM_I reads 0x00.*'
                                            r'check wiring and chip select'):
        driver.probe()


@pytest.mark.parametrize('fields, message', [
    (dict(gyro_range_dps=300), 'gyro_range_dps: one of 250, 500, 1000, 2000 deg/s, got 300'),
    (dict(accel_range_g=3), 'accel_range_g: one of 2, 4, 8, 16 g, got 3'),
    (dict(dlpf_hz=50), 'dlpf_hz: one of 184, 92, 41, 20, 10, 5 Hz, got 50'),
    (dict(sample_rate_hz=300.0), r'sample_rate_hz: 1000 / \(1 \+ d\) Hz'),
    (dict(sample_rate_hz=2.0, dlpf_hz=5), r'sample_rate_hz: 1000 / \(1 \+ d\) Hz'),
    (dict(sample_rate_hz=1000 / 256, dlpf_hz=5), 'dlpf_hz: 5 Hz aliases .*raise sample_rate_hz '
                                                 'to at least 10 Hz'),
    (dict(sample_rate_hz=100.0, dlpf_hz=92), 'dlpf_hz: 92 Hz aliases at sample_rate_hz 100.0 '
                                             'Hz .*one of 41, 20, 10, 5'),
])
def test_settings_the_chip_does_not_offer_are_refused_with_the_allowed_values(fields, message):
    with pytest.raises(Mpu9250ConfigError, match=message):
        Mpu9250Config(**fields)


def test_sample_rate_divider_and_noise():
    config = Mpu9250Config(dlpf_hz=41, sample_rate_hz=100.0)
    assert dict(config.registers())[reg.SMPLRT_DIV] == 9
    assert Mpu9250Config(dlpf_hz=5, sample_rate_hz=10.0).sample_rate_divider == 99
    gyro_var, accel_var = config.noise_variances()
    assert gyro_var == pytest.approx(math.radians(0.01) ** 2 * 41)
    assert accel_var == pytest.approx((300e-6 * G) ** 2 * 44.8)


def test_bad_bus_settings_are_named():
    with pytest.raises(Mpu9250Error, match='mux_address: 0x70..0x77'):
        Tca9548a(FakeI2cBus({}), 0x50)
    with pytest.raises(Mpu9250Error, match='i2c_channels: 0..7'):
        I2cMuxBus(Tca9548a(FakeI2cBus({})), 8)
    with pytest.raises(Mpu9250Error, match='i2c_addresses: 0x68 or 0x69'):
        I2cMuxBus(Tca9548a(FakeI2cBus({})), 0, 0x6A)
