"""ROS node ``conflict_detector``: camera frames of one robot -> help_msgs/Conflict reports.

Start it in the robot's namespace (``--ros-args -r __ns:=/mobile_1``). It subscribes to
``camera/image_raw`` and ``camera/camera_info`` (relative, best effort, latest frame only) and to
/world/state for the robot's own cell, plan and plan step (the pose with the frame's stamp;
a frame without one is skipped). The backend (``backend``: ``opencv`` default, or ``vlm`` with
``model_dir``) looks at each frame; :class:`~warehouse_sim.conflict_tracker.ConflictTracker`
turns detections into one Conflict per blockage, published on ``conflicts`` (relative,
reliable, depth 10).

Authentication (``auth_mode``/``keystore``, see help_common.secure_io): the detector signs its
conflicts as ``<robot>.detector`` and takes /world/state only from the simulator's key.
"""

from __future__ import annotations

import threading

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from help_common import auth, names
from help_common.convert import cell_from_msg, cell_to_msg, cells_from_msgs
from help_common.node_main import spin_node
from help_common.qos import CAMERA_QOS, CONFLICT_QOS, WORLD_QOS
from help_common.secure_io import (
    auth_from_node,
    make_signed_publisher,
    make_verified_subscription,
)
from help_msgs.msg import Conflict, WorldState
from warehouse_sim.camera import CameraGeometry
from warehouse_sim.conflict_tracker import ConflictTracker
from warehouse_sim.detector import ConflictReport, OpenCVDetector
from warehouse_sim.pose_history import Pose, PoseHistory
from warehouse_sim.world import Cell, heading_from_plan

_POSE_HISTORY = 64
_POSE_WAIT = 0.5      # seconds a frame waits for the /world/state of its own step


