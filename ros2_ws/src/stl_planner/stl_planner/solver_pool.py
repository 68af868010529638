"""Solver worker processes for the planner service (plain Python, no rclpy).

Each worker is a spawned process with a pipe of its own that solves one request at a time. A
pool of them gives concurrent solves without shared solver state, and makes failures local:

* a solve that overruns its deadline is killed with its worker, which is replaced;
* a worker that dies (crash, OOM, SIGKILL) fails only its own request and is replaced;
* the pool never becomes unusable: every ``solve`` either returns a result dict or an error
  dict, and the next request gets a fresh worker.

Requests are bounded before they reach a worker (``check_request``), so a hostile or careless
caller cannot make one solve unbounded in memory.
"""

from __future__ import annotations

import math
import multiprocessing
import signal
import threading
import time
from dataclasses import dataclass
from functools import lru_cache
from multiprocessing.connection import Connection
from typing import Any

#: seconds allowed beyond a request's time limit for model building and hand-over
GRACE_SECONDS = 10.0


@dataclass(frozen=True)
class RequestLimits:
    """Upper bounds on one PlanPath request."""

    max_cells_times_horizon: int = 400_000   # map cells x horizon (MILP size grows with it)
    max_horizon: int = 1_000
    max_formula_chars: int = 2_000
    max_map_chars: int = 200_000
    max_extra_regions: int = 64
    max_region_cells: int = 1_000
    max_time_limit: float = 300.0


def check_request(request: dict, limits: RequestLimits = RequestLimits()) -> str:
    """'' when ``request`` is within ``limits``, else a readable reason (no solve is run)."""
    from .gridmap import MapError

    horizon = request.get("horizon", 0)
    if not isinstance(horizon, int) or horizon <= 0:
        return f"horizon must be a positive integer, got {horizon!r}"
    if horizon > limits.max_horizon:
        return f"horizon {horizon} exceeds the limit of {limits.max_horizon}"
    limit = request.get("time_limit", 0.0)
    if not isinstance(limit, float) or not math.isfinite(limit) or limit <= 0:
        return f"time_limit must be a positive number of seconds, got {limit!r}"
    if limit > limits.max_time_limit:
        return f"time_limit {limit:g} s exceeds the limit of {limits.max_time_limit:g} s"
    for key in ("spec", "help_spec"):
        text = request.get(key) or ""
        if len(text) > limits.max_formula_chars:
            return f"{key} has {len(text)} characters; the limit is {limits.max_formula_chars}"
    map_yaml = request.get("map_yaml") or ""
    if len(map_yaml) > limits.max_map_chars:
        return f"map_yaml has {len(map_yaml)} characters; the limit is {limits.max_map_chars}"
    regions = request.get("extra_regions") or {}
    if len(regions) > limits.max_extra_regions:
        return f"{len(regions)} extra regions; the limit is {limits.max_extra_regions}"
    if any(len(cells) > limits.max_region_cells for cells in regions.values()):
        return f"an extra region has more than {limits.max_region_cells} cells"
    try:
        grid = grid_from_text(map_yaml)
    except MapError as err:
        return f"map_yaml: {err}"
    cells = grid.width * grid.height
    if cells * horizon > limits.max_cells_times_horizon:
        return (f"map of {cells} cells x horizon {horizon} = {cells * horizon} exceeds the "
                f"limit of {limits.max_cells_times_horizon}")
    return ""


@lru_cache(maxsize=8)
def grid_from_text(text: str):
    """Parsed map of a YAML text (cached: requests usually share one map)."""
    from .gridmap import GridMap

    return GridMap.from_yaml_text(text)


def solve_request(request: dict) -> dict:
    """Run one plan: ``request`` holds plain values taken from PlanPath.Request."""
    from .gridmap import MapError
    from .planner import _error, plan

    try:
        grid = grid_from_text(request["map_yaml"])
    except MapError as err:
        return _error(f"map_yaml: {err}").to_dict()
    result = plan(grid, tuple(request["start"]), request["spec"],
                  help_spec=request["help_spec"], horizon=request["horizon"],
                  encoding=request["encoding"], time_limit=request["time_limit"],
                  extra_regions=request["extra_regions"] or None)
    return result.to_dict()


def error_result(status: str, message: str, encoding: str = "") -> dict:
    return {"status": status, "message": message, "path": [], "encoding": encoding}


