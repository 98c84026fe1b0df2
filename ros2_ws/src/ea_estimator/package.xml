<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ea_estimator</name>
  <version>0.1.0</version>
  <description>Error-state EKF over the ea_model dynamics and its Odometry node.</description>
  <maintainer email="maintainers@ea-control.invalid">EA control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ea_model</exec_depend>
  <exec_depend>ea_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- no rosdep key yet; pip: filterpy (test-only oracle of the UKF, pinned in requirements-test.txt) -->
  <test_depend>python3-filterpy-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
