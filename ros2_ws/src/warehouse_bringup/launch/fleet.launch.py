"""A planner, an optional simulator and every robot of a fleet file (full ROS 2 install).

    ros2 launch warehouse_bringup fleet.launch.py fleet:=/path/fleet_demo.yaml

The fleet file format is the one of ``scripts/launch_fleet.sh`` (warehouse_bringup.fleet),
which is the way to start a fleet with the PyPI wheels (no ``ros2 launch`` there).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def _nodes(context, *args, **kwargs):
    from help_common import names
    from warehouse_bringup import fleet as fleet_file

    fleet = fleet_file.load_fleet(LaunchConfiguration("fleet").perform(context))
    nodes = []
    if fleet_file.section_enabled(fleet.planner, fleet_file.PLANNER_MODULE, "planner"):
        nodes.append(Node(package="stl_planner", executable="planner_node",
                          namespace=names.PLANNER_NAMESPACE, output="screen",
                          parameters=[fleet.planner.get("parameters") or {}]))
    if fleet_file.section_enabled(fleet.simulator, fleet_file.SIMULATOR_MODULE, "simulator"):
        params = dict(fleet.simulator.get("parameters") or {})
        if fleet.simulator.get("scenario") is not None:
            import yaml

            params["scenario_yaml"] = yaml.safe_dump(fleet.simulator["scenario"], sort_keys=False)
        params.setdefault("robots", [r["id"] for r in fleet.robots])
        nodes.append(Node(package="warehouse_sim", executable="sim_node", output="screen",
                          parameters=[params]))
    for robot in fleet.robots:
        params = {k: v for k, v in robot.items() if k != "id" and v != []}
        nodes.append(Node(package="help_agent", executable="robot_node",
                          name=names.ROBOT_NODE_NAME, namespace=robot["id"], output="screen",
                          parameters=[params]))
        for extra in fleet.per_robot_nodes:
            module = str(extra["module"])
            if not fleet_file.section_enabled(extra, module, module):
                continue
            package, executable = module.split(".")[0], module.rsplit(".", 1)[-1]
            nodes.append(Node(package=package, executable=executable, namespace=robot["id"],
                              name=extra.get("name"), output="screen",
                              parameters=[extra.get("parameters") or {}]))
    return nodes


def generate_launch_description() -> LaunchDescription:
    default = PathJoinSubstitution(
        [FindPackageShare("warehouse_bringup"), "config", "fleet_demo.yaml"])
    return LaunchDescription([
        DeclareLaunchArgument("fleet", default_value=default, description="fleet YAML file"),
        OpaqueFunction(function=_nodes),
    ])
