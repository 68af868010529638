"""Ground truth of the simulated warehouse: static map, pallets, robots and discrete stepping.

Plain Python (no rclpy) so that the simulator's rules are unit-tested directly and the trial
runner can drive a world in-process as well as through ``sim_node``.

Step rules (one call of :meth:`World.step` = one time step of every robot's plan):

* A robot at plan index ``i`` tries to move to ``plan[i + 1]``. A plan entry equal to the
  current cell is a planned wait and always succeeds.
* It stays and is ``"blocked"`` when that cell holds a pallet it is not about to lift (it is about
  to lift it when it can lift, carries nothing and ``i + 1`` is one of its ``pick_steps``).
* It stays and is ``"waiting"`` when another robot occupies that cell at this step (a robot that
  stays, two robots swapping cells, or two robots entering the same cell: the one with the smaller
  id goes first). With ``robot_collisions=False`` robots pass through each other, as in the
  paper's grid world, where every robot plans alone (Experiment 2 uses this).
* On reaching index ``k`` (including index 0 of a newly adopted plan, applied at the next step
  before anyone moves): ``k`` in ``pick_steps`` -> a lifting robot picks up the pallet in its
  cell; ``k`` in ``place_steps`` -> it sets down what it carries in its cell.
* A robot past the end of its plan is ``"idle"``; one that moved or waited as planned is
  ``"executing"``.
"""

from __future__ import annotations

import random
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from help_common.capabilities import GENERIC_CAPABILITIES, default_capabilities
from help_common.capabilities import can_lift as can_lift_from_text
from help_common.constants import RobotStatus

Cell = tuple[int, int]

#: Heading used for a robot that has neither a planned nor a past move (east, +x).
DEFAULT_HEADING: Cell = (1, 0)

STATUS_IDLE = RobotStatus.IDLE.value
STATUS_EXECUTING = RobotStatus.EXECUTING.value
STATUS_BLOCKED = RobotStatus.BLOCKED.value
STATUS_WAITING = RobotStatus.WAITING.value
STATUS_OFFLINE = RobotStatus.OFFLINE.value


class GridMapLike(Protocol):
    """The part of ``stl_planner.gridmap.GridMap`` the simulator relies on."""

    width: int
    height: int
    regions: dict

    def is_free(self, cell: Cell) -> bool: ...

    def free_cells(self) -> Iterable[Cell]: ...


class WorldError(ValueError):
    """A request the world cannot carry out (bad plan, occupied cell, unknown id)."""


def as_cell(value: object, what: str = "cell") -> Cell:
    """Turn ``[x, y]``, ``(x, y)`` or an object with ``.x``/``.y`` into a cell tuple."""
    if hasattr(value, "x") and hasattr(value, "y"):
        return (int(value.x), int(value.y))  # type: ignore[attr-defined]
    if isinstance(value, (list, tuple)) and len(value) == 2:
        try:
            return (int(value[0]), int(value[1]))
        except (TypeError, ValueError):
            pass
    raise WorldError(f"{what} must be [x, y] with two integers, got {value!r}")


@dataclass
class Pallet:
    """A movable object in one cell; ``carrier`` is the robot holding it, if any."""

    pallet_id: str
    cell: Cell
    carrier: str | None = None


@dataclass
class Robot:
    """One robot as the simulator sees it (its plan is what the robot node last published)."""

    robot_id: str
    cell: Cell
    robot_type: str = "mobile_picker"
    capabilities: str = GENERIC_CAPABILITIES
    can_lift: bool = False
    plan: list[Cell] = field(default_factory=list)
    plan_step: int = 0
    plan_revision: int = 0
    pick_steps: frozenset[int] = frozenset()
    place_steps: frozenset[int] = frozenset()
    carrying: str | None = None
    status: str = STATUS_IDLE
    last_move: Cell | None = None
    actions_pending: bool = False
    adopted_revision: int | None = None   # None until a plan was adopted
    #: (revision, plan, plan_step, picks, places) of the plan a halt interrupted, else None
    halted: tuple[int, list[Cell], int, frozenset[int], frozenset[int]] | None = None

    def next_target(self) -> Cell | None:
        """Cell the robot tries to enter on the next step, or None when its plan is done."""
        if self.plan_step + 1 < len(self.plan):
            return self.plan[self.plan_step + 1]
        return None

    def heading(self) -> Cell:
        """Direction the robot (and its camera) faces, see :func:`heading_from_plan`."""
        return heading_from_plan(self.cell, self.plan, self.plan_step, self.last_move)

    def remaining_path(self) -> list[Cell]:
        """Plan cells after the current index (the robot's way ahead)."""
        return list(self.plan[self.plan_step + 1:])


