<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ufo_bringup</name>
  <version>0.1.0</version>
  <description>Launch files and deployable configs of a ufo platform: the sim graph and the hardware graph (Raspberry Pi beside a PX4 flight controller).</description>
  <maintainer email="maintainers@ufo-flight.org">ufo maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>

  <exec_depend>ufo_control</exec_depend>
  <exec_depend>ufo_estimation</exec_depend>
  <exec_depend>ufo_hardware</exec_depend>
  <!-- sim.launch.xml also starts ufo_sim, which depends on this package for its configs. -->

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
