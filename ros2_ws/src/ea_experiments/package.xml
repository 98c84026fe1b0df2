<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ea_experiments</name>
  <version>0.1.0</version>
  <description>Experiments that fly: sweep planning and runners (local processes or a Dask cluster), the INDI study, the public code's noise-free flights; their tables and pages come from ea_analysis (which alone rebuilds them with --pages-only).</description>
  <maintainer email="maintainers@ea-control.invalid">EA control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ea_flight</exec_depend>
  <exec_depend>ea_bringup</exec_depend>
  <exec_depend>ea_analysis</exec_depend>
  <exec_depend>ea_reference</exec_depend>
  <exec_depend>python3-dask</exec_depend>  <!-- no rosdep key yet; pip: dask (pinned in requirements.txt); the Dask sweep runner only -->
  <exec_depend>python3-distributed</exec_depend>  <!-- no rosdep key yet; pip: distributed (pinned in requirements.txt); the Dask sweep runner only -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-numpy</test_depend>
  <test_depend>python3-scipy</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
