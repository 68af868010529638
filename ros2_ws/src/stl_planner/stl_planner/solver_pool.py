"""Solver worker processes for the planner service (plain Python, no rclpy).

Each worker is a spawned process with a pipe of its own that solves one request at a time. A
pool of them gives concurrent solves without shared solver state, and makes failures local:

* a solve that overruns its deadline is killed with its worker, which is replaced;
* a worker that dies (crash, OOM, SIGKILL) fails only its own request and is replaced;
* a worker found dead or broken *before it took the request* (killed while idle: the send
  fails, or its pipe closes before it acknowledged) costs nothing: a solve is idempotent, so
  the request is retried on a fresh worker within its deadline. A worker that dies after it
  acknowledged is not retried (the request itself may be what kills workers);
* the pool never becomes unusable: every ``solve`` either returns a result dict or an error
  dict, and the next request gets a fresh worker.

Requests are bounded before they reach a worker (``check_request``), so a hostile or careless
caller cannot make one solve unbounded in memory; ``RequestLimits.max_time_limit`` (30 s by
default, a node parameter) bounds what one request may cost in solver time.

Admission (issue #27: a compromised robot's flood and two exponential specs starved every
genuine call). Each request names its client (``PlanPath.Request.client_id``; in auth mode
enforce the node has checked that it is the request's verified signer; unnamed requests share
the client ``""``). The rule, see ``Admission``:

* at most ``max_per_client`` solves of one client run at once (default 1), so one client can
  never hold more than that many workers, however long its solves are;
* each client may have ``max_queue_per_client`` more requests waiting (default 4), and all
  clients together ``max_waiting`` (default 32); a request beyond that is refused at once with
  the reason (status ``error``, "request refused: ..."), never queued;
* a free worker goes to the waiting clients in round-robin order (the client served longest
  ago first), one request at a time, so a client with many queued requests gets its turn and
  then waits behind everyone else;
* a waiting request gives up at its deadline (its time limit + ``GRACE_SECONDS``) with status
  ``timeout`` ("no solver free ...").
"""

from __future__ import annotations

import math
import multiprocessing
import signal
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

#: seconds allowed beyond a request's time limit for model building and hand-over
GRACE_SECONDS = 10.0
#: how often one request is sent to a fresh worker after the previous one was found lost
#: before it acknowledged the request
MAX_ATTEMPTS = 3
#: what a worker sends when it has taken a request (before solving it)
_ACK = "taken"
MAX_CLIENT_CHARS = 64


@dataclass(frozen=True)
class RequestLimits:
    """Upper bounds on one PlanPath request."""

    max_cells_times_horizon: int = 400_000   # map cells x horizon (MILP size grows with it)
    max_horizon: int = 1_000
    max_formula_chars: int = 2_000
    max_map_chars: int = 200_000
    max_extra_regions: int = 64
    max_region_cells: int = 1_000
    max_time_limit: float = 30.0             # solver seconds one request may cost


@dataclass(frozen=True)
class Admission:
    """Per-client admission (module docstring): concurrent solves and waiting requests."""

    max_per_client: int = 1
    max_queue_per_client: int = 4
    max_waiting: int = 32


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


def grid_from_text(text: str):
    """Parsed map of a YAML text (cached by the text's sha256: requests usually share one
    map; ``gridmap.parse_cached`` bounds the parse and keeps no text alive)."""
    from .gridmap import parse_cached

    return parse_cached(text)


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


def _worker_main(conn: Connection, solver: Callable[[dict], dict] | None = None) -> None:
    """Worker loop: import the planner once, then answer requests until the pipe closes.
    ``solver``: a stand-in for ``solve_request`` (a module-level function: tests)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C is the node's business
    if solver is None:
        from . import planner  # noqa: F401 - warm up Pyomo and HiGHS before the first request

    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):
            return
        if request is None:
            return
        try:
            conn.send(_ACK)          # taken: from now on a loss of this worker is not retried
        except (BrokenPipeError, OSError):
            return
        try:
            answer = solve_request(request) if solver is None else solver(request)
        except Exception as err:  # noqa: BLE001 - report, keep the worker
            answer = error_result("error", f"planner failed: {type(err).__name__}: {err}",
                                  request.get("encoding", ""))
        try:
            conn.send(answer)
        except (BrokenPipeError, OSError):
            return


class _Worker:
    def __init__(self, ctx, solver: Callable[[dict], dict] | None = None) -> None:
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child, solver), daemon=True)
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


class _Ticket:
    """One admitted request: waits in its client's queue until a worker is assigned."""

    __slots__ = ("client", "worker")

    def __init__(self, client: str) -> None:
        self.client = client
        self.worker: _Worker | None = None


class _Lost(Exception):
    """The worker was lost before it acknowledged the request (safe to retry)."""


