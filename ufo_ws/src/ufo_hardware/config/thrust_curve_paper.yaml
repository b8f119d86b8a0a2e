# Thrust curve of the paper's propelling module (ZTW BW 2204 2300KV motor with built-in ESC,
# Quanum 6 x 4.5 inch carbon propeller, one 550 mAh battery per module; paper Table "Major
# components", max thrust 6.5 N, |c_i| = 0.016 m), read by the mavlink_bridge node
# (ufo_hardware.core.thrust_curve: format, fit and validation).
#
# ASSUMED, NOT MEASURED. The paper measured its modules on an ATI Nano25 load cell but publishes
# only the maximum thrust (6.5 N), not the curve. These points are the model T = 6.5 N * u^2
# (static thrust grows with the square of the rotor speed, and the speed roughly linearly with
# the ESC command), so the mapping the bridge applies is u = sqrt(T / 6.5 N). Measure your own
# module (docs/mavlink_bridge.md, "Thrust curve") and replace the points before flying: a wrong
# curve is a wrong gain on every rotor, which the adaptive law only partly absorbs.
thrust_curve:
  measured: false
  source: "assumed quadratic model T = 6.5 N * u^2 (paper: 6.5 N max thrust per module)"
  degree: 2
  max_residual: 0.05          # N, RMS of the fit
  points:                     # [command u (normalized, 0..1), thrust N]
    - [0.0, 0.000]
    - [0.1, 0.065]
    - [0.2, 0.260]
    - [0.3, 0.585]
    - [0.4, 1.040]
    - [0.5, 1.625]
    - [0.6, 2.340]
    - [0.7, 3.185]
    - [0.8, 4.160]
    - [0.9, 5.265]
    - [1.0, 6.500]
