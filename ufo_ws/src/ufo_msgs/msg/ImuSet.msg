# One time-aligned set of module IMU samples (imu_aggregator output), flat for a cheap 100 Hz stream.
# Row i is module i (0 = control module, 1..N = propelling modules), each in its own module frame.
std_msgs/Header header             # stamp: the aggregation tick
float64[] stamps                   # N+1, s: each sample's own stamp
float64[] angular_velocity         # (N+1) x 3, rad/s, row-major
float64[] linear_acceleration      # (N+1) x 3, m/s^2 specific force, row-major
