"""The one ``main()`` body of every node of the project: spin until Ctrl-C, then clean up."""

from __future__ import annotations

import faulthandler
from collections.abc import Callable

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


def spin_node(make_node: Callable[[], Node], args: list[str] | None = None,
              before_destroy: Callable[[Node], None] | None = None,
              executor_factory: Callable[[Node], Executor] | None = None) -> None:
    """Create the node, spin it, and shut down without a traceback on Ctrl-C/SIGTERM.

    A ``SystemExit`` raised while the node starts (a bad parameter, an unreadable file) prints
    its message and exits with status 2. ``before_destroy`` runs on every exit path (stop
    worker threads and processes, say goodbye to peers); ``executor_factory`` chooses the
    executor (default: single-threaded).

    A crash in native code (a segfault in a middleware or OpenCV call) prints every thread's
    Python stack to stderr, so the node's log says where it died.
    """
    if not faulthandler.is_enabled():
        faulthandler.enable(all_threads=True)
    rclpy.init(args=args)
    node = None
    executor = None
    try:
        node = make_node()
        executor = executor_factory(node) if executor_factory else SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SystemExit as exc:
        if exc.code not in (None, 0):
            print(exc.code if isinstance(exc.code, str) else exc, flush=True)
            raise SystemExit(2) from None
    finally:
        if node is not None:
            if before_destroy is not None:
                try:
                    before_destroy(node)
                except Exception as err:  # noqa: BLE001 - clean-up must not mask the exit
                    print(f"clean-up of {node.get_name()} failed: {err}", flush=True)
            if executor is not None:
                executor.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
