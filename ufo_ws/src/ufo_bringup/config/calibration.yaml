/**/calibration:
  ros__parameters:
    modules_file: ""            # empty: the paper's modules (share/ufo_bringup/config/modules_paper.yaml)
    spin: [""]                  # cw/ccw per propelling module; empty: the modules file's list
    output_file: calibration.yaml
    overwrite: false
    calibration_file: ""        # a stored calibration to publish instead of calibrating
    gyro_lowpass_hz: 4.0        # the paper's 4 Hz
    min_excitation: 0.3         # rad/s RMS about each body axis
    estimate_biases: true       # false: the paper's plain equations
    max_duration: 600.0
    accept_poor_fit: false      # true: publish a calibration the rigid-body model does not fit (warns)
