"""ros2_lite: a `ros2` command line and rosbag2 bags for the PyPI-wheels ROS 2 install.

Subcommands: topic list/echo/info/type/hz/pub, node list/info, service list/call,
param list/get/set/describe/dump/load, interface show/list/package/packages,
bag record/info/play. Library use: ros2_lite.bag (writing/reading bags, no rclpy) and
ros2_lite.bag_ros (recording from and replaying onto a live graph).
"""

__version__ = '0.1.0'