def heading_from_plan(
    cell: Cell, plan: Sequence[Cell], plan_step: int, last_move: Cell | None = None
) -> Cell:
    """Direction of the next planned move, else the last move, else east.

    Planned waits are skipped, so a robot pausing in front of a pallet keeps looking at it.
    Shared by the simulator's camera and the detector node (which sees the same plan).
    """
    for nxt in list(plan)[plan_step + 1:]:
        if tuple(nxt) != tuple(cell):
            return _unit(nxt[0] - cell[0], nxt[1] - cell[1])
    return last_move or DEFAULT_HEADING


def _unit(dx: int, dy: int) -> Cell:
    """Axis-aligned unit direction of a displacement (dominant axis wins)."""
    if abs(dx) >= abs(dy):
        return (1 if dx > 0 else -1, 0) if dx else DEFAULT_HEADING
    return (0, 1 if dy > 0 else -1)


@dataclass
class StepEvent:
    """Something that happened in a step, for logs and tests."""

    step: int
    kind: str          # "pick", "place", "blocked", "waiting", "drop_pallet", "remove_pallet", ...
    robot_id: str = ""
    pallet_id: str = ""
    cell: Cell | None = None
    message: str = ""


class World:
    """Mutable ground truth. All cells are ``(x, y)``, x the column, y the row from the top."""

    def __init__(self, gridmap: GridMapLike, map_name: str = "", *,
                 robot_collisions: bool = True) -> None:
        self.gridmap = gridmap
        self.robot_collisions = robot_collisions
        self.map_name = map_name or str(getattr(gridmap, "name", ""))
        self.step_count = 0
        self.robots: dict[str, Robot] = {}
        self.pallets: dict[str, Pallet] = {}
        self.events: list[StepEvent] = []
        self._pallet_counter = 0

    # ----------------------------------------------------------------- queries
    def in_bounds(self, cell: Cell) -> bool:
        return 0 <= cell[0] < self.gridmap.width and 0 <= cell[1] < self.gridmap.height

    def is_static_free(self, cell: Cell) -> bool:
        """Inside the map and not a static obstacle (rack or wall)."""
        return self.in_bounds(cell) and bool(self.gridmap.is_free(cell))

    def pallet_at(self, cell: Cell) -> Pallet | None:
        """The pallet standing on the floor at ``cell`` (carried pallets are not on the floor)."""
        for pallet in self.pallets.values():
            if pallet.carrier is None and pallet.cell == cell:
                return pallet
        return None

    def robot_at(self, cell: Cell) -> Robot | None:
        for robot in self.robots.values():
            if robot.cell == cell:
                return robot
        return None

    def robot(self, robot_id: str) -> Robot:
        try:
            return self.robots[robot_id]
        except KeyError:
            raise WorldError(f"unknown robot {robot_id!r}; known: {sorted(self.robots)}") from None

    def floor_pallets(self) -> dict[Cell, str]:
        """Cell -> pallet id of every pallet on the floor."""
        return {p.cell: p.pallet_id for p in self.pallets.values() if p.carrier is None}

    # ----------------------------------------------------------------- editing
    def add_robot(
        self,
        robot_id: str,
        cell: Cell,
        robot_type: str = "mobile_picker",
        capabilities: str | None = None,
        can_lift: bool | None = None,
    ) -> Robot:
        """Place a new robot; its cell must be free of racks and other robots."""
        if not robot_id or "/" in robot_id:
            raise WorldError(f"robot id must be a non-empty name without '/', got {robot_id!r}")
        if robot_id in self.robots:
            raise WorldError(f"robot {robot_id!r} already exists")
        cell = as_cell(cell, f"start cell of {robot_id}")
        if not self.is_static_free(cell):
            raise WorldError(f"robot {robot_id!r} cannot start at {cell}: not a free map cell")
        other = self.robot_at(cell)
        if other is not None:
            raise WorldError(
                f"robot {robot_id!r} cannot start at {cell}: {other.robot_id} is there")
        if capabilities is None:
            capabilities = default_capabilities(robot_type)
        lift = can_lift_from_text(capabilities) if can_lift is None else bool(can_lift)
        if self.pallet_at(cell) is not None and not lift:
            raise WorldError(f"robot {robot_id!r} cannot start at {cell}: a pallet is there")
        robot = Robot(robot_id, cell, robot_type, capabilities, lift, plan=[cell])
        self.robots[robot_id] = robot
        return robot

    def remove_robot(self, robot_id: str) -> None:
        robot = self.robot(robot_id)
        if robot.carrying:
            self.pallets[robot.carrying].carrier = None
            self.pallets[robot.carrying].cell = robot.cell
        del self.robots[robot_id]

    def add_pallet(self, cell: Cell, pallet_id: str | None = None) -> Pallet:
        """Put a pallet on a free floor cell (no rack, no pallet, no robot that cannot lift)."""
        cell = as_cell(cell, "pallet cell")
        if pallet_id is None:
            pallet_id = self._new_pallet_id()
        if pallet_id in self.pallets:
            raise WorldError(f"pallet {pallet_id!r} already exists")
        if not self.is_static_free(cell):
            raise WorldError(f"cannot put pallet {pallet_id!r} at {cell}: not a free map cell")
        if self.pallet_at(cell) is not None:
            raise WorldError(f"cannot put pallet {pallet_id!r} at {cell}: a pallet is there")
        robot = self.robot_at(cell)
        if robot is not None and not robot.can_lift:
            raise WorldError(
                f"cannot put pallet {pallet_id!r} at {cell}: {robot.robot_id} is there")
        pallet = Pallet(pallet_id, cell)
        self.pallets[pallet_id] = pallet
        return pallet

    def remove_pallet(self, pallet_id: str) -> Pallet:
        try:
            pallet = self.pallets.pop(pallet_id)
        except KeyError:
            raise WorldError(f"unknown pallet {pallet_id!r}") from None
        if pallet.carrier is not None:
            self.robots[pallet.carrier].carrying = None
        return pallet

    def _new_pallet_id(self) -> str:
        while True:
            self._pallet_counter += 1
            candidate = f"pallet_{self._pallet_counter}"
            if candidate not in self.pallets:
                return candidate

    def set_plan(
        self,
        robot_id: str,
        plan: Sequence[Cell],
        revision: int,
        pick_steps: Iterable[int] = (),
        place_steps: Iterable[int] = (),
    ) -> bool:
        """Adopt ``plan`` if ``revision`` is new; returns True when it was adopted.

        The adopted revision re-published is ignored (robot nodes re-publish their state), so
        the sim does not restart a plan it is executing; a newer one restarts the robot on its
        plan, and so does an older one, which only a restarted robot process sends.
        ``plan[0]`` must be the robot's current cell, every cell must be free of racks, and
        consecutive cells must be equal or 4-neighbours.
        """
        robot = self.robot(robot_id)
        cells = [as_cell(c, f"plan cell {i} of {robot_id}") for i, c in enumerate(plan)]
        if robot.halted is not None:
            if self._resume(robot, revision, cells):
                return True
        elif robot.adopted_revision is not None:
            if revision == robot.adopted_revision:
                return False                  # the robot re-published the plan it runs
            # a lower revision comes only from a new process of the robot (a live one counts
            # up, and DDS keeps one writer's order): a restarted robot counts from 1 again
        if not cells:
            cells = [robot.cell]
        if cells[0] != robot.cell:
            raise WorldError(
                f"plan revision {revision} of {robot_id} starts at {cells[0]} but the robot is at "
                f"{robot.cell}; plan[0] must be the robot's current cell"
            )
        for i, cell in enumerate(cells):
            if not self.is_static_free(cell):
                raise WorldError(
                    f"plan revision {revision} of {robot_id}: cell {i} {cell} is not a free "
                    "map cell"
                )
            if i and abs(cell[0] - cells[i - 1][0]) + abs(cell[1] - cells[i - 1][1]) > 1:
                raise WorldError(
                    f"plan revision {revision} of {robot_id}: step {i - 1}->{i} jumps from "
                    f"{cells[i - 1]} to {cell}; moves must be to a 4-neighbour or a wait"
                )
        picks = frozenset(int(s) for s in pick_steps)
        places = frozenset(int(s) for s in place_steps)
        bad = sorted(s for s in picks | places if s < 0 or s >= len(cells))
        if bad:
            raise WorldError(
                f"plan revision {revision} of {robot_id}: pick/place steps {bad} are outside the "
                f"plan (0..{len(cells) - 1})"
            )
        if picks and not robot.can_lift:
            raise WorldError(f"plan revision {revision} of {robot_id}: it cannot lift pallets")
        robot.halted = None
        robot.plan = cells
        robot.plan_step = 0
        robot.plan_revision = revision
        robot.adopted_revision = revision
        robot.pick_steps = picks
        robot.place_steps = places
        robot.actions_pending = True
        robot.status = STATUS_EXECUTING if len(cells) > 1 else STATUS_IDLE
        return True

    def halt(self, robot_id: str) -> bool:
        """Stop executing ``robot_id``'s plan: it went silent (crashed, killed, cut off).

        A dead robot's last plan must not go on moving it (it would carry a pallet away that a
        re-auctioned helper is coming for). It stays where it is, an obstacle with status
        ``offline``; what it carries stays on it. Its next state resumes the interrupted plan
        if that is the plan it names (it was only slow), and otherwise starts the plan it names
        whatever its revision (a restarted robot counts revisions from 1 again). Returns True
        if the robot was moving or had a plan left, i.e. the halt changed something.
        """
        robot = self.robot(robot_id)
        if robot.halted is not None:
            return False
        robot.halted = (robot.plan_revision, list(robot.plan), robot.plan_step,
                        robot.pick_steps, robot.place_steps)
        changed = robot.next_target() is not None or robot.actions_pending
        robot.plan = [robot.cell]
        robot.plan_step = 0
        robot.pick_steps = frozenset()
        robot.place_steps = frozenset()
        robot.actions_pending = False
        robot.status = STATUS_OFFLINE
        return changed

    def _resume(self, robot: Robot, revision: int, cells: list[Cell]) -> bool:
        """Give a halted robot back the plan it was halted in, if that is what it names."""
        assert robot.halted is not None
        old_revision, plan, plan_step, picks, places = robot.halted
        if revision != old_revision or cells != plan:
            return False
        robot.halted = None
        robot.plan, robot.plan_step = plan, plan_step
        robot.pick_steps, robot.place_steps = picks, places
        robot.plan_revision = robot.adopted_revision = revision
        robot.status = STATUS_EXECUTING if robot.next_target() is not None else STATUS_IDLE
        return True

    # ----------------------------------------------------------------- stepping
    def step(self) -> list[StepEvent]:
        """Advance every robot by one step; returns the events of this step."""
        events: list[StepEvent] = []
        now = self.step_count + 1
        for robot in self._ordered():
            if robot.actions_pending:
                events += self._apply_actions(robot, self.step_count)
                robot.actions_pending = False

        movers = self._resolve_moves(now, events)
        for robot in self._ordered():
            target = movers.get(robot.robot_id)
            if target is None:
                continue
            if target != robot.cell:
                robot.last_move = (target[0] - robot.cell[0], target[1] - robot.cell[1])
                robot.cell = target
                if robot.carrying:
                    self.pallets[robot.carrying].cell = target
            robot.plan_step += 1
            robot.status = STATUS_EXECUTING if robot.next_target() is not None else STATUS_IDLE
            events += self._apply_actions(robot, now)
        self.step_count = now
        self.events += events
        return events

    def _ordered(self) -> list[Robot]:
        return [self.robots[rid] for rid in sorted(self.robots)]

    def _resolve_moves(self, now: int, events: list[StepEvent]) -> dict[str, Cell]:
        """Decide who moves where this step; blocked/waiting robots get their status set."""
        wanted: dict[str, Cell] = {}
        for robot in self._ordered():
            target = robot.next_target()
            if target is None:
                robot.status = STATUS_OFFLINE if robot.halted is not None else STATUS_IDLE
                continue
            if target != robot.cell:
                pallet = self.pallet_at(target)
                about_to_lift = (
                    robot.can_lift
                    and robot.carrying is None
                    and (robot.plan_step + 1) in robot.pick_steps
                )
                if pallet is not None and not about_to_lift:
                    robot.status = STATUS_BLOCKED
                    events.append(StepEvent(now, STATUS_BLOCKED, robot.robot_id, pallet.pallet_id,
                                            target, f"pallet {pallet.pallet_id} at {target}"))
                    continue
            wanted[robot.robot_id] = target
        if not self.robot_collisions:
            return wanted

        # Fixpoint: a robot whose target is held by a robot that stays, or that loses a tie,
        # or that would swap with another, waits; waiting makes it a stayer for the others.
        changed = True
        while changed:
            changed = False
            staying = {r.cell: r.robot_id for r in self.robots.values() if r.robot_id not in wanted}
            claimed: dict[Cell, str] = {}
            for rid in sorted(wanted):
                robot = self.robots[rid]
                target = wanted[rid]
                reason = ""
                if target == robot.cell:
                    pass
                elif target in staying:
                    reason = f"{staying[target]} occupies {target}"
                elif target in claimed:
                    reason = f"{claimed[target]} enters {target} first"
                else:
                    other = self.robot_at(target)
                    if other is not None and wanted.get(other.robot_id) == robot.cell:
                        reason = f"would swap cells with {other.robot_id}"
                if reason:
                    del wanted[rid]
                    robot.status = STATUS_WAITING
                    events.append(StepEvent(now, STATUS_WAITING, rid, cell=target, message=reason))
                    changed = True
                    break
                claimed[target] = rid
        return wanted

    def _apply_actions(self, robot: Robot, now: int) -> list[StepEvent]:
        events: list[StepEvent] = []
        index = robot.plan_step
        if index in robot.place_steps and robot.carrying is not None:
            if self.pallet_at(robot.cell) is not None:
                events.append(StepEvent(now, "place_failed", robot.robot_id, robot.carrying,
                                        robot.cell, "another pallet is already there"))
            else:
                pallet = self.pallets[robot.carrying]
                pallet.carrier = None
                pallet.cell = robot.cell
                robot.carrying = None
                events.append(StepEvent(now, "place", robot.robot_id, pallet.pallet_id, robot.cell))
        if index in robot.pick_steps and robot.can_lift and robot.carrying is None:
            pallet = self.pallet_at(robot.cell)
            if pallet is None:
                events.append(StepEvent(now, "pick_failed", robot.robot_id, cell=robot.cell,
                                        message="no pallet in the cell"))
            else:
                pallet.carrier = robot.robot_id
                robot.carrying = pallet.pallet_id
                events.append(StepEvent(now, "pick", robot.robot_id, pallet.pallet_id, robot.cell))
        return events

    # ----------------------------------------------------------------- conflicts
    def cell_ahead(self, robot_id: str, cells_ahead: int = 1, region_pattern: str = "") -> Cell:
        """A cell on the robot's remaining plan where a dropped pallet will block it.

        With ``region_pattern`` (fnmatch over region names, e.g. ``"aisle_*_entrance"``) the
        first remaining plan cell inside a matching region; else the ``cells_ahead``-th distinct
        cell ahead on the plan (the last one if the plan is shorter).
        """
        from fnmatch import fnmatch

        robot = self.robot(robot_id)
        ahead: list[Cell] = []
        for cell in robot.remaining_path():
            if cell != robot.cell and (not ahead or ahead[-1] != cell):
                ahead.append(cell)
        if not ahead:
            raise WorldError(f"robot {robot_id} has no cells ahead on its plan to block")
        if region_pattern:
            matching = {
                tuple(c)
                for name, cells in self.gridmap.regions.items()
                if fnmatch(name, region_pattern)
                for c in _region_cells(cells)
            }
            for cell in ahead:
                if cell in matching:
                    return cell
            raise WorldError(
                f"robot {robot_id}'s remaining plan enters no region matching {region_pattern!r}"
            )
        return ahead[min(max(cells_ahead, 1), len(ahead)) - 1]

    def drop_pallet_ahead(
        self,
        robot_id: str,
        cells_ahead: int = 1,
        region_pattern: str = "",
        pallet_id: str | None = None,
    ) -> Pallet:
        """Inject a conflict: put a pallet on the robot's way (see :meth:`cell_ahead`)."""
        cell = self.cell_ahead(robot_id, cells_ahead, region_pattern)
        pallet = self.add_pallet(cell, pallet_id)
        self.events.append(StepEvent(self.step_count, "drop_pallet", robot_id, pallet.pallet_id,
                                     cell, "conflict injected"))
        return pallet

    def drop_random_pallet_ahead(
        self, rng: random.Random, robot_ids: Sequence[str] | None = None, max_ahead: int = 3
    ) -> Pallet | None:
        """Seeded random conflict: a pallet 1..max_ahead cells ahead of a random moving robot.

        Returns None when no robot has a free cell ahead to block.
        """
        candidates: list[tuple[str, Cell]] = []
        for rid in sorted(robot_ids if robot_ids is not None else self.robots):
            if rid not in self.robots:
                continue
            robot = self.robots[rid]
            ahead = []
            for cell in robot.remaining_path():
                if cell != robot.cell and cell not in ahead:
                    ahead.append(cell)
            for cell in ahead[:max_ahead]:
                if self.pallet_at(cell) is None and self.robot_at(cell) is None:
                    candidates.append((rid, cell))
        if not candidates:
            return None
        rid, cell = rng.choice(candidates)
        pallet = self.add_pallet(cell)
        self.events.append(StepEvent(self.step_count, "drop_pallet", rid, pallet.pallet_id, cell,
                                     "random conflict injected"))
        return pallet


