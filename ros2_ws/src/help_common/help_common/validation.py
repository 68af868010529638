"""Boundary checks of every message type a robot receives (plain Python, no rclpy).

Anything on the domain can publish to the protocol topics, so a receiver checks each message
before its contents reach a core: ids are single ROS name segments of bounded length, enums are
in range, costs are non-negative and bounded, floats finite, cells on the map, strings and
arrays bounded. Each ``check_*`` returns ``''`` for a usable message, else a short reason; the
node drops the message, counts it and logs it through ``DropLog`` (once per sender and topic
per minute), so a flood of malformed messages costs a counter, not a process.

Messages are read by attribute only (duck typing), so these checks are tested without DDS.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from help_common.constants import (
    MAX_COORDINATE,
    MAX_ID_LENGTH,
    MAX_LIST_LENGTH,
    MAX_PLAN_LENGTH,
    MAX_STEPS,
    MAX_STL_LENGTH,
    MAX_TEXT_LENGTH,
    ROBOT_STATUSES,
    AckResult,
    Decision,
    PlanStatus,
)
from help_common.names import is_valid_robot_id

#: Longest request / conflict id (requester id + nonce + counter fits easily).
MAX_REQUEST_ID_LENGTH = 2 * MAX_ID_LENGTH
#: Longest bidding window a request may announce (s).
MAX_BIDDING_WINDOW = 3600.0
#: Longest planner time an offer may report (s).
MAX_SOLVE_SECONDS = 3600.0
#: Largest attempt / sequence number accepted on the wire.
MAX_COUNTER = 1_000_000


@dataclass(frozen=True)
class Bounds:
    """The receiver's map size and horizon: cells must lie on the map, costs within reach."""

    width: int = MAX_COORDINATE
    height: int = MAX_COORDINATE
    max_cost: int = MAX_STEPS


def _id(value: Any, what: str) -> str:
    return "" if is_valid_robot_id(value) else f"{what} {str(value)[:80]!r} is not a valid id"


def _request_id(value: Any, what: str = "request_id") -> str:
    if not isinstance(value, str) or not 0 < len(value) <= MAX_REQUEST_ID_LENGTH:
        return f"{what} must be a non-empty string of at most {MAX_REQUEST_ID_LENGTH} chars"
    if not all(c.isalnum() or c in "-_." for c in value) or not value.isascii():
        return f"{what} {value[:80]!r} has characters other than letters, digits, - _ ."
    return ""


def _text(value: Any, what: str, limit: int = MAX_TEXT_LENGTH) -> str:
    if not isinstance(value, str):
        return f"{what} is not a string"
    return "" if len(value) <= limit else f"{what} has {len(value)} chars (limit {limit})"


def _int(value: Any, what: str, low: int, high: int) -> str:
    if isinstance(value, bool) or not isinstance(value, int):
        return f"{what} is not an integer"
    return "" if low <= value <= high else f"{what} {value} is outside [{low}, {high}]"


def _float(value: Any, what: str, low: float, high: float) -> str:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"{what} is not a number"
    if not math.isfinite(value):
        return f"{what} is not finite"
    return "" if low <= value <= high else f"{what} {value:g} is outside [{low:g}, {high:g}]"


def _enum(value: Any, what: str, allowed: Iterable[int]) -> str:
    allowed = tuple(int(a) for a in allowed)
    return "" if value in allowed else f"{what} {value!r} is not one of {list(allowed)}"


def _cell(cell: Any, what: str, bounds: Bounds) -> str:
    x, y = getattr(cell, "x", None), getattr(cell, "y", None)
    if isinstance(x, bool) or isinstance(y, bool) or not isinstance(x, int) \
            or not isinstance(y, int):
        return f"{what} is not a grid cell"
    if not (0 <= x < bounds.width and 0 <= y < bounds.height):
        return f"{what} ({x}, {y}) is off the {bounds.width}x{bounds.height} map"
    return ""


def _cells(cells: Any, what: str, bounds: Bounds, limit: int = MAX_PLAN_LENGTH) -> str:
    if len(cells) > limit:
        return f"{what} has {len(cells)} cells (limit {limit})"
    for i, c in enumerate(cells):
        problem = _cell(c, f"{what}[{i}]", bounds)
        if problem:
            return problem
    return ""


