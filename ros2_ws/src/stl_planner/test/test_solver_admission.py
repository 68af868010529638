"""The pool's admission rule and its retry of lost workers (issue #27).

Most tests run the real pool (spawned worker processes, pipes, kills) with a slow stand-in
solve: a module written to a temporary folder on ``sys.path`` (the spawned workers get the
parent's ``sys.path``), which sleeps for the seconds its spec names and reports when it ran.
The retry tests use the real planner.
"""

from __future__ import annotations

import os
import signal
import sys
import textwrap
import threading
import time

import pytest

from stl_planner import solver_pool
from stl_planner.gridmap import GridMap
from stl_planner.solver_pool import Admission, SolverPool, request_from_values

STANDIN = textwrap.dedent("""
    import time

    def solve(request):
        started = time.time()
        time.sleep(float(request["spec"].split()[1]))
        return {"status": "optimal", "message": request["spec"], "path": [],
                "encoding": "standin", "started": started, "finished": time.time()}
""")
MAP = GridMap(["......."], {f"c{x}": [[x, 0]] for x in range(7)}, name="corridor").to_yaml_text()


@pytest.fixture
def standin(tmp_path, monkeypatch):
    folder = tmp_path / "standin"
    folder.mkdir()
    (folder / "slow_standin.py").write_text(STANDIN)
    monkeypatch.syspath_prepend(str(folder))
    import slow_standin

    yield slow_standin.solve
    sys.modules.pop("slow_standin", None)


def _job(tag: str, seconds: float, time_limit: float = 20.0) -> dict:
    return request_from_values(map_yaml=MAP, spec=f"sleep {seconds} {tag}", horizon=10,
                               time_limit=time_limit)


