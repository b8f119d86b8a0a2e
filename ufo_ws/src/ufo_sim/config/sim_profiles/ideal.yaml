# The ideal sim profile: the controller's own model (thrust along body z, one motor lag, no
# aerodynamics, no wind, no vibration). Every value zero: the engine's original code path, so
# runs are bit-identical to those made before profiles existed. The default (docs/sim_profiles.md).
name: ideal
rotor:
  drag_coefficient: 0.0        # N/(m/s)/sqrt(N)
  inflow_sensitivity: 0.0      # 1
  disc_diameter: 0.0           # m
  thrust_curve_error: 0.0      # fraction
  axis_tilt_sigma: 0.0         # rad
  time_constant_spread: 0.0    # fraction
body:
  drag_coefficient: 0.0        # 1
  payload_cm_offset_sigma: 0.0 # m
  payload_inertia_spread: 0.0  # fraction
  payload_mass_sigma: 0.0      # fraction
battery:
  sag_over_pack: 0.0           # fraction
  pack_seconds: 0.0            # s
  reference_thrust: 0.0        # N
  initial_charge_used_max: 0.0 # fraction
wind:
  steady_speed: 0.0            # m/s
  sigma_horizontal: 0.0        # m/s
  sigma_vertical: 0.0          # m/s
  length_horizontal: 0.0       # m
  length_vertical: 0.0         # m
  advection_speed: 0.0         # m/s
imu_vibration:
  module_accel: 0.0            # m/s^2
  module_gyro: 0.0             # rad/s
  attitude_accel: 0.0          # m/s^2
  attitude_gyro: 0.0           # rad/s
  reference_thrust: 0.0        # N
mocap:
  fit_position_noise: 0.0      # m
  fit_orientation_noise: 0.0   # rad
  link_latency_min: 0.0        # s (no link: SimConfig's per-sample latency and drops)
  link_latency_max: 0.0        # s
  link_jitter: 0.0             # s
  burst_start_probability: 0.0 # per capture
  burst_mean_samples: 0.0      # captures
