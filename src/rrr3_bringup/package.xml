<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rrr3_bringup</name>
  <version>0.1.0</version>
  <description>Experiment runner, offline closed-loop simulator, analysis and report.</description>
  <maintainer email="rrr3@example.com">rrr3 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rrr3_model</exec_depend>
  <exec_depend>rrr3_sim</exec_depend>
  <exec_depend>rrr3_control</exec_depend>
  <exec_depend>rrr3_trajectory</exec_depend>
  <exec_depend>rrr3_ros</exec_depend>
  <exec_depend>rrr3_bag</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pandas</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>rcl_interfaces</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
