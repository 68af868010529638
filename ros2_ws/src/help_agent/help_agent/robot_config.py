"""The robot's parameters as plain values: checks and the agent's configuration (no rclpy).

The node reads ROS parameters into a dict and asks here whether they are usable, so the rules
(strategy and backend names, a free start cell, tasks that parse against the map, positive
timings) are unit-tested without DDS and refuse a bad ``set_parameters`` with a reason.
"""

from __future__ import annotations

import array
from typing import Any

from help_agent import planning
from help_agent.protocol import STRATEGIES, SessionConfig
from help_agent.reasoning import BACKENDS
from help_agent.robot_agent import AgentConfig, Faults


def load_grid(map_file: str):
    """The map of ``map_file`` ('' = stl_planner's default map)."""
    from stl_planner.gridmap import GridMap, default_map_path

    return GridMap.load(map_file or default_map_path())


def check_values(values: dict[str, Any]) -> str:
    """'' when the parameter values are usable, else a readable reason."""
    from stl_planner.gridmap import MapError

    if values.get("strategy") not in STRATEGIES:
        return f"strategy {values.get('strategy')!r} is not one of {', '.join(STRATEGIES)}"
    if values.get("llm_backend") not in BACKENDS:
        return f"llm_backend {values.get('llm_backend')!r} is not one of {', '.join(BACKENDS)}"
    try:
        grid = load_grid(values.get("map_file", ""))
    except MapError as exc:
        return str(exc)
    cell = values.get("start_cell")
    if isinstance(cell, (list, tuple, array.array)):
        cell = list(cell)
    if not isinstance(cell, list) or len(cell) != 2 or not all(
            isinstance(v, int) for v in cell):
        return f"start_cell must be [x, y], got {cell!r}"
    if not grid.is_free((int(cell[0]), int(cell[1]))):
        return f"start_cell {list(cell)} is not a free cell of map {grid.name!r}"
    problem = planning.check_tasks(values.get("tasks") or [], grid.regions)
    if problem:
        return problem
    for name in ("bidding_window", "ack_timeout", "max_ack_wait", "retry_delay",
                 "planner_timeout", "state_period", "step_period", "commit_margin",
                 "helper_silence"):
        if not float(values.get(name, 1.0)) > 0:
            return f"{name} must be > 0"
    if float(values.get("ack_backoff", 1.0)) < 1.0:
        return "ack_backoff must be >= 1"
    if int(values.get("max_resends", 0)) < 0 or int(values.get("max_attempts", 1)) < 1 \
            or int(values.get("max_reauctions", 0)) < 0:
        return "max_resends, max_reauctions must be >= 0 and max_attempts >= 1"
    if int(values.get("horizon", 1)) < 1:
        return "horizon must be >= 1"
    return ""


def faults_from(values: dict[str, Any]) -> Faults:
    """The test-only fault parameters (all default = no fault)."""
    return Faults(drop_confirmations=int(values["test_drop_confirmations"]),
                  offer_delay=float(values["test_offer_delay"]),
                  crash_after_offer=bool(values["test_crash_after_offer"]))


def agent_config(robot_id: str, values: dict[str, Any], *, planner_wait: float) -> AgentConfig:
    """What the agent needs of the parameters (already checked by ``check_values``)."""
    v = values
    session = SessionConfig(
        strategy=v["strategy"], bidding_window=float(v["bidding_window"]),
        ack_timeout=float(v["ack_timeout"]), backoff=float(v["ack_backoff"]),
        max_ack_wait=float(v["max_ack_wait"]), max_resends=int(v["max_resends"]),
        max_attempts=int(v["max_attempts"]), retry_delay=float(v["retry_delay"]),
        step_period=float(v["step_period"]), commit_margin=float(v["commit_margin"]),
        max_reauctions=int(v["max_reauctions"]))
    return AgentConfig(robot_id=robot_id, robot_type=str(v["robot_type"]),
                       capabilities=str(v["capabilities"]),
                       start_cell=(int(v["start_cell"][0]), int(v["start_cell"][1])),
                       tasks=tuple(v["tasks"]), session=session, planner_wait=planner_wait,
                       helper_silence=float(v["helper_silence"]))
