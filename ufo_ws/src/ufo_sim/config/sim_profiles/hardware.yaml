# The hardware-like sim profile: the paper's modules (6x4.5-inch propellers, 2204 2300KV motors,
# one 550 mAh pack per module) in its indoor OptiTrack arena. Each size and its source:
# docs/sim_profiles.md. Opt-in (--profile hardware) until the controller's part of issue 9 lands.
name: hardware
rotor:
  drag_coefficient: 0.06       # N/(m/s)/sqrt(N): 0.38 /s mass-normalised on A (Faessler 2018)
  inflow_sensitivity: 0.26     # 1: linearised blade-element momentum theory (0.28-0.33 here)
  disc_diameter: 0.1524        # m, 6-inch propeller (paper, Table module components)
  thrust_curve_error: 0.10     # fraction, each module's curve within +-10 % (issue 9)
  axis_tilt_sigma: 0.0175      # rad (1 deg per axis): 3D-printed arm, screw / gel-pad mounts
  time_constant_spread: 0.25   # fraction around SimConfig's 0.03 s
body:
  drag_coefficient: 1.1        # 1, bluff bodies (flat plate / cylinder side)
  payload_cm_offset_sigma: 0.005  # m per axis: printed disc with screws, wood block
  payload_inertia_spread: 0.2  # fraction: not a uniform solid
  payload_mass_sigma: 0.0      # the payloads were weighed (paper tables.yaml)
battery:
  sag_over_pack: 0.12          # fraction of thrust at a constant command over a pack
  pack_seconds: 300.0          # s at reference_thrust: 550 mAh 2S-3S at ~47 W per module
  reference_thrust: 2.4        # N, platform A's hover thrust per rotor
  initial_charge_used_max: 0.1 # fraction: packs not all equally full at take-off
wind:
  steady_speed: 0.15           # m/s: indoor draught (ISO 7730 / ASHRAE 55 occupied zone)
  sigma_horizontal: 0.1        # m/s
  sigma_vertical: 0.05         # m/s
  length_horizontal: 3.6       # m: the arena's side bounds the eddies
  length_vertical: 0.8         # m: L_w = h (MIL-HDBK-1797 low altitude) at the hover height
  advection_speed: 0.3         # m/s
imu_vibration:
  module_accel: 2.0            # m/s^2 at reference_thrust, hard-mounted MPU9250 under the motor
  module_gyro: 0.05            # rad/s
  attitude_accel: 0.3          # m/s^2, Pixfalcon on the control module, filtered
  attitude_gyro: 0.01          # rad/s
  reference_thrust: 2.4        # N
mocap:
  fit_position_noise: 0.0003   # m (OptiTrack rigid-body jitter, sub-millimetre)
  fit_orientation_noise: 0.0017  # rad (0.1 deg)
  link_latency_min: 0.1        # s: the paper's "~100-300 ms" over XBee, drawn once per run
  link_latency_max: 0.3        # s
  link_jitter: 0.01            # s per sample, FIFO (XBee one-way 5-9 ms, Digi forum measurement)
  burst_start_probability: 0.0068  # per capture: with 3-sample bursts, 2 % of captures lost
  burst_mean_samples: 3.0      # captures (40 ms at 75 Hz): 802.15.4 losses come in bursts