def _strings(values: Any, what: str, limit: int = MAX_TEXT_LENGTH) -> str:
    if len(values) > MAX_LIST_LENGTH:
        return f"{what} has {len(values)} entries (limit {MAX_LIST_LENGTH})"
    for v in values:
        problem = _text(v, f"an entry of {what}", limit)
        if problem:
            return problem
    return ""


def _first(*problems: str) -> str:
    return next((p for p in problems if p), "")


def check_request(msg: Any, bounds: Bounds = Bounds()) -> str:
    """help_msgs/HelpRequest."""
    return _first(
        _request_id(msg.request_id), _id(msg.requester_id, "requester_id"),
        _int(msg.attempt, "attempt", 0, MAX_COUNTER),
        _text(msg.description, "description"),
        _text(msg.conflict_id, "conflict_id", MAX_REQUEST_ID_LENGTH),
        _text(msg.conflict_description, "conflict_description"),
        _cell(msg.conflict_cell, "conflict_cell", bounds),
        _int(msg.conflict_duration, "conflict_duration", 0, MAX_STEPS),
        _strings(msg.required_capabilities, "required_capabilities", MAX_ID_LENGTH * 4),
        _text(msg.requester_capabilities, "requester_capabilities"),
        _float(msg.bidding_window, "bidding_window", 0.0, MAX_BIDDING_WINDOW))


def check_offer(msg: Any, bounds: Bounds = Bounds()) -> str:
    """help_msgs/HelpOffer: a feasible offer must price itself within the horizon."""
    problem = _first(
        _request_id(msg.request_id), _id(msg.helper_id, "helper_id"),
        _int(msg.attempt, "attempt", 0, MAX_COUNTER),
        _text(msg.offer_text, "offer_text"),
        _strings(msg.capabilities_used, "capabilities_used", MAX_ID_LENGTH * 4),
        _cell(msg.helper_cell, "helper_cell", bounds),
        _int(msg.distance_to_conflict, "distance_to_conflict", 0, MAX_STEPS),
        _text(msg.help_stl, "help_stl", MAX_STL_LENGTH),
        _text(msg.stl_source, "stl_source", MAX_ID_LENGTH),
        _int(msg.orig_makespan, "orig_makespan", 0, MAX_STEPS),
        _int(msg.new_makespan, "new_makespan", 0, MAX_STEPS),
        _float(msg.solve_seconds, "solve_seconds", 0.0, MAX_SOLVE_SECONDS),
        _enum(msg.plan_status, "plan_status", PlanStatus),
        _text(msg.decline_reason, "decline_reason"),
        _cells(msg.plan, "plan", bounds))
    if problem:
        return problem
    if len(msg.help_regions) > MAX_LIST_LENGTH:
        return f"help_regions has {len(msg.help_regions)} entries (limit {MAX_LIST_LENGTH})"
    for region in msg.help_regions:
        problem = _first(_text(region.name, "a region name", MAX_ID_LENGTH),
                         _cells(region.cells, f"region {str(region.name)[:40]!r}", bounds,
                                MAX_LIST_LENGTH))
        if problem:
            return problem
    if msg.can_help:
        return _first(_int(msg.tau_help, "tau_help", 0, bounds.max_cost),
                      _int(msg.tau_new, "tau_new", 0, bounds.max_cost))
    return _first(_int(msg.tau_help, "tau_help", -MAX_STEPS, MAX_STEPS),
                  _int(msg.tau_new, "tau_new", -MAX_STEPS, MAX_STEPS))


def check_confirmation(msg: Any) -> str:
    """help_msgs/HelpConfirmation."""
    return _first(
        _request_id(msg.request_id), _id(msg.requester_id, "requester_id"),
        _id(msg.helper_id, "helper_id"), _enum(msg.decision, "decision", Decision),
        _text(msg.strategy, "strategy", MAX_ID_LENGTH),
        _int(msg.sequence, "sequence", 0, MAX_COUNTER), _text(msg.reason, "reason"))


def check_ack(msg: Any) -> str:
    """help_msgs/HelpAck."""
    return _first(
        _request_id(msg.request_id), _id(msg.helper_id, "helper_id"),
        _id(msg.requester_id, "requester_id"), _enum(msg.result, "result", AckResult),
        _int(msg.sequence, "sequence", 0, MAX_COUNTER), _text(msg.reason, "reason"))


