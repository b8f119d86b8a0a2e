"""ROS-free algorithms of ufo_estimation: arrays in, arrays out."""
