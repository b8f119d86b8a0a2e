# Parameters of the controller node (ufo_control/controller_node.py), ROS 2 params file.
/**/controller:
  ros__parameters:
    # Paper Table "Controller gains" (tab.parameters_tuning), hovering flights, as
    # ControllerGains.hover(), but for the adaptation gains (below). For the trajectory-tracking
    # flights the paper used k_phi = k_theta = k_psi = 10.0, lambda_z = 3.5e-2, lambda_phi = 1.1e-1, lambda_theta = 1.3e-1,
    # lambda_psi = 1.0e-2 (ControllerGains.trajectory()). Routh-Hurwitz needs k > k_p / k_d.
    gains.k_d: 4.0
    gains.k_p: 8.0
    gains.k: 4.0
    gains.k_z: 2.0              # both in K0 (altitude error) and in K = diag(k_z, k_phi, ...)
    gains.k_phi: 9.0
    gains.k_theta: 9.0
    gains.k_psi: 9.0            # also the yaw-error gain of eqn.variables
    # Adaptation gains: 3x the paper's hover values (1.2e-2, 3.5e-2, 3.5e-2, 3.5e-3): with them
    # A-F converge within 15 s instead of 16-41 s at the same hover error (docs/experiments.md
    # flies both). 0 on every lambda: the paper's no-adaptation flights.
    gains.lambda_z: 3.6e-2
    gains.lambda_phi: 1.05e-1
    gains.lambda_theta: 1.05e-1
    gains.lambda_psi: 1.05e-2
    # Fast disturbance rejection (our extension; ufo_control.core.controller item 5,
    # docs/actuator_faults.md): integral action on the altitude and attitude rows of s, rates in
    # 1/s (the composite error becomes s + C int s; the adaptation learns what the integral
    # holds), and an observer of the horizontal acceleration the attitude projection misses,
    # bandwidth in rad/s. Each correction is bounded (anti-windup), frozen until lift-off, reset
    # on arming. All 0: the paper's law exactly.
    gains.integral_z: 10.0
    gains.integral_attitude: 25.0
    gains.observer_z: 0.0
    gains.observer_attitude: 0.0
    gains.integral_xy: 0.0                   # < k_d - k_p / k (Routh-Hurwitz); removes offsets only
    gains.observer_xy: 40.0
    gains.disturbance_limit_z: 4.0           # m/s^2 (a +30 % payload needs 2.3)
    gains.disturbance_limit_attitude: 40.0   # rad/s^2 (one module of A at 70 %: about 20)
    gains.disturbance_limit_xy: 4.0          # m/s^2 (a 2 N push on A: 2)

    # Hover mission (HoverMission): take-off from where the vehicle stands to the hover point,
    # landing straight down to the take-off height.
    mission.takeoff_duration: 5.0            # s
    mission.landing_duration: 6.0            # s
    mission.hover_position: [0.0, 0.0, 0.8]  # m, world ENU (paper: hover setpoint 0.8 m)

    # Loop timing: one control step per /ufo/imu sample (150 Hz), A-hat update at 25 Hz
    # (every 6th step, in sample time: deterministic in lockstep).
    control_rate: 150.0                      # Hz, the rate of /ufo/imu
    adaptation_rate: 25.0                    # Hz; 0 disables adaptation
    adaptation_bound: 0.5                    # A-hat kept within 50 % of each row's scale of the calibration
    state_divider: 3                         # /ufo/controller/state and /ufo/setpoint at 50 Hz

    # Position feedback: the paper's mocap (75 Hz, 100-300 ms late, occasional drops).
    mocap_velocity_window: 5                 # samples in the velocity line fit
    sensor_reliability: best_effort          # /ufo/imu and mocap QoS (the demo: reliable)
    position_source: filter                  # filter: mocap + IMU over the latency; mocap: the paper's line fit
    mocap_latency_compensation: false        # position_source mocap: extrapolate the fit over the latency
    failsafe.disarm_after: 1.0               # s after the failsafe landing segment ends

    # Supervisor (core/supervisor.py; docs/safety.md gives the reason for every default).
    # supervisor.enabled false: the stack as it was before it (SupervisorConfig.off(); every
    # supervisor.* below is then ignored).
    supervisor.enabled: true
    supervisor.mocap_timeout: 1.0      # s since the newest ACCEPTED capture -> failsafe landing
    supervisor.gate_sigma: 5.0         # SD, mocap innovation gate (PX4 EKF2_EV_GATE 5); 0: none
    supervisor.gate_floor: 0.05        # m, innovations up to this always pass
    supervisor.gate_reset: 0.5         # s of gate rejections -> filter reset to the mocap
    supervisor.freeze_detection: true  # bit-identical poses while the IMU moves: rejected
    supervisor.freeze_gyro: 0.02       # rad/s, IMU motion: |omega| above this
    supervisor.freeze_accel: 0.3       # m/s^2, IMU motion: specific force change above this
    supervisor.crash_check: true       # upset / crash: motors stopped
    supervisor.upset_tilt: 60.0        # deg (PX4 FD_FAIL_R / FD_FAIL_P)
    supervisor.upset_time: 0.3         # s in all within upset_window (PX4 FD_FAIL_R_TTRI)
    supervisor.upset_window: 1.0       # s: a tumble passes 60 deg for < 0.3 s on each turn
    supervisor.crash_angle: 30.0       # deg attitude error near the ground (ArduCopter crash check)
    supervisor.crash_position: 0.3     # m position error near the ground
    supervisor.crash_height: 0.15      # m above the take-off point: "near the ground"
    supervisor.crash_time: 0.5         # s (ArduCopter: 2 s; here motors stop within 1 s)
    supervisor.crash_raw_mocap: true   # raw mocap (gate-rejected too) as crash evidence only
    supervisor.landed_check: true      # disarm once landed (the landing timer stays the fallback)
    supervisor.landed_height: 0.05     # m above the landing's end height
    supervisor.landed_speed_z: 0.25    # m/s (PX4 LNDMC_Z_VEL_MAX)
    supervisor.landed_speed_xy: 1.5    # m/s (PX4 LNDMC_XY_VEL_MAX)
    supervisor.landed_rotation: 20.0   # deg/s (PX4 LNDMC_ROT_MAX)
    supervisor.landed_time: 1.0        # s (PX4 LNDMC_TRIG_TIME)
    supervisor.imu_watchdog: true      # /ufo/imu stale in flight: hold, then motors stopped
    supervisor.imu_stale: 0.1          # s: reported, the last command held
    supervisor.imu_timeout: 0.5        # s: motors stopped (Crazyflie: 0.5 s level, 2 s stop)