def _region_cells(cells: object) -> list[Cell]:
    """Cells of a region value, whether a list of [x, y] or of cell tuples."""
    if isinstance(cells, dict) and "cells" in cells:
        cells = cells["cells"]
    return [as_cell(c, "region cell") for c in cells]  # type: ignore[union-attr]



# ----------------------------------------------------------------- save / restore
#: Version of the saved world format (``world_to_dict``); another version is not restored.
STATE_FORMAT = 1


def scenario_fingerprint(text: str) -> str:
    """SHA-256 of a scenario's text: a saved world belongs to exactly this scenario."""
    import hashlib

    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def world_to_dict(world: World) -> dict:
    """The world's whole state as JSON-able data (the step history is not kept)."""
    robots = []
    for robot in world._ordered():
        halted = None
        if robot.halted is not None:
            rev, plan, step, picks, places = robot.halted
            halted = {"revision": rev, "plan": [list(c) for c in plan], "plan_step": step,
                      "pick_steps": sorted(picks), "place_steps": sorted(places)}
        robots.append({
            "id": robot.robot_id, "cell": list(robot.cell), "robot_type": robot.robot_type,
            "capabilities": robot.capabilities, "can_lift": robot.can_lift,
            "plan": [list(c) for c in robot.plan], "plan_step": robot.plan_step,
            "plan_revision": robot.plan_revision, "pick_steps": sorted(robot.pick_steps),
            "place_steps": sorted(robot.place_steps), "carrying": robot.carrying,
            "status": robot.status,
            "last_move": list(robot.last_move) if robot.last_move else None,
            "actions_pending": robot.actions_pending,
            "adopted_revision": robot.adopted_revision, "halted": halted,
        })
    pallets = [{"id": p.pallet_id, "cell": list(p.cell), "carrier": p.carrier}
               for p in sorted(world.pallets.values(), key=lambda p: p.pallet_id)]
    return {"format": STATE_FORMAT, "step": world.step_count, "map_name": world.map_name,
            "robot_collisions": world.robot_collisions, "pallet_counter": world._pallet_counter,
            "robots": robots, "pallets": pallets}


