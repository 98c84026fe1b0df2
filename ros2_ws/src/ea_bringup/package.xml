<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ea_bringup</name>
  <version>0.1.0</version>
  <description>Closed-loop composition, bag recording, scoring and replay for the estimation-aware stack.</description>
  <maintainer email="maintainers@ea-control.invalid">EA control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ea_model</exec_depend>
  <exec_depend>ea_bag</exec_depend>
  <exec_depend>ea_ros</exec_depend>
  <exec_depend>ea_controller</exec_depend>
  <exec_depend>ea_sim</exec_depend>
  <exec_depend>ea_flight</exec_depend>
  <exec_depend>ea_estimator</exec_depend>
  <exec_depend>ea_reference</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>  <!-- no rosdep key yet; pip: zstandard (pinned in requirements.txt) -->
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>  <!-- no rosdep key yet; pip: foxglove-sdk (pinned in requirements.txt) -->
  <!-- the recorder and the Foxglove bridge import the message package of every recorded topic -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>python3-websockets</test_depend>
  <test_depend>python3-scipy</test_depend>
  <test_depend>mcap-ros2-support</test_depend>
  <test_depend>python3-mcap-pip</test_depend>  <!-- no rosdep key yet; pip: mcap (pinned in requirements.txt) -->

  <!-- workspace packages that only the tests import are not declared: colcon orders packages by
       test dependencies too, and those packages depend on this one (a cycle) -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
