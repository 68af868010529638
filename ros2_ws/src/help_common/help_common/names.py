"""The one place that names the fleet's topics and services.

Fleet-wide names are absolute; per-robot names are relative and resolve inside the robot's
namespace (a node started with namespace ``/forklift_1`` publishes ``state`` as
``/forklift_1/state``). Code that must address *another* robot's inbox uses ``robot_topic``.
"""

from __future__ import annotations

import re

# Fleet-wide (absolute)
HELP_REQUESTS = "/help/requests"          # help_msgs/HelpRequest, every robot subscribes
WORLD_STATE = "/world/state"              # help_msgs/WorldState, simulator ground truth
CLOCK = "/clock"                          # rosgraph_msgs/Clock, simulated time
PLANNER_NAMESPACE = "planner"
PLANNER_NODE_NAME = "planner"
PLANNER_SERVICE_RELATIVE = "plan_path"    # inside the planner namespace
PLANNER_SERVICE = f"/{PLANNER_NAMESPACE}/{PLANNER_SERVICE_RELATIVE}"   # help_msgs/srv/PlanPath

# Shared language model (help_agent.llm_node, one per fleet)
LLM_NAMESPACE = "llm"
LLM_NODE_NAME = "llm_node"
LLM_SERVICE = f"/{LLM_NAMESPACE}/generate"         # help_msgs/srv/Generate
LLM_DIAGNOSTICS = f"/{LLM_NAMESPACE}/diagnostics"  # std_msgs/String, JSON queue/latency stats

# Simulator (node /warehouse_sim)
SIMULATOR_NODE_NAME = "warehouse_sim"
SIM_RESET_SERVICE = "~/reset"             # std_srvs/Trigger, relative to the simulator node
SIM_STEP_SERVICE = "~/step"               # std_srvs/Trigger
SIM_PAUSE_SERVICE = "~/pause"             # std_srvs/SetBool
SIM_CONTROL_SERVICE = "~/control"         # help_msgs/srv/Control, signed by the operator
SIM_RESET = f"/{SIMULATOR_NODE_NAME}/reset"
SIM_STEP = f"/{SIMULATOR_NODE_NAME}/step"
SIM_PAUSE = f"/{SIMULATOR_NODE_NAME}/pause"
SIM_CONTROL = f"/{SIMULATOR_NODE_NAME}/control"

# Conflict detector (one per robot, inside the robot's namespace)
DETECTOR_NODE_NAME = "conflict_detector"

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


_SEGMENT = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
#: Longest robot id accepted anywhere (ids become namespace segments and log keys).
MAX_ROBOT_ID_LENGTH = 64


def is_valid_robot_id(robot_id: object) -> bool:
    """A robot id is one ROS name segment: a letter, then letters, digits or ``_`` (<= 64)."""
    return (isinstance(robot_id, str) and 0 < len(robot_id) <= MAX_ROBOT_ID_LENGTH
            and "__" not in robot_id and _SEGMENT.fullmatch(robot_id) is not None)


def robot_topic(robot_id: str, relative_name: str) -> str:
    """Absolute name of ``relative_name`` inside robot ``robot_id``'s namespace.

    Raises ``ValueError`` for an id that is not a single valid name segment; callers that take
    ids from the wire check ``is_valid_robot_id`` first.
    """
    robot = str(robot_id).strip("/")
    if not is_valid_robot_id(robot):
        raise ValueError(f"robot id must be a single ROS name segment, got {robot_id!r}")
    return f"/{robot}/{relative_name}"
