"""Supervision: back-off, reset after a stable run, give-up, restart of real processes."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

from warehouse_bringup.supervisor import RestartPolicy, RestartState, Supervisor


def test_backoff_doubles_on_quick_crashes_and_resets_after_a_stable_run():
    state = RestartState(RestartPolicy(initial_backoff=1.0, max_backoff=4.0, stable_after=10.0))
    state.on_start(0.0)
    assert state.on_exit(0.5) == 1.5            # first crash: 1 s
    state.on_restart(1.5)
    assert state.on_exit(2.0) == 4.0            # quick crash again: 2 s
    state.on_restart(4.0)
    assert state.on_exit(4.1) == 8.1            # 4 s
    state.on_restart(8.1)
    assert state.on_exit(8.2) == 12.2           # capped at 4 s
    state.on_restart(12.2)
    assert state.on_exit(30.0) == 31.0          # ran 17.8 s >= stable_after: back to 1 s
    assert state.restarts == 4


def test_gives_up_after_max_restarts_within_the_window_and_can_be_disabled():
    state = RestartState(RestartPolicy(initial_backoff=0.1, max_restarts=2, window=100.0))
    state.on_start(0.0)
    for t in (1.0, 2.0):
        due = state.on_exit(t)
        assert due is not None
        state.on_restart(due)
    assert state.on_exit(3.0) is None and state.given_up
    off = RestartState(RestartPolicy(enabled=False))
    off.on_start(0.0)
    assert off.on_exit(1.0) is None


@dataclass
class _Spec:
    name: str
    argv: list[str]
    role: str = "robot"


def test_a_crashed_process_is_restarted_and_counted(tmp_path):
    lines: list[str] = []
    marker = tmp_path / "starts"
    script = (f"import pathlib, sys; p = pathlib.Path({str(marker)!r}); "
              "n = len(p.read_text()) if p.exists() else 0; p.write_text('x' * (n + 1)); "
              "sys.exit(3 if n == 0 else 0)")
    sup = Supervisor([_Spec("crashy", [sys.executable, "-c", script])],
                     policy=RestartPolicy(initial_backoff=0.05, max_restarts=1),
                     log_dir=tmp_path / "logs", say=lines.append)
    sup.start(sup.items[0])
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not (sup.items[0].state.given_up or
                                                len(sup.items[0].exit_codes) >= 2):
        sup.poll()
        time.sleep(0.02)
    sup.close_logs()
    assert sup.items[0].exit_codes[:2] == [3, 0], lines
    assert sup.restart_counts() == {"crashy": 1}
    assert any("restarted crashy (restart count 1)" in line for line in lines), lines
    assert marker.read_text() == "xx"
