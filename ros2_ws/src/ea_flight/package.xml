<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ea_flight</name>
  <version>0.1.0</version>
  <description>What a flight is, without flying it: the parameter schema of a whole flight (FlightConfig, composed from every package's config dataclasses), the presets lookup, and the core recording format (FlightRecord).</description>
  <maintainer email="maintainers@ea-control.invalid">EA control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ea_model</exec_depend>
  <exec_depend>ea_controller</exec_depend>
  <exec_depend>ea_estimator</exec_depend>
  <exec_depend>ea_reference</exec_depend>
  <exec_depend>ea_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>  <!-- no rosdep key yet; pip: zstandard (pinned in requirements.txt) -->
  <exec_depend>ament_index_python</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
