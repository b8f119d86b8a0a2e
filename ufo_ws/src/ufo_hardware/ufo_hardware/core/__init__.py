"""ROS-free hardware cores: MAVLink session and link monitor, NED/FRD <-> ENU/FLU, thrust
curve, MPU-9250 register map."""
