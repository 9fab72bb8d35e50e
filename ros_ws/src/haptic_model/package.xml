<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>haptic_model</name>
  <version>0.1.0</version>
  <description>ROS-free math core of the 6-PSU haptic device: kinematics, Lagrangian dynamics, user model.</description>
  <maintainer email="haptics@example.com">Haptic stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>haptic_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-mujoco</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
