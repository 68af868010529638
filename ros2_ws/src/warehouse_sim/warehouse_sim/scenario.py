"""Scenario files and the simulation loop around a :class:`~warehouse_sim.world.World`.

A scenario is YAML (all keys but ``robots`` optional)::

    name: aisle_2_blocked
    map: warehouse_15x10          # map name (stl_planner/maps/<name>.yaml), or a path relative to
                                  # the scenario file, or absolute; default: the sim's map_file
    robots:
      - id: mobile_1
        type: mobile_picker       # forklift | mobile_picker | any name
        capabilities: "can navigate; cannot lift pallets"   # default from the type
        can_lift: false           # default: read from capabilities
        start: [7, 0]
        plan: [[7, 0], [7, 1], [7, 2], [7, 3]]   # optional initial plan (robot nodes override it)
        pick_steps: []
        place_steps: []
    pallets:
      - {id: pallet_1, cell: [3, 9]}
    robot_collisions: true        # false: robots pass through each other (paper's grid world)
    events:                       # applied before the robots move in step `step` (1 = first step)
      - step: 2
        drop_pallet: {id: blocker, ahead_of: mobile_1, region: "aisle_*_entrance"}
      - step: 3
        drop_pallet: {cell: [10, 5]}
      - step: 2
        drop_pallet: {ahead_of: mobile_1, cells_ahead: 2}
      - step: 20
        remove_pallet: {id: blocker}
    random_conflicts:             # seeded: `count` pallets dropped 1..max_ahead cells ahead of a
      seed: 7                     # random robot of `robots` at random steps in [first, last]
      count: 1
      robots: [mobile_1]
      steps: [1, 5]
      max_ahead: 3

A ``drop_pallet`` that cannot be applied (no plan ahead, cell taken) is skipped and logged as a
``"drop_failed"`` event instead of stopping the simulation.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from warehouse_sim.world import Cell, GridMapLike, StepEvent, World, WorldError, as_cell

#: The top-level keys of a scenario (the fleet launcher checks a fleet file's scenario with it).
SCENARIO_KEYS = frozenset({"name", "map", "robots", "pallets", "events", "random_conflicts",
                           "robot_collisions"})


class ScenarioError(ValueError):
    """A scenario file that cannot be read; the message says where and why."""


@dataclass
class RobotSpec:
    robot_id: str
    start: Cell
    robot_type: str = "mobile_picker"
    capabilities: str | None = None
    can_lift: bool | None = None
    plan: list[Cell] = field(default_factory=list)
    pick_steps: list[int] = field(default_factory=list)
    place_steps: list[int] = field(default_factory=list)


@dataclass
class ScenarioEvent:
    step: int
    action: str                   # "drop_pallet" | "remove_pallet"
    pallet_id: str | None = None
    cell: Cell | None = None
    ahead_of: str = ""
    cells_ahead: int = 1
    region: str = ""


@dataclass
class RandomConflicts:
    seed: int = 0
    count: int = 1
    robots: list[str] = field(default_factory=list)   # empty = every robot
    first_step: int = 1
    last_step: int = 10
    max_ahead: int = 3


@dataclass
class Scenario:
    name: str = "empty"
    map_ref: str = ""
    robots: list[RobotSpec] = field(default_factory=list)
    pallets: list[tuple[str | None, Cell]] = field(default_factory=list)
    events: list[ScenarioEvent] = field(default_factory=list)
    random_conflicts: RandomConflicts | None = None
    base_dir: Path | None = None
    robot_collisions: bool = True

    @classmethod
    def load(cls, path: str | Path) -> Scenario:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ScenarioError(f"cannot read scenario file {path}: {exc.strerror}") from None
        return cls.from_yaml_text(text, base_dir=path.parent, source=str(path))

    @classmethod
    def from_yaml_text(
        cls, text: str, base_dir: Path | None = None, source: str = "scenario"
    ) -> Scenario:
        from stl_planner.gridmap import MapError, load_map_yaml

        try:
            # the one bounded loader of outside YAML: no anchors/aliases (an alias bomb in
            # scenario_yaml or LOAD_SCENARIO would expand in the simulator), bounded size
            data = load_map_yaml(text, what="scenario")
        except MapError as exc:
            raise ScenarioError(f"{source}: {exc}") from None
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ScenarioError(f"{source}: top level must be a mapping, got {type(data).__name__}")
        try:
            return cls._from_dict(data, base_dir, source)
        except (WorldError, TypeError, ValueError, KeyError) as exc:
            if isinstance(exc, ScenarioError):
                raise
            raise ScenarioError(f"{source}: {exc}") from None

    @classmethod
    def _from_dict(cls, data: dict[str, Any], base_dir: Path | None, source: str) -> Scenario:
        known = set(SCENARIO_KEYS)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ScenarioError(f"{source}: unknown keys {unknown}; known: {sorted(known)}")
        robots = []
        for i, item in enumerate(_as_list(data.get("robots"), "robots")):
            if not isinstance(item, dict) or "id" not in item or "start" not in item:
                raise ScenarioError(f"{source}: robots[{i}] needs at least 'id' and 'start'")
            robots.append(RobotSpec(
                robot_id=str(item["id"]),
                start=as_cell(item["start"], f"robots[{i}].start"),
                robot_type=str(item.get("type", "mobile_picker")),
                capabilities=item.get("capabilities"),
                can_lift=item.get("can_lift"),
                plan=[as_cell(c, f"robots[{i}].plan") for c in _as_list(item.get("plan"), "plan")],
                pick_steps=[int(s) for s in _as_list(item.get("pick_steps"), "pick_steps")],
                place_steps=[int(s) for s in _as_list(item.get("place_steps"), "place_steps")],
            ))
        pallets = []
        for i, item in enumerate(_as_list(data.get("pallets"), "pallets")):
            if isinstance(item, dict):
                pallets.append((item.get("id"), as_cell(item.get("cell"), f"pallets[{i}].cell")))
            else:
                pallets.append((None, as_cell(item, f"pallets[{i}]")))
        events = [_parse_event(item, i) for i, item in enumerate(_as_list(data.get("events"),
                                                                           "events"))]
        rc = data.get("random_conflicts")
        random_conflicts = None
        if rc is not None:
            if not isinstance(rc, dict):
                raise ScenarioError(f"{source}: random_conflicts must be a mapping")
            steps = _as_list(rc.get("steps", [1, 10]), "random_conflicts.steps")
            if len(steps) != 2 or int(steps[0]) > int(steps[1]) or int(steps[0]) < 1:
                raise ScenarioError(f"{source}: random_conflicts.steps must be [first, last] >= 1")
            random_conflicts = RandomConflicts(
                seed=int(rc.get("seed", 0)),
                count=int(rc.get("count", 1)),
                robots=[str(r) for r in _as_list(rc.get("robots"), "random_conflicts.robots")],
                first_step=int(steps[0]),
                last_step=int(steps[1]),
                max_ahead=int(rc.get("max_ahead", 3)),
            )
        return cls(
            name=str(data.get("name", "scenario")),
            map_ref=str(data.get("map") or ""),
            robots=robots,
            pallets=pallets,
            events=events,
            random_conflicts=random_conflicts,
            base_dir=base_dir,
            robot_collisions=bool(data.get("robot_collisions", True)),
        )

    def resolve_map_path(self) -> Path | None:
        """Path of the scenario's map, or None when it names none (use the sim's map_file)."""
        if not self.map_ref:
            return None
        candidate = Path(self.map_ref)
        if candidate.is_absolute():
            return candidate
        if self.base_dir is not None and (self.base_dir / candidate).is_file():
            return self.base_dir / candidate
        from stl_planner.gridmap import default_map_path

        maps_dir = Path(default_map_path()).parent
        name = self.map_ref if self.map_ref.endswith((".yaml", ".yml")) else f"{self.map_ref}.yaml"
        return maps_dir / name


def _as_list(value: Any, what: str) -> list:
    if value is None:
        return []
    if not isinstance(value, list):
        raise ScenarioError(f"'{what}' must be a list, got {type(value).__name__}")
    return value


def _parse_event(item: Any, index: int) -> ScenarioEvent:
    if not isinstance(item, dict) or "step" not in item:
        raise ScenarioError(f"events[{index}] must be a mapping with 'step' and one action")
    actions = [k for k in ("drop_pallet", "remove_pallet") if k in item]
    if len(actions) != 1:
        raise ScenarioError(f"events[{index}] needs exactly one of drop_pallet / remove_pallet")
    action = actions[0]
    body = item[action] or {}
    if not isinstance(body, dict):
        raise ScenarioError(f"events[{index}].{action} must be a mapping")
    event = ScenarioEvent(step=int(item["step"]), action=action, pallet_id=body.get("id"))
    if action == "remove_pallet":
        if not event.pallet_id:
            raise ScenarioError(f"events[{index}].remove_pallet needs an 'id'")
        return event
    if "cell" in body:
        event.cell = as_cell(body["cell"], f"events[{index}].drop_pallet.cell")
    elif "ahead_of" in body:
        event.ahead_of = str(body["ahead_of"])
        event.cells_ahead = int(body.get("cells_ahead", 1))
        event.region = str(body.get("region", ""))
    else:
        raise ScenarioError(f"events[{index}].drop_pallet needs 'cell' or 'ahead_of'")
    return event


def load_gridmap(path: str | Path | None = None) -> GridMapLike:
    """Load a map with the one map loader, ``stl_planner.gridmap`` (default map when None)."""
    from stl_planner.gridmap import GridMap, default_map_path

    return GridMap.load(path if path is not None else default_map_path())


def build_world(scenario: Scenario, gridmap: GridMapLike) -> World:
    """A fresh world with the scenario's robots, pallets and initial plans."""
    world = World(gridmap, robot_collisions=scenario.robot_collisions)
    for pallet_id, cell in scenario.pallets:
        world.add_pallet(cell, pallet_id)
    for spec in scenario.robots:
        world.add_robot(spec.robot_id, spec.start, spec.robot_type, spec.capabilities,
                        spec.can_lift)
    for spec in scenario.robots:
        if spec.plan:
            world.set_plan(spec.robot_id, spec.plan, 0, spec.pick_steps, spec.place_steps)
            # Any revision a robot node publishes (from 0 up) replaces the scenario's plan.
            world.robots[spec.robot_id].adopted_revision = -1
    return world


