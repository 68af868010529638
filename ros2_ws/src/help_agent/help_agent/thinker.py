"""Reasoning off the executor thread: a one-worker pool and its results queue (no rclpy).

The agent asks for reasoning with ``Think(token, work)``. The template backend is fast and
runs inline; an LLM call runs in the worker thread, and its result (and every log record the
backend writes meanwhile, from that thread) is queued and ``wake()`` is called, which the node
wires to a guard condition, so that ``drain()`` runs on the executor thread and hands them to
the agent there.

A result is tagged with the epoch it was asked in: after ``forget()`` (a reset) the results of
earlier work are dropped, and so is the work of a cancelled future. ``drain()`` is lazy: the
epoch is checked as each item is taken, so a reset caused by one result drops the stale ones
behind it in the same drain.
"""

from __future__ import annotations

import queue
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Thought:
    """A reasoning result for ``RobotAgent.on_thought`` (``error`` set when it raised)."""

    token: int
    result: Any
    error: str = ""


@dataclass(frozen=True)
class LogLine:
    """A record the reasoning backend logged (an events line of kind ``kind``)."""

    kind: str
    data: dict


class Thinker:
    """Runs reasoning work, inline or in one worker thread, and queues what comes back."""

    def __init__(self, wake: Callable[[], None], *, name: str = "llm") -> None:
        self._wake = wake
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)
        self._results: queue.Queue = queue.Queue()
        self.epoch = 0
        self.closed = False

    def think(self, token: int, work: Callable[[], Any], *, inline: bool) -> Thought | None:
        """Run ``work``: inline, returning its ``Thought`` now, or in the worker (None; the
        result comes out of ``drain`` later). After ``close`` worker jobs are not started."""
        if inline:
            try:
                return Thought(token, work())
            except Exception as exc:  # noqa: BLE001 - reported as an event by the agent
                return Thought(token, None, repr(exc))
        if self.closed:
            return None         # shut down: the pool is gone, and work for a request is moot
        epoch = self.epoch

        def done(fut: Future) -> None:
            self._results.put(("thought", epoch, token, fut))
            self._wake()

        self._pool.submit(work).add_done_callback(done)
        return None

    def log(self, record: dict) -> None:
        """The backend's log hook (any thread): queue ``record`` as an events line."""
        record = dict(record)
        kind = record.pop("event", "llm")
        self._results.put(("log", kind, record))
        self._wake()

    def forget(self) -> None:
        """A reset: results of work asked for until now are dropped."""
        self.epoch += 1

    def drain(self) -> Iterator[Thought | LogLine]:
        """What came back since the last drain, in order (stale results left out)."""
        while True:
            try:
                item = self._results.get_nowait()
            except queue.Empty:
                return
            if item[0] == "log":
                yield LogLine(item[1], item[2])
                continue
            _, epoch, token, fut = item
            if epoch != self.epoch or fut.cancelled():
                continue
            exc = fut.exception()
            yield Thought(token, None, repr(exc)) if exc is not None else \
                Thought(token, fut.result())

    def close(self) -> None:
        """Stop the worker: queued work is cancelled, running work is not waited for."""
        self.closed = True
        self._pool.shutdown(wait=False, cancel_futures=True)
