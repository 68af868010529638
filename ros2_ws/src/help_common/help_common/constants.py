"""Protocol and status constants of the wire contract (plain Python, no rclpy).

The enum values equal the constants of the help_msgs messages; ``test_constants`` pins them to
the generated message classes, so a change on either side fails a test.
"""

from __future__ import annotations

from enum import IntEnum, StrEnum


class Decision(IntEnum):
    """Requester decisions (help_msgs/HelpConfirmation)."""

    ACCEPT = 1
    REJECT = 2
    CANCEL = 3
    CLOSE = 4


class AckResult(IntEnum):
    """Helper answers (help_msgs/HelpAck)."""

    COMMITTED = 1
    REFUSED = 2
    RELEASED = 3
    COMPLETED = 4
    FAILED = 5


class PlanStatus(IntEnum):
    """How the helper's plans for an offer ended (help_msgs/HelpOffer.plan_status)."""

    NONE = 0
    OPTIMAL = 1
    INFEASIBLE = 2
    TIMEOUT = 3
    ERROR = 4


class RobotStatus(StrEnum):
    """Vocabulary of ``RobotState.status`` shared by robots, simulator and tools."""

    IDLE = "idle"
    EXECUTING = "executing"
    BLOCKED = "blocked"
    WAITING = "waiting"
    HELPING = "helping"
    OFFLINE = "offline"


ROBOT_STATUSES: tuple[str, ...] = tuple(s.value for s in RobotStatus)

#: Upper bounds every receiver enforces on incoming messages (see ``help_common.validation``).
MAX_ID_LENGTH = 64
MAX_TEXT_LENGTH = 2000
MAX_STL_LENGTH = 2000
MAX_LIST_LENGTH = 64
MAX_PLAN_LENGTH = 2000
MAX_COORDINATE = 10_000
MAX_STEPS = 100_000

#: What a PlanPath request may ask for: the planner refuses more (stl_planner.solver_pool
#: RequestLimits), so a robot refuses a parameter beyond it (help_agent.parameters.BOUNDS).
MAX_HORIZON = 1_000
MAX_PLAN_TIME_LIMIT = 30.0
PLAN_ENCODINGS: tuple[str, ...] = ("auto", "general", "compact")
