"""Everything a fleet file says, checked before the launcher starts anything (issue #26).

Without it a bad fleet file surfaced late: a robot with an unknown region or a start cell in a
wall exited 2 at start, a simulator parameter typo was ignored, a scenario typo restarted the
simulator in a loop. ``check_fleet`` reports every problem at once, each naming the file, the
line (from the YAML nodes' marks) and the key, with a did-you-mean for unknown keys. It reuses
the robot's own rules (``help_agent.parameters.check_bound``, ``robot_config.load_grid``,
``planning.check_tasks``) and the scenario loader, so the launcher refuses exactly what the
processes would. Plain Python (no rclpy).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from help_agent.parameters import PARAMETERS, check_bound
from help_common import names
from help_common.capabilities import DEFAULT_CAPABILITIES

Path_ = tuple[Any, ...]          # a key path: ("robots", 0, "tasks", 1)

TOP_KEYS = frozenset({"planner", "simulator", "llm", "per_robot_nodes", "defaults", "robots",
                      "map_file", "domain", "auth", "keystore"})
SECTION_KEYS: dict[str, frozenset[str]] = {
    "planner": frozenset({"enabled", "parameters"}),
    "simulator": frozenset({"enabled", "parameters", "scenario"}),
    "llm": frozenset({"parameters"}),
}
PER_ROBOT_NODE_KEYS = frozenset({"module", "name", "enabled", "parameters"})
ROBOT_KEYS = frozenset(PARAMETERS) | {"id"}

#: Parameters each node declares (the nodes import rclpy, so their declarations cannot be read
#: here; test_fleet_check compares these tables with the nodes' sources).
NODE_PARAMETERS: dict[str, frozenset[str]] = {
    "stl_planner.planner_node": frozenset({
        "map_file", "default_horizon", "default_time_limit", "max_workers",
        "max_cells_times_horizon", "max_time_limit", "max_per_client", "max_queue_per_client",
        "keystore", "auth_mode"}),
    "warehouse_sim.sim_node": frozenset({
        "control_signers", "map_file", "step_period", "autostart", "scenario_file",
        "scenario_yaml", "state_file", "robots", "camera_robots", "discover_robots",
        "robot_timeout", "publish_camera", "camera_every", "camera_noise",
        "camera.mount_height", "camera.mount_back", "camera.pitch_deg", "camera.max_range",
        "keystore", "auth_mode"}),
    "help_agent.llm_node": frozenset({
        "model_path", "n_ctx", "n_threads", "max_queue", "max_per_client", "max_turn_seconds",
        "cache_entries", "cache_mb", "memo_entries", "default_timeout", "max_timeout",
        "default_max_tokens", "diagnostics_period"}),
    "warehouse_sim.detector_node": frozenset({
        "robot_id", "backend", "model_dir", "vlm_device", "vlm_max_new_tokens",
        "report_robots", "min_confidence", "clear_frames", "confirm_frames",
        "republish_every", "check_without_plan", "camera.mount_height", "camera.mount_back",
        "camera.pitch_deg", "camera.max_range", "keystore", "auth_mode"}),
}
SECTION_MODULES = {"planner": "stl_planner.planner_node", "simulator": "warehouse_sim.sim_node",
                   "llm": "help_agent.llm_node"}


def shown_path(path: Path_) -> str:
    """``robots[0].tasks[1]`` for ("robots", 0, "tasks", 1)."""
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text or "(top level)"


def key_lines(text: str) -> dict[Path_, int]:
    """1-based line of every key path of a YAML text ({} when it does not compose)."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return {}
    lines: dict[Path_, int] = {}

    def walk(node: Any, path: Path_) -> None:
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                sub = (*path, key.value)
                lines.setdefault(sub, key.start_mark.line + 1)
                walk(value, sub)
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                lines.setdefault((*path, i), item.start_mark.line + 1)
                walk(item, (*path, i))

    if root is not None:
        walk(root, ())
    return lines


