/**/imu_aggregator:
  ros__parameters:
    num_propelling_modules: 4   # N; module IMUs /ufo/module_0/imu .. /ufo/module_N/imu
    period: 0.01                # s, one set per module IMU sample (100 Hz)
    tolerance: 0.005            # s
    max_age: 10.0               # s: module streams arrive in bursts, seconds apart, when the CPU is busy
    reliability: best_effort    # QoS of the module IMU subscriptions (the demo uses reliable)
    durability: volatile        # transient_local (the demo): also what the sim sent before the match
