"""The trial runner under faults (issue #27), through ``run_trials`` and its real fleet.

* A forklift SIGKILLed while it prices the first request of a two-trial run: that trial is
  recorded as invalid (never as valid with five offers), the forklift is started again before
  the next trial, which is valid with every forklift's answer; the summary says one trial
  failed and the exit status is 3 (finished, some trials not valid). Today's runner recorded
  the trial as valid with five offers, failed every later trial ("fleet processes exited")
  and its summary said "0 failed to run".
* The runner SIGKILLed mid-run: its fleet dies with it (parent-death signal), and the next
  run removes the unreadable bag it left. Today's fleet ran on in its own sessions.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.multiprocess

RUNNER = [sys.executable, "-m", "warehouse_experiments.exp2.trial_runner"]
SEED = 11                  # seeds 11 and 12 are cleared trials (test_exp2_trials)


def _children(pid: int) -> dict[int, str]:
    """Processes whose parent is ``pid``: pid -> command line."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            out[int(entry.name)] = cmdline
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait(what: str, fn, timeout: float, runner: subprocess.Popen | None = None,
          log: Path | None = None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = fn()
        if value:
            return value
        if runner is not None and runner.poll() is not None:
            raise AssertionError(f"the runner exited ({runner.returncode}) while waiting for "
                                 f"{what}:\n{log.read_text()[-3000:] if log else ''}")
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}:\n"
                         f"{log.read_text()[-3000:] if log else ''}")


def _start(out: Path, ros_env: dict[str, str], trials: int, *extra: str):
    log = out.parent / f"{out.name}.log"
    out.parent.mkdir(parents=True, exist_ok=True)
    f = open(log, "w")  # noqa: SIM115
    proc = subprocess.Popen([*RUNNER, "--trials", str(trials), "--seed", str(SEED), "--out",
                             str(out), "--bidding-window", "4", *extra],
                            env=ros_env, stdout=f, stderr=subprocess.STDOUT,
                            start_new_session=True)
    return proc, log, f


def _kill_all(runner: subprocess.Popen, children: dict[int, str]) -> None:
    for pid in [runner.pid, *children]:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    runner.wait(timeout=30)


def test_a_killed_forklift_makes_its_trial_invalid_and_is_restarted(ros_env, tmp_path):
    out = tmp_path / "run"
    runner, log, f = _start(out, ros_env, 2, "--no-bags")
    children: dict[int, str] = {}
    try:
        # killed while it prices the first trial's request (planning takes a while): the
        # request reached it, its answer never reaches the picker
        robot_log = out / "logs" / "forklift_3.log"
        _wait("forklift_3 receiving the first request",
              lambda: robot_log.is_file() and '"event": "request_received"' in
              robot_log.read_text(), 240, runner, log)
        children = _children(runner.pid)
        victim = next(pid for pid, cmd in children.items() if "__ns:=/forklift_3 " in cmd)
        os.kill(victim, signal.SIGKILL)
        runner.wait(timeout=480)
    finally:
        if runner.poll() is None:
            _kill_all(runner, _children(runner.pid))
        f.close()
    text = log.read_text()
    assert runner.returncode == 3, text[-4000:]
    first = json.loads((out / f"trial_{SEED:06d}.json").read_text())
    second = json.loads((out / f"trial_{SEED + 1:06d}.json").read_text())
    assert "error" in first, first                       # not a valid trial with 5 offers
    if "spec" in first:                                  # the trial ran to its end: invalid
        assert first["invalid"] and first["error"].startswith("invalid: "), first["error"]
        assert "forklift_3" in first["error"]
    assert "error" not in second, second.get("error")
    assert sorted(o["helper"] for o in second["offers"]) == [f"forklift_{i}"
                                                           for i in range(1, 7)]
    assert "restarted forklift_3" in text, text[-4000:]
    summary = (out / "summary.md").read_text()
    assert "2 trials (1 failed to run or invalid)" in summary, summary
    assert f"seed {SEED}: " in summary
    assert "1 trials failed or are invalid" in text


def test_the_fleet_dies_with_a_runner_killed_by_sigkill(ros_env, tmp_path):
    out = tmp_path / "run"
    runner, log, f = _start(out, ros_env, 1)
    children: dict[int, str] = {}
    try:
        _wait("the first trial's bag", (out / "bags" / f"trial_{SEED:06d}").is_dir, 240,
              runner, log)
        children = _children(runner.pid)
        assert len(children) >= 10, children             # planner, sim, detector, 7 robots
        runner.send_signal(signal.SIGKILL)
        runner.wait(timeout=30)
        _wait("every fleet process to end",
              lambda: not [pid for pid in children if _alive(pid)], 60)
    finally:
        _kill_all(runner, {pid: "" for pid in children if _alive(pid)})
        f.close()
    # the bag it was writing has no metadata.yaml: the next run removes it and says so
    bag = out / "bags" / f"trial_{SEED:06d}"
    assert bag.is_dir() and not (bag / "metadata.yaml").is_file()   # killed while recording
    again = subprocess.run([*RUNNER, "--trials", "0", "--out", str(out)], env=ros_env,
                           capture_output=True, text=True, timeout=120)
    assert not bag.exists(), again.stderr
    assert "removed 1 incomplete bags of an interrupted run" in again.stderr, again.stderr