def _stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class DetectorNode(Node):
    def __init__(self) -> None:
        super().__init__(names.DETECTOR_NODE_NAME)
        defaults = CameraGeometry()
        self.declare_parameter("robot_id", "")
        self.declare_parameter("backend", "opencv")
        self.declare_parameter("model_dir", "")
        self.declare_parameter("vlm_device", "cpu")
        self.declare_parameter("vlm_max_new_tokens", 64)
        self.declare_parameter("report_robots", False)
        self.declare_parameter("min_confidence", 0.3)
        self.declare_parameter("clear_frames", 2)
        self.declare_parameter("confirm_frames", 1)
        # a conflict that persists is reported again every N frames under its id (0 = once): a
        # robot that restarted, or whose request found no helper, hears about it again
        self.declare_parameter("republish_every", 4)
        self.declare_parameter("check_without_plan", False)
        for name in ("mount_height", "mount_back", "pitch_deg"):
            self.declare_parameter(f"camera.{name}", float(getattr(defaults, name)))
        self.declare_parameter("camera.max_range", defaults.max_range)

        robot_id = self.get_parameter("robot_id").value or self.get_namespace().strip("/")
        if not robot_id or "/" in robot_id:
            raise SystemExit(
                "conflict_detector: start it in a robot's namespace (-r __ns:=/<robot>) or set "
                f"robot_id; got namespace '{self.get_namespace()}'")
        self.robot_id = robot_id
        self.auth = auth_from_node(self, auth.detector_id(robot_id))
        self.geometry = CameraGeometry(
            mount_height=self._p("camera.mount_height"),
            mount_back=self._p("camera.mount_back"),
            pitch_deg=self._p("camera.pitch_deg"),
            max_range=self._p("camera.max_range"),
        )
        self.backend = self._make_backend(self.geometry)
        self.tracker = ConflictTracker(robot_id, int(self._p("clear_frames")),
                                       int(self._p("confirm_frames")),
                                       max(0, int(self._p("republish_every"))))
        self._poses = PoseHistory(_POSE_HISTORY)
        self._last_cell: Cell | None = None
        self._last_move: Cell | None = None
        self._geometry_from_info = False
        self._pending: Image | None = None
        self._wakeup = threading.Condition()
        self._stop = False

        self.conflict_pub = make_signed_publisher(self, Conflict, names.CONFLICTS, CONFLICT_QOS,
                                                  self.auth.signer)
        make_verified_subscription(self, WorldState, names.WORLD_STATE, self._on_world,
                                   WORLD_QOS, self.auth.verifier, mode=self.auth.mode,
                                   stats=self.auth.stats)
        self.create_subscription(CameraInfo, names.CAMERA_INFO, self._on_info,
                                 CAMERA_QOS)
        self.create_subscription(Image, names.CAMERA_IMAGE, self._on_image,
                                 CAMERA_QOS)
        # Frames are processed in one worker so a slow backend (VLM) drops frames, not messages.
        self._worker = threading.Thread(target=self._work, daemon=True)
        self._worker.start()
        self.get_logger().info(f"detector for {robot_id} with backend {self.backend.name}")

    def _p(self, name: str):
        return self.get_parameter(name).value

    def _make_backend(self, geometry: CameraGeometry):
        backend = str(self._p("backend")).lower()
        if backend == "opencv":
            return OpenCVDetector(geometry, report_robots=bool(self._p("report_robots")))
        if backend == "vlm":
            from warehouse_sim.vlm_detector import VlmDetector, VlmLoadError

            model_dir = self._p("model_dir")
            if not model_dir:
                raise SystemExit("conflict_detector: backend vlm needs the parameter model_dir")
            try:
                return VlmDetector(model_dir, geometry, int(self._p("vlm_max_new_tokens")),
                                   str(self._p("vlm_device")))
            except (VlmLoadError, ValueError) as exc:
                raise SystemExit(f"conflict_detector: {exc}") from None
        raise SystemExit(f"conflict_detector: unknown backend '{backend}' (opencv or vlm)")

    # ---------------------------------------------------------------- inputs
    def _on_world(self, msg: WorldState) -> None:
        for robot in msg.robots:
            if robot.robot_id != self.robot_id:
                continue
            cell = cell_from_msg(robot.cell)
            if self._last_cell is not None and cell != self._last_cell:
                self._last_move = (cell[0] - self._last_cell[0], cell[1] - self._last_cell[1])
            self._last_cell = cell
            plan = cells_from_msgs(robot.plan)
            step = int(robot.plan_step)
            heading = heading_from_plan(cell, plan, step, self._last_move)
            self._poses.add(_stamp_ns(msg.header.stamp), Pose(cell, heading, plan[step + 1:]))
            return

    def _on_info(self, msg: CameraInfo) -> None:
        if self._geometry_from_info or len(msg.k) != 9 or msg.k[0] <= 0:
            return
        self.geometry = self.geometry.with_intrinsics(list(msg.k), msg.width, msg.height)
        self.backend.geometry = self.geometry
        self._geometry_from_info = True

    def _on_image(self, msg: Image) -> None:
        with self._wakeup:
            self._pending = msg
            self._wakeup.notify()

    # ---------------------------------------------------------------- work
    def _work(self) -> None:
        while True:
            with self._wakeup:
                while self._pending is None and not self._stop:
                    self._wakeup.wait(0.5)
                if self._stop:
                    return
                msg, self._pending = self._pending, None
            try:
                self._process(msg)
            except Exception as exc:  # noqa: BLE001 - one bad frame must not kill the detector
                self.get_logger().error(f"frame skipped: {exc}", throttle_duration_sec=5.0)

    def _process(self, msg: Image) -> None:
        if msg.encoding not in ("bgr8", "rgb8"):
            self.get_logger().warning(f"unsupported encoding {msg.encoding}",
                                      throttle_duration_sec=10.0)
            return
        # the pose of the frame's own step, never another (warehouse_sim.pose_history)
        pose = self._poses.at(_stamp_ns(msg.header.stamp), _POSE_WAIT)
        if pose is None:
            self.get_logger().info("frame skipped: no /world/state of the robot at its stamp",
                                   throttle_duration_sec=10.0)
            return
        row = np.frombuffer(bytes(msg.data), dtype=np.uint8)
        image = row.reshape(msg.height, msg.step)[:, : msg.width * 3].reshape(
            msg.height, msg.width, 3)
        if msg.encoding == "rgb8":
            image = image[..., ::-1]
        if not pose.path and not self._p("check_without_plan"):
            report = None          # no way ahead to block: an idle robot raises no conflict
        else:
            report = self.backend.detect(np.ascontiguousarray(image), pose.cell, pose.heading,
                                         pose.path)
        if report is not None and report.confidence < float(self._p("min_confidence")):
            report = None
        tracked = self.tracker.update(report)
        if tracked is not None:
            self.conflict_pub.publish(self._conflict_msg(tracked.conflict_id, tracked.report, msg))
            self.get_logger().info(f"{tracked.conflict_id}: {tracked.report.description}")

    def _conflict_msg(self, conflict_id: str, report: ConflictReport, image: Image) -> Conflict:
        out = Conflict()
        out.header = image.header
        out.conflict_id = conflict_id
        out.robot_id = self.robot_id
        out.description = report.description
        out.object_type = report.object_type
        out.cell = cell_to_msg(report.cell)
        out.duration = int(report.duration)
        out.blocked_fraction = float(report.blocked_fraction)
        out.confidence = float(report.confidence)
        out.detector = report.detector
        return out

    def stop(self) -> None:
        with self._wakeup:
            self._stop = True
            self._wakeup.notify()
        self._poses.close()
        self._worker.join(timeout=2.0)


def main(args: list[str] | None = None) -> None:
    spin_node(DetectorNode, args, before_destroy=lambda node: node.stop())


if __name__ == "__main__":
    main()
