# The paper's trajectory-tracking flight (sec.exp.traj), loaded AFTER controller.yaml:
#   --params-file controller.yaml --params-file controller_trajectory.yaml
# S1 take-off (0-10 s), S2 hover (10-20 s), S3 helix of 0.5 m radius (20-50 s), S4 hover
# (50-60 s), times from the take-off command; then the land call.
/**/controller:
  ros__parameters:
    # Paper Table "Controller gains", trajectory-tracking flights (ControllerGains.trajectory())
    gains.k_phi: 10.0
    gains.k_theta: 10.0
    gains.k_psi: 10.0
    gains.lambda_z: 3.5e-2
    gains.lambda_phi: 1.1e-1
    gains.lambda_theta: 1.3e-1
    gains.lambda_psi: 1.0e-2
    # gains.integral_*, observer_*, disturbance_limit_*: as controller.yaml (the helix flies the
    # same or better with them, docs/actuator_faults.md)

    mission.trajectory: helix
    mission.helix.start_after: 20.0   # s after the take-off command (after S1 and S2)
    mission.helix.duration: 30.0      # s (S3)
    mission.helix.radius: 0.5         # m
    mission.helix.turns: 2.0          # the paper does not give its turns or climb:
    mission.helix.climb: 0.4          # two turns rising 0.4 m, 0.21 m/s on average
