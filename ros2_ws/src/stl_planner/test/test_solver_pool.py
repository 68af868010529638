"""The solver pool survives what kills a planner: a worker killed mid-solve, a solve that
overruns its deadline, an oversized request. After each, the next request is answered."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from stl_planner import solver_pool
from stl_planner.gridmap import GridMap
from stl_planner.solver_pool import RequestLimits, SolverPool, request_from_values


def _corridor_yaml(width: int = 7) -> str:
    grid = GridMap(["." * width], {f"c{x}": [[x, 0]] for x in range(width)}, name="corridor")
    return grid.to_yaml_text()


def _big_yaml(side: int) -> str:
    grid = GridMap(["." * side] * side, {"far": [[side - 1, side - 1]], "mid": [[side // 2, 0]],
                                         "low": [[0, side - 1]]}, name="big")
    return grid.to_yaml_text()


def _small_request() -> dict:
    return request_from_values(map_yaml=_corridor_yaml(), start=(0, 0), spec="F(c6)",
                               horizon=10, time_limit=30.0)


def _slow_request(time_limit: float) -> dict:
    # a disjunction kept for 100 steps and two more goals on 60x60 cells x horizon 110 with the
    # general encoding: building the MILP alone takes tens of seconds (three far-apart goals
    # on 40x40 x 200 once took seconds, but HiGHS solves it in one second now)
    return request_from_values(map_yaml=_big_yaml(60), start=(0, 0),
                               spec="G[0,100](F(far) | F(mid)) & F(low)", horizon=110,
                               encoding="general", time_limit=time_limit)


def _wait(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise TimeoutError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture
def pool():
    p = SolverPool(size=1)
    try:
        yield p
    finally:
        p.close()


def test_worker_killed_mid_solve_gives_an_error_and_the_next_request_works(pool):
    answers: list[dict] = []
    solving = threading.Thread(target=lambda: answers.append(pool.solve(_slow_request(25.0))))
    solving.start()
    _wait(pool.taken, 60, "the worker to take the solve")
    (pid,) = pool.worker_pids()
    os.kill(pid, signal.SIGKILL)
    solving.join(timeout=30)
    assert not solving.is_alive()
    assert answers[0]["status"] == "error" and "replaced" in answers[0]["message"]
    assert pool.replaced == 1 and pool.worker_pids() != [pid]
    result = pool.solve(_small_request())
    assert result["status"] == "optimal" and tuple(result["path"][-1]) == (6, 0)


def test_overrunning_solve_is_stopped_and_the_next_request_works(pool, monkeypatch):
    # no grace: the pool's deadline (0.2 s) falls inside the model building, so only the
    # pool can stop this solve (the planner's own time limit is never checked in time)
    monkeypatch.setattr(solver_pool, "GRACE_SECONDS", 0.0)
    before = pool.worker_pids()
    started = time.monotonic()
    result = pool.solve(_slow_request(0.2))
    took = time.monotonic() - started
    assert result["status"] == "timeout" and "worker was stopped" in result["message"]
    assert took < 10.0                         # the deadline plus the kill, not the solve
    assert pool.replaced == 1 and pool.worker_pids() != before
    result = pool.solve(_small_request())
    assert result["status"] == "optimal"


def test_oversized_requests_are_refused_without_a_solve(pool):
    limits = RequestLimits()
    huge = request_from_values(map_yaml=_big_yaml(100), spec="F(far)", horizon=100)
    answer = pool.solve(huge)
    assert answer["status"] == "error" and "exceeds the limit" in answer["message"]
    long_spec = request_from_values(map_yaml=_corridor_yaml(), spec="F(c1)" + " & F(c2)" * 400)
    assert "characters" in pool.solve(long_spec)["message"]
    too_long = request_from_values(map_yaml=_corridor_yaml(), spec="F(c1)",
                                   time_limit=limits.max_time_limit + 1.0)
    assert "time_limit" in pool.solve(too_long)["message"]
    assert pool.replaced == 0
    assert pool.solve(_small_request())["status"] == "optimal"


def test_close_during_a_solve_answers_it_and_stops_every_worker():
    """Ctrl-C while a solve runs: close() neither raises nor waits for the solve, the solving
    thread gets an error answer, and no worker process is left (a double close of the busy
    worker's pipe once raised EBADF here and left the planner to be SIGKILLed)."""
    p = SolverPool(size=2)
    answers: list[dict] = []
    solving = threading.Thread(target=lambda: answers.append(p.solve(_slow_request(25.0))))
    solving.start()
    try:
        _wait(lambda: p._busy, 10, "the solve to take a worker")   # noqa: SLF001
        processes = [w.process for w in (*p._idle, *p._busy)]      # noqa: SLF001
        started = time.monotonic()
        p.close()
        solving.join(timeout=30)
        assert time.monotonic() - started < 15.0
    finally:
        p.close()
    assert not solving.is_alive()
    assert answers and answers[0]["status"] == "error", answers
    assert not any(proc.is_alive() for proc in processes)
    assert p.solve(_small_request())["status"] == "error"          # closed: refused at once
