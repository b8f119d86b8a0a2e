<?xml version="1.0"?>
<!-- The flight stack on the Pi (docs/hardware.md):
       ros2 launch ufo_bringup hardware.launch.xml num_propelling_modules:=4 spin:="['cw','ccw','cw','ccw']"
     module IMUs (imu_driver) -> imu_aggregator -> calibration -> controller <-> mavlink_bridge
     (PX4 on the Pixfalcon: /ufo/imu out, /ufo/rotor_thrusts in). Mocap is not started here: the
     controller reads /ufo/mocap/pose from whatever publishes it on the network.
     Then, props off for the first run: ros2 service call /ufo/calibration/start std_srvs/srv/Trigger,
     turn the vehicle by hand, /ufo/calibration/finish, /ufo/arm, /ufo/takeoff, /ufo/land. -->
<launch>
  <arg name="namespace" default="ufo" description="the graph's namespace: /ufo keeps the default
       names; another one (uav1) moves every topic and service under /uav1"/>
  <arg name="num_propelling_modules" default="4" description="N: propelling modules (chips 0..N)"/>
  <arg name="spin" default="['cw', 'ccw', 'cw', 'ccw']" description="spin per propelling module"/>
  <arg name="imu_bus" default="i2c" description="i2c (TCA9548A) or spi (see imu_driver.yaml)"/>
  <arg name="calibration_file" default="" description="a stored calibration to fly with; empty: calibrate"/>
  <arg name="output_file" default="calibration.yaml" description="where a new calibration is written"/>

  <node pkg="ufo_hardware" exec="imu_driver" name="imu_driver" namespace="$(var namespace)" output="screen">
    <param from="$(find-pkg-share ufo_bringup)/config/imu_driver.yaml"/>
    <param name="num_propelling_modules" value="$(var num_propelling_modules)"/>
    <param name="bus" value="$(var imu_bus)"/>
  </node>
  <node pkg="ufo_estimation" exec="imu_aggregator" name="imu_aggregator" namespace="$(var namespace)" output="screen">
    <param from="$(find-pkg-share ufo_bringup)/config/imu_aggregator.yaml"/>
    <param name="num_propelling_modules" value="$(var num_propelling_modules)"/>
  </node>
  <node pkg="ufo_estimation" exec="calibration" name="calibration" namespace="$(var namespace)" output="screen">
    <param from="$(find-pkg-share ufo_bringup)/config/calibration.yaml"/>
    <param name="spin" value="$(var spin)"/>
    <param name="calibration_file" value="$(var calibration_file)"/>
    <param name="output_file" value="$(var output_file)"/>
  </node>
  <node pkg="ufo_control" exec="controller" name="controller" namespace="$(var namespace)" output="screen">
    <param from="$(find-pkg-share ufo_bringup)/config/controller.yaml"/>
  </node>
  <node pkg="ufo_hardware" exec="mavlink_bridge" name="mavlink_bridge" namespace="$(var namespace)" output="screen">
    <param from="$(find-pkg-share ufo_bringup)/config/mavlink_bridge.yaml"/>
    <param name="num_rotors" value="$(var num_propelling_modules)"/>
  </node>
</launch>