def check_conflict(msg: Any, bounds: Bounds = Bounds()) -> str:
    """help_msgs/Conflict (robot_id may be empty: the detector of this robot)."""
    return _first(
        "" if msg.robot_id == "" else _id(msg.robot_id, "robot_id"),
        "" if msg.conflict_id == "" else _request_id(msg.conflict_id, "conflict_id"),
        _text(msg.description, "description"), _text(msg.object_type, "object_type",
                                                     MAX_ID_LENGTH),
        _cell(msg.cell, "cell", bounds), _int(msg.duration, "duration", 0, MAX_STEPS),
        _float(msg.blocked_fraction, "blocked_fraction", 0.0, 1.0),
        _float(msg.confidence, "confidence", 0.0, 1.0),
        _text(msg.detector, "detector", MAX_ID_LENGTH * 4))


def check_robot_state(msg: Any, bounds: Bounds = Bounds()) -> str:
    """help_msgs/RobotState (inside WorldState or on a robot's state topic)."""
    return _first(
        _id(msg.robot_id, "robot_id"), _text(msg.robot_type, "robot_type", MAX_ID_LENGTH),
        _text(msg.capabilities, "capabilities"), _cell(msg.cell, "cell", bounds),
        "" if msg.status in ROBOT_STATUSES or msg.status == "" else
        f"status {str(msg.status)[:40]!r} is not one of {list(ROBOT_STATUSES)}",
        "" if msg.current_request_id == "" else _request_id(msg.current_request_id,
                                                            "current_request_id"),
        _strings(msg.task_specs, "task_specs", MAX_STL_LENGTH),
        _cells(msg.plan, "plan", bounds),
        _int(msg.plan_step, "plan_step", 0, MAX_PLAN_LENGTH),
        "" if len(msg.pick_steps) <= MAX_PLAN_LENGTH else "too many pick_steps",
        "" if len(msg.place_steps) <= MAX_PLAN_LENGTH else "too many place_steps")


def check_world_state(msg: Any, bounds: Bounds = Bounds()) -> str:
    """help_msgs/WorldState: every robot and pallet in it."""
    if len(msg.robots) > MAX_LIST_LENGTH * 4 or len(msg.pallets) > MAX_PLAN_LENGTH:
        return "too many robots or pallets"
    problem = _cells(msg.pallets, "pallets", bounds)
    if problem:
        return problem
    for robot in msg.robots:
        problem = check_robot_state(robot, bounds)
        if problem:
            return f"robot {str(robot.robot_id)[:40]!r}: {problem}"
    return ""


def sender_of(msg: Any) -> str:
    """The claimed sender of a message, printable and bounded (for logs and drop counters)."""
    for field in ("helper_id", "requester_id", "robot_id"):
        value = getattr(msg, field, None)
        if isinstance(value, str) and value:
            return value if is_valid_robot_id(value) else "<invalid id>"
    return "<unknown>"


class DropLog:
    """Counts dropped messages and says when a drop should be logged: once per minute per
    (topic, sender, kind of problem), with the number of drops since the last line, and at most
    ``max_lines`` lines per period in all (a flood under many sender ids). Bounded in memory."""

    def __init__(self, period: float = 60.0, max_keys: int = 256, max_lines: int = 20) -> None:
        self.period = period
        self.max_keys = max_keys
        self.max_lines = max_lines
        self._window: tuple[float, int] = (-math.inf, 0)
        self.total = 0
        self.by_topic: dict[str, int] = {}
        self._last: OrderedDict[tuple[str, str, str], tuple[float, int]] = OrderedDict()

    def drop(self, topic: str, sender: str, now: float, kind: str = "") -> int | None:
        """Count one drop; the number of drops to report when a log line is due, else None.
        ``kind``: what was wrong (e.g. the field name), so different problems of one sender
        are each reported."""
        self.total += 1
        self.by_topic[topic] = self.by_topic.get(topic, 0) + 1
        key = (topic, sender, kind)
        last, pending = self._last.pop(key, (-math.inf, 0))
        pending += 1
        start, lines = self._window
        if now - start >= self.period:
            start, lines = now, 0
        if now - last >= self.period and lines < self.max_lines:
            self._window = (start, lines + 1)
            self._last[key] = (now, 0)
            report: int | None = pending
        else:
            self._last[key] = (last, pending)
            report = None
        while len(self._last) > self.max_keys:
            self._last.popitem(last=False)
        return report
