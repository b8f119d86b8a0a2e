"""ROS-free algorithms of ufo_control: arrays in, arrays out."""
