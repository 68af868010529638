"""The robot node's reasoning worker: inline and threaded work, the epoch guard (no ROS)."""

from __future__ import annotations

import threading

import pytest

from help_agent.thinker import LogLine, Thinker, Thought

WAIT = 10.0


class Wake:
    """Counts ``wake()`` calls (the node's guard condition) and lets a test wait for them."""

    def __init__(self) -> None:
        self.count = 0
        self._cond = threading.Condition()

    def __call__(self) -> None:
        with self._cond:
            self.count += 1
            self._cond.notify_all()

    def wait_for(self, n: int) -> None:
        with self._cond:
            assert self._cond.wait_for(lambda: self.count >= n, WAIT), f"{self.count} < {n}"


@pytest.fixture
def thinker():
    wake = Wake()
    t = Thinker(wake, name="test-llm")
    t.wake = wake
    yield t
    t.close()


def test_inline_work_returns_its_thought_at_once(thinker):
    assert thinker.think(1, lambda: "yes", inline=True) == Thought(1, "yes")

    def broken():
        raise ValueError("bad")

    assert thinker.think(2, broken, inline=True) == Thought(2, None, "ValueError('bad')")
    assert list(thinker.drain()) == [] and thinker.wake.count == 0


def test_worker_result_comes_out_of_drain_after_a_wake(thinker):
    assert thinker.think(5, lambda: 42, inline=False) is None
    thinker.wake.wait_for(1)
    assert list(thinker.drain()) == [Thought(5, 42)]
    assert list(thinker.drain()) == []


def test_worker_exception_becomes_an_error(thinker):
    def broken():
        raise RuntimeError("model gone")

    thinker.think(3, broken, inline=False)
    thinker.wake.wait_for(1)
    assert list(thinker.drain()) == [Thought(3, None, "RuntimeError('model gone')")]


def test_stale_epoch_thought_is_dropped(thinker):
    release = threading.Event()
    thinker.think(1, lambda: release.wait(WAIT) and "old", inline=False)
    thinker.forget()                                # a reset while the model thinks
    release.set()
    thinker.wake.wait_for(1)
    assert list(thinker.drain()) == []
    thinker.think(2, lambda: "new", inline=False)   # work asked after the reset counts
    thinker.wake.wait_for(2)
    assert list(thinker.drain()) == [Thought(2, "new")]


def test_a_reset_during_a_drain_drops_the_stale_results_behind_it(thinker):
    thinker.think(1, lambda: "first", inline=False)
    thinker.think(2, lambda: "second", inline=False)
    thinker.wake.wait_for(2)
    drained = thinker.drain()
    assert next(drained) == Thought(1, "first")
    thinker.forget()                                # the first result reset the robot
    assert list(drained) == []


def test_log_records_from_any_thread_keep_their_order(thinker):
    record = {"event": "llm_overruled", "prompt": "p"}
    worker = threading.Thread(target=lambda: (thinker.log(record), thinker.log({"a": 1})))
    worker.start()
    worker.join(WAIT)
    thinker.wake.wait_for(2)
    assert list(thinker.drain()) == [LogLine("llm_overruled", {"prompt": "p"}),
                                     LogLine("llm", {"a": 1})]
    assert record == {"event": "llm_overruled", "prompt": "p"}     # the caller's is untouched


def test_log_lines_pass_the_epoch_guard(thinker):
    thinker.log({"event": "llm"})
    thinker.forget()
    assert list(thinker.drain()) == [LogLine("llm", {})]


def test_after_close_queued_work_is_cancelled_and_new_work_not_started(thinker):
    started, release = threading.Event(), threading.Event()
    ran = []

    def first():
        started.set()
        return release.wait(WAIT) and "running"

    thinker.think(1, first, inline=False)
    thinker.think(2, lambda: ran.append(2), inline=False)        # queued behind job 1
    assert started.wait(WAIT)
    thinker.close()
    assert thinker.think(3, lambda: ran.append(3), inline=False) is None
    release.set()
    thinker.wake.wait_for(2)                        # job 2 cancelled, job 1 finished
    assert list(thinker.drain()) == [Thought(1, "running")]
    assert ran == []
    assert thinker.think(4, lambda: "inline", inline=True) == Thought(4, "inline")
