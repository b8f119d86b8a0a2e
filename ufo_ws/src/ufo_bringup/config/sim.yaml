/**/sim:
  ros__parameters:
    platform: A                 # A..F (ufo_sim/platforms) or a platform file path
    modules_file: ""            # empty: the paper's modules (ufo_bringup/config/modules_paper.yaml)
    seed: 0
    calibration_seconds: 60.0   # hand motion before the flight phase (0: start on the ground)
    still_seconds: 3.0
    lockstep: true              # false: paced at real_time_factor with the newest command
    real_time_factor: 1.0
    pause_times: [-1.0]         # sim seconds to pause at until /ufo/sim/resume; negative: none
    resend_timeout: 0.25        # s of wall time before a tick is sent again
    wait_for_subscribers: ['/ufo/imu', '/ufo/mocap/pose']  # before the first tick (lockstep)
    discovery_settle: 3.0       # s of wall time after that, for the subscribers to match back
    ground_truth_divider: 3     # /ufo/sim/ground_truth at 50 Hz
    clock_divider: 3            # /clock at 50 Hz (and at every pause)
    module_imus_in_flight: false  # module IMUs stream during calibration only
    motor_time_constant: 0.03   # s
    profile: ideal              # sim profile: ideal | hardware | a profile file (docs/sim_profiles.md)
    faults_file: ""             # fault file to inject (ufo_sim/core/faults.py); empty: none
    takeoff_time: 0.0           # s, sim time of the take-off command: the flight faults' origin
    mocap.latency_min: 0.1      # s, the paper's 100-300 ms
    mocap.latency_max: 0.3
    mocap.drop_probability: 0.02
    # MPU9250-class module IMUs after the usual factory trim
    imu.gyro_noise_density: 1.75e-4    # rad/s/sqrt(Hz)  (0.01 deg/s/sqrt(Hz))
    imu.accel_noise_density: 2.94e-3   # m/s^2/sqrt(Hz)  (300 ug/sqrt(Hz))
    imu.gyro_bias_sigma: 8.7e-3        # rad/s (0.5 deg/s)
    imu.accel_bias_sigma: 0.05         # m/s^2
    imu.scale_factor_sigma: 0.005
    imu.read_delay_max: 0.0            # s; the calibration tests use a few ms (docs/calibration.md)
    imu.time_jitter_sigma: 0.0         # s
    imu.sample_phase_max: 0.0          # s, each module IMU samples at its own phase
    imu.stamp_jitter_sigma: 0.0        # s
