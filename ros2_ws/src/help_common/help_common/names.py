"""The one place that names the fleet's topics and services.

Fleet-wide names are absolute; per-robot names are relative and resolve inside the robot's
namespace (a node started with namespace ``/forklift_1`` publishes ``state`` as
``/forklift_1/state``). Code that must address *another* robot's inbox uses ``robot_topic``.
"""

from __future__ import annotations

# Fleet-wide (absolute)
HELP_REQUESTS = "/help/requests"          # help_msgs/HelpRequest, every robot subscribes
WORLD_STATE = "/world/state"              # help_msgs/WorldState, simulator ground truth
CLOCK = "/clock"                          # rosgraph_msgs/Clock, simulated time
PLANNER_NAMESPACE = "planner"
PLANNER_SERVICE = "/planner/plan_path"    # help_msgs/srv/PlanPath

# Per robot (relative to the robot's namespace)
OFFERS = "help/offers"                    # help_msgs/HelpOffer, the requester's inbox
CONFIRMATIONS = "help/confirmations"      # help_msgs/HelpConfirmation, the helper's inbox
ACKS = "help/acks"                        # help_msgs/HelpAck, the requester's inbox
STATE = "state"                           # help_msgs/RobotState
CONFLICTS = "conflicts"                   # help_msgs/Conflict, from the robot's detector
CAMERA_IMAGE = "camera/image_raw"         # sensor_msgs/Image
CAMERA_INFO = "camera/camera_info"        # sensor_msgs/CameraInfo
EVENTS = "help/events"                    # std_msgs/String, one JSON protocol event per message

# Node-private (relative to the robot node itself)
RESET_SERVICE = "~/reset"                 # std_srvs/Trigger, back to the start cell, all forgotten

#: Name of the robot node inside each robot's namespace (peers are found by it in the graph).
ROBOT_NODE_NAME = "help_agent"


def robot_topic(robot_id: str, relative_name: str) -> str:
    """Absolute name of ``relative_name`` inside robot ``robot_id``'s namespace."""
    robot = robot_id.strip("/")
    if not robot or "/" in robot:
        raise ValueError(f"robot id must be a single namespace segment, got {robot_id!r}")
    return f"/{robot}/{relative_name}"
