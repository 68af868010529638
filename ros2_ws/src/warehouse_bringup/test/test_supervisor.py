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


def test_a_configuration_error_exit_2_is_not_restarted_and_reported_once(tmp_path):
    """Exit 2 (a bad key or parameter) cannot heal by restarting: no restart, one report with
    the process's last log line, and ``fatal()`` names it for the launcher."""
    lines: list[str] = []
    marker = tmp_path / "starts"
    script = (f"import pathlib, sys; p = pathlib.Path({str(marker)!r}); "
              "p.write_text(p.read_text() + 'x' if p.exists() else 'x'); "
              "print('warehouse_sim: keystore: no key for robot_9', file=sys.stderr); "
              "sys.exit(2)")
    sup = Supervisor([_Spec("bad_key", [sys.executable, "-c", script])],
                     policy=RestartPolicy(initial_backoff=0.01), log_dir=tmp_path / "logs",
                     say=lines.append)
    sup.start(sup.items[0])
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not sup.fatal():
        sup.poll()
        time.sleep(0.02)
    for _ in range(20):                       # more polls change nothing
        sup.poll()
        time.sleep(0.01)
    sup.close_logs()
    assert sup.fatal() == {"bad_key": "warehouse_sim: keystore: no key for robot_9"}, lines
    assert sup.restart_counts() == {"bad_key": 0} and marker.read_text() == "x"
    reports = [line for line in lines if "exited" in line]
    assert reports == ["[fleet] bad_key exited with code 2 (configuration error, not "
                       "restarted): warehouse_sim: keystore: no key for robot_9"], lines


def test_the_fleet_launcher_stops_with_exit_2_when_a_process_has_a_configuration_error(
        tmp_path, capsys):
    from warehouse_bringup import fleet

    good = _Spec("sleeper", [sys.executable, "-c", "import time; time.sleep(60)"], "planner")
    bad = _Spec("robot_1", [sys.executable, "-c",
                            "import sys; print('robot_1: bad parameter x', file=sys.stderr); "
                            "sys.exit(2)"], "robot")
    import signal

    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    started = time.monotonic()
    try:
        code = fleet.run([good, bad], log_dir=tmp_path / "logs", grace=2.0)
    finally:
        for sig, handler in handlers.items():         # run() installs its own
            signal.signal(sig, handler)
    assert code == 2
    assert time.monotonic() - started < 30            # it did not wait for the sleeper
    err = capsys.readouterr().err
    assert "robot_1 exited with a configuration error (exit code 2)" in err, err
    assert "robot_1: bad parameter x" in err, err


def test_children_die_with_a_supervisor_killed_by_sigkill(tmp_path):
    """The parent-death signal: a launcher killed with SIGKILL leaves no process behind."""
    import os
    import signal
    import subprocess

    parent = tmp_path / "parent.py"
    parent.write_text(
        "import sys, time\n"
        "from dataclasses import dataclass\n"
        "from warehouse_bringup.supervisor import Supervisor\n"
        "@dataclass\n"
        "class S:\n"
        "    name: str\n"
        "    argv: list\n"
        "    role: str = 'robot'\n"
        "sup = Supervisor([S('child', [sys.executable, '-c', 'import time; time.sleep(120)'])],"
        " say=lambda t: None)\n"
        "sup.start(sup.items[0])\n"
        "print(sup.items[0].proc.pid, flush=True)\n"
        "time.sleep(120)\n")
    proc = subprocess.Popen([sys.executable, str(parent)], stdout=subprocess.PIPE, text=True)
    child = 0
    try:
        child = int(proc.stdout.readline())
        os.kill(child, 0)                              # it runs
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            # a dead child stays a zombie until its new parent (init) reaps it
            try:
                with open(f"/proc/{child}/stat") as f:
                    if f.read().split(") ", 1)[1].startswith("Z"):
                        break
            except OSError:
                break
            time.sleep(0.05)
        else:
            raise AssertionError(f"child {child} still runs after its supervisor was killed")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        if child:
            try:
                os.kill(child, signal.SIGKILL)
            except ProcessLookupError:
                pass
