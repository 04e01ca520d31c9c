<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rrr3_trajectory</name>
  <version>0.1.0</version>
  <description>Triangle and rectangle platform paths, timing laws, joint setpoints and the trajectory_node.</description>
  <maintainer email="rrr3@example.com">rrr3 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rrr3_model</exec_depend>
  <exec_depend>rrr3_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
