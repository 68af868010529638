"""The robot node's parameters: name -> (default, description), and their bounds. One table for
the node, the fleet launcher and the docs (``scripts/launch_robot.sh --help`` prints both). A
default of ``None`` marks a string list that may be empty (ROS cannot infer the type of ``[]``;
the node declares it as STRING_ARRAY).

``BOUNDS`` gives every parameter its type and range, choices or length; the node applies them
when it declares the parameters (a bad start value: exit 2 with the reason), in the
set_parameters callback and to a signed ``~/control`` CONFIGURE (refused with the reason). They
are the bounds the peers and the planner apply (help_common.constants / validation): a robot
must not accept a value that makes its own messages or planner calls fail elsewhere.

The ``test_*`` fault-injection parameters are accepted only when the process is started with
the test flag (environment ``WAREHOUSE_HELP_TEST_FAULTS=1`` or the ``--test-faults`` argument);
a non-default value without it refuses the start. They, ``event_log`` (a file the process
appends to) and the folders that confine path parameters (``map_dir``, ``model_dir``) are
read-only after start, so nobody on the domain can change them remotely. In auth mode
``enforce`` every parameter is read-only for set_parameters: changes come only through the
robot's signed ``~/control`` service (see ``ENFORCE_READ_ONLY``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from help_agent.protocol import STRATEGIES
from help_agent.reasoning import BACKENDS
from help_common import names
from help_common.capabilities import default_capabilities
from help_common.constants import (
    MAX_COORDINATE,
    MAX_HORIZON,
    MAX_ID_LENGTH,
    MAX_LIST_LENGTH,
    MAX_PLAN_TIME_LIMIT,
    MAX_STL_LENGTH,
    MAX_TEXT_LENGTH,
    PLAN_ENCODINGS,
)
from help_common.validation import MAX_BIDDING_WINDOW, MAX_COUNTER

#: help_common.auth.OPERATOR_ID (not imported: this table loads without the crypto library)
OPERATOR_ID = "operator"

PARAMETERS: dict[str, tuple[Any, str]] = {
    "robot_id": ("", "robot id; must equal the namespace ('' = the namespace)"),
    "robot_type": ("forklift", "e.g. forklift, mobile_picker"),
    "start_cell": ([0, 0], "[x, y] start cell (also the cell while no /world/state arrives)"),
    "capabilities": (default_capabilities("forklift"), "NL capabilities"),
    "tasks": (None, "own tasks, one STL formula each"),
    "map_file": ("", "map YAML ('' = stl_planner's default map); a regular file under "
                 "stl_planner's maps folder or map_dir"),
    "map_dir": ("", "READ-ONLY: a further folder map_file may name ('' = none)"),
    "strategy": ("optimal", "offer selection: optimal | closest | first"),
    "llm_backend": ("template", "reasoning backend: template | llm (shared llm_node) | llm-local"),
    "llm_service": (names.LLM_SERVICE, "Generate service of the shared model (llm backend)"),
    "model_path": ("", "GGUF model for the llm-local backend ('' = Gemma 3 270M); a regular "
                   "file under the default model's folder or model_dir"),
    "model_dir": ("", "READ-ONLY: a further folder model_path may name ('' = none)"),
    "llm_n_ctx": (2048, "llama.cpp context length"),
    "llm_threads": (0, "llama.cpp threads (0 = every core)"),
    "bidding_window": (3.0, "seconds a request collects offers at most"),
    "ack_timeout": (0.5, "seconds before an unacknowledged ACCEPT is first re-sent"),
    "ack_backoff": (1.5, "growth factor of the re-send interval"),
    "max_ack_wait": (4.0, "longest re-send interval (s)"),
    "max_resends": (5, "re-sends before the awarded helper counts as gone"),
    "max_attempts": (2, "broadcasts of a request in all (retries after a failed round + 1)"),
    "retry_delay": (2.0, "seconds between a failed round and its retry"),
    "step_period": (1.0, "seconds per plan step, for the deadline of a helper's commitment"),
    "commit_margin": (20.0, "seconds a commitment may overrun tau_help steps before re-auction"),
    "max_reauctions": (3, "re-auctions after lost or failed commitments before giving up"),
    "helper_silence": (8.0, "seconds without a RobotState from a committed helper: it is gone"),
    "intake_rate": (2.0, "help requests per second one requester may have priced here"),
    "intake_burst": (16, "help requests one requester may have priced here at once"),
    "max_pricing": (4, "requesters whose offers are priced at once; more are declined busy"),
    "horizon": (40, "planning horizon H (steps)"),
    "encoding": ("auto", "MILP encoding: auto | general | compact"),
    "plan_time_limit": (20.0, "solver time limit per planner call (s)"),
    "planner_service": (names.PLANNER_SERVICE, "PlanPath service"),
    "planner_timeout": (30.0, "seconds to wait for a planner answer before giving up"),
    "state_period": (1.0, "seconds between state re-publications"),
    "event_log": ("", "append every protocol event as a JSON line to this file"),
    "control_signers": ([OPERATOR_ID], "READ-ONLY: key ids that may sign ~/control"),
    "test_drop_confirmations": (0, "TEST ONLY: ignore this many incoming confirmations"),
    "test_offer_delay": (0.0, "TEST ONLY: hold every offer this many seconds"),
    "test_crash_after_offer": (False, "TEST ONLY: SIGKILL itself right after an offer"),
}

#: Longest path a path parameter may hold (Linux PATH_MAX).
MAX_PATH_LENGTH = 4096
#: Longest ROS service name a parameter may hold.
MAX_SERVICE_NAME_LENGTH = 256
_SERVICE_NAME = re.compile(r"/?[A-Za-z~][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*")


@dataclass(frozen=True)
class Bound:
    """What one parameter accepts.

    ``kind``: ``str``, ``int``, ``float`` (finite), ``bool``, ``strs`` (list of strings) or
    ``cell`` ([x, y] integers). ``low``/``high`` bound numbers (and a cell's coordinates);
    ``low_open`` makes ``low`` exclusive (``> 0``). ``choices`` lists the only strings allowed;
    ``max_len`` bounds a string (each string of a list); ``max_items`` a list's length;
    ``pattern`` names a string rule (``id``, ``ids``, ``service``; ``path`` only documents);
    ``may_be_empty`` lets a patterned string be ``''``.
    """

    kind: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()
    max_len: int = MAX_TEXT_LENGTH
    max_items: int = MAX_LIST_LENGTH
    pattern: str = ""
    may_be_empty: bool = True

    def describe(self) -> str:
        """The bound as the docs show it (``launch_robot.sh --help``)."""
        if self.choices:
            return " | ".join(self.choices)
        if self.kind in ("int", "float"):
            low = "" if self.low is None else f"{'>' if self.low_open else '>='} {_num(self.low)}"
            high = "" if self.high is None else f"<= {_num(self.high)}"
            return f"{self.kind} {low}{', ' if low and high else ''}{high}".strip()
        if self.kind == "cell":
            return f"[x, y], 0..{_num(self.high)}, a free cell of the map"
        if self.kind == "strs":
            return f"<= {self.max_items} strings of <= {self.max_len} chars"
        if self.kind == "bool":
            return "true | false"
        rule = {"id": "an id", "service": "a service name", "path": "a path"}.get(
            self.pattern, "text")
        return f"{rule}, <= {self.max_len} chars"


def _num(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


def _seconds(high: float, low: float = 0.0, low_open: bool = True) -> Bound:
    return Bound("float", low, high, low_open=low_open)


#: The bounds of every parameter (``test_bounds_cover_every_parameter`` keeps them complete).
BOUNDS: dict[str, Bound] = {
    "robot_id": Bound("str", max_len=MAX_ID_LENGTH, pattern="id"),
    "robot_type": Bound("str", max_len=MAX_ID_LENGTH, pattern="id", may_be_empty=False),
    "start_cell": Bound("cell", 0, MAX_COORDINATE),
    "capabilities": Bound("str", max_len=MAX_TEXT_LENGTH),
    "tasks": Bound("strs", max_len=MAX_STL_LENGTH, max_items=MAX_LIST_LENGTH),
    "map_file": Bound("str", max_len=MAX_PATH_LENGTH, pattern="path"),
    "map_dir": Bound("str", max_len=MAX_PATH_LENGTH, pattern="path"),
    "strategy": Bound("str", choices=STRATEGIES),
    "llm_backend": Bound("str", choices=BACKENDS),
    "llm_service": Bound("str", max_len=MAX_SERVICE_NAME_LENGTH, pattern="service",
                         may_be_empty=False),
    "model_path": Bound("str", max_len=MAX_PATH_LENGTH, pattern="path"),
    "model_dir": Bound("str", max_len=MAX_PATH_LENGTH, pattern="path"),
    "llm_n_ctx": Bound("int", 128, 131_072),
    "llm_threads": Bound("int", 0, 256),
    "bidding_window": _seconds(MAX_BIDDING_WINDOW),
    "ack_timeout": _seconds(60.0),
    "ack_backoff": Bound("float", 1.0, 10.0),
    "max_ack_wait": _seconds(600.0),
    "max_resends": Bound("int", 0, 100),
    "max_attempts": Bound("int", 1, 100),
    "retry_delay": _seconds(600.0),
    "step_period": _seconds(60.0),
    "commit_margin": _seconds(3600.0),
    "max_reauctions": Bound("int", 0, 100),
    "helper_silence": _seconds(3600.0),
    "intake_rate": Bound("float", 0.0, 1000.0, low_open=True),
    "intake_burst": Bound("int", 1, 1000),
    "max_pricing": Bound("int", 1, 64),
    "horizon": Bound("int", 1, MAX_HORIZON),
    "encoding": Bound("str", choices=PLAN_ENCODINGS),
    "plan_time_limit": _seconds(MAX_PLAN_TIME_LIMIT),
    "planner_service": Bound("str", max_len=MAX_SERVICE_NAME_LENGTH, pattern="service",
                             may_be_empty=False),
    "planner_timeout": _seconds(3600.0),
    "state_period": _seconds(60.0),
    "event_log": Bound("str", max_len=MAX_PATH_LENGTH, pattern="path"),
    "control_signers": Bound("strs", max_len=MAX_ID_LENGTH, max_items=16, pattern="ids"),
    "test_drop_confirmations": Bound("int", 0, MAX_COUNTER),
    "test_offer_delay": _seconds(3600.0, low_open=False),
    "test_crash_after_offer": Bound("bool"),
}


def _number(name: str, value: Any, bound: Bound) -> str:
    if bound.kind == "int" and (isinstance(value, bool) or not isinstance(value, int)):
        return f"{name} must be an integer, got {_shown(value)}"
    if bound.kind == "float" and (isinstance(value, bool) or not isinstance(value, (int, float))
                                  or not math.isfinite(value)):
        return f"{name} must be a finite number, got {_shown(value)}"
    if bound.low is not None and (value <= bound.low if bound.low_open else value < bound.low):
        return f"{name} must be {'>' if bound.low_open else '>='} {bound.low:g}"
    if bound.high is not None and value > bound.high:
        return f"{name} must be <= {bound.high:g}"
    return ""


def _string(name: str, value: Any, bound: Bound, what: str = "") -> str:
    what = what or name
    if not isinstance(value, str):
        return f"{what} must be a string, got {_shown(value)}"
    if len(value) > bound.max_len:
        return f"{what} has {len(value)} chars (limit {bound.max_len})"
    if bound.choices and value not in bound.choices:
        return f"{what} {_shown(value)} is not one of {', '.join(bound.choices)}"
    if "\x00" in value:
        return f"{what} contains a NUL character"
    if value == "":
        return "" if bound.may_be_empty else f"{what} must not be empty"
    if bound.pattern in ("id", "ids") and not names.is_valid_robot_id(value):
        return f"{what} {_shown(value)} is not a valid id (a letter, then letters, digits, _)"
    if bound.pattern == "service" and not _SERVICE_NAME.fullmatch(value):
        return f"{what} {_shown(value)} is not a valid ROS service name"
    return ""


def _shown(value: Any) -> str:
    """A value in a reason: its repr, cut short (a refused value may be huge)."""
    text = repr(value)
    return text if len(text) <= 80 else f"{text[:60]}... ({len(text)} chars)"


def check_bound(name: str, value: Any) -> str:
    """'' when ``value`` is within ``name``'s bounds, else the reason (never raises)."""
    bound = BOUNDS.get(name)
    if bound is None:
        return f"unknown parameter {_shown(name)}"
    if bound.kind in ("int", "float"):
        return _number(name, value, bound)
    if bound.kind == "bool":
        return "" if isinstance(value, bool) else f"{name} must be true or false"
    if bound.kind == "str":
        return _string(name, value, bound)
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") \
            or not hasattr(value, "__iter__"):
        return f"{name} must be a list, got {_shown(value)}"
    if bound.kind == "cell":
        cell = list(value)
        if len(cell) != 2 or not all(isinstance(v, int) and not isinstance(v, bool)
                                     for v in cell):
            return f"start_cell must be [x, y], got {_shown(cell)}" if name == "start_cell" \
                else f"{name} must be [x, y], got {_shown(cell)}"
        if not all(bound.low <= v <= bound.high for v in cell):
            return f"{name} {cell} is outside [{bound.low:g}, {bound.high:g}]"
        return ""
    if len(value) > bound.max_items:
        return f"{name} has {len(value)} entries (limit {bound.max_items})"
    for i, item in enumerate(value):
        problem = _string(name, item, bound, what=f"{name}[{i}]")
        if problem:
            return problem
    return ""


def check_bounds(values: dict[str, Any]) -> str:
    """The first bound that ``values`` breaks ('' for none); unknown names are skipped (the
    node checks only what it declared)."""
    for name, value in values.items():
        if name in BOUNDS and value is not None:
            problem = check_bound(name, value)
            if problem:
                return problem
    return ""


#: Changing one of these at run time resets the robot.
RESET_PARAMS = frozenset({"start_cell", "tasks", "capabilities", "robot_type", "map_file"})
#: Changing one of these rebuilds the reasoning backend.
REASONER_PARAMS = frozenset({"llm_backend", "llm_service", "model_path", "llm_n_ctx",
                             "llm_threads"})
#: Test-only fault injection: allowed only under the test flag, never changed after start.
TEST_FAULT_PARAMS = frozenset({"test_drop_confirmations", "test_offer_delay",
                               "test_crash_after_offer"})
#: The environment variable (value "1") and the argument that allow fault injection.
TEST_FAULTS_ENV = "WAREHOUSE_HELP_TEST_FAULTS"
TEST_FAULTS_ARG = "--test-faults"
#: Fixed after start.
READ_ONLY_PARAMS = frozenset({"robot_id", "planner_service", "state_period", "event_log",
                              "map_dir", "model_dir", "control_signers"} | TEST_FAULT_PARAMS)
#: In auth mode enforce, set_parameters may change none of them (anyone on the domain can call
#: it): a signed ``~/control`` CONFIGURE is the one way, validated with the same ``BOUNDS``.
ENFORCE_READ_ONLY = frozenset(PARAMETERS)
#: How a refused set_parameters in auth mode enforce reads.
ENFORCE_REASON = "read-only in auth mode enforce: use the signed ~/control service"
