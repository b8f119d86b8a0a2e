# Flat-output setpoint, world frame (ENU): position and its derivatives up to snap, yaw and yaw rate.
std_msgs/Header header
geometry_msgs/Vector3 position     # m
geometry_msgs/Vector3 velocity     # m/s
geometry_msgs/Vector3 acceleration # m/s^2
geometry_msgs/Vector3 jerk         # m/s^3
geometry_msgs/Vector3 snap         # m/s^4
float64 yaw                        # rad, about world z
float64 yaw_rate                   # rad/s
