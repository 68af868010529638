"""Processes of a multi-process test, each with a log file, and their health at teardown.

Why: a node that crashes in a callback keeps the test waiting until a timeout, and a node
that prints a traceback on shutdown passed unnoticed. ``ProcessGroup.stop()`` stops every
process (SIGINT, then SIGKILL after a grace period) and ``assert_healthy()`` fails if any
exited with an error or any log holds a Python traceback -- unless the test declared that
process's end (``expect_exit``) because it killed it on purpose.
"""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Iterable, Sequence
from pathlib import Path

#: Exit statuses of a clean stop: 0, or killed by the SIGINT/SIGTERM the test sent.
CLEAN_EXITS = frozenset({0, -signal.SIGINT, -signal.SIGTERM})
TRACEBACK = "Traceback (most recent call last)"


class ManagedProcess:
    """One child process with its output in ``log_path``."""

    def __init__(self, name: str, argv: Sequence[str], log_path: Path, *,
                 env: dict[str, str] | None = None, cwd: str | Path | None = None) -> None:
        self.name = name
        self.argv = list(argv)
        self.log_path = Path(log_path)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = self.log_path.open("w")
        self.popen = subprocess.Popen(self.argv, env=env, cwd=cwd, stdout=self._log,
                                      stderr=subprocess.STDOUT, start_new_session=True)
        self.pid = self.popen.pid
        #: Exit statuses accepted at teardown; a test that kills on purpose widens this.
        self.ok_exits: set[int] = set(CLEAN_EXITS)
        #: True once an exit is expected: readiness waits then do not fail on it.
        self.may_exit = False
        #: Tracebacks the test provoked on purpose do not fail the health check.
        self.allow_traceback = False

    def poll(self) -> int | None:
        return self.popen.poll()

    @property
    def returncode(self) -> int | None:
        return self.popen.returncode

    def expect_exit(self, *codes: int, traceback: bool = False) -> None:
        """Declare that this process will end with one of ``codes`` (e.g. -SIGKILL)."""
        self.ok_exits.update(codes)
        self.may_exit = True
        self.allow_traceback = self.allow_traceback or traceback

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            self.popen.send_signal(sig)

    def stop(self, grace: float = 15.0) -> int:
        """SIGINT, wait ``grace`` s, then SIGKILL the whole process group; the exit status."""
        self.may_exit = True
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(self.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.popen.wait(timeout=10)
        if not self._log.closed:
            self._log.close()
        return self.popen.returncode

    def log_text(self) -> str:
        if not self._log.closed:
            self._log.flush()
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def log_tail(self, lines: int = 40) -> str:
        return "\n".join(self.log_text().splitlines()[-lines:])

    def problems(self) -> list[str]:
        """What is wrong with this (stopped) process: bad exit status, traceback in its log."""
        found = []
        code = self.popen.returncode
        if code is not None and code not in self.ok_exits:
            found.append(f"{self.name} exited with {code} (accepted: {sorted(self.ok_exits)})")
        if not self.allow_traceback and TRACEBACK in self.log_text():
            found.append(f"{self.name} logged a traceback")
        if found:
            found[-1] += f"\n--- {self.log_path} (tail) ---\n{self.log_tail()}"
        return found

    def __repr__(self) -> str:
        return f"ManagedProcess({self.name!r}, pid={self.pid}, rc={self.popen.returncode})"


class ProcessGroup:
    """The processes of one fixture; stop them in reverse start order, then check health."""

    def __init__(self, log_dir: Path, env: dict[str, str] | None = None) -> None:
        self.log_dir = Path(log_dir)
        self.env = env
        self.processes: list[ManagedProcess] = []

    def start(self, name: str, argv: Sequence[str], *, env: dict[str, str] | None = None,
              cwd: str | Path | None = None) -> ManagedProcess:
        """Start ``argv`` with its output in ``<log_dir>/<name>.log``."""
        safe = name.strip("/").replace("/", ".") or "process"
        proc = ManagedProcess(name, argv, self.log_dir / f"{safe}.log",
                              env=env if env is not None else self.env, cwd=cwd)
        self.processes.append(proc)
        return proc

    def __iter__(self):
        return iter(self.processes)

    def __len__(self) -> int:
        return len(self.processes)

    def __getitem__(self, name: str) -> ManagedProcess:
        return next(p for p in self.processes if p.name == name)

    def stop(self, grace: float = 15.0, order: Iterable[ManagedProcess] | None = None) -> None:
        """Stop every process; by default the last started first (robots before planner)."""
        for proc in order if order is not None else reversed(self.processes):
            proc.stop(grace)

    def problems(self) -> list[str]:
        return [p for proc in self.processes for p in proc.problems()]

    def assert_healthy(self) -> None:
        """AssertionError listing every process that exited badly or logged a traceback."""
        found = self.problems()
        assert not found, "unhealthy processes:\n" + "\n".join(found)

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, exc_type: object, *_rest: object) -> None:
        self.stop()
        if exc_type is None:
            self.assert_healthy()


def assert_logs_clean(paths: Iterable[Path]) -> None:
    """No file in ``paths`` holds a Python traceback (for logs written by a launcher)."""
    dirty = [str(p) for p in paths if TRACEBACK in Path(p).read_text(errors="replace")]
    assert not dirty, f"tracebacks in {dirty}:\n" + "\n".join(
        Path(p).read_text(errors="replace")[-3000:] for p in dirty)
