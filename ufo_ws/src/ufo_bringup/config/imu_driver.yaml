/**/imu_driver:
  ros__parameters:
    num_propelling_modules: 4     # N; chips of modules 0..N (0 = control module)
    bus: i2c                      # i2c: behind a TCA9548A; spi: one chip select per module
    i2c_bus: 1                    # /dev/i2c-1: the Pi's GPIO 2 (SDA) / 3 (SCL)
    mux_address: 112              # 0x70: TCA9548A with A2..A0 low
    i2c_channels: [0, 1, 2, 3, 4] # mux channel of module 0..N
    i2c_addresses: [104]          # 0x68 (AD0 low) for all; 105 = 0x69 lets two chips share a channel
    spi_devices: ["0.0", "0.1", "1.0", "1.1", "1.2"]  # /dev/spidevBUS.CS of module 0..N
    spi_speed_hz: 1000000
    gyro_range_dps: 1000          # 250, 500, 1000, 2000
    accel_range_g: 8              # 2, 4, 8, 16
    dlpf_hz: 41                   # gyro 184, 92, 41, 20, 10, 5 Hz (accel 44.8 Hz with 41)
    sample_rate_hz: 100.0         # the imu_aggregator's 10 ms tick
    axis_maps: ["+x+y+z"]         # chip axes that the module's x, y, z are; one for all or one per module
    max_repeated_polls: 1
    reliability: best_effort
