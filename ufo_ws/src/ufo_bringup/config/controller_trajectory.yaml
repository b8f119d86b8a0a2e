# The paper's trajectory-tracking flight (sec.exp.traj), loaded AFTER controller.yaml:
#   --params-file controller.yaml --params-file controller_trajectory.yaml
# S1 take-off (0-10 s), S2 hover (10-20 s), S3 helix (20-50 s), S4 hover (50-60 s), times from
# the take-off command; then the land call. The helix is HelixPlan's defaults
# (mission.helix.*: start after 20 s, 30 s long, 0.5 m radius, two turns rising 0.4 m).
/**/controller:   # any namespace: /ufo by default, or the remapped one
  ros__parameters:
    # Paper Table "Controller gains", trajectory-tracking flights (ControllerGains.trajectory()),
    # where they differ from the hover gains we fly by default; gains.integral_*, observer_*,
    # disturbance_limit_*: the defaults (the helix flies the same or better with them,
    # docs/actuator_faults.md)
    gains.k_phi: 10.0
    gains.k_theta: 10.0
    gains.k_psi: 10.0
    gains.lambda_z: 3.5e-2
    gains.lambda_phi: 1.1e-1
    gains.lambda_theta: 1.3e-1
    gains.lambda_psi: 1.0e-2
    # Ours for manoeuvres (issue 9; docs/sim_profiles.md, "Manoeuvres"): a position loop 1.5x
    # the paper's (poles -1.7 +- 4.9j, -2.7 rad/s instead of -0.7 +- 3.4j, -2.6) and the rotor
    # drag's feed-forward with its coefficient estimated online (controller item 7)
    gains.k: 6.0
    gains.k_d: 6.0
    gains.k_p: 12.0
    gains.rotor_drag_estimation_s: 3.0
    # No lateral low-pass in manoeuvres: the body x, y force then is the rotor drag changing at
    # the trajectory's frequency, which a 1 s lag turns into error (circle, A seed 1, hardware:
    # 0.89 / 0.88 cm with 0, 1.7 cm with 0.2 s, 3.0 cm with the hover's 1 s, 1.9 cm with the
    # hover's 1 s and its gate)
    position_filter.lateral_force_time_constant: 0.0

    mission.trajectory: helix
