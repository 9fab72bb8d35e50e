<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>haptic_tools</name>
  <version>0.1.0</version>
  <description>Recording and offline tools of the haptic graph: the recorder node (every topic into a rosbag2 MCAP bag), bag I/O with rosbags, and the report of the paper's experiment.</description>
  <maintainer email="haptics@example.com">Haptic stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>haptic_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- the report's ground-truth analysis: free space from the scene geometry (virtual_env's
       renderer) and the gravity feed-forward at the measured pose (haptic_model) -->
  <exec_depend>haptic_model</exec_depend>
  <exec_depend>virtual_env</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
