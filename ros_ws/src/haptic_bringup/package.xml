<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>haptic_bringup</name>
  <version>0.1.0</version>
  <description>Brings up the haptic graph (driver, control, virtual environment, recorder, front-end bridge): a launch file and the paper's experiment session.</description>
  <maintainer email="haptics@example.com">Haptic stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>haptic_common</exec_depend>
  <exec_depend>haptic_model</exec_depend>
  <exec_depend>haptic_driver</exec_depend>
  <exec_depend>haptic_control</exec_depend>
  <exec_depend>haptic_tools</exec_depend>
  <exec_depend>virtual_env</exec_depend>
  <exec_depend>haptic_frontend</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
