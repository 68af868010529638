"""The robot's messages <-> the agent's plain events and effects (help_msgs, no rclpy).

Incoming messages (already accepted by ``help_common.validation``) become the agent's events;
the fields of a ``Publish`` / ``PublishState`` effect fill an outgoing message; a
``CallPlanner`` effect becomes a ``PlanPath`` request and its response a ``PlanOutcome``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from help_agent.robot_agent import (
    AckIn,
    CallPlanner,
    ConfirmationIn,
    ConflictIn,
    PeerState,
    PlanOutcome,
    RequestIn,
)
from help_common import auth, names
from help_common.convert import (
    cell_from_msg,
    cell_to_msg,
    cells_from_msgs,
    cells_to_msgs,
    regions_to_msgs,
)
from help_common.types import Cell
from help_msgs.msg import Conflict, HelpAck, HelpConfirmation, HelpOffer, RobotState
from help_msgs.srv import PlanPath

#: Publish kind -> (message type, inbox of the target robot); "request" is the broadcast.
INBOX = {"offer": (HelpOffer, names.OFFERS),
         "ack": (HelpAck, names.ACKS),
         "confirmation": (HelpConfirmation, names.CONFIRMATIONS)}


def claim(msg_type: type, topic: str, robot_id: str) -> Callable[[Any], Any] | None:
    """Who must have signed a message of ``msg_type`` on ``topic`` that robot ``robot_id``
    receives, when it is not the id the message speaks for (None: requester_id / helper_id /
    robot_id): its conflicts only by its own detector or the operator, ``/<robot>/state``
    only by that robot."""
    if msg_type is Conflict:
        signers = (auth.detector_id(robot_id), auth.OPERATOR_ID)
        return lambda _msg: signers
    if msg_type is RobotState and topic.startswith("/"):
        owner = topic.strip("/").split("/")[0]
        return lambda _msg: owner
    return None


def fill(msg: Any, fields: dict) -> Any:
    """Set plain ``fields`` on a message (cells and cell lists converted)."""
    for key, value in fields.items():
        if key in ("conflict_cell", "helper_cell", "cell"):
            value = cell_to_msg(value)
        elif key == "plan":
            value = cells_to_msgs(value)
        elif key == "help_regions":
            value = regions_to_msgs(value)
        setattr(msg, key, value)
    return msg


def request_in(msg: Any) -> RequestIn:
    return RequestIn(msg.request_id, msg.requester_id, int(msg.attempt), msg.description,
                     msg.conflict_id, msg.conflict_description, cell_from_msg(msg.conflict_cell),
                     int(msg.conflict_duration), tuple(msg.required_capabilities),
                     msg.requester_capabilities)


def ack_in(msg: Any) -> AckIn:
    return AckIn(msg.request_id, msg.helper_id, msg.requester_id, int(msg.result),
                 int(msg.sequence), msg.reason)


def confirmation_in(msg: Any) -> ConfirmationIn:
    return ConfirmationIn(msg.request_id, msg.requester_id, msg.helper_id, int(msg.decision),
                          int(msg.sequence))


def conflict_in(msg: Any) -> ConflictIn:
    return ConflictIn(msg.conflict_id, msg.robot_id, msg.description, msg.object_type,
                      cell_from_msg(msg.cell), int(msg.duration))


def world_in(msg: Any) -> tuple[list[PeerState], list[Cell]]:
    """The robots and the pallets of a ``WorldState`` message."""
    robots = [PeerState(r.robot_id, cell_from_msg(r.cell), tuple(cells_from_msgs(r.plan)),
                        int(r.plan_step), int(r.plan_revision), bool(r.carrying),
                        str(r.capabilities))
              for r in msg.robots]
    return robots, cells_from_msgs(msg.pallets)


def plan_request(effect: CallPlanner, map_yaml: str, values: dict[str, Any],
                 client_id: str = "") -> Any:
    """The ``PlanPath`` request of a ``CallPlanner`` effect (planner settings from the
    robot's parameter ``values``); ``client_id``: the robot (the planner's fair queuing and,
    in auth mode enforce, the signer the planner expects; the node signs it when sending)."""
    request = PlanPath.Request()
    request.client_id = client_id
    request.map_yaml = map_yaml
    request.extra_regions = regions_to_msgs(effect.regions)
    request.start = cell_to_msg(effect.start)
    request.spec = effect.spec
    request.help_spec = effect.help_spec
    request.horizon = int(values["horizon"])
    request.encoding = str(values["encoding"])
    request.time_limit = float(values["plan_time_limit"])
    return request


def plan_outcome(r: Any) -> PlanOutcome:
    """A ``PlanPath`` response as plain data."""
    return PlanOutcome(r.status, r.message, cells_from_msgs(r.path), int(r.makespan),
                       int(r.orig_makespan), int(r.tau_help), int(r.tau_new),
                       float(r.solve_seconds), orig_path=cells_from_msgs(r.orig_path))
