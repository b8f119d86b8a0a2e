# Parameters of the calibration node (ufo_estimation/calibration_node.py), ROS 2 params file.
# The defaults (CalibrationNodeConfig: the paper's modules, the modules file's spin list, the
# paper's 4 Hz low-pass, 0.3 rad/s RMS excitation, our bias / scale / time-offset estimation,
# calibration.yaml as output, never overwritten) are what we run; this file holds only what a
# deployment changes (the demo gives spin, modules_file and output_file on its command line).
/**/calibration:   # any namespace: /ufo by default, or the remapped one
  ros__parameters: {}
