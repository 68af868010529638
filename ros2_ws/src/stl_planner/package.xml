<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>stl_planner</name>
  <version>0.1.0</version>
  <description>STL language, STL to MILP path planner (Pyomo + HiGHS), planner node and stl-plan CLI.</description>
  <maintainer email="maintainers@warehouse-help.dev">Warehouse Help maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>help_msgs</exec_depend>
  <exec_depend>help_common</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- pip (in the project venv): pyomo, highspy, numpy -->

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-pyomo</exec_depend>
  <exec_depend>python3-highspy</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
