<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ea_ros</name>
  <version>0.1.0</version>
  <description>ROS side shared by the nodes: message &lt;-&gt; array conversion, message guards, QoS, parameter declaration, the lockstep run loop. Everything ROS-free stays in ea_model.</description>
  <maintainer email="maintainers@ea-control.invalid">EA control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ea_model</exec_depend>
  <exec_depend>ea_bag</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <!-- the topic table (ea_ros.topics) names these message packages -->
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
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>  <!-- no rosdep key yet; pip: rosbags (pinned in requirements.txt); test_ros_frames decodes with it -->
  <!-- workspace packages that only the tests import are not declared: colcon orders packages by
       test dependencies too, and those packages depend on this one (a cycle) -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