def world_from_dict(data: object, gridmap: GridMapLike) -> World:
    """A world rebuilt from ``world_to_dict`` data on ``gridmap``.

    The data comes from a file that may be stale, truncated or edited: every field is checked
    and anything that does not fit the map (a rack cell, a carrier that does not exist, two
    robots in one cell) raises ``WorldError`` instead of giving a half-restored world.
    """
    try:
        if not isinstance(data, dict) or data.get("format") != STATE_FORMAT:
            raise WorldError(f"not a saved world of format {STATE_FORMAT}")
        world = World(gridmap, str(data.get("map_name") or ""),
                      robot_collisions=bool(data["robot_collisions"]))
        world.step_count = _int(data["step"], "step")
        world._pallet_counter = _int(data.get("pallet_counter", 0), "pallet_counter")
        for entry in data["robots"]:
            cell = as_cell(entry["cell"], "robot cell")
            if not world.is_static_free(cell):
                raise WorldError(f"robot {entry['id']!r} at {cell}: not a free map cell")
            robot_id = str(entry["id"])
            if not robot_id or "/" in robot_id or robot_id in world.robots:
                raise WorldError(f"bad or duplicate robot id {robot_id!r}")
            # not add_robot: without robot collisions two robots may share a cell
            robot = Robot(robot_id, cell, str(entry["robot_type"]), str(entry["capabilities"]),
                          bool(entry["can_lift"]))
            world.robots[robot_id] = robot
            carrying = entry.get("carrying")
            robot.carrying = None if carrying is None else str(carrying)
            robot.plan = _cells(entry["plan"], robot.robot_id) or [cell]
            robot.plan_step = _int(entry["plan_step"], "plan_step")
            if robot.plan_step >= len(robot.plan):
                raise WorldError(f"robot {robot.robot_id!r}: plan_step beyond its plan")
            robot.plan_revision = _int(entry["plan_revision"], "plan_revision", low=-1)
            robot.pick_steps = frozenset(_int(s, "pick step") for s in entry["pick_steps"])
            robot.place_steps = frozenset(_int(s, "place step") for s in entry["place_steps"])
            robot.status = str(entry["status"])
            robot.last_move = (as_cell(entry["last_move"], "last move")
                               if entry.get("last_move") else None)
            robot.actions_pending = bool(entry["actions_pending"])
            adopted = entry.get("adopted_revision")
            robot.adopted_revision = None if adopted is None else _int(adopted, "revision",
                                                                       low=-1)
            halted = entry.get("halted")
            if halted:
                robot.halted = (_int(halted["revision"], "revision", low=-1),
                                _cells(halted["plan"], robot.robot_id),
                                _int(halted["plan_step"], "plan_step"),
                                frozenset(_int(s, "pick step") for s in halted["pick_steps"]),
                                frozenset(_int(s, "place step") for s in halted["place_steps"]))
        for entry in data["pallets"]:
            pallet_id = str(entry["id"])
            carrier = entry.get("carrier")
            cell = as_cell(entry["cell"], "pallet cell")
            if pallet_id in world.pallets or not world.is_static_free(cell):
                raise WorldError(f"pallet {pallet_id!r} at {cell}: duplicate or not free")
            if carrier is not None and str(carrier) not in world.robots:
                raise WorldError(f"pallet {pallet_id!r} carried by unknown robot {carrier!r}")
            world.pallets[pallet_id] = Pallet(pallet_id, cell,
                                              None if carrier is None else str(carrier))
        for robot in world.robots.values():
            if robot.carrying is not None:
                pallet = world.pallets.get(str(robot.carrying))
                if pallet is None or pallet.carrier != robot.robot_id:
                    raise WorldError(f"robot {robot.robot_id!r} carries an unknown pallet")
                robot.carrying = pallet.pallet_id
    except (KeyError, TypeError, AttributeError) as exc:
        raise WorldError(f"saved world is incomplete: {exc!r}") from None
    return world


def _int(value: object, what: str, low: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise WorldError(f"{what} must be an integer >= {low}, got {value!r}")
    return value


def _cells(values: object, robot_id: str) -> list[Cell]:
    if not isinstance(values, list):
        raise WorldError(f"plan of {robot_id!r} must be a list of cells")
    return [as_cell(c, f"plan cell of {robot_id}") for c in values]


def save_state(path: str, data: dict) -> None:
    """Write ``data`` as JSON to ``path`` atomically (temporary file, fsync, rename).

    A simulator killed while saving leaves the previous file whole, never a truncated one.
    """
    import json

    from help_common.files import write_atomic

    write_atomic(path, json.dumps(data, separators=(",", ":")))


def load_state(path: str) -> dict | None:
    """The JSON saved at ``path``; None when there is none. A corrupt file raises WorldError."""
    import json

    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise WorldError(f"cannot read saved state {path}: {exc}") from None
    if not isinstance(data, dict):
        raise WorldError(f"saved state {path} is not a JSON object")
    return data
