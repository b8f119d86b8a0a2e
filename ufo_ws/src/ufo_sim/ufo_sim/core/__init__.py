"""ROS-free algorithms of ufo_sim: arrays in, arrays out."""
