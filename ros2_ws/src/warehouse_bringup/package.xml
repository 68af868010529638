<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>warehouse_bringup</name>
  <version>0.1.0</version>
  <description>Bringup of the warehouse fleet: the process launcher with supervision, launch files, fleet and scenario files.</description>
  <maintainer email="maintainers@warehouse-help.dev">Warehouse Help maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>help_common</exec_depend>
  <exec_depend>help_agent</exec_depend>
  <exec_depend>stl_planner</exec_depend>
  <exec_depend>warehouse_sim</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
