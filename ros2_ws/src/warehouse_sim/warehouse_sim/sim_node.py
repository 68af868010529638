"""ROS node ``warehouse_sim``: steps the simulated warehouse and publishes its ground truth.

Thin wiring around :class:`warehouse_sim.scenario.Simulation`; see the README section
"Driving the simulator" for the trial runner's view. In short:

Publishes
  /clock (rosgraph_msgs/Clock): sim time = step * step_period seconds, on every step.
  /world/state (help_msgs/WorldState, reliable, transient local, depth 1): after every step,
      reset, scenario load and plan adoption. Robot cells here are the ground truth.
  /<robot>/camera/image_raw (sensor_msgs/Image, bgr8, reliable depth 2) and
  /<robot>/camera/camera_info (sensor_msgs/CameraInfo): every ``camera_every`` steps, stamped
      with the sim time of the step (the same stamp as that step's /world/state).
Subscribes
  /<robot>/state (help_msgs/RobotState, reliable, transient local): a new plan_revision makes
      the robot restart that plan from index 0. Robots are the scenario's, the ``robots``
      parameter's and (``discover_robots``) any publisher of a RobotState topic /<name>/state;
      an unknown robot is added at the cell of its first state message. A robot silent for
      ``robot_timeout`` s whose state publisher left the graph is halted where it stands
      (status ``offline``) until it is heard again: a dead robot's plan does not run on.
Services
  ~/reset (std_srvs/Trigger): back to step 0 of the loaded scenario.
  ~/step (std_srvs/Trigger): advance exactly one step (the way to drive it with autostart false).
  ~/pause (std_srvs/SetBool): true pauses the step timer, false resumes it.
  ~/control (help_msgs/srv/Control): the same commands plus scenario loading, signed by one of
      ``control_signers`` (default: the fleet's ``operator`` key).
Run-time scenario loading: set the parameter ``scenario_yaml`` to a scenario's YAML text (or
``scenario_file`` to a path) with set_parameters; it is validated, loaded and the world reset
to step 0 at once; a bad scenario is refused with the reason in the SetParameters result.

Restart (``state_file``, read-only; "" = off, the default; the fleet launcher and the trial
runner set it): after every change of the world (step, reset, scenario load, plan adoption, halt)
the world is saved there atomically (temporary file + rename), at most once per publication of
/world/state. At start a saved world is restored if it belongs to the same start-up scenario
and its loaded scenario is unchanged (SHA-256 of their texts), so a restarted simulator goes on
from its last published state: moved pallets stay moved, robots keep their cells and plans. A
stale, foreign or corrupt file is ignored with a warning (the scenario starts at step 0).

Authentication (``auth_mode`` and ``keystore``, read-only, defaults from $HELP_AUTH_MODE and
$HELP_KEYSTORE; see the README's Security section): with ``warn`` or ``enforce`` the simulator
signs /world/state as ``warehouse_sim`` (one signature over the whole message; the RobotStates
inside are the simulator's own account of the robots and carry no signature of their own) and
checks that /<robot>/state is signed by that robot. With ``enforce`` it drops what fails, the
unsigned services (~/reset, ~/step, ~/pause) are not offered and every parameter is read-only:
only a signed ~/control request changes the world from outside. ``map_file`` is read-only in
every mode.
"""

from __future__ import annotations

import json
import math
import threading
import time

from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import SetBool, Trigger

from help_common import auth, names
from help_common.convert import cell_from_msg, cell_to_msg, cells_from_msgs
from help_common.node_main import spin_node
from help_common.qos import CAMERA_QOS, CLOCK_QOS, STATE_QOS, WORLD_QOS
from help_common.secure_io import (
    auth_from_node,
    authorize_request,
    make_signed_publisher,
    make_verified_subscription,
)
from help_msgs.msg import RobotState, WorldState
from help_msgs.srv import Control
from warehouse_sim.camera import CameraGeometry, render_robot_view
from warehouse_sim.robot_intake import RobotIntake, bounds_of
from warehouse_sim.scenario import Scenario, ScenarioError, Simulation, load_gridmap
from warehouse_sim.world import (
    WorldError,
    load_state,
    save_state,
    scenario_fingerprint,
    world_from_dict,
    world_to_dict,
)

_STRING_ARRAY = ParameterDescriptor(type=ParameterType.PARAMETER_STRING_ARRAY)
_READ_ONLY = ParameterDescriptor(read_only=True)
#: With auth on, the world state is re-published (re-signed) when it has not been for this long,
#: so that the transient-local sample a late joiner gets is always within the receivers' age
#: window (help_common.auth, 30 s by default).
_WORLD_REFRESH_S = 10.0


