"""The shared ``main()`` body of this package's nodes: spin until Ctrl-C, then clean up."""

from __future__ import annotations

from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


def spin_node(make_node: Callable[[], Node], args: list[str] | None = None,
              before_destroy: Callable[[Node], None] | None = None) -> None:
    """Create the node, spin it, and shut down without a traceback on Ctrl-C/SIGTERM.

    A ``SystemExit`` raised while the node starts (a bad parameter) prints its message and exits
    with status 2.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SystemExit as exc:
        print(exc, flush=True)
        raise SystemExit(2) from None
    finally:
        if node is not None:
            if before_destroy is not None:
                before_destroy(node)
            node.destroy_node()
        rclpy.try_shutdown()
