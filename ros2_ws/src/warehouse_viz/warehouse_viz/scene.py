"""What the fleet looks like from above, as plain data and as RViz messages (no rclpy).

``world_view`` reads a (validated) help_msgs/WorldState into a small ``WorldView``;
``HelpBoard`` remembers the open help requests and the awards (ACCEPT confirmations) seen on
the protocol topics; ``occupancy_grid`` and ``MarkerBuilder`` turn map + view + board into a
nav_msgs/OccupancyGrid and a visualization_msgs/MarkerArray in frame ``map``.

Coordinates: grid cell (x, y) has x = column from the left and y = row from the *top*; RViz's
``map`` frame has y pointing up. Cell (x, y) is drawn centred at (x + 0.5, H - 1 - y + 0.5)
metres (1 m per cell, H = map height), so the picture in RViz looks like the map file. The
OccupancyGrid's origin is (0, 0) and its row r is map row H - 1 - r.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point
from nav_msgs.msg import OccupancyGrid
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from help_common.constants import Decision

Cell = tuple[int, int]
RGB = tuple[float, float, float]
FRAME = "map"
WALL, FREE_CELL = 100, 0

#: Colour of each robot status (RViz, GIF and terminal agree on the hue).
STATUS_RGB: dict[str, RGB] = {
    "idle": (0.62, 0.62, 0.62),
    "executing": (0.12, 0.47, 1.0),
    "blocked": (0.9, 0.1, 0.1),
    "helping": (0.1, 0.75, 0.2),
    "offline": (0.3, 0.3, 0.3),
}
UNKNOWN_RGB: RGB = (1.0, 0.0, 1.0)
PALLET_RGB: RGB = (0.65, 0.4, 0.1)
REQUEST_RGB: RGB = (1.0, 0.55, 0.0)
AWARD_RGB: RGB = (1.0, 0.85, 0.0)

#: Marker namespaces (one per kind of thing; ids are stable per thing inside a namespace).
NS_ROBOTS, NS_LABELS, NS_PLANS = "robots", "labels", "plans"
NS_PALLETS, NS_REQUESTS, NS_AWARDS = "pallets", "help_requests", "help_awards"


def status_rgb(status: str) -> RGB:
    """The colour of a status; magenta for anything unexpected (visible, not hidden)."""
    return STATUS_RGB.get(status, UNKNOWN_RGB)


@dataclass(frozen=True)
class RobotView:
    """One robot as the viewer needs it."""

    robot_id: str
    robot_type: str
    cell: Cell
    status: str
    carrying: bool = False
    current_request_id: str = ""
    plan_left: tuple[Cell, ...] = ()     # plan cells after the current one


@dataclass(frozen=True)
class WorldView:
    """One simulator step, as the viewer needs it."""

    step: int
    map_name: str
    robots: tuple[RobotView, ...]
    pallets: tuple[tuple[str, Cell], ...]

    def robot(self, robot_id: str) -> RobotView | None:
        return next((r for r in self.robots if r.robot_id == robot_id), None)


def _cell(c: Any) -> Cell:
    return (int(c.x), int(c.y))


def world_view(msg: Any) -> WorldView:
    """A ``WorldView`` of a help_msgs/WorldState (check it with ``check_world_state`` first)."""
    robots = []
    for r in msg.robots:
        plan = [_cell(c) for c in r.plan]
        start = min(int(r.plan_step) + 1, len(plan))
        robots.append(RobotView(r.robot_id, r.robot_type, _cell(r.cell), r.status or "idle",
                                bool(r.carrying), r.current_request_id, tuple(plan[start:])))
    pallets = tuple(zip(list(msg.pallet_ids), [_cell(c) for c in msg.pallets], strict=False))
    return WorldView(int(msg.step), msg.map_name, tuple(robots), pallets)


@dataclass
class HelpRequestView:
    """An open help request and, once the requester accepted an offer, its helper."""

    request_id: str
    requester_id: str
    conflict_cell: Cell
    seen_at: float
    helper_id: str = ""


@dataclass
class HelpBoard:
    """Open requests and awards, from /help/requests and the helpers' confirmations.

    Bounded: at most ``max_requests`` (oldest forgotten first), each forgotten ``ttl`` seconds
    after its last message; a CLOSE ends it, a CANCEL takes the award back.
    """

    max_requests: int = 64
    ttl: float = 300.0
    requests: OrderedDict[str, HelpRequestView] = field(default_factory=OrderedDict)

    def on_request(self, msg: Any, now: float) -> None:
        old = self.requests.pop(msg.request_id, None)
        self.requests[msg.request_id] = HelpRequestView(
            msg.request_id, msg.requester_id, _cell(msg.conflict_cell), now,
            old.helper_id if old else "")
        while len(self.requests) > self.max_requests:
            self.requests.popitem(last=False)

    def on_confirmation(self, msg: Any, now: float) -> None:
        request = self.requests.get(msg.request_id)
        if request is None or request.requester_id != msg.requester_id:
            return                       # an award of a request never seen: nothing to draw
        if msg.decision == Decision.ACCEPT:
            request.helper_id, request.seen_at = msg.helper_id, now
        elif msg.decision == Decision.CANCEL and request.helper_id == msg.helper_id:
            request.helper_id = ""
        elif msg.decision == Decision.CLOSE:
            del self.requests[msg.request_id]

    def expire(self, now: float) -> None:
        for rid in [r for r, v in self.requests.items() if now - v.seen_at > self.ttl]:
            del self.requests[rid]

    def open(self) -> list[HelpRequestView]:
        return list(self.requests.values())


def centre(cell: Cell, height: int, z: float = 0.0) -> Point:
    """The ``map``-frame point at the centre of ``cell`` (see the module docstring)."""
    return Point(x=cell[0] + 0.5, y=height - 1 - cell[1] + 0.5, z=z)


def occupancy_grid(gridmap: Any, stamp: Time | None = None) -> OccupancyGrid:
    """The static map: walls 100, free 0, 1 m per cell, origin (0, 0), frame ``map``."""
    grid = OccupancyGrid()
    grid.header.frame_id = FRAME
    if stamp is not None:
        grid.header.stamp = stamp
    grid.info.resolution = 1.0
    grid.info.width, grid.info.height = gridmap.width, gridmap.height
    grid.info.origin.orientation.w = 1.0
    data = []
    for r in range(gridmap.height):
        y = gridmap.height - 1 - r
        data.extend(FREE_CELL if gridmap.is_free((x, y)) else WALL for x in range(gridmap.width))
    grid.data = data
    return grid


def _colour(rgb: RGB, alpha: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=float(alpha))


class MarkerBuilder:
    """Builds the fleet's MarkerArray; ids are stable per (namespace, thing) and whatever was
    drawn last time and is gone now (a robot that left, a pallet picked up, a plan finished,
    a closed request) gets a DELETE, so RViz never shows a ghost."""

    def __init__(self, frame: str = FRAME) -> None:
        self.frame = frame
        self._ids: dict[tuple[str, str], int] = {}
        self._next: dict[str, int] = {}

    def _id(self, key: tuple[str, str]) -> int:
        if key not in self._ids:
            self._ids[key] = self._next.get(key[0], 0)
            self._next[key[0]] = self._ids[key] + 1
        return self._ids[key]

    def _marker(self, ns: str, name: str, kind: int, stamp: Time | None) -> Marker:
        m = Marker()
        m.header.frame_id = self.frame
        if stamp is not None:
            m.header.stamp = stamp
        m.ns, m.id, m.type, m.action = ns, self._id((ns, name)), kind, Marker.ADD
        m.pose.orientation.w = 1.0
        m.lifetime = Duration()          # forever: replaced or deleted explicitly
        return m

    def build(self, world: WorldView, height: int, board: HelpBoard | None = None,
              stamp: Time | None = None) -> MarkerArray:
        """All markers of ``world`` (map height ``height``) plus DELETEs for vanished ones."""
        out: list[Marker] = []
        for robot in world.robots:
            out.extend(self._robot(robot, height, stamp))
        for pallet_id, cell in world.pallets:
            m = self._marker(NS_PALLETS, pallet_id, Marker.CUBE, stamp)
            m.pose.position = centre(cell, height, 0.25)
            m.scale.x = m.scale.y = m.scale.z = 0.5
            m.color = _colour(PALLET_RGB)
            m.text = pallet_id
            out.append(m)
        for request in (board.open() if board else []):
            out.extend(self._help(request, world, height, stamp))
        shown = {(m.ns, m.id) for m in out}
        for key, mid in list(self._ids.items()):
            if (key[0], mid) not in shown:
                gone = Marker()
                gone.header.frame_id = self.frame
                if stamp is not None:
                    gone.header.stamp = stamp
                gone.ns, gone.id, gone.action = key[0], mid, Marker.DELETE
                out.append(gone)
                del self._ids[key]       # a thing that comes back gets a fresh id
        return MarkerArray(markers=out)

    def _robot(self, robot: RobotView, height: int, stamp: Time | None) -> list[Marker]:
        rgb = status_rgb(robot.status)
        body = self._marker(NS_ROBOTS, robot.robot_id, Marker.CYLINDER, stamp)
        body.pose.position = centre(robot.cell, height, 0.2)
        body.scale.x = body.scale.y = 0.7
        body.scale.z = 0.4
        body.color = _colour(rgb)
        label = self._marker(NS_LABELS, robot.robot_id, Marker.TEXT_VIEW_FACING, stamp)
        label.pose.position = centre(robot.cell, height, 0.9)
        label.scale.z = 0.35
        label.color = _colour((1.0, 1.0, 1.0))
        label.text = f"{robot.robot_id} {robot.status}"
        out = [body, label]
        if robot.plan_left:
            line = self._marker(NS_PLANS, robot.robot_id, Marker.LINE_STRIP, stamp)
            line.scale.x = 0.08
            line.color = _colour(rgb, 0.8)
            line.points = [centre(c, height, 0.05) for c in (robot.cell, *robot.plan_left)]
            out.append(line)
        return out

    def _help(self, request: HelpRequestView, world: WorldView, height: int,
              stamp: Time | None) -> list[Marker]:
        spot = self._marker(NS_REQUESTS, request.request_id, Marker.SPHERE, stamp)
        spot.pose.position = centre(request.conflict_cell, height, 0.6)
        spot.scale.x = spot.scale.y = spot.scale.z = 0.4
        spot.color = _colour(REQUEST_RGB, 0.9)
        spot.text = f"{request.requester_id} needs help"
        out = [spot]
        helper = world.robot(request.helper_id) if request.helper_id else None
        if helper is not None:
            arrow = self._marker(NS_AWARDS, request.request_id, Marker.ARROW, stamp)
            arrow.points = [centre(helper.cell, height, 0.5),
                            centre(request.conflict_cell, height, 0.5)]
            arrow.scale.x, arrow.scale.y, arrow.scale.z = 0.1, 0.25, 0.3
            arrow.color = _colour(AWARD_RGB)
            arrow.text = f"{request.helper_id} -> {request.requester_id}"
            out.append(arrow)
        return out


def counts(markers: Iterable[Marker]) -> dict[tuple[str, int], int]:
    """(namespace, action) -> number of markers: a summary for tests and logs."""
    out: dict[tuple[str, int], int] = {}
    for m in markers:
        out[(m.ns, m.action)] = out.get((m.ns, m.action), 0) + 1
    return out