def sim_time(step: int, step_period: float) -> Time:
    """Stamp of a step: step * step_period seconds."""
    nanos = int(round(step * step_period * 1e9))
    return Time(sec=nanos // 1_000_000_000, nanosec=nanos % 1_000_000_000)


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__(names.SIMULATOR_NODE_NAME)
        defaults = CameraGeometry()
        self.auth = auth_from_node(self, auth.SIMULATOR_ID)
        self.declare_parameter("control_signers", [auth.OPERATOR_ID],
                               ParameterDescriptor(read_only=True))
        self.declare_parameter("map_file", "", _READ_ONLY)
        self.declare_parameter("step_period", 0.2)
        self.declare_parameter("autostart", True)
        self.declare_parameter("scenario_file", "")
        self.declare_parameter("scenario_yaml", "")
        self.declare_parameter("state_file", "", _READ_ONLY)
        # Declared without a value: a [] default would be typed BYTE_ARRAY and refuse strings.
        self.declare_parameter("robots", Parameter.Type.STRING_ARRAY, _STRING_ARRAY)
        self.declare_parameter("camera_robots", Parameter.Type.STRING_ARRAY, _STRING_ARRAY)
        self.declare_parameter("discover_robots", True)
        # a robot node silent for this long (wall seconds) is halted where it stands; 0: never
        self.declare_parameter("robot_timeout", 2.0)
        self.declare_parameter("publish_camera", True)
        self.declare_parameter("camera_every", 1)
        self.declare_parameter("camera_noise", 0.0)
        for name in ("mount_height", "mount_back", "pitch_deg"):
            self.declare_parameter(f"camera.{name}", float(getattr(defaults, name)))
        self.declare_parameter("camera.max_range", defaults.max_range)

        self.geometry = CameraGeometry(
            mount_height=self._p("camera.mount_height"),
            mount_back=self._p("camera.mount_back"),
            pitch_deg=self._p("camera.pitch_deg"),
            max_range=self._p("camera.max_range"),
        )
        self.step_period = max(1e-3, float(self._p("step_period")))
        self._lock = threading.RLock()
        self._robot_subs: dict[str, object] = {}
        self._camera_pubs: dict[str, tuple[object, object]] = {}
        self._last_state: dict[str, RobotState] = {}
        self._spawn: dict[str, RobotState] = {}     # robots added from their state messages
        self._rejected: set[tuple[str, int]] = set()
        self._last_world = time.monotonic()
        self._heard: dict[str, float] = {}          # robot -> when its state last arrived
        self.intake = RobotIntake()     # bounded robot admission (map bounds set per state)

        self.clock_pub = self.create_publisher(Clock, names.CLOCK, CLOCK_QOS)
        self.world_pub = make_signed_publisher(self, WorldState, names.WORLD_STATE, WORLD_QOS,
                                               self.auth.signer)

        gridmap_path = self._p("map_file") or None
        try:
            self.default_gridmap = load_gridmap(gridmap_path)
            scenario = self._scenario_from_params(self._p("scenario_yaml"),
                                                  self._p("scenario_file"))
            self.sim = Simulation(self._gridmap_for(scenario), scenario)
        except (ScenarioError, WorldError, OSError, ValueError) as exc:
            raise SystemExit(f"warehouse_sim: {exc}") from None
        # the scenario a saved world must belong to: the start-up one, and the loaded one
        self._source = self._scenario_source(self._p("scenario_yaml"), self._p("scenario_file"))
        self._base_fingerprint = scenario_fingerprint(self._source_text(self._source))
        self._state_file = str(self._p("state_file"))
        self._saved_text = ""
        if self._state_file:
            self._restore_state()

        if not self.auth.enforcing:
            self.create_service(Trigger, names.SIM_RESET_SERVICE, self._on_reset)
            self.create_service(Trigger, names.SIM_STEP_SERVICE, self._on_step)
            self.create_service(SetBool, names.SIM_PAUSE_SERVICE, self._on_pause)
        self.create_service(Control, names.SIM_CONTROL_SERVICE, self._on_control)
        self._control_name = self.resolve_service_name(names.SIM_CONTROL_SERVICE)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if self.auth.mode != "off":
            self.create_timer(1.0, self._refresh_world)

        self._sync_robot_io()
        self._timer = self.create_timer(self.step_period, self._on_timer)
        self._paused = not self._p("autostart")
        self._discovery_timer = self.create_timer(1.0, self._discover)
        self._liveness_timer = self.create_timer(1.0, self._check_liveness)
        self._publish_all()
        self.get_logger().info(
            f"map {self.sim.world.map_name or gridmap_path}, scenario '{self.sim.scenario.name}', "
            f"robots {sorted(self.sim.world.robots)}, step_period {self.step_period}s, "
            f"{'running' if not self._paused else 'paused (use ~/step)'}"
        )

    # ----------------------------------------------------------------- params
    def _p(self, name: str):
        return self.get_parameter(name).value

    def _names(self, name: str) -> list[str]:
        """A string-list parameter; an empty list in a YAML file leaves it unset, read as []."""
        try:
            value = self.get_parameter(name).value
        except ParameterUninitializedException:
            return []
        return [str(v) for v in (value or []) if str(v)]

    def _scenario_from_params(self, yaml_text: str, path: str) -> Scenario:
        if yaml_text:
            return Scenario.from_yaml_text(yaml_text, source="scenario_yaml")
        if path:
            return Scenario.load(path)
        return Scenario()

    @staticmethod
    def _scenario_source(yaml_text: str, path: str) -> dict[str, str]:
        """Where the loaded scenario came from (as ``_scenario_from_params`` chooses)."""
        if yaml_text:
            return {"kind": "yaml", "text": yaml_text}
        if path:
            return {"kind": "file", "path": path}
        return {"kind": "none"}

    @staticmethod
    def _source_text(source: dict[str, str]) -> str:
        """The text a scenario source is fingerprinted by (a file: its path and contents)."""
        kind = source.get("kind")
        if kind == "yaml":
            return "yaml\n" + source["text"]
        if kind == "file":
            try:
                with open(source["path"], encoding="utf-8") as f:
                    return f"file {source['path']}\n" + f.read()
            except OSError:
                return f"file {source['path']}\n<unreadable>"
        return ""

    def _restore_state(self) -> None:
        """Continue from the world saved in ``state_file`` when it belongs to this scenario."""
        log = self.get_logger()
        try:
            data = load_state(self._state_file)
            if data is None:
                return
            if data.get("base") != self._base_fingerprint:
                log.warning(f"state_file {self._state_file} belongs to another start-up "
                            "scenario; starting the scenario at step 0")
                return
            source = data.get("source")
            if not isinstance(source, dict) or scenario_fingerprint(
                    self._source_text(source)) != data.get("scenario"):
                log.warning(f"state_file {self._state_file}: its scenario changed since it was "
                            "saved; starting the scenario at step 0")
                return
            scenario = self._scenario_from_params(
                source.get("text", "") if source.get("kind") == "yaml" else "",
                source.get("path", "") if source.get("kind") == "file" else "")
            gridmap = self._gridmap_for(scenario)
            world = world_from_dict(data.get("world"), gridmap)
            self.sim.load(scenario, gridmap)
            self.sim.resume(world)
            self._source = source
        except (ScenarioError, WorldError, OSError, ValueError, TypeError) as exc:
            log.warning(f"cannot restore state_file {self._state_file}: {exc}; starting the "
                        "scenario at step 0")
            return
        log.info(f"restored the world of scenario '{self.sim.scenario.name}' at step "
                 f"{self.sim.world.step_count} from {self._state_file}")

    def _save_state(self) -> None:
        """Save the world if it changed since the last save (caller holds the lock)."""
        if not self._state_file:
            return
        data = {"base": self._base_fingerprint, "source": self._source,
                "scenario": scenario_fingerprint(self._source_text(self._source)),
                "world": world_to_dict(self.sim.world)}
        text = json.dumps(data, sort_keys=True)
        if text == self._saved_text:
            return
        try:
            save_state(self._state_file, data)
            self._saved_text = text
        except OSError as exc:
            self.get_logger().warning(f"cannot save state_file {self._state_file}: {exc}",
                                      throttle_duration_sec=30.0)

    def _gridmap_for(self, scenario: Scenario):
        path = scenario.resolve_map_path()
        return load_gridmap(path) if path is not None else self.default_gridmap

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        if self.auth.enforcing:
            return SetParametersResult(
                successful=False, reason="parameters are read-only in auth mode enforce; "
                "use the signed ~/control service (README, Security)")
        by_name = {p.name: p.value for p in params}
        if "scenario_yaml" in by_name or "scenario_file" in by_name:
            # The parameter being set wins; clearing it falls back to the other one.
            text = by_name.get("scenario_yaml", self._p("scenario_yaml"))
            path = by_name.get("scenario_file", self._p("scenario_file"))
            if by_name.get("scenario_file") and "scenario_yaml" not in by_name:
                text = ""
            error = self._load_scenario(text, path)
            if error:
                return SetParametersResult(successful=False, reason=error)
        if "robot_timeout" in by_name:
            timeout = by_name["robot_timeout"]
            if not isinstance(timeout, float | int) or not math.isfinite(timeout) or timeout < 0:
                return SetParametersResult(successful=False,
                                           reason="robot_timeout must be a float >= 0")
        if "step_period" in by_name:
            period = float(by_name["step_period"])
            if period <= 0:
                return SetParametersResult(successful=False, reason="step_period must be > 0")
            self.step_period = period
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(period, self._on_timer)
        if "robots" in by_name:
            self._sync_robot_io(extra=[str(v) for v in (by_name["robots"] or [])])
        return SetParametersResult(successful=True)

    def _load_scenario(self, text: str, path: str) -> str:
        """Load a scenario (YAML text, else a file) and reset to step 0; '' or the error."""
        try:
            scenario = self._scenario_from_params(text, path)
            gridmap = self._gridmap_for(scenario)
            with self._lock:
                self.sim.load(scenario, gridmap)
                self._source = self._scenario_source(text, path)
                self._spawn.clear()
                self._last_state.clear()
                self._rejected.clear()
        except (ScenarioError, WorldError, OSError, ValueError) as exc:
            return str(exc)
        self.get_logger().info(
            f"loaded scenario '{scenario.name}' with robots {sorted(self.sim.world.robots)}")
        self._sync_robot_io()
        self._publish_all()
        return ""

    def _on_control(self, request: Control.Request, response: Control.Response
                    ) -> Control.Response:
        """The signed way to drive the simulator (the only one in auth mode enforce)."""
        refusal = authorize_request(self.auth, request, self._control_name,
                                              self._p("control_signers"),
                                              self.get_logger().warning)
        if refusal:
            response.success = False
            response.message = refusal
            return response
        command = int(request.command)
        if command == Control.Request.RESET:
            return self._on_reset(Trigger.Request(), response)
        if command == Control.Request.STEP:
            return self._on_step(Trigger.Request(), response)
        if command in (Control.Request.PAUSE, Control.Request.RESUME):
            return self._on_pause(SetBool.Request(data=command == Control.Request.PAUSE),
                                  response)
        if command == Control.Request.LOAD_SCENARIO:
            error = self._load_scenario(str(request.argument), "")
            response.success = not error
            response.message = error or f"loaded scenario '{self.sim.scenario.name}'"
            return response
        response.success = False
        response.message = f"unknown command {command}"
        return response

    # ----------------------------------------------------------------- robots
    def _sync_robot_io(self, extra: list[str] | None = None) -> None:
        wanted = set(self.sim.world.robots) | set(extra if extra is not None else
                                                  self._names("robots"))
        for robot_id in sorted(wanted):
            self._ensure_subscription(robot_id)
        camera_ids = set(self._names("camera_robots")) or set(self.sim.world.robots)
        for robot_id in sorted(camera_ids & set(self.sim.world.robots)):
            if robot_id not in self._camera_pubs:
                self._camera_pubs[robot_id] = (
                    self.create_publisher(Image, names.robot_topic(robot_id, names.CAMERA_IMAGE),
                                          CAMERA_QOS),
                    self.create_publisher(CameraInfo,
                                          names.robot_topic(robot_id, names.CAMERA_INFO),
                                          CAMERA_QOS),
                )

    def _known_robots(self) -> set[str]:
        """The scenario's and the ``robots`` parameter's robots (always admitted)."""
        return {spec.robot_id for spec in self.sim.scenario.robots} | set(self._names("robots"))

    def _ensure_subscription(self, robot_id: str) -> None:
        if robot_id in self._robot_subs or not self.intake.may_subscribe(
                robot_id, self._robot_subs, self._known_robots()):
            return
        try:
            topic = names.robot_topic(robot_id, names.STATE)
        except ValueError as exc:
            self.get_logger().warning(f"ignoring robot id: {exc}")
            return
        self._robot_subs[robot_id] = make_verified_subscription(
            self, RobotState, topic, lambda msg, rid=robot_id: self._on_robot_state(rid, msg),
            STATE_QOS, self.auth.verifier, claimed_id=lambda _msg, rid=robot_id: rid,
            mode=self.auth.mode, stats=self.auth.stats)

    def _discover(self) -> None:
        if not self._p("discover_robots"):
            return
        for topic, types in self.get_topic_names_and_types():
            parts = topic.strip("/").split("/")
            if len(parts) == 2 and parts[1] == names.STATE and "help_msgs/msg/RobotState" in types:
                self._ensure_subscription(parts[0])

    def _on_robot_state(self, robot_id: str, msg: RobotState) -> None:
        now = time.monotonic()
        with self._lock:
            world = self.sim.world
            self.intake.bounds = bounds_of(world.gridmap)
            problem = self.intake.check(robot_id, msg, known=self._known_robots(),
                                        present=world.robots)
            if problem:
                report = self.intake.drop(robot_id, problem, now)
                if report is not None:
                    self.get_logger().warning(
                        f"dropped {report} state(s) on /{robot_id}/state: {problem}")
                return
            self.intake.heard(robot_id, now)
            self._heard[robot_id] = now
            changed = False
            if robot_id not in world.robots:
                try:
                    world.add_robot(robot_id, cell_from_msg(msg.cell),
                                    msg.robot_type or "mobile_picker", msg.capabilities or None)
                except WorldError as exc:
                    self.get_logger().warning(f"cannot add robot: {exc}",
                                              throttle_duration_sec=5.0)
                    return
                self._spawn[robot_id] = msg
                changed = True
                self.get_logger().info(f"added robot {robot_id} at ({msg.cell.x}, {msg.cell.y})")
            self._last_state[robot_id] = msg
            try:
                adopted = world.set_plan(robot_id, cells_from_msgs(msg.plan),
                                         int(msg.plan_revision), msg.pick_steps,
                                         msg.place_steps)
            except WorldError as exc:
                if self.intake.first_rejection(robot_id, int(msg.plan_revision)):
                    self.get_logger().error(f"rejected plan: {exc}")
                adopted = False
            if adopted:
                self.get_logger().info(
                    f"{robot_id} adopted plan revision {msg.plan_revision} "
                    f"({len(msg.plan)} cells)")
        if changed:
            self._sync_robot_io()
        if adopted or changed:
            self._publish_world()

    # ----------------------------------------------------------------- stepping
    def _on_timer(self) -> None:
        if not self._paused:
            self._advance()

    def _silent_robots(self) -> list[str]:
        """Robots heard once, then silent for ``robot_timeout`` s with their state publisher
        gone from the graph (or silent five times as long: a hung process keeps its
        publisher). A slow but live robot keeps its publisher and is not halted."""
        timeout = float(self._p("robot_timeout"))
        if timeout <= 0:
            return []
        now = time.monotonic()
        silent = []
        for rid, heard in self._heard.items():
            quiet = now - heard
            if quiet <= timeout or rid not in self.sim.world.robots:
                continue
            gone = self.count_publishers(names.robot_topic(rid, names.STATE)) == 0
            if gone or quiet > 5 * timeout:
                silent.append(rid)
        return silent

    def _halt_silent(self) -> bool:
        """Halt the plans of robots that went silent (their last plan must not run on)."""
        halted = False
        with self._lock:
            for robot_id in self._silent_robots():
                if self.sim.world.robots[robot_id].halted is None:
                    self.sim.world.halt(robot_id)
                    halted = True
                    self.get_logger().warning(
                        f"{robot_id}: no state for {self._p('robot_timeout')} s; halted where "
                        "it stands until it is heard again")
        return halted

    def _check_liveness(self) -> None:
        forgotten = self._forget_silent_extras()
        if self._halt_silent() or forgotten:
            self._publish_world()

    def _forget_silent_extras(self) -> bool:
        """Remove robots outside the scenario silent for long (ghosts of forged states)."""
        with self._lock:
            gone = self.intake.forget(time.monotonic(), known=self._known_robots(),
                                      present=self.sim.world.robots)
            for robot_id in gone:
                self.sim.world.remove_robot(robot_id)
                for table in (self._spawn, self._last_state, self._heard):
                    table.pop(robot_id, None)
                sub = self._robot_subs.pop(robot_id, None)
                if sub is not None:
                    self.destroy_subscription(sub)
                self.get_logger().warning(
                    f"forgot robot {robot_id}: no state for {self.intake.forget_after:g} s")
        return bool(gone)

    def _advance(self) -> int:
        self._halt_silent()
        with self._lock:
            events = self.sim.step()
        for event in events:
            if event.kind in ("pick", "place", "drop_pallet", "remove_pallet", "drop_failed",
                              "pick_failed", "place_failed"):
                self.get_logger().info(
                    f"step {event.step}: {event.kind} {event.robot_id} {event.pallet_id} "
                    f"{event.cell or ''} {event.message}".rstrip())
        self._publish_all()
        return self.sim.step_count

    def _on_step(self, _request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        step = self._advance()
        response.success = True
        response.message = f"step {step}"
        return response

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        with self._lock:
            self.sim.reset()
            self._rejected.clear()
            for robot_id, msg in self._spawn.items():
                try:
                    self.sim.world.add_robot(robot_id, cell_from_msg(msg.cell),
                                             msg.robot_type or "mobile_picker",
                                             msg.capabilities or None)
                except WorldError as exc:
                    self.get_logger().warning(f"reset: cannot re-add {robot_id}: {exc}")
        self._publish_all()
        response.success = True
        response.message = f"reset scenario '{self.sim.scenario.name}' to step 0"
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response
                  ) -> SetBool.Response:
        self._paused = bool(request.data)
        response.success = True
        response.message = "paused" if self._paused else "running"
        return response

    # ----------------------------------------------------------------- output
    def _publish_all(self) -> None:
        stamp = sim_time(self.sim.step_count, self.step_period)
        self.clock_pub.publish(Clock(clock=stamp))
        self._publish_world(stamp)
        every = max(1, int(self._p("camera_every")))
        if self._p("publish_camera") and self.sim.step_count % every == 0:
            self._publish_cameras(stamp)

    def _refresh_world(self) -> None:
        if time.monotonic() - self._last_world >= _WORLD_REFRESH_S:
            self._publish_world()

    def _publish_world(self, stamp: Time | None = None) -> None:
        with self._lock:
            world = self.sim.world
            msg = WorldState()
            msg.header.stamp = stamp or sim_time(world.step_count, self.step_period)
            msg.header.frame_id = "map"
            msg.step = world.step_count
            msg.map_name = world.map_name
            for pallet in sorted(world.pallets.values(), key=lambda p: p.pallet_id):
                msg.pallet_ids.append(pallet.pallet_id)
                msg.pallets.append(cell_to_msg(pallet.cell))
            for robot_id in sorted(world.robots):
                msg.robots.append(self._robot_msg(robot_id, msg.header.stamp))
            self._last_world = time.monotonic()
            self.world_pub.publish(msg)
            self._save_state()

    def _robot_msg(self, robot_id: str, stamp: Time) -> RobotState:
        robot = self.sim.world.robots[robot_id]
        last = self._last_state.get(robot_id)
        out = RobotState()
        out.header.stamp = stamp
        out.robot_id = robot_id
        out.robot_type = robot.robot_type
        out.capabilities = robot.capabilities
        out.cell = cell_to_msg(robot.cell)
        out.carrying = robot.carrying is not None
        out.status = robot.status
        out.plan = [cell_to_msg(c) for c in robot.plan]
        out.plan_step = robot.plan_step
        out.pick_steps = sorted(robot.pick_steps)
        out.place_steps = sorted(robot.place_steps)
        out.plan_revision = max(0, robot.plan_revision)
        if last is not None:        # the robot's own intentions pass through
            out.busy = last.busy
            out.current_request_id = last.current_request_id
            out.task_specs = list(last.task_specs)
        return out

    def _publish_cameras(self, stamp: Time) -> None:
        noise = float(self._p("camera_noise"))
        g = self.geometry
        for robot_id, (image_pub, info_pub) in self._camera_pubs.items():
            with self._lock:
                if robot_id not in self.sim.world.robots:
                    continue
                frame = render_robot_view(self.sim.world, robot_id, g, noise)
            image = Image()
            image.header.stamp = stamp
            image.header.frame_id = f"{robot_id}/camera"
            image.height, image.width = frame.shape[:2]
            image.encoding = "bgr8"
            image.step = frame.shape[1] * 3
            image.data = frame.tobytes()
            info = CameraInfo()
            info.header = image.header
            info.height, info.width = g.height, g.width
            info.distortion_model = "plumb_bob"
            info.d = [0.0] * 5
            info.k = g.k_matrix
            info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
            info.p = g.p_matrix
            image_pub.publish(image)
            info_pub.publish(info)


def main(args: list[str] | None = None) -> None:
    spin_node(SimNode, args)


if __name__ == "__main__":
    main()
