# Parameters of the imu_driver node (ufo_hardware/imu_driver_node.py), ROS 2 params file.
# The defaults (ImuDriverConfig, the chips' Mpu9250Config) are our wiring: N = 4, I2C bus 1 (the
# Pi's GPIO 2 / 3) behind a TCA9548A at 0x70, module i on mux channel i at 0x68, 1000 deg/s,
# 8 g, a 41 Hz low-pass, 100 Hz (the imu_aggregator's tick). This file holds only what a
# deployment wires differently (bus: spi with spi_devices, per-module axis_maps, ...).
/**/imu_driver:   # any namespace: /ufo by default, or the remapped one
  ros__parameters: {}