class Calls:
    """Solves started in threads; ``results[tag]`` once answered."""

    def __init__(self, pool: SolverPool) -> None:
        self.pool = pool
        self.results: dict[str, dict] = {}
        self.threads: list[threading.Thread] = []

    def start(self, client: str, tag: str, seconds: float, **kw) -> None:
        def run() -> None:
            self.results[tag] = self.pool.solve(_job(tag, seconds, **kw), client_id=client)

        thread = threading.Thread(target=run, daemon=True)
        thread.start()
        self.threads.append(thread)

    def join(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        for thread in self.threads:
            thread.join(timeout=max(0.1, deadline - time.monotonic()))
        assert not any(t.is_alive() for t in self.threads), f"unanswered: {self.results}"


def _wait(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise TimeoutError(f"timed out after {timeout} s waiting for {what}")


def test_one_client_runs_one_solve_at_a_time_and_its_queue_is_bounded(standin):
    pool = SolverPool(2, admission=Admission(max_per_client=1, max_queue_per_client=2),
                      solver=standin)
    calls = Calls(pool)
    try:
        calls.start("flooder", "f1", 1.0)
        _wait(lambda: pool.running() == {"flooder": 1}, 30, "f1 running")
        calls.start("flooder", "f2", 0.3)
        calls.start("flooder", "f3", 0.3)
        _wait(lambda: pool.queued() == {"flooder": 2}, 30, "f2 and f3 waiting")
        # beyond the queue: refused at once, no solve, a reason that says why
        started = time.monotonic()
        refused = pool.solve(_job("f4", 0.1), client_id="flooder")
        assert time.monotonic() - started < 1.0
        assert refused["status"] == "error"
        assert refused["message"] == ("request refused: client 'flooder' already has 2 "
                                      "requests waiting (limit 2 waiting, 1 solving)")
        # the second worker is idle, not taken by the flooder: another client starts at once
        calls.start("genuine", "g1", 0.1)
        calls.join()
    finally:
        pool.close()
    r = calls.results
    assert all(r[t]["status"] == "optimal" for t in ("f1", "f2", "f3", "g1")), r
    assert r["g1"]["finished"] < r["f1"]["finished"]
    flooder = sorted((r[t]["started"], r[t]["finished"]) for t in ("f1", "f2", "f3"))
    assert all(a[1] <= b[0] for a, b in zip(flooder, flooder[1:], strict=False)), "overlap"
    assert pool.refused == 1
    assert pool.queued() == {} and pool.running() == {} and not pool._served  # noqa: SLF001


def test_long_solves_of_one_client_cannot_starve_another(standin):
    """One worker; a client with three long solves in line; another client's short request
    is served as soon as the running long solve ends, before the rest of that line."""
    pool = SolverPool(1, solver=standin)
    calls = Calls(pool)
    try:
        calls.start("hog", "h1", 1.5)
        _wait(lambda: pool.running() == {"hog": 1}, 30, "h1 running")
        calls.start("hog", "h2", 1.5)
        calls.start("hog", "h3", 1.5)
        _wait(lambda: pool.queued() == {"hog": 2}, 30, "h2 and h3 waiting")
        asked = time.time()
        calls.start("fair", "x1", 0.05)
        calls.join()
    finally:
        pool.close()
    r = calls.results
    assert all(v["status"] == "optimal" for v in r.values()), r
    assert r["h1"]["finished"] <= r["x1"]["started"] < r["h2"]["started"]
    assert r["x1"]["finished"] - asked < 1.5 + 1.0      # at most the one running solve


def test_clients_take_turns(standin):
    """Round robin: two clients with queued requests alternate on one worker."""
    pool = SolverPool(1, admission=Admission(max_queue_per_client=4), solver=standin)
    calls = Calls(pool)
    try:
        calls.start("a", "a0", 0.5)
        _wait(lambda: pool.running() == {"a": 1}, 30, "a0 running")
        for i in (1, 2):
            calls.start("a", f"a{i}", 0.05)
        _wait(lambda: pool.queued() == {"a": 2}, 30, "a's queue")
        for i in (1, 2):
            calls.start("b", f"b{i}", 0.05)
        _wait(lambda: pool.queued() == {"a": 2, "b": 2}, 30, "b's queue")
        calls.join()
    finally:
        pool.close()
    order = sorted(calls.results, key=lambda t: calls.results[t]["started"])
    assert order[0] == "a0"
    assert [t[0] for t in order[1:]] == ["b", "a", "b", "a"], order


def test_a_waiting_request_gives_up_at_its_deadline_and_leaves_the_queue(standin, monkeypatch):
    monkeypatch.setattr(solver_pool, "GRACE_SECONDS", 0.0)
    pool = SolverPool(1, admission=Admission(max_per_client=2), solver=standin)
    calls = Calls(pool)
    try:
        calls.start("a", "long", 2.0, time_limit=5.0)
        _wait(lambda: pool.running() == {"a": 1}, 30, "the long solve")
        answer = pool.solve(_job("short", 0.01, time_limit=0.3), client_id="b")
        assert answer["status"] == "timeout" and "no solver free" in answer["message"]
        assert pool.queued() == {}
        calls.join()
    finally:
        pool.close()
    assert calls.results["long"]["status"] == "optimal"
    assert pool.running() == {} and not pool._served     # noqa: SLF001


def test_total_waiting_requests_are_bounded(standin):
    pool = SolverPool(1, admission=Admission(max_queue_per_client=4, max_waiting=2),
                      solver=standin)
    calls = Calls(pool)
    try:
        calls.start("c0", "run", 0.8)
        _wait(lambda: pool.running() == {"c0": 1}, 30, "the first solve")
        calls.start("c1", "w1", 0.01)
        calls.start("c2", "w2", 0.01)
        _wait(lambda: sum(pool.queued().values()) == 2, 30, "two waiting")
        refused = pool.solve(_job("w3", 0.01), client_id="c3")
        assert refused["message"] == "request refused: the planner queue is full (2 requests " \
                                     "waiting)"
        calls.join()
    finally:
        pool.close()
    assert all(v["status"] == "optimal" for v in calls.results.values())


def test_hostile_client_ids_are_bounded(standin):
    pool = SolverPool(1, solver=standin)
    try:
        answer = pool.solve(_job("x", 0.01), client_id="x" * 10_000)
        assert answer["status"] == "optimal"
        assert pool.running() == {} and not pool._served     # noqa: SLF001
    finally:
        pool.close()


# ---------------------------------------------------------------------- lost workers (real)

def _small() -> dict:
    return request_from_values(map_yaml=MAP, start=(0, 0), spec="F(c6)", horizon=10,
                               time_limit=20.0)


def _dead(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    with open(f"/proc/{pid}/stat") as stat:        # a zombie: killed, not yet reaped
        return stat.read().split(") ")[-1].startswith("Z")


@pytest.mark.parametrize("size, settle", [(1, True), (2, True), (1, False)])
def test_a_worker_killed_while_idle_costs_the_next_request_nothing(size, settle):
    """The red team's "first plan request after a solver worker is killed fails with Broken
    pipe": a solve is idempotent, so it is retried on a live worker. ``settle``: the kill has
    landed before the request (found dead when taken) or not (the send fails, or the pipe
    closes before the worker acknowledged)."""
    pool = SolverPool(size)
    try:
        assert pool.solve(_small())["status"] == "optimal"        # the workers are warm
        for pid in pool.worker_pids():
            os.kill(pid, signal.SIGKILL)
            if settle:
                _wait(lambda p=pid: _dead(p), 10, f"worker {pid} dead")
        for _ in range(2):
            result = pool.solve(_small())
            assert result["status"] == "optimal", result
            assert tuple(result["path"][-1]) == (6, 0)
        assert pool.replaced >= 1
    finally:
        pool.close()


def test_a_worker_killed_after_it_took_the_request_is_not_retried(standin):
    """A worker that dies mid-solve fails only its own request (the request may be what kills
    workers: it is not sent to another one); the next request is served."""
    pool = SolverPool(1, solver=standin)
    try:
        calls = Calls(pool)
        calls.start("a", "doomed", 30.0)
        _wait(pool.taken, 30, "the worker to take the request")
        (pid,) = pool.worker_pids()
        os.kill(pid, signal.SIGKILL)
        calls.join(timeout=30)
        doomed = calls.results["doomed"]
        assert doomed["status"] == "error" and doomed["message"].endswith("replaced"), doomed
        assert pool.retried == 0 and pool.replaced == 1
        assert pool.solve(_job("next", 0.01), client_id="a")["status"] == "optimal"
    finally:
        pool.close()
