<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>haptic_control</name>
  <version>0.1.0</version>
  <description>1 kHz control node of the 6-PSU haptic device: forward kinematics, computed-torque feed-forward, PI force loop.</description>
  <maintainer email="haptics@example.com">Haptic stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>haptic_common</exec_depend>
  <exec_depend>haptic_model</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>haptic_driver</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
