# Parameters of the imu_aggregator node (ufo_estimation/imu_aggregator_node.py), ROS 2 params
# file. The defaults (ImuAggregatorConfig, core.aggregator.AlignerConfig: N = 4, a 10 ms tick,
# 5 ms tolerance, 10 s max_age, best_effort / volatile QoS) are what we run; this file holds only
# what a deployment changes (the demo: -p reliability:=reliable -p durability:=transient_local).
/**/imu_aggregator:   # any namespace: /ufo by default, or the remapped one
  ros__parameters: {}
