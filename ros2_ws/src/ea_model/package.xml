<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ea_model</name>
  <version>0.1.0</version>
  <description>Shared quadrotor model: parameters, rotations, dynamics, Jacobians, integrator, mixer, actuator lag (ROS-free).</description>
  <maintainer email="maintainers@ea-control.invalid">EA control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-coverage</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- workspace packages that only the tests import are not declared: colcon orders packages by
       test dependencies too, and those packages depend on this one (a cycle) -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
