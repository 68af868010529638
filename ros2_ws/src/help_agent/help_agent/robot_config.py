"""The robot's parameters as plain values: checks and the agent's configuration (no rclpy).

The node reads ROS parameters into a dict and asks here whether they are usable, so the rules
(strategy and backend names, a free start cell, tasks that parse against the map, positive
timings) are unit-tested without DDS and refuse a bad ``set_parameters`` with a reason.
"""

from __future__ import annotations

import array
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from help_agent import planning
from help_agent.parameters import READ_ONLY_PARAMS, TEST_FAULTS_ARG, TEST_FAULTS_ENV
from help_agent.protocol import STRATEGIES, SessionConfig
from help_agent.reasoning import BACKENDS, make_reasoner
from help_agent.robot_agent import AgentConfig, Faults
from help_common import names, validation

#: Paths that could point the robot elsewhere: read-only in auth mode enforce (robot_id,
#: planner_service, event_log and the test_* parameters are read-only in every mode;
#: map_file stays settable because the Experiment-2 runner sets it per trial).
ENFORCE_READ_ONLY = frozenset({"model_path", "llm_service"})


def test_faults_enabled(argv: Sequence[str], environ: Mapping[str, str] = os.environ) -> bool:
    """Whether this process was started with the explicit test flag."""
    return environ.get(TEST_FAULTS_ENV, "") == "1" or TEST_FAULTS_ARG in argv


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


def startup(values: dict[str, Any], namespace: str, *, test_faults: bool) -> tuple[str, Faults]:
    """The robot id and the test faults of a starting node; ``SystemExit`` with the reason
    when it must not start (id and namespace disagree, bad values, faults without the flag)."""
    ns = namespace.strip("/")
    robot_id = str(values["robot_id"] or ns)
    if not names.is_valid_robot_id(robot_id) or (ns and robot_id != ns):
        raise SystemExit(
            f"robot_id {robot_id!r} and namespace {namespace!r} disagree: start "
            "the node in namespace /<robot_id> (--ros-args -r __ns:=/forklift_1)")
    problem = check_values(values)
    if problem:
        raise SystemExit(f"{robot_id}: bad parameters: {problem}")
    faults = faults_from(values)
    if faults != Faults() and not test_faults:
        raise SystemExit(f"{robot_id}: test fault parameters need {TEST_FAULTS_ENV}=1 or "
                         f"{TEST_FAULTS_ARG}; refusing to start")
    return robot_id, faults


def message_bounds(grid: Any, values: dict[str, Any]) -> validation.Bounds:
    """The bounds incoming messages are checked against (the map, plans up to 4 horizons)."""
    return validation.Bounds(grid.width, grid.height, max(int(values["horizon"]) * 4, 1))


def normalized(values: dict[str, Any]) -> dict[str, Any]:
    """Parameter values as read from ROS (``tasks`` None when never set, arrays) as plain
    lists."""
    values = dict(values)
    values["tasks"] = [str(t) for t in values.get("tasks") or []]
    values["start_cell"] = list(values["start_cell"])
    return values


def check_change(current: dict[str, Any], changes: Iterable[tuple[str, Any]], *,
                 enforcing: bool) -> str:
    """'' when ``changes`` (name, value) may be applied to the ``current`` values, else why
    not: a read-only parameter (some only in auth mode enforce) or a bad resulting set."""
    try:
        values = dict(current)
        for name, value in changes:
            if name in READ_ONLY_PARAMS and value != current.get(name):
                return f"{name} is read-only after start"
            if enforcing and name in ENFORCE_READ_ONLY and value != current.get(name):
                return f"{name} is read-only in auth mode enforce"
            values[name] = value
        if values.get("tasks") is None:
            values["tasks"] = []
        return check_values(values)
    except Exception as exc:  # noqa: BLE001 - a malformed value is refused, not fatal
        return f"cannot apply parameters: {exc}"


def reasoner(values: dict[str, Any], robot_id: str,
             log: Callable[[dict], None]) -> tuple[Any, str]:
    """The reasoning backend the values ask for, and ''; or the template backend and why the
    asked one is unavailable (a missing model must not stop the robot)."""
    try:
        return make_reasoner(str(values["llm_backend"]), model_path=str(values["model_path"]),
                             log=log, n_ctx=int(values["llm_n_ctx"]),
                             n_threads=int(values["llm_threads"]) or None, client_id=robot_id,
                             service=str(values["llm_service"])), ""
    except Exception as exc:  # noqa: BLE001 - reported, and the robot goes on
        return make_reasoner("template"), str(exc)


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
