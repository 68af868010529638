"""Process supervision of a fleet, like ``respawn`` in ROS launch (plain Python, no rclpy).

Each process is started in a session of its own (a terminal Ctrl-C reaches only the launcher,
which stops the fleet in order). A process that exits while the fleet runs is restarted after a
back-off that doubles on every quick crash (1 s, 2 s, 4 s ... up to ``max_backoff``) and resets
once the process stayed up for ``stable_after`` seconds; after ``max_restarts`` restarts within
``window`` seconds it is given up (reported, not restarted), so a process that can never start
does not spin. Every start, exit and restart is printed with its count.

The policy (``RestartPolicy``/``RestartState``) is separate from the process handling so it is
unit-tested with a fake clock.
"""

from __future__ import annotations

import subprocess
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any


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
                                start_new_session=True)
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

    def running(self) -> list[tuple[Any, subprocess.Popen]]:
        return [(i.spec, i.proc) for i in self.items if i.proc is not None]

    def restart_counts(self) -> dict[str, int]:
        return {i.spec.name: i.state.restarts for i in self.items}

    def close_logs(self) -> None:
        for item in self.items:
            if item.log is not None:
                item.log.close()
                item.log = None
