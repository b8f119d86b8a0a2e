# Parameters of the sim node (ufo_sim/sim_node.py), ROS 2 params file. The defaults are in
# SimNodeConfig (platform A, seed 0, 60 s of hand motion, lockstep), the engine's SimConfig (the
# paper's 100-300 ms mocap latency, 2 % drops, 30 ms motor lag) and ImuErrorConfig (imu.*:
# MPU9250-class module IMUs after the usual factory trim); `ros2 param describe /sim <name>`.
# This file holds only what the demo's sim flies differently.
/**/sim:   # any namespace: /ufo by default, or the remapped one
  ros__parameters:
    # The module IMU noise as every published figure was flown: the datasheet values rounded to
    # three digits (ImuErrorConfig holds them exact: 0.01 deg/s/sqrt(Hz) = 1.7453e-4, 300
    # ug/sqrt(Hz) = 2.942e-3, 0.5 deg/s = 8.727e-3).
    imu.gyro_noise_density: 1.75e-4    # rad/s/sqrt(Hz)
    imu.accel_noise_density: 2.94e-3   # m/s^2/sqrt(Hz)
    imu.gyro_bias_sigma: 8.7e-3        # rad/s
