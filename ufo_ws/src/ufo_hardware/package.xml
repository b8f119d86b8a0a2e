<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ufo_hardware</name>
  <version>0.1.0</version>
  <description>Hardware of a ufo platform: the PX4 flight controller over MAVLink and the MPU-9250 module IMUs.</description>
  <maintainer email="maintainers@ufo-flight.org">ufo maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>ufo_msgs</exec_depend>
  <exec_depend>ufo_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pymavlink</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>ufo_control</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
