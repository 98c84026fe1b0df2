<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ea_analysis</name>
  <version>0.1.0</version>
  <description>ROS-free analysis of recorded flights, never flying one: scores, statistics, estimator consistency, the frequency study, figures, and every generated page (sweep, INDI study, public code) with its --pages-only rebuild from the committed CSVs.</description>
  <maintainer email="maintainers@ea-control.invalid">EA control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ea_model</exec_depend>
  <exec_depend>ea_bag</exec_depend>
  <exec_depend>ea_ros</exec_depend>
  <exec_depend>ea_controller</exec_depend>
  <exec_depend>ea_estimator</exec_depend>
  <exec_depend>ea_reference</exec_depend>
  <exec_depend>ea_flight</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python-control-pip</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>  <!-- no rosdep key yet; pip: mcap (pinned in requirements.txt) -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>ea_bringup</test_depend>  <!-- the tests fly short flights to have recordings to read -->
  <test_depend>python3-yaml</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>  <!-- an outside reader of the bags (test oracle) -->
  <test_depend>rclpy</test_depend>
  <test_depend>rcl_interfaces</test_depend>
  <test_depend>builtin_interfaces</test_depend>
  <test_depend>diagnostic_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
