"""viz_node: the fleet for RViz. Publishes ``/map`` and ``/fleet/markers`` (thin node).

Subscribes /world/state, /help/requests and each robot's /<robot>/help/confirmations (robots
are taken from the world state, at most ``max_robots``); every message is checked with
``help_common.validation`` and a bad one is dropped with a rate-limited log line. Signatures
are not verified: a viewer changes nothing, and what it draws is what was on the wire.

Parameters: ``map_file`` (default: the shipped map), ``rate`` (marker publications per second,
default 2), ``max_robots`` (default 64). ``/map`` is transient local (RViz started later gets
it at once) and re-published when the world's map name changes to one it can load.
"""

from __future__ import annotations

import time
from typing import Any

from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from help_common import names, validation
from help_common.node_main import spin_node
from help_common.qos import PROTOCOL_QOS, WORLD_QOS
from help_msgs.msg import HelpConfirmation, HelpRequest, WorldState
from warehouse_viz.scene import HelpBoard, MarkerBuilder, WorldView, occupancy_grid, world_view

MAP_TOPIC = "/map"
MARKERS_TOPIC = "/fleet/markers"
MAP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
MARKERS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


def load_map(path: str) -> Any:
    """The map at ``path`` (the shipped one when empty); SystemExit with the reason if bad."""
    from stl_planner.gridmap import GridMap, MapError, default_map_path

    try:
        return GridMap.load(path or default_map_path())
    except MapError as err:
        raise SystemExit(f"viz_node: {err}") from None


class VizNode(Node):
    """Wires the topics to ``warehouse_viz.scene``; no drawing logic here."""

    def __init__(self) -> None:
        super().__init__("fleet_viz")
        self.declare_parameter("map_file", "")
        # dynamic typing: "-p rate:=5" (an int on the command line) is as good as 5.0
        self.declare_parameter("rate", 2.0, ParameterDescriptor(dynamic_typing=True))
        self.declare_parameter("max_robots", 64)
        self.gridmap = load_map(str(self.get_parameter("map_file").value))
        try:
            rate = float(self.get_parameter("rate").value)
        except (TypeError, ValueError):
            rate = float("nan")
        if not 0.05 <= rate <= 50.0:
            raise SystemExit(f"viz_node: rate {self.get_parameter('rate').value!r} must be a "
                             "number within [0.05, 50] per second")
        self.max_robots = int(self.get_parameter("max_robots").value)
        self.bounds = validation.Bounds(self.gridmap.width, self.gridmap.height)
        self.board = HelpBoard()
        self.builder = MarkerBuilder()
        self.drops = validation.DropLog()
        self.world: WorldView | None = None
        self._warned_map = ""
        self._confirmations: dict[str, Any] = {}
        self.map_pub = self.create_publisher(OccupancyGrid, MAP_TOPIC, MAP_QOS)
        self.markers_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, MARKERS_QOS)
        self.create_subscription(WorldState, names.WORLD_STATE, self._on_world, WORLD_QOS)
        self.create_subscription(HelpRequest, names.HELP_REQUESTS, self._on_request,
                                 PROTOCOL_QOS)
        self.create_timer(1.0 / rate, self._publish_markers)
        self._publish_map()
        self.get_logger().info(
            f"map {self.gridmap.name} ({self.gridmap.width}x{self.gridmap.height}) on "
            f"{MAP_TOPIC}, markers on {MARKERS_TOPIC} at {rate:g}/s")

    def _drop(self, topic: str, msg: Any, problem: str) -> None:
        sender = validation.sender_of(msg)
        count = self.drops.drop(topic, sender, time.monotonic(), problem.split(" ")[0])
        if count is not None:
            self.get_logger().warning(f"dropped {count} message(s) on {topic} from {sender}: "
                                      f"{problem}")

    def _publish_map(self) -> None:
        self.map_pub.publish(occupancy_grid(self.gridmap, self.get_clock().now().to_msg()))

    def _on_world(self, msg: WorldState) -> None:
        problem = validation.check_world_state(msg, self.bounds)
        if problem:
            self._drop(names.WORLD_STATE, msg, problem)
            return
        if msg.map_name and msg.map_name != self.gridmap.name \
                and self._warned_map != msg.map_name:
            self._warned_map = msg.map_name
            self.get_logger().warning(f"the simulator runs map {msg.map_name!r}, this viewer "
                                      f"shows {self.gridmap.name!r} (set map_file)")
        self.world = world_view(msg)
        for robot in self.world.robots:
            if robot.robot_id not in self._confirmations \
                    and len(self._confirmations) < self.max_robots:
                topic = names.robot_topic(robot.robot_id, names.CONFIRMATIONS)
                self._confirmations[robot.robot_id] = self.create_subscription(
                    HelpConfirmation, topic,
                    lambda m, t=topic: self._on_confirmation(t, m), PROTOCOL_QOS)

    def _on_request(self, msg: HelpRequest) -> None:
        problem = validation.check_request(msg, self.bounds)
        if problem:
            self._drop(names.HELP_REQUESTS, msg, problem)
            return
        self.board.on_request(msg, time.monotonic())

    def _on_confirmation(self, topic: str, msg: HelpConfirmation) -> None:
        problem = validation.check_confirmation(msg)
        if problem or names.robot_topic(msg.helper_id, names.CONFIRMATIONS) != topic:
            self._drop(topic, msg, problem or "helper_id is not the inbox's robot")
            return
        self.board.on_confirmation(msg, time.monotonic())

    def _publish_markers(self) -> None:
        if self.world is None:
            return
        self.board.expire(time.monotonic())
        self.markers_pub.publish(self.builder.build(
            self.world, self.gridmap.height, self.board, self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> None:
    spin_node(VizNode, args)


if __name__ == "__main__":
    main()
