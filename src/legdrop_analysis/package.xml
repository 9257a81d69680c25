<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>legdrop_analysis</name>
  <version>0.1.0</version>
  <description>Analysis for the legdrop drop bench: stream checks, drop segmentation, filters, work-loop energies.</description>
  <maintainer email="maintainers@users.noreply.legdrop.example">legdrop maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>legdrop_daq</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags is on PyPI only; rosdep resolves pip keys named *-pip -->
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
