# Progress of a calibration recording, one message per /ufo/imu_set taken while collecting: a
# user turning the platform by hand sees whether every axis is excited enough yet.
std_msgs/Header header         # stamp: the newest set's tick; frame_id: base_link
uint32 sets                    # sets collected since /ufo/calibration/start
float64 duration               # s, from the first set to the newest
float64[3] angular_rate_rms    # rad/s, control-module body rate about x, y, z (FLU) so far
