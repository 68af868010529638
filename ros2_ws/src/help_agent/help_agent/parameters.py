"""The robot node's parameters: name -> (default, description). One table for the node, the
fleet launcher and the docs. A default of ``None`` marks a string list that may be empty (ROS
cannot infer the type of ``[]``; the node declares it as STRING_ARRAY).

The ``test_*`` fault-injection parameters are accepted only when the process is started with
the test flag (environment ``WAREHOUSE_HELP_TEST_FAULTS=1`` or the ``--test-faults`` argument);
a non-default value without it refuses the start. They, and ``event_log`` (a file the process
appends to), are read-only after start, so nobody on the domain can change them remotely.
"""

from __future__ import annotations

from typing import Any

from help_common import names
from help_common.capabilities import default_capabilities

PARAMETERS: dict[str, tuple[Any, str]] = {
    "robot_id": ("", "robot id; must equal the namespace ('' = the namespace)"),
    "robot_type": ("forklift", "e.g. forklift, mobile_picker"),
    "start_cell": ([0, 0], "[x, y] start cell (also the cell while no /world/state arrives)"),
    "capabilities": (default_capabilities("forklift"), "NL capabilities"),
    "tasks": (None, "own tasks, one STL formula each"),
    "map_file": ("", "map YAML ('' = stl_planner's default map)"),
    "strategy": ("optimal", "offer selection: optimal | closest | first"),
    "llm_backend": ("template", "reasoning backend: template | llm (shared llm_node) | llm-local"),
    "llm_service": (names.LLM_SERVICE, "Generate service of the shared model (llm backend)"),
    "model_path": ("", "GGUF model for the llm backend ('' = Gemma 3 270M)"),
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
    "horizon": (40, "planning horizon H (steps)"),
    "encoding": ("auto", "MILP encoding: auto | general | compact"),
    "plan_time_limit": (20.0, "solver time limit per planner call (s)"),
    "planner_service": (names.PLANNER_SERVICE, "PlanPath service"),
    "planner_timeout": (30.0, "seconds to wait for a planner answer before giving up"),
    "state_period": (1.0, "seconds between state re-publications"),
    "event_log": ("", "append every protocol event as a JSON line to this file"),
    "test_drop_confirmations": (0, "TEST ONLY: ignore this many incoming confirmations"),
    "test_offer_delay": (0.0, "TEST ONLY: hold every offer this many seconds"),
    "test_crash_after_offer": (False, "TEST ONLY: SIGKILL itself right after an offer"),
}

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
READ_ONLY_PARAMS = frozenset({"robot_id", "planner_service", "state_period", "event_log"}
                             | TEST_FAULT_PARAMS)
