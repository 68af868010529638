"""A private rclpy context with one node, spun in a background thread.

Why: tests that share the global rclpy context leak state (domain, nodes, guard conditions)
into each other, and a callback exception inside a spin thread otherwise vanishes and turns
into a confusing timeout. ``TestNode`` owns its context (initialised on the leased domain, no
environment mutation) and keeps every exception raised in a callback; :meth:`check` re-raises
the first one and :func:`warehouse_testing.readiness.wait_for` calls it on every poll.
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


class CallbackError(AssertionError):
    """A callback of a test node raised; carries the original traceback text."""


class TestNode:
    """Context + node + executor thread; use as a context manager or call :meth:`close`."""

    __test__ = False   # not a pytest test class

    def __init__(self, domain_id: int, name: str = "test_observer", *,
                 spin: bool = True) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(domain_id))
        self.node: Node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.errors: list[str] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if spin:
            self._thread = threading.Thread(target=self._spin, daemon=True,
                                            name=f"spin-{name}")
            self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except (ExternalShutdownException, rclpy.executors.ShutdownException):
                return
            except Exception:  # noqa: BLE001 - recorded and re-raised by check()
                if self._stop.is_set():
                    return
                self.errors.append(traceback.format_exc())

    def guarded(self, callback: Callable[..., Any]) -> Callable[..., Any]:
        """Wrap a callback so that its exception is recorded even when spun elsewhere."""
        def wrapper(*args: Any) -> Any:
            try:
                return callback(*args)
            except Exception:
                self.errors.append(traceback.format_exc())
                raise
        return wrapper

    def check(self) -> None:
        """Raise CallbackError if any callback of this node raised."""
        if self.errors:
            raise CallbackError(f"{len(self.errors)} callback exception(s); first:\n"
                                f"{self.errors[0]}")

    def spin_once(self, timeout: float = 0.05) -> None:
        """Spin from the caller's thread (only for a node created with ``spin=False``)."""
        if self._thread is not None:
            raise RuntimeError("this TestNode spins in its own thread")
        self.executor.spin_once(timeout_sec=timeout)

    def close(self) -> None:
        """Stop spinning, destroy the node and shut the private context down."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        if self.context.ok():
            rclpy.shutdown(context=self.context)

    def __enter__(self) -> TestNode:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
