<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ea_bag</name>
  <version>0.1.0</version>
  <description>rosbag2 (Jazzy) MCAP bags written and read without the rosbag2 C++ stack, canonical CDR, and fixed-layout CDR codecs for the 1 kHz topics (ROS-free).</description>
  <maintainer email="maintainers@ea-control.invalid">EA control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>  <!-- no rosdep key yet; pip: zstandard (pinned in requirements.txt) -->
  <exec_depend>python3-lz4</exec_depend>  <!-- no rosdep key yet; pip: lz4 (pinned in requirements.txt); read only for lz4-compressed bags -->
  <exec_depend>python3-mcap-pip</exec_depend>  <!-- no rosdep key yet; pip: mcap (pinned in requirements.txt) -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>  <!-- no rosdep key yet; pip: rosbags (pinned in requirements.txt); a writer's schemas and type hashes (its Jazzy type store) -->
  <!-- rclpy only for message objects and type hashes (imported lazily); interface files (message
       definitions, type hashes, layouts of every recorded type) are read from AMENT_PREFIX_PATH -->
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
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
