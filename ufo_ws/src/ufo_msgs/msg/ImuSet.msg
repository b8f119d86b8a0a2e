# One time-aligned set of module IMU samples (imu_aggregator output).
# Element i is module i (0 = control module, 1..N = propelling modules), each in its own module frame.
std_msgs/Header header             # stamp: the aggregation tick
sensor_msgs/Imu[] imus             # N+1 samples; each keeps its own header.stamp
