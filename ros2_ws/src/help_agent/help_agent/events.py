"""The robot's events lines (no rclpy): one JSON object per protocol event.

Every event goes to the console (warnings for the kinds that need a look), to the robot's
``help/events`` topic and, when the ``event_log`` parameter names a file, to that file.
"""

from __future__ import annotations

import json
from typing import Any

#: Kinds logged as warnings on the console.
WARNING_KINDS = frozenset({"no_feasible_offer", "backend_fallback", "planner_error", "dropped",
                           "callback_error", "commitment_timeout", "helper_lost", "reauction",
                           "plan_check_failed", "offer_refused"})
#: Kinds whose console line leaves out the (long) prompt and grammar.
LLM_KINDS = frozenset({"llm", "llm_overruled"})


def event_line(robot_id: str, kind: str, data: dict[str, Any],
               t: float) -> tuple[str, bool, str]:
    """(the JSON line, whether the console shows it as a warning, the console text)."""
    record = {"t": round(t, 4), "robot": robot_id, "event": kind, **data}
    line = json.dumps(record, default=str, sort_keys=False)
    if kind in LLM_KINDS:
        short = {k: v for k, v in record.items() if k not in ("prompt", "grammar")}
        return line, False, json.dumps(short, default=str)
    return line, kind in WARNING_KINDS, line


def append(path: str, line: str) -> str:
    """Append ``line`` to the file ``path`` ('' = no file); '' or why it failed."""
    if not path:
        return ""
    try:
        with open(path, "a", encoding="utf-8") as fh:
            fh.write(line + "\n")
    except OSError as exc:
        return f"cannot write event_log {path}: {exc}"
    return ""
