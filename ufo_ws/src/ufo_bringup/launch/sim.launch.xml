<?xml version="1.0"?>
<!-- Sim in the loop on a full ROS 2 install: ros2 launch ufo_bringup sim.launch.xml platform:=B
     Then: ros2 service call /ufo/calibration/start std_srvs/srv/Trigger, and so on
     (./scripts/demo.sh runs the whole sequence where ros2 launch is not available). -->
<launch>
  <arg name="namespace" default="ufo" description="the graph's namespace: /ufo keeps the default
       names; another one (uav1) moves every topic and service under /uav1"/>
  <arg name="platform" default="A" description="A..F or a platform file"/>
  <arg name="num_propelling_modules" default="4" description="N of the platform"/>
  <arg name="spin" default="['cw', 'ccw', 'cw', 'ccw']" description="spin per propelling module"/>
  <arg name="seed" default="0"/>
  <arg name="lockstep" default="true"/>

  <node pkg="ufo_estimation" exec="imu_aggregator" name="imu_aggregator" namespace="$(var namespace)" output="screen">
    <param from="$(find-pkg-share ufo_bringup)/config/imu_aggregator.yaml"/>
    <param name="use_sim_time" value="true"/>
    <param name="num_propelling_modules" value="$(var num_propelling_modules)"/>
  </node>
  <node pkg="ufo_estimation" exec="calibration" name="calibration" namespace="$(var namespace)" output="screen">
    <param from="$(find-pkg-share ufo_bringup)/config/calibration.yaml"/>
    <param name="use_sim_time" value="true"/>
    <param name="spin" value="$(var spin)"/>
  </node>
  <node pkg="ufo_control" exec="controller" name="controller" namespace="$(var namespace)" output="screen">
    <param from="$(find-pkg-share ufo_bringup)/config/controller.yaml"/>
    <param name="use_sim_time" value="true"/>
  </node>
  <node pkg="ufo_sim" exec="sim" name="sim" namespace="$(var namespace)" output="screen">
    <param from="$(find-pkg-share ufo_bringup)/config/sim.yaml"/>
    <param name="platform" value="$(var platform)"/>
    <param name="seed" value="$(var seed)"/>
    <param name="lockstep" value="$(var lockstep)"/>
  </node>
</launch>
