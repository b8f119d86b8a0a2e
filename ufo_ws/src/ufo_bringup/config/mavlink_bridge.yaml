# Parameters of the mavlink_bridge node (ufo_control/mavlink_bridge_node.py), ROS 2 params file.
# docs/mavlink_bridge.md: wiring, the PX4 v1.13 parameters, the failsafe, tlog record and replay.
/**/mavlink_bridge:
  ros__parameters:
    # The link. On the Pi: fcu_url /dev/serial0 with baud 921600 (PX4 TELEM2, MAV_1_CONFIG).
    # Tests and SITL: udpout:127.0.0.1:PORT (the bridge sends first), or udpin:0.0.0.0:PORT.
    fcu_url: /dev/serial0
    baud: 921600                  # serial only
    source_system: 1              # the bridge is component 191 (onboard computer) of this system
    target_system: 1              # the FC; messages of other systems are dropped and counted
    target_component: 0           # 0: the autopilot component that sends HEARTBEAT (PX4: 1)
    signing_key_file: ''          # MAVLink 2 signing: 32 raw bytes or 64 hex digits; '': unsigned

    # To the FC: /ufo/rotor_thrusts -> SET_ACTUATOR_CONTROL_TARGET group 0, controls[k] = u of
    # module k+1 through the thrust curve (''): config/thrust_curve_paper.yaml, an ASSUMED curve).
    thrust_curve_file: ''
    num_rotors: 4                 # length of /ufo/rotor_thrusts; other lengths are dropped
    vision_max_rate: 50.0         # Hz, VISION_POSITION_ESTIMATE (75 Hz mocap -> 37.5 Hz)
    sensor_reliability: best_effort   # /ufo/mocap/pose subscription

    # From the FC, asked for with MAV_CMD_SET_MESSAGE_INTERVAL at start and at each reconnect.
    imu_rate: 150.0               # Hz, HIGHRES_IMU (clocks the controller)
    attitude_rate: 150.0          # Hz, ATTITUDE_QUATERNION
    attitude_timeout: 0.2         # s: a HIGHRES_IMU needs an attitude this recent for /ufo/imu
    timesync_rate: 5.0            # Hz, TIMESYNC requests (stamps in ROS time once converged)
    timesync_max_rtt: 0.05        # s, slower TIMESYNC answers are not used

    # Failsafe: flight controller lost -> no actuator commands (the last is never repeated).
    heartbeat_timeout: 3.0        # s without HEARTBEAT
    imu_timeout: 0.2              # s without HIGHRES_IMU (30 control periods at 150 Hz)

    # Pre-flight check at every (re)connect: the FC's parameters read (PARAM_REQUEST_READ) and
    # judged by px4_check's rules (core/px4_parameters.py); true: no actuator command until all
    # are safe, /diagnostics names the unsafe ones. false only on a bench, props off.
    require_safe_parameters: true

    # Mode and arming on request (/ufo/fc/offboard, arm, disarm, force_disarm; std_srvs/Trigger):
    # the safe order, docs/mavlink_bridge.md "Arming order".
    offboard_min_stream: 0.5      # s of actuator commands streaming before offboard / arm
    command_ack_timeout: 1.0      # s without COMMAND_ACK: sent once more, then refused

    # Logs: every frame in and out to a new .tlog; or play a .tlog into the bridge (no link).
    tlog_path: ''
    replay_tlog: ''
    replay_rate: 1.0              # multiples of real time