def did_you_mean(word: Any, known: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for a close known word, else ''."""
    close = difflib.get_close_matches(str(word), sorted(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


class _Report:
    """Collects problems, each named by file, line and key path."""

    def __init__(self, source: str, lines: dict[Path_, int]) -> None:
        self.source = source
        self.lines = lines
        self.problems: list[str] = []
        self.problems_at: list[tuple[int, str]] = []

    def add(self, path: Path_, message: str) -> None:
        line = None
        for cut in range(len(path), 0, -1):      # the nearest key that has a line
            line = self.lines.get(tuple(path[:cut]))
            if line is not None:
                break
        where = f"{self.source}:{line}" if line else self.source
        self.problems.append(f"{where}: {shown_path(path)}: {message}")
        self.problems_at.append((line or 0, self.problems[-1]))

    def unknown_keys(self, mapping: dict[Any, Any], known: Iterable[str], path: Path_,
                     what: str) -> None:
        known = sorted(known)
        for key in mapping:
            if key not in known:
                hint = did_you_mean(key, known) or f"; known: {', '.join(known)}"
                self.add((*path, key), f"unknown {what} {str(key)[:80]!r}{hint}")

    def sorted_problems(self) -> list[str]:
        """The problems in file order (those without a line first)."""
        return [text for _, text in sorted(self.problems_at, key=lambda item: item[0])]


def check_fleet_text(text: str, source: str = "<fleet>", base_dir: Path | None = None
                     ) -> list[str]:
    """Every problem of a fleet file's text ([] when it can be launched)."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        first = (str(exc).splitlines() or [""])[0]
        return [f"{source}: not valid YAML: {first} {getattr(exc, 'problem_mark', '') or ''}"]
    return check_fleet(data, source, lines=key_lines(text), base_dir=base_dir)


def check_fleet(data: Any, source: str = "<fleet>", *, lines: dict[Path_, int] | None = None,
                base_dir: Path | None = None) -> list[str]:
    """Every problem of a parsed fleet file: unknown keys of every section, robot parameters
    against the robot's bounds, known robot types, start cells inside the map and free, tasks
    that parse against the map's regions, node parameter names, the scenario."""
    report = _Report(source, lines or {})
    if not isinstance(data, dict):
        report.add((), "a fleet file is a mapping with a 'robots' list")
        return report.sorted_problems()
    report.unknown_keys(data, TOP_KEYS, (), "key")
    _check_security(report, data)
    defaults = data.get("defaults") or {}
    if not isinstance(defaults, dict):
        report.add(("defaults",), "must be a mapping of robot parameters")
        defaults = {}
    _check_robot_values(report, defaults, ("defaults",))
    if data.get("map_file"):
        defaults = {"map_file": data["map_file"], **defaults}
    robots = data.get("robots")
    if not isinstance(robots, list) or not robots:
        report.add(("robots",), "must be a non-empty list of robots")
        robots = []
    grids: dict[tuple[str, str], Any] = {}
    seen: set[str] = set()
    before = len(report.problems)
    for i, entry in enumerate(robots):
        if not isinstance(entry, dict):
            report.add(("robots", i), "must be a mapping with an 'id'")
            continue
        if "id" in entry:
            robot_id = str(entry["id"])
            if not names.is_valid_robot_id(robot_id):
                report.add(("robots", i, "id"), f"{robot_id[:80]!r} is not a valid robot id "
                                                "(a letter, then letters, digits or single '_')")
            elif robot_id in seen:
                report.add(("robots", i, "id"), f"robot id {robot_id!r} appears twice")
            seen.add(robot_id)
        _check_robot_values(report, entry, ("robots", i))
        _check_robot_world(report, {**defaults, **entry}, ("robots", i), grids)
    robots_ok = len(report.problems) == before     # else the world would repeat their problems
    for name, known in SECTION_KEYS.items():
        section = data.get(name)
        if section is None:
            continue
        if not isinstance(section, dict):
            report.add((name,), "must be a mapping")
            continue
        report.unknown_keys(section, known, (name,), f"{name} key")
        _check_enabled(report, section, (name, "enabled"))
        _check_node_parameters(report, section.get("parameters"), SECTION_MODULES[name],
                               (name, "parameters"))
    simulator = data.get("simulator")
    if isinstance(simulator, dict) and simulator.get("scenario") is not None:
        sim_params = simulator.get("parameters")
        sim_map = str((sim_params or {}).get("map_file") or "") if isinstance(sim_params, dict) \
            else ""
        _check_scenario(report, simulator["scenario"],
                        [{**defaults, **r} for r in robots if isinstance(r, dict)], base_dir,
                        sim_map, build=robots_ok)
    extra = data.get("per_robot_nodes") or []
    if not isinstance(extra, list):
        report.add(("per_robot_nodes",), "must be a list of {module: ...}")
        extra = []
    for i, node in enumerate(extra):
        path = ("per_robot_nodes", i)
        if not isinstance(node, dict) or "module" not in node:
            report.add(path, "needs a 'module'")
            continue
        report.unknown_keys(node, PER_ROBOT_NODE_KEYS, path, "per_robot_nodes key")
        _check_enabled(report, node, (*path, "enabled"))
        _check_node_parameters(report, node.get("parameters"), str(node["module"]),
                               (*path, "parameters"))
    return report.sorted_problems()


def _check_security(report: _Report, data: dict[str, Any]) -> None:
    """``domain``, ``auth`` and ``keystore`` with the checks the launcher applies."""
    from help_common import auth, domains

    for key, check in (("domain", domains.check_domain), ("auth", auth.check_mode)):
        if data.get(key) is not None:
            try:
                check(data[key])
            except ValueError as exc:
                report.add((key,), str(exc))
    if data.get("keystore") is not None and not isinstance(data["keystore"], str):
        report.add(("keystore",), "must be a folder path")


def _check_enabled(report: _Report, section: dict[str, Any], path: Path_) -> None:
    value = section.get("enabled", "auto")
    if value != "auto" and not isinstance(value, bool):
        report.add(path, f"must be true, false or auto, got {value!r}"[:200])


def _check_robot_values(report: _Report, values: dict[str, Any], path: Path_) -> None:
    """Names, bounds and the robot type of a robot entry (or of ``defaults``)."""
    known = ROBOT_KEYS if path[0] == "robots" else frozenset(PARAMETERS)
    report.unknown_keys(values, known, path, "robot parameter")
    for key, value in values.items():
        if key not in PARAMETERS or value is None:
            continue
        problem = check_bound(key, value)
        if problem:
            report.add((*path, key), problem)
        elif key == "robot_type" and value not in DEFAULT_CAPABILITIES:
            types = sorted(DEFAULT_CAPABILITIES)
            report.add((*path, key), f"unknown robot type {value!r}"
                                     f"{did_you_mean(value, types)}; known: {', '.join(types)}")
    if path[0] == "robots" and "id" not in values:
        report.add(path, "needs an 'id'")


def _check_robot_world(report: _Report, values: dict[str, Any], path: Path_,
                       grids: dict[tuple[str, str], Any]) -> None:
    """The robot's map, start cell and tasks, as the robot checks them at start."""
    from help_agent import planning, robot_config
    from stl_planner.gridmap import MapError

    map_file = str(values.get("map_file") or "")
    map_dir = str(values.get("map_dir") or "")
    if map_file and not map_dir:            # the launcher gives the map's folder (fleet.py)
        map_dir = str(Path(map_file).expanduser().resolve().parent)
    key = (map_file, map_dir)
    if key not in grids:
        try:
            grids[key] = robot_config.load_grid(map_file, map_dir)
        except MapError as exc:
            grids[key] = None
            report.add((*path, "map_file"), str(exc))
    grid = grids[key]
    if grid is None:
        return
    cell = values.get("start_cell", PARAMETERS["start_cell"][0])
    if not check_bound("start_cell", cell):
        x, y = int(cell[0]), int(cell[1])
        if not grid.in_bounds((x, y)):
            report.add((*path, "start_cell"), f"start_cell [{x}, {y}] is outside map "
                                              f"{grid.name!r} ({grid.width}x{grid.height})")
        elif not grid.is_free((x, y)):
            report.add((*path, "start_cell"), f"start_cell [{x}, {y}] is an obstacle of map "
                                              f"{grid.name!r}")
    tasks = values.get("tasks") or []
    if isinstance(tasks, list) and not check_bound("tasks", tasks):
        for i, task in enumerate(tasks):
            problem = planning.check_tasks([task], grid.regions)
            if problem:
                report.add((*path, "tasks", i), problem.removeprefix("task 0 "))


def _check_node_parameters(report: _Report, params: Any, module: str, path: Path_) -> None:
    if params is None:
        return
    if not isinstance(params, dict):
        report.add(path, "must be a mapping of parameters")
        return
    known = NODE_PARAMETERS.get(module)
    if known is not None:
        report.unknown_keys(params, known, path, f"{module} parameter")


def _check_scenario(report: _Report, scenario: Any, robots: list[Any],
                    base_dir: Path | None, sim_map: str = "", build: bool = True) -> None:
    """The inline scenario through the simulator's own loader, and its world built on its map
    (pallets and robots on free cells, no two on one cell), with the fleet's robots."""
    path: Path_ = ("simulator", "scenario")
    if not isinstance(scenario, dict):
        report.add(path, "must be a mapping")
        return
    try:
        from warehouse_sim.scenario import (
            SCENARIO_KEYS,
            Scenario,
            ScenarioError,
            build_world,
            load_gridmap,
        )
    except ImportError:
        return                               # no simulator installed: it will not start
    report.unknown_keys(scenario, SCENARIO_KEYS, path, "scenario key")
    if set(scenario) - SCENARIO_KEYS:
        return
    from warehouse_bringup.fleet import scenario_robots_of

    full = {**scenario, "robots": scenario.get("robots") or scenario_robots_of(
        [r for r in robots if isinstance(r, dict) and "id" in r])}
    try:
        loaded = Scenario.from_yaml_text(yaml.safe_dump(full, sort_keys=False),
                                         base_dir=base_dir, source="scenario")
    except (ScenarioError, ValueError, TypeError) as exc:
        report.add(path, str(exc).removeprefix("scenario: "))
        return
    if not build:
        return
    try:
        gridmap = load_gridmap(loaded.resolve_map_path() or sim_map or None)
    except (OSError, ValueError) as exc:
        report.add((*path, "map") if loaded.map_ref else path, f"cannot load the map: {exc}")
        return
    try:
        build_world(loaded, gridmap)
    except (ValueError, TypeError, KeyError) as exc:
        report.add(path, f"the simulator cannot build this world: {exc}")
