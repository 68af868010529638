"""The robot's recent poses by stamp, for placing camera frames (no rclpy).

A frame is placed with the pose of its own step only. The world-state reader keeps only the
newest message, so a burst of simulator steps can skip a step's pose; placing that step's frame
with another step's pose puts what it sees a cell off (seen from one cell, placed at the next).
"""

from __future__ import annotations

import threading
from collections import OrderedDict

from warehouse_sim.world import Cell


class Pose:
    """The robot's cell, heading and way ahead at one step (from /world/state)."""

    def __init__(self, cell: Cell, heading: Cell, path: list[Cell]) -> None:
        self.cell, self.heading, self.path = cell, heading, path


class PoseHistory:
    """The last ``size`` poses by stamp (nanoseconds); thread-safe, waits are bounded."""

    def __init__(self, size: int = 64) -> None:
        if size < 1:
            raise ValueError("a pose history holds at least one pose")
        self.size = size
        self._poses: OrderedDict[int, Pose] = OrderedDict()
        self._arrived = threading.Condition()
        self._closed = False

    def __len__(self) -> int:
        with self._arrived:
            return len(self._poses)

    def add(self, stamp_ns: int, pose: Pose) -> None:
        with self._arrived:
            self._poses[stamp_ns] = pose
            self._poses.move_to_end(stamp_ns)
            while len(self._poses) > self.size:
                self._poses.popitem(last=False)
            self._arrived.notify_all()

    def at(self, stamp_ns: int, timeout: float) -> Pose | None:
        """The pose stamped ``stamp_ns``, waiting up to ``timeout`` s for it to arrive; None if
        it does not (never a pose of another stamp) or the history was closed."""
        with self._arrived:
            self._arrived.wait_for(lambda: stamp_ns in self._poses or self._closed, timeout)
            return self._poses.get(stamp_ns)

    def close(self) -> None:
        """Wake every waiter (shutdown)."""
        with self._arrived:
            self._closed = True
            self._arrived.notify_all()
