"""One robot node in namespace /<name> (needs a full ROS 2 install with ``launch_ros``).

    ros2 launch warehouse_bringup robot.launch.py name:=forklift_1 params_file:=/path/robot.yaml

Without ``ros2 launch`` (PyPI wheels) use ``scripts/launch_robot.sh NAME ...`` instead.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    default_params = PathJoinSubstitution([FindPackageShare("help_agent"), "config", "robot.yaml"])
    return LaunchDescription([
        DeclareLaunchArgument("name", description="robot id; the node runs in namespace /<name>"),
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="robot parameters (see config/robot.yaml)"),
        Node(
            package="help_agent",
            executable="robot_node",
            name="help_agent",
            namespace=LaunchConfiguration("name"),
            parameters=[LaunchConfiguration("params_file")],
            output="screen",
            emulate_tty=True,
        ),
    ])