def _worker_main(conn: Connection) -> None:
    """Worker loop: import the planner once, then answer requests until the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C is the node's business
    from . import planner  # noqa: F401 - warm up Pyomo and HiGHS before the first request

    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):
            return
        if request is None:
            return
        try:
            answer = solve_request(request)
        except Exception as err:  # noqa: BLE001 - report, keep the worker
            answer = error_result("error", f"planner failed: {type(err).__name__}: {err}",
                                  request.get("encoding", ""))
        try:
            conn.send(answer)
        except (BrokenPipeError, OSError):
            return


class _Worker:
    def __init__(self, ctx) -> None:
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        self.process.start()
        child.close()
        self._lock = threading.Lock()

    def stop_process(self) -> None:
        """Kill the process (not the pipe: a solving thread may be reading it)."""
        with self._lock:
            if self.process.is_alive():
                self.process.kill()
            self.process.join(timeout=5)

    def kill(self) -> None:
        """Kill the process and close the pipe; safe to call twice, from two threads."""
        self.stop_process()
        with self._lock:
            if not self.conn.closed:
                self.conn.close()


class SolverPool:
    """``size`` solver processes; ``solve`` blocks the calling thread until its answer."""

    def __init__(self, size: int = 2, *, limits: RequestLimits = RequestLimits()) -> None:
        self.size = max(1, int(size))
        self.limits = limits
        self._ctx = multiprocessing.get_context("spawn")   # never fork a process running DDS
        self._idle: list[_Worker] = [_Worker(self._ctx) for _ in range(self.size)]
        self._busy: set[_Worker] = set()
        self._cond = threading.Condition()
        self._closed = False
        self.replaced = 0     # workers replaced after a crash or a timeout (diagnostics)

    def _take(self, deadline: float) -> _Worker | None:
        with self._cond:
            while not self._idle and not self._closed:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(timeout=left)
            if self._closed:
                return None
            worker = self._idle.pop()
            self._busy.add(worker)
            return worker

    def _give_back(self, worker: _Worker, healthy: bool) -> None:
        if not healthy:
            worker.kill()
        with self._cond:
            self._busy.discard(worker)
            if self._closed:
                if healthy:
                    worker.kill()
                return
            if not healthy:
                self.replaced += 1
                worker = _Worker(self._ctx)
            self._idle.append(worker)
            self._cond.notify()

    def solve(self, request: dict) -> dict:
        """Result dict of ``request``; errors and timeouts come back as status dicts."""
        encoding = request.get("encoding", "")
        reason = check_request(request, self.limits)
        if reason:
            return error_result("error", f"request refused: {reason}", encoding)
        limit = float(request["time_limit"])
        deadline = time.monotonic() + limit + GRACE_SECONDS
        worker = self._take(deadline)
        if worker is None:
            if self._closed:
                return error_result("error", "planner shutting down", encoding)
            return error_result("timeout", f"no solver free within the time limit of "
                                f"{limit:g} s (solver queue busy)", encoding)
        healthy = False
        try:
            worker.conn.send(request)
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    return error_result("timeout", f"solve exceeded the time limit of "
                                        f"{limit:g} s; its worker was stopped", encoding)
                if worker.conn.poll(min(left, 0.5)):
                    answer = worker.conn.recv()
                    healthy = True
                    return answer
                if not worker.process.is_alive():
                    return error_result("error", "solver process died "
                                        f"(exit code {worker.process.exitcode}); replaced",
                                        encoding)
        except (EOFError, OSError, BrokenPipeError) as err:
            return error_result("error", f"solver process lost ({err}); replaced", encoding)
        finally:
            self._give_back(worker, healthy)

    def worker_pids(self) -> list[int]:
        with self._cond:
            return [w.process.pid for w in (*self._idle, *self._busy) if w.process.pid]

    def close(self) -> None:
        """Stop every worker now (a busy one is killed, so Ctrl-C never waits for a solve).

        A busy worker's pipe belongs to the thread solving on it: that thread sees the worker
        die, answers its caller with an error and closes the pipe itself (``_give_back``);
        closing it here as well raced that thread (EBADF from a double close).
        """
        with self._cond:
            self._closed = True
            idle, busy = list(self._idle), list(self._busy)
            self._idle.clear()
            self._cond.notify_all()
        for worker in idle:
            try:
                worker.conn.send(None)
            except (OSError, BrokenPipeError):
                pass
        for worker in busy:
            worker.stop_process()
        for worker in idle:
            worker.process.join(timeout=2)
            worker.kill()


def request_from_values(**values: Any) -> dict:
    """A request dict with every key a worker reads (for callers outside the node)."""
    base = {"map_yaml": "", "start": (0, 0), "spec": "true", "help_spec": None, "horizon": 50,
            "encoding": "auto", "time_limit": 10.0, "extra_regions": {}}
    base.update(values)
    return base
