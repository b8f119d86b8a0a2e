"""Hardware of a ufo platform: the PX4 (MAVLink) bridge, frame conversions, thrust curve and
the MPU-9250 module IMU driver."""
