"""ROS-free shared utilities: arrays in, arrays out."""
