<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>warehouse_experiments</name>
  <version>0.1.0</version>
  <description>Experiments 1 (NL to LTL) and 2 (fleet help trials), benchmarks and the fleet observer harness.</description>
  <maintainer email="maintainers@warehouse-help.dev">Warehouse Help maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>help_msgs</exec_depend>
  <exec_depend>help_common</exec_depend>
  <exec_depend>stl_planner</exec_depend>
  <exec_depend>help_agent</exec_depend>
  <exec_depend>warehouse_sim</exec_depend>
  <exec_depend>warehouse_bringup</exec_depend>
  <exec_depend>ros2_lite</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>lbt</exec_depend>

  <exec_depend>ament_index_python</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