def client_key(client_id: Any) -> str:
    """The admission key of a client id (bounded: a hostile id cannot grow memory)."""
    return str(client_id or "")[:MAX_CLIENT_CHARS]


class SolverPool:
    """``size`` solver processes; ``solve`` blocks the calling thread until its answer."""

    def __init__(self, size: int = 2, *, limits: RequestLimits = RequestLimits(),
                 admission: Admission = Admission(),
                 solver: Callable[[dict], dict] | None = None) -> None:
        """``solver``: a module-level stand-in for ``solve_request`` run in the workers
        (tests of the pool's rules with slow fake solves); None = the planner."""
        self.size = max(1, int(size))
        self.limits = limits
        self.admission = admission
        self._solver = solver
        self._ctx = multiprocessing.get_context("spawn")   # never fork a process running DDS
        self._idle: list[_Worker] = [self._new_worker() for _ in range(self.size)]
        self._busy: set[_Worker] = set()
        self._taken: set[_Worker] = set()                    # busy and acknowledged
        self._cond = threading.Condition()
        self._closed = False
        self._active: dict[str, int] = {}                    # client -> solves running
        self._queues: OrderedDict[str, deque[_Ticket]] = OrderedDict()   # round-robin order
        self._waiting = 0
        self._served: dict[str, int] = {}     # client -> serial of its last dispatch
        self._serial = 0
        self.replaced = 0     # workers replaced after a crash or a timeout (diagnostics)
        self.retried = 0      # requests re-sent after their worker was lost before taking them
        self.refused = 0      # requests refused by the admission rule

    def _new_worker(self) -> _Worker:
        return _Worker(self._ctx, self._solver)

    # -- admission ---------------------------------------------------------------------------

    def _admit(self, client: str) -> _Ticket | str:
        """A queued ticket, or the reason the request is refused now."""
        rules = self.admission
        with self._cond:
            if self._closed:
                return "planner shutting down"
            queue = self._queues.get(client)
            queued = len(queue) if queue else 0
            starts_now = (bool(self._idle) and not self._queues
                          and self._active.get(client, 0) < rules.max_per_client)
            if not starts_now and queued >= rules.max_queue_per_client:
                self.refused += 1
                return (f"client {client or '<unnamed>'!r} already has {queued} requests "
                        f"waiting (limit {rules.max_queue_per_client} waiting, "
                        f"{rules.max_per_client} solving)")
            if not starts_now and self._waiting >= rules.max_waiting:
                self.refused += 1
                return f"the planner queue is full ({self._waiting} requests waiting)"
            ticket = _Ticket(client)
            self._queues.setdefault(client, deque()).append(ticket)
            self._waiting += 1
            self._dispatch()
            return ticket

    def _dispatch(self) -> None:
        """Hand idle workers to waiting tickets, round-robin over clients (lock held)."""
        while self._idle and self._queues:
            eligible = [c for c in self._queues
                        if self._active.get(c, 0) < self.admission.max_per_client]
            if not eligible:
                return
            # the client served longest ago (or never) first; ties: the one waiting longest
            chosen = min(eligible, key=lambda c: self._served.get(c, -1))
            queue = self._queues[chosen]
            ticket = queue.popleft()
            if not queue:
                del self._queues[chosen]
            self._serial += 1
            self._served[chosen] = self._serial
            self._waiting -= 1
            ticket.worker = self._live_idle_worker()
            self._busy.add(ticket.worker)
            self._active[chosen] = self._active.get(chosen, 0) + 1
            self._cond.notify_all()

    def _live_idle_worker(self) -> _Worker:
        """An idle worker, replacing one found dead (killed while idle) first (lock held)."""
        worker = self._idle.pop()
        if not worker.process.is_alive():
            worker.kill()
            self.replaced += 1
            worker = self._new_worker()
        return worker

    def _wait_for_worker(self, ticket: _Ticket, deadline: float) -> _Worker | None:
        with self._cond:
            while ticket.worker is None and not self._closed:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(timeout=left)
            if ticket.worker is not None:
                return ticket.worker
            queue = self._queues.get(ticket.client)     # gave up: leave the queue
            if queue is not None and ticket in queue:
                queue.remove(ticket)
                self._waiting -= 1
                if not queue:
                    del self._queues[ticket.client]
                self._forget_idle_client(ticket.client)
            return None

    def _forget_idle_client(self, client: str) -> None:
        """Drop the bookkeeping of a client with nothing waiting or running (lock held):
        memory stays bounded by the requests in the pool, whatever the client ids."""
        if client not in self._queues and client not in self._active:
            self._served.pop(client, None)

    def _finish(self, ticket: _Ticket, worker: _Worker, healthy: bool) -> None:
        """The ticket's solve ended: its worker (or a replacement) serves the next one."""
        if not healthy:
            worker.kill()
        with self._cond:
            self._busy.discard(worker)
            self._taken.discard(worker)
            left = self._active.get(ticket.client, 0) - 1
            if left > 0:
                self._active[ticket.client] = left
            else:
                self._active.pop(ticket.client, None)
            self._forget_idle_client(ticket.client)
            if self._closed:
                if healthy:
                    worker.kill()
                self._cond.notify_all()
                return
            if not healthy:
                self.replaced += 1
                worker = self._new_worker()
            self._idle.append(worker)
            self._dispatch()
            self._cond.notify_all()

    def _replace_for_retry(self, ticket: _Ticket, worker: _Worker) -> _Worker | None:
        """A fresh worker for the same ticket (the lost one is killed); None when closed."""
        worker.kill()
        with self._cond:
            self._busy.discard(worker)
            self._taken.discard(worker)
            if self._closed:
                return None
            self.replaced += 1
            self.retried += 1
            fresh = self._new_worker()
            self._busy.add(fresh)
            ticket.worker = fresh
            return fresh

    def queued(self) -> dict[str, int]:
        """Waiting requests per client (diagnostics, tests)."""
        with self._cond:
            return {c: len(q) for c, q in self._queues.items()}

    def taken(self) -> int:
        """Workers that acknowledged the request they are solving (tests: "mid-solve")."""
        with self._cond:
            return len(self._taken)

    def running(self) -> dict[str, int]:
        """Solves running per client (diagnostics, tests)."""
        with self._cond:
            return dict(self._active)

    # -- solving -----------------------------------------------------------------------------

    def solve(self, request: dict, client_id: str = "") -> dict:
        """Result dict of ``request``; errors, refusals and timeouts come back as status
        dicts. ``client_id``: who asks (the admission rule of the module docstring)."""
        encoding = request.get("encoding", "")
        reason = check_request(request, self.limits)
        if reason:
            return error_result("error", f"request refused: {reason}", encoding)
        limit = float(request["time_limit"])
        deadline = time.monotonic() + limit + GRACE_SECONDS
        ticket = self._admit(client_key(client_id))
        if isinstance(ticket, str):
            if self._closed:
                return error_result("error", ticket, encoding)
            return error_result("error", f"request refused: {ticket}", encoding)
        worker = self._wait_for_worker(ticket, deadline)
        if worker is None:
            if self._closed:
                return error_result("error", "planner shutting down", encoding)
            return error_result("timeout", f"no solver free within the time limit of "
                                f"{limit:g} s (solver queue busy)", encoding)
        healthy = False
        try:
            for attempt in range(1, MAX_ATTEMPTS + 1):
                try:
                    answer, healthy = self._run_on(worker, request, deadline, limit, encoding)
                    return answer
                except _Lost as lost:
                    if attempt == MAX_ATTEMPTS or time.monotonic() >= deadline:
                        return error_result("error", f"solver process lost ({lost}) before "
                                            f"it took the request, {attempt} times; replaced",
                                            encoding)
                    fresh = self._replace_for_retry(ticket, worker)
                    if fresh is None:
                        return error_result("error", "planner shutting down", encoding)
                    worker = fresh
            return error_result("error", "solver attempts exhausted", encoding)  # not reached
        finally:
            self._finish(ticket, worker, healthy)

    def _run_on(self, worker: _Worker, request: dict, deadline: float, limit: float,
                encoding: str) -> tuple[dict, bool]:
        """One attempt on ``worker``: (answer, whether the worker may serve again); raises
        ``_Lost`` when the worker was lost before it took the request (safe to retry)."""
        taken = False
        try:
            worker.conn.send(request)
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    return error_result("timeout", f"solve exceeded the time limit of "
                                        f"{limit:g} s; its worker was stopped", encoding), False
                if worker.conn.poll(min(left, 0.5)):
                    answer = worker.conn.recv()
                    if answer == _ACK:
                        taken = True
                        with self._cond:
                            self._taken.add(worker)
                        continue
                    return answer, True
                if not worker.process.is_alive() and not worker.conn.poll(0):
                    if not taken:
                        raise _Lost(f"exit code {worker.process.exitcode}")
                    return error_result("error", "solver process died "
                                        f"(exit code {worker.process.exitcode}); replaced",
                                        encoding), False
        except (EOFError, OSError) as err:
            if not taken:
                raise _Lost(str(err) or type(err).__name__) from None
            return error_result("error", f"solver process lost ({err}); replaced",
                                encoding), False

    def worker_pids(self) -> list[int]:
        with self._cond:
            return [w.process.pid for w in (*self._idle, *self._busy) if w.process.pid]

    def close(self) -> None:
        """Stop every worker now (a busy one is killed, so Ctrl-C never waits for a solve).

        A busy worker's pipe belongs to the thread solving on it: that thread sees the worker
        die, answers its caller with an error and closes the pipe itself (``_finish``);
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