class Simulation:
    """World + the scenario's scheduled and random conflict injections."""

    def __init__(self, gridmap: GridMapLike, scenario: Scenario | None = None) -> None:
        self.gridmap = gridmap
        self.scenario = scenario or Scenario()
        self.reset()

    def reset(self) -> None:
        """Back to step 0 of the current scenario (same random conflicts: same seed)."""
        self.world = build_world(self.scenario, self.gridmap)
        self._schedule: list[ScenarioEvent] = sorted(self.scenario.events, key=lambda e: e.step)
        self._random_steps: list[int] = []
        rc = self.scenario.random_conflicts
        self._rng = random.Random(rc.seed if rc else 0)
        if rc is not None:
            self._random_steps = sorted(
                self._rng.randint(rc.first_step, rc.last_step) for _ in range(rc.count)
            )

    def load(self, scenario: Scenario, gridmap: GridMapLike | None = None) -> None:
        """Switch to another scenario at step 0; on an error the old one stays loaded."""
        gridmap = gridmap if gridmap is not None else self.gridmap
        build_world(scenario, gridmap)          # raises WorldError before anything changes
        self.scenario, self.gridmap = scenario, gridmap
        self.reset()

    def resume(self, world: World) -> None:
        """Continue the current scenario from a restored ``world`` (a restarted simulator):
        injections due up to its step are not applied again (random ones are drawn anew)."""
        self.reset()
        self.world = world
        self._schedule = [e for e in self._schedule if e.step > world.step_count]
        self._random_steps = [s for s in self._random_steps if s > world.step_count]

    @property
    def step_count(self) -> int:
        return self.world.step_count

    def step(self) -> list[StepEvent]:
        """Apply the injections due at the coming step, then move every robot once."""
        world = self.world
        now = world.step_count + 1
        first_new = len(world.events)
        while self._schedule and self._schedule[0].step <= now:
            self._apply(self._schedule.pop(0))
        rc = self.scenario.random_conflicts
        while rc is not None and self._random_steps and self._random_steps[0] <= now:
            self._random_steps.pop(0)
            if world.drop_random_pallet_ahead(self._rng, rc.robots or None, rc.max_ahead) is None:
                world.events.append(StepEvent(now, "drop_failed", message="no robot to block"))
        injected = world.events[first_new:]
        for event in injected:
            event.step = now              # they belong to the coming step
        return injected + world.step()

    def _apply(self, event: ScenarioEvent) -> None:
        """Carry out one scheduled injection; a failure becomes a 'drop_failed' event."""
        world = self.world
        try:
            if event.action == "remove_pallet":
                pallet = world.remove_pallet(event.pallet_id or "")
                world.events.append(StepEvent(world.step_count, "remove_pallet",
                                              pallet_id=pallet.pallet_id, cell=pallet.cell))
            elif event.cell is not None:
                pallet = world.add_pallet(event.cell, event.pallet_id)
                world.events.append(StepEvent(world.step_count, "drop_pallet",
                                              pallet_id=pallet.pallet_id, cell=pallet.cell))
            else:
                world.drop_pallet_ahead(event.ahead_of, event.cells_ahead, event.region,
                                        event.pallet_id)
        except WorldError as exc:
            world.events.append(StepEvent(world.step_count, "drop_failed", event.ahead_of,
                                          event.pallet_id or "", event.cell, str(exc)))
