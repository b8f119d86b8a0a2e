# Parameters of the mavlink_bridge node (ufo_hardware/mavlink_bridge_node.py), ROS 2 params file.
# docs/mavlink_bridge.md: wiring, the PX4 v1.13 parameters, the failsafe, tlog record and replay.
# The defaults (MavlinkBridgeConfig, LinkConfig) are the Pi on PX4 TELEM2: fcu_url /dev/serial0
# at 921600 baud, system 1, 4 modules through config/thrust_curve_paper.yaml (an ASSUMED curve),
# HIGHRES_IMU and ATTITUDE_QUATERNION at 150 Hz, the FC's parameters checked at every connect.
# `ros2 param describe /mavlink_bridge <name>` gives each with its unit and range. This file
# holds only what a deployment changes (tests and SITL: -p fcu_url:=udpout:127.0.0.1:PORT).
/**/mavlink_bridge:   # any namespace: /ufo by default, or the remapped one
  ros__parameters: {}
