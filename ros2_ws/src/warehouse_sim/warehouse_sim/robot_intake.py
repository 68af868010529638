"""Which robot states the simulator lets into its world (plain Python, no rclpy).

Why (issue #27): with ``auth: off`` anything on the domain can publish ``/<name>/state``; the
simulator kept 20 ghost robots from forged states and remembered every forged plan revision it
rejected. Here, in every auth mode, an incoming ``RobotState`` is checked with the shared
boundary checks (``help_common.validation.check_robot_state``) against the map; the robots of
the scenario and of the ``robots`` parameter ("known") are always admitted, any other robot
only while fewer than ``max_extra`` such extras are in the world; an extra robot silent for
``forget_after`` seconds is forgotten (its cell is free again); the rejected plan revisions
remembered (to log each once) and the state subscriptions are bounded too. Drops are counted
and logged through ``validation.DropLog`` (once per sender and reason a minute).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterable
from typing import Any

from help_common import validation

#: Robots beyond the known ones the world may hold (discovered robots, e.g. a hand-started one).
MAX_EXTRA_ROBOTS = 8
#: Seconds of silence after which an extra robot is removed from the world.
FORGET_AFTER = 60.0
#: (robot, revision) pairs of rejected plans remembered, to log each rejection once.
MAX_REJECTED = 256


class RobotIntake:
    """Admission of robot states into the simulated world, bounded in every map it keeps."""

    def __init__(self, bounds: validation.Bounds | None = None, *,
                 max_extra: int = MAX_EXTRA_ROBOTS, forget_after: float = FORGET_AFTER,
                 max_rejected: int = MAX_REJECTED) -> None:
        self.bounds = bounds or validation.Bounds()
        self.max_extra = max(0, int(max_extra))
        self.forget_after = float(forget_after)
        self.max_rejected = max(1, int(max_rejected))
        self.drops = validation.DropLog()
        self._heard: dict[str, float] = {}
        self._rejected: OrderedDict[tuple[str, int], None] = OrderedDict()

    def check(self, robot_id: str, msg: Any, *, known: Iterable[str],
              present: Iterable[str]) -> str:
        """'' when the state of ``robot_id`` (from its own topic) may go in, else why not.

        ``known``: the scenario's and the parameter's robots; ``present``: the world's robots.
        An empty ``robot_id`` in the message means the topic's robot."""
        claimed = getattr(msg, "robot_id", "")
        if claimed and claimed != robot_id:
            return f"robot_id {str(claimed)[:40]!r} on the state topic of {robot_id}"
        problem = validation.check_robot_state(_Named(msg, robot_id), self.bounds)
        if problem:
            return problem
        known, present = set(known), set(present)
        if robot_id not in known and robot_id not in present:
            extras = len(present - known)
            if extras >= self.max_extra:
                return (f"{extras} robots beyond the scenario's already (limit "
                        f"{self.max_extra})")
        return ""

    def may_subscribe(self, robot_id: str, subscribed: Iterable[str],
                      known: Iterable[str]) -> bool:
        """Whether to subscribe to one more robot's state topic (discovery is bounded too)."""
        known = set(known)
        if robot_id in known:
            return True
        others = len(set(subscribed) - known)
        return others < 2 * self.max_extra

    def heard(self, robot_id: str, now: float) -> None:
        self._heard[robot_id] = now

    def forget(self, now: float, *, known: Iterable[str], present: Iterable[str]) -> list[str]:
        """The extra robots to remove now: silent for ``forget_after`` s (or never heard)."""
        known, present = set(known), set(present)
        gone = []
        for robot_id in sorted(present - known):
            heard = self._heard.setdefault(robot_id, now)
            if now - heard > self.forget_after:
                gone.append(robot_id)
        for robot_id in [r for r in self._heard
                         if r in gone or (r not in known and r not in present)]:
            del self._heard[robot_id]
        return gone

    def first_rejection(self, robot_id: str, revision: int) -> bool:
        """True the first time this plan revision of this robot is rejected (log it)."""
        key = (robot_id, int(revision))
        if key in self._rejected:
            self._rejected.move_to_end(key)
            return False
        self._rejected[key] = None
        while len(self._rejected) > self.max_rejected:
            self._rejected.popitem(last=False)
        return True

    @property
    def rejected(self) -> int:
        return len(self._rejected)

    def drop(self, robot_id: str, problem: str, now: float) -> int | None:
        """Count a refused state; the number to report when a log line is due, else None."""
        return self.drops.drop("state", robot_id, now, kind=problem.split(" ", 1)[0])


class _Named:
    """``msg`` read through, with an empty robot_id taken as the topic's robot."""

    def __init__(self, msg: Any, robot_id: str) -> None:
        self._msg = msg
        self.robot_id = getattr(msg, "robot_id", "") or robot_id

    def __getattr__(self, name: str) -> Any:
        return getattr(self._msg, name)


def bounds_of(gridmap: Any) -> validation.Bounds:
    """The message bounds of a map (cells on it)."""
    return validation.Bounds(int(gridmap.width), int(gridmap.height))
