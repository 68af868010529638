"""Process supervision of a fleet, like ``respawn`` in ROS launch (plain Python, no rclpy).

Each process is started in a session of its own (a terminal Ctrl-C reaches only the launcher,
which stops the fleet in order). A process that exits while the fleet runs is restarted after a
back-off that doubles on every quick crash (1 s, 2 s, 4 s ... up to ``max_backoff``) and resets
once the process stayed up for ``stable_after`` seconds; after ``max_restarts`` restarts within
``window`` seconds it is given up (reported, not restarted), so a process that can never start
does not spin. Every start, exit and restart is printed with its count.

An exit with status 2 (``CONFIG_EXIT``: the process's configuration is wrong, e.g. a bad
parameter or a key it cannot load; ``help_common.node_main`` exits so) is never restarted: a
restart cannot fix it. It is reported once, with the last line the process wrote to its log when
there is one, and ``fatal()`` names it so the launcher can stop the fleet with a non-zero exit.

Every child gets a parent-death signal (``die_with_parent``, Linux ``PR_SET_PDEATHSIG``): when
the supervising process dies, even by SIGKILL, its children get SIGTERM instead of running on
in their own sessions. The kernel sends it when the *thread* that forked the child exits, so
start processes from a thread that lives as long as the supervisor (the main thread).

The policy (``RestartPolicy``/``RestartState``) is separate from the process handling so it is
unit-tested with a fake clock.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

#: Exit status of a configuration error (bad parameter, unreadable key): never restarted.
CONFIG_EXIT = 2
_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM) -> Callable[[], None]:
    """A ``preexec_fn`` that makes the child get ``sig`` when its parent (thread) dies.

    Why: children run in sessions of their own (Ctrl-C reaches only the parent), so without
    this a parent killed by SIGKILL leaves its whole fleet running. On other systems than
    Linux it does nothing. If the parent died before the call took effect, the child signals
    itself at once (the race the prctl manual page describes).
    """
    parent = os.getpid()
    prctl = None
    if sys.platform.startswith("linux"):
        try:                     # looked up here: the child of a threaded parent must not load
            prctl = ctypes.CDLL(None, use_errno=True).prctl
        except (OSError, AttributeError):
            prctl = None

    def preexec() -> None:
        if prctl is None:
            return
        prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        if os.getppid() != parent:
            os.kill(os.getpid(), sig)

    return preexec


def last_log_line(path: Path | None, limit: int = 8192) -> str:
    """The last non-empty line of a log file ('' when there is none): why a process failed."""
    if path is None:
        return ""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - limit))
            tail = f.read().decode("utf-8", "replace")
    except OSError:
        return ""
    lines = [line.strip() for line in tail.splitlines() if line.strip()]
    return lines[-1][:300] if lines else ""


@dataclass(frozen=True)
class RestartPolicy:
    """When to restart a process that exited."""

    enabled: bool = True
    initial_backoff: float = 1.0
    max_backoff: float = 30.0
    stable_after: float = 30.0       # an uptime this long resets the back-off
    max_restarts: int = 10           # within ``window`` seconds, then give up
    window: float = 300.0


@dataclass
class RestartState:
    """Restart bookkeeping of one process."""

    policy: RestartPolicy
    restarts: int = 0
    backoff: float = 0.0
    started_at: float = 0.0
    due_at: float | None = None      # when a pending restart is due
    given_up: bool = False
    recent: deque = field(default_factory=deque)

    def on_start(self, now: float) -> None:
        self.started_at = now
        self.due_at = None

    def on_exit(self, now: float) -> float | None:
        """Record an exit; the time the restart is due, or None when it is not restarted."""
        if not self.policy.enabled or self.given_up:
            return None
        while self.recent and now - self.recent[0] > self.policy.window:
            self.recent.popleft()
        if len(self.recent) >= self.policy.max_restarts:
            self.given_up = True
            return None
        uptime = now - self.started_at
        if uptime >= self.policy.stable_after or self.backoff <= 0:
            self.backoff = self.policy.initial_backoff
        else:
            self.backoff = min(self.policy.max_backoff, self.backoff * 2)
        self.due_at = now + self.backoff
        return self.due_at

    def restart_due(self, now: float) -> bool:
        return self.due_at is not None and now >= self.due_at

    def on_restart(self, now: float) -> None:
        self.restarts += 1
        self.recent.append(now)
        self.on_start(now)


@dataclass
class Supervised:
    """One supervised process: its spec (``name``, ``argv``, ``role``), process and state."""

    spec: Any
    state: RestartState
    proc: subprocess.Popen | None = None
    log: IO[str] | None = None
    exit_codes: list[int] = field(default_factory=list)
    config_error: str = ""           # set (the reason) when it exited with CONFIG_EXIT


class Supervisor:
    """Starts processes, restarts the ones that exit, stops them all in order on request."""

    def __init__(self, specs: Sequence[Any], *, policy: RestartPolicy = RestartPolicy(),
                 log_dir: Path | None = None, clock: Callable[[], float] = time.monotonic,
                 popen: Callable[..., subprocess.Popen] = subprocess.Popen,
                 say: Callable[[str], None] = lambda text: print(text, flush=True)) -> None:
        self.items = [Supervised(spec, RestartState(policy)) for spec in specs]
        self.log_dir = log_dir
        self._clock = clock
        self._popen = popen
        self._say = say

    def _open_log(self, item: Supervised) -> IO[str] | None:
        if self.log_dir is None:
            return None
        if item.log is None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            name = item.spec.name.replace("/", ".")
            item.log = open(self.log_dir / f"{name}.log", "a", encoding="utf-8")  # noqa: SIM115
        return item.log

    def start(self, item: Supervised) -> None:
        out = self._open_log(item)
        item.proc = self._popen(item.spec.argv, stdout=out,
                                stderr=subprocess.STDOUT if out else None,
                                start_new_session=True, preexec_fn=die_with_parent())
        item.state.on_start(self._clock())
        self._say(f"[fleet] started {item.spec.name} (pid {item.proc.pid})")

    def poll(self) -> None:
        """Notice exits, schedule and carry out restarts (call periodically)."""
        now = self._clock()
        for item in self.items:
            if item.proc is None:
                continue
            code = item.proc.poll()
            if code is not None and item.state.due_at is None and not item.state.given_up \
                    and not getattr(item.proc, "_noticed", False):
                item.proc._noticed = True  # type: ignore[attr-defined]
                item.exit_codes.append(code)
                if code == CONFIG_EXIT:
                    item.state.given_up = True
                    line = last_log_line(self._log_path(item))
                    item.config_error = line or f"exit code {CONFIG_EXIT}"
                    self._say(f"[fleet] {item.spec.name} exited with code {code} (configuration "
                              f"error, not restarted){': ' + line if line else ''}")
                    continue
                due = item.state.on_exit(now)
                if due is None:
                    why = ("restart disabled" if not item.state.policy.enabled else
                           f"giving up after {item.state.restarts} restarts")
                    self._say(f"[fleet] {item.spec.name} exited with code {code} ({why})")
                else:
                    self._say(f"[fleet] {item.spec.name} exited with code {code}; restart "
                              f"{item.state.restarts + 1} in {due - now:.1f} s")
            if item.state.restart_due(now):
                item.state.on_restart(now)
                self.start(item)
                self._say(f"[fleet] restarted {item.spec.name} "
                          f"(restart count {item.state.restarts})")

    def _log_path(self, item: Supervised) -> Path | None:
        if item.log is not None:
            item.log.flush()
        name = getattr(item.log, "name", None)
        return Path(name) if isinstance(name, str) else None

    def fatal(self) -> dict[str, str]:
        """Processes that exited with a configuration error: name -> their last log line."""
        return {i.spec.name: i.config_error for i in self.items if i.config_error}

    def running(self) -> list[tuple[Any, subprocess.Popen]]:
        return [(i.spec, i.proc) for i in self.items if i.proc is not None]

    def restart_counts(self) -> dict[str, int]:
        return {i.spec.name: i.state.restarts for i in self.items}

    def close_logs(self) -> None:
        for item in self.items:
            if item.log is not None:
                item.log.close()
                item.log = None
