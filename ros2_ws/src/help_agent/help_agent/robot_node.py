"""One robot of the fleet: ROS wiring around ``robot_agent.RobotAgent`` (the plain core).

Run one node per robot, named ``help_agent``, in the robot's namespace::

    python -m help_agent.robot_node --ros-args -r __ns:=/forklift_1 --params-file robot.yaml

What this node does, and nothing more: declare and check parameters, validate every incoming
message at the boundary (``help_common.validation``: a bad one is dropped, counted and logged
once per sender per minute), turn callbacks into agent events and carry out the effects the
agent returns (publish, call the planner, run reasoning, publish the state, log an event).

Topics (names from ``help_common.names``; QoS from ``help_common.qos``):

=========================== ===== ===================== =========================================
topic                       dir   type                  QoS
=========================== ===== ===================== =========================================
/help/requests              pub/s HelpRequest           reliable, volatile, depth 50
help/offers (own inbox)     sub   HelpOffer             reliable, volatile, depth 50
/<requester>/help/offers    pub   HelpOffer             reliable, volatile, depth 50
help/confirmations (inbox)  sub   HelpConfirmation      reliable, volatile, depth 50
/<helper>/help/confirmations pub  HelpConfirmation      reliable, volatile, depth 50
help/acks (own inbox)       sub   HelpAck               reliable, volatile, depth 50
/<requester>/help/acks      pub   HelpAck               reliable, volatile, depth 50
conflicts                   sub   Conflict              reliable, volatile, depth 10
/world/state                sub   WorldState            best effort, depth 1 (matches any sim)
state                       pub   RobotState            reliable, transient local, depth 1
help/events                 pub   std_msgs/String       reliable, volatile, depth 100 (JSON)
~/test_faults               sub   std_msgs/String       only under the test flag (JSON faults)
=========================== ===== ===================== =========================================

Nothing blocks the executor: planner calls are asynchronous with a deadline checked by the
20 Hz tick, LLM calls run in a worker thread whose results come back through a guard
condition. Protocol time is a steady clock, so simulated time never stalls the protocol.
All publishers and subscriptions are made by ``_make_publisher`` / ``_make_subscription``
(the one place where message signing and verification will hook in), and every callback runs
under a last-resort guard that logs a ``callback_error`` event and keeps the node alive (tests
treat that event as a bug).
"""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import sys
import time
import traceback
from collections import OrderedDict
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String
from std_srvs.srv import Trigger

from help_agent import robot_config
from help_agent.parameters import (
    PARAMETERS,
    READ_ONLY_PARAMS,
    REASONER_PARAMS,
    RESET_PARAMS,
    TEST_FAULTS_ARG,
    TEST_FAULTS_ENV,
)
from help_agent.reasoning import make_reasoner
from help_agent.robot_agent import (
    AckIn,
    AgentConfig,
    CallPlanner,
    ConfirmationIn,
    ConflictIn,
    Crash,
    Faults,
    ForgetCalls,
    Log,
    PeerState,
    PlanOutcome,
    Publish,
    PublishState,
    RequestIn,
    RobotAgent,
    Think,
    Watch,
)
from help_common import auth as fleet_auth
from help_common import names, validation
from help_common.convert import (
    cell_from_msg,
    cell_to_msg,
    cells_from_msgs,
    cells_to_msgs,
    offer_from_msg,
    regions_to_msgs,
)
from help_common.qos import (
    CONFLICT_QOS,
    EVENTS_QOS,
    PROTOCOL_QOS,
    STATE_QOS,
    WORLD_QOS,
)
from help_common.secure_io import (
    AuthContext,
    auth_from_node,
    make_signed_publisher,
    make_verified_subscription,
)
from help_msgs.msg import (
    Conflict,
    HelpAck,
    HelpConfirmation,
    HelpOffer,
    HelpRequest,
    RobotState,
    WorldState,
)
from help_msgs.srv import PlanPath

TICK_PERIOD = 0.05          # protocol timer (s): window deadlines, re-sends, planner timeouts
GRAPH_PERIOD = 1.0          # how often the live-robot set is refreshed (s)
PLANNER_WAIT = 5.0          # how long an offer waits for an undiscovered planner service (s)
OUTBOX_HOLD = 3.0           # how long a message waits for its topic's first reader (s)
MAX_HELD = 256              # messages waiting for a reader at most
MAX_INBOX_PUBLISHERS = 96   # publishers to other robots' inboxes (LRU, 3 per peer)
TEST_FAULTS_TOPIC = "~/test_faults"


@dataclass
class _PendingCall:
    deadline: float
    future: Future | None
    request: PlanPath.Request
    wait_until: float
    what: str
    sent: float


@dataclass
class _Held:
    deadline: float
    topic: str
    msg: Any


def _mono() -> float:
    return time.monotonic()


def test_faults_enabled(argv: Sequence[str]) -> bool:
    """Whether this process was started with the explicit test flag."""
    return os.environ.get(TEST_FAULTS_ENV, "") == "1" or TEST_FAULTS_ARG in argv


def _fill(msg: Any, fields: dict) -> Any:
    """Set plain ``fields`` on a message (cells and cell lists converted)."""
    for key, value in fields.items():
        if key in ("conflict_cell", "helper_cell", "cell"):
            value = cell_to_msg(value)
        elif key == "plan":
            value = cells_to_msgs(value)
        elif key == "help_regions":
            value = regions_to_msgs(value)
        setattr(msg, key, value)
    return msg


#: Paths that could point the robot elsewhere: read-only in auth mode enforce (robot_id,
#: planner_service, event_log and the test_* parameters are read-only in every mode;
#: map_file stays settable because the Experiment-2 runner sets it per trial).
ENFORCE_READ_ONLY = frozenset({"model_path", "llm_service"})


class RobotNode(Node):
    """The robot: parameters, topics and services wired to ``RobotAgent``."""

    def __init__(self, *, test_faults: bool = False) -> None:
        super().__init__(names.ROBOT_NODE_NAME)
        for name, (default, text) in PARAMETERS.items():
            value = Parameter.Type.STRING_ARRAY if default is None else default
            read_only = name in READ_ONLY_PARAMS
            self.declare_parameter(name, value, ParameterDescriptor(description=text,
                                                                    read_only=read_only))
        self.values = self._read_values()
        namespace = self.get_namespace().strip("/")
        robot_id = str(self.values["robot_id"] or namespace)
        if not names.is_valid_robot_id(robot_id) or (namespace and robot_id != namespace):
            raise SystemExit(
                f"robot_id {robot_id!r} and namespace {self.get_namespace()!r} disagree: start "
                "the node in namespace /<robot_id> (--ros-args -r __ns:=/forklift_1)")
        self.robot_id = robot_id
        problem = robot_config.check_values(self.values)
        if problem:
            raise SystemExit(f"{robot_id}: bad parameters: {problem}")
        self.test_faults = test_faults
        faults = robot_config.faults_from(self.values)
        if faults != Faults() and not test_faults:
            raise SystemExit(f"{robot_id}: test fault parameters need {TEST_FAULTS_ENV}=1 or "
                             f"{TEST_FAULTS_ARG}; refusing to start")
        self.grid = robot_config.load_grid(self.values["map_file"])
        self.bounds = validation.Bounds(self.grid.width, self.grid.height,
                                        max(int(self.values["horizon"]) * 4, 1))
        self.drops = validation.DropLog()
        self.guard_failures = 0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"{robot_id}-llm")
        self._results: queue.Queue = queue.Queue()
        self._calls: dict[int, _PendingCall] = {}
        self._held: list[_Held] = []
        self._inbox_pubs: OrderedDict[str, Any] = OrderedDict()
        self._watches: dict[str, Any] = {}        # committed helper -> its state subscription
        self._epoch = 0
        self._next_graph = 0.0
        self._events_pub = self._make_publisher(String, names.EVENTS, EVENTS_QOS)
        self._state_pub = self._make_publisher(RobotState, names.STATE, STATE_QOS)
        self._request_pub = self._make_publisher(HelpRequest, names.HELP_REQUESTS, PROTOCOL_QOS)
        self._wake = self.create_guard_condition(self._guarded("results", self._drain_results))
        self.agent = RobotAgent(self._agent_config(), self.grid, self._make_reasoner(),
                                now=_mono(), nonce=self._nonce(), faults=faults)
        self._make_subscription(HelpRequest, names.HELP_REQUESTS, self._on_request,
                                PROTOCOL_QOS)
        self._make_subscription(HelpOffer, names.OFFERS, self._on_offer, PROTOCOL_QOS)
        self._make_subscription(HelpAck, names.ACKS, self._on_ack, PROTOCOL_QOS)
        self._make_subscription(HelpConfirmation, names.CONFIRMATIONS, self._on_confirmation,
                                PROTOCOL_QOS)
        self._make_subscription(Conflict, names.CONFLICTS, self._on_conflict, CONFLICT_QOS)
        self._make_subscription(WorldState, names.WORLD_STATE, self._on_world,
                                WORLD_QOS)
        if test_faults:
            self._make_subscription(String, TEST_FAULTS_TOPIC, self._on_test_faults, 10)
        self._planner = self.create_client(PlanPath, self.values["planner_service"])
        self.create_service(Trigger, names.RESET_SERVICE,
                            self._guarded("reset", self._on_reset_service))
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._guarded("parameters",
                                                            self._parameters_applied))
        self.create_timer(TICK_PERIOD, self._guarded("tick", self._tick), clock=self._steady)
        self.create_timer(float(self.values["state_period"]),
                          self._guarded("state", self._publish_state), clock=self._steady)
        self._run(self.agent.start(_mono()))

    # ================================================================= the two hooks

    def _auth_context(self) -> AuthContext:
        """The robot's signer and verifier (keystore and mode from the node's auth settings)."""
        ctx = getattr(self, "_auth", None)
        if ctx is None:
            ctx = self._auth = auth_from_node(self, self.robot_id)
        return ctx

    def _make_publisher(self, msg_type: type, topic: str, qos: Any):
        """Every publisher of the node: messages are signed as this robot."""
        return make_signed_publisher(self, msg_type, topic, qos, self._auth_context().signer)

    def _make_subscription(self, msg_type: type, topic: str,
                           callback: Callable[[Any], None], qos: Any):
        """Every subscription of the node: verified before the (guarded) callback sees it.

        A message must be signed by the id it speaks for (requester_id / helper_id /
        robot_id); conflicts only by this robot's own detector or the operator; a
        ``/<robot>/state`` only by that robot; world state only by the simulator.
        """
        ctx = self._auth_context()
        claim = None
        if msg_type is Conflict:
            def claim(_msg: Any) -> tuple[str, str]:
                return (fleet_auth.detector_id(self.robot_id), fleet_auth.OPERATOR_ID)
        elif msg_type is RobotState and topic.startswith("/"):
            owner = topic.strip("/").split("/")[0]

            def claim(_msg: Any) -> str:
                return owner
        return make_verified_subscription(self, msg_type, topic, self._guarded(topic, callback),
                                          qos, ctx.verifier, claimed_id=claim, mode=ctx.mode,
                                          stats=ctx.stats)

    def _guarded(self, what: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """Last resort: an exception never leaves a callback. Each time it fires is a bug,
        reported as a ``callback_error`` event with its context."""
        def run(*args: Any) -> Any:
            try:
                return fn(*args)
            except Exception as exc:  # noqa: BLE001 - keep the robot alive, report the bug
                self.guard_failures += 1
                detail = traceback.format_exc(limit=6)
                self.get_logger().error(f"callback {what} failed: {exc!r}\n{detail}")
                try:
                    self._event("callback_error", callback=what, error=repr(exc)[:500],
                                count=self.guard_failures)
                except Exception:  # noqa: BLE001 - the report itself must not raise
                    pass
                if args and isinstance(args[-1], (SetParametersResult, Trigger.Response)):
                    return args[-1]
                return None
        return run

    # ================================================================= configuration

    def _read_values(self) -> dict[str, Any]:
        values = {}
        for name in PARAMETERS:
            try:
                value = self.get_parameter(name).value
            except ParameterUninitializedException:   # a typed list never set ('tasks')
                value = None
            values[name] = [] if value is None and name == "tasks" else value
        values["tasks"] = [str(t) for t in values["tasks"]]
        values["start_cell"] = list(values["start_cell"])
        return values

    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        try:
            values = dict(self.values)
            enforcing = self._auth_context().enforcing
            for p in params:
                if p.name in READ_ONLY_PARAMS and p.value != self.values.get(p.name):
                    return SetParametersResult(successful=False,
                                               reason=f"{p.name} is read-only after start")
                if enforcing and p.name in ENFORCE_READ_ONLY and p.value != self.values.get(
                        p.name):
                    return SetParametersResult(
                        successful=False, reason=f"{p.name} is read-only in auth mode enforce")
                values[p.name] = p.value
            if values.get("tasks") is None:
                values["tasks"] = []
            problem = robot_config.check_values(values)
        except Exception as exc:  # noqa: BLE001 - a malformed value is refused, not fatal
            problem = f"cannot apply parameters: {exc}"
        return SetParametersResult(successful=not problem, reason=problem)

    def _parameters_applied(self, params: list[Parameter]) -> None:
        changed = {p.name for p in params}
        self.values = self._read_values()
        self._event("parameters", changed=sorted(changed))
        if changed & REASONER_PARAMS:
            self.agent.reasoner = self._make_reasoner()
        if "map_file" in changed:
            self.grid = robot_config.load_grid(self.values["map_file"])
        self.bounds = validation.Bounds(self.grid.width, self.grid.height,
                                        max(int(self.values["horizon"]) * 4, 1))
        reset = bool(changed & RESET_PARAMS)
        why = f"parameters changed: {', '.join(sorted(changed & RESET_PARAMS))}"
        self._run(self.agent.reconfigure(self._agent_config(), self.grid, reset=reset, why=why,
                                         now=_mono(), nonce=self._nonce()))

    def _agent_config(self) -> AgentConfig:
        return robot_config.agent_config(self.robot_id, self.values,
                                         planner_wait=min(PLANNER_WAIT,
                                                          float(self.values["planner_timeout"])))

    def _make_reasoner(self):
        backend = str(self.values["llm_backend"])
        try:
            return make_reasoner(backend, model_path=str(self.values["model_path"]),
                                 log=self._llm_log, n_ctx=int(self.values["llm_n_ctx"]),
                                 n_threads=int(self.values["llm_threads"]) or None,
                                 client_id=self.robot_id,
                                 service=str(self.values["llm_service"]))
        except Exception as exc:  # noqa: BLE001 - a missing model must not kill the robot
            self.get_logger().error(
                f"llm backend unavailable ({exc}); falling back to the template backend")
            self._event("backend_fallback", requested=backend, error=str(exc))
            return make_reasoner("template")

    @staticmethod
    def _nonce() -> str:
        return f"{int(time.time() * 1000) % 100000000:08d}"

    def _on_reset_service(self, request: Trigger.Request, response: Trigger.Response):
        if self._auth_context().enforcing:
            response.success = False
            response.message = "~/reset is disabled in auth mode enforce (restart the robot)"
            return response
        self._run(self.agent.reset("~/reset called", _mono(), self._nonce()))
        response.success = True
        response.message = f"{self.robot_id} reset to {list(self.agent.cell)}"
        return response

    # ================================================================= boundary

    def _accept(self, topic: str, msg: Any, problem: str) -> bool:
        """Count and (rate-limited) log a bad message; True when ``msg`` may go in."""
        if not problem:
            return True
        sender = validation.sender_of(msg)
        report = self.drops.drop(topic, sender, _mono(), kind=problem.split(" ", 1)[0])
        if report is not None:
            self.get_logger().warning(f"dropped {report} bad message(s) on {topic} from "
                                      f"{sender}: {problem}")
            self._event("dropped", topic=topic, sender=sender, reason=problem[:200],
                        count=report, total=self.drops.total)
        return False

    def _on_request(self, msg: HelpRequest) -> None:
        if not self._accept(names.HELP_REQUESTS, msg, validation.check_request(msg, self.bounds)):
            return
        self._run(self.agent.on_request(RequestIn(
            msg.request_id, msg.requester_id, int(msg.attempt), msg.description,
            msg.conflict_id, msg.conflict_description, cell_from_msg(msg.conflict_cell),
            int(msg.conflict_duration), tuple(msg.required_capabilities),
            msg.requester_capabilities), _mono()))

    def _on_offer(self, msg: HelpOffer) -> None:
        if not self._accept(names.OFFERS, msg, validation.check_offer(msg, self.bounds)):
            return
        self._run(self.agent.on_offer(offer_from_msg(msg, keep_payload=False), _mono()))

    def _on_ack(self, msg: HelpAck) -> None:
        if not self._accept(names.ACKS, msg, validation.check_ack(msg)):
            return
        self._run(self.agent.on_ack(AckIn(msg.request_id, msg.helper_id, msg.requester_id,
                                          int(msg.result), int(msg.sequence), msg.reason),
                                    _mono()))

    def _on_confirmation(self, msg: HelpConfirmation) -> None:
        if not self._accept(names.CONFIRMATIONS, msg, validation.check_confirmation(msg)):
            return
        self._run(self.agent.on_confirmation(ConfirmationIn(
            msg.request_id, msg.requester_id, msg.helper_id, int(msg.decision),
            int(msg.sequence)), _mono()))

    def _on_conflict(self, msg: Conflict) -> None:
        if not self._accept(names.CONFLICTS, msg, validation.check_conflict(msg, self.bounds)):
            return
        self._run(self.agent.on_conflict(ConflictIn(
            msg.conflict_id, msg.robot_id, msg.description, msg.object_type,
            cell_from_msg(msg.cell), int(msg.duration)), _mono()))

    def _on_world(self, msg: WorldState) -> None:
        if not self._accept(names.WORLD_STATE, msg,
                            validation.check_world_state(msg, self.bounds)):
            return
        robots = [PeerState(r.robot_id, cell_from_msg(r.cell), tuple(cells_from_msgs(r.plan)),
                            int(r.plan_step), int(r.plan_revision), bool(r.carrying))
                  for r in msg.robots]
        self._run(self.agent.on_world(robots, cells_from_msgs(msg.pallets), _mono()))

    def _watch(self, robots: frozenset[str]) -> None:
        """Subscribe to the committed helpers' RobotState (heartbeat and progress)."""
        for robot in [r for r in self._watches if r not in robots]:
            self.destroy_subscription(self._watches.pop(robot))
        for robot in sorted(robots - set(self._watches)):
            if names.is_valid_robot_id(robot):
                self._watches[robot] = self._make_subscription(
                    RobotState, names.robot_topic(robot, names.STATE),
                    lambda msg, robot=robot: self._on_peer_state(robot, msg), STATE_QOS)

    def _on_peer_state(self, robot: str, msg: RobotState) -> None:
        topic = names.robot_topic(robot, names.STATE)
        problem = validation.check_robot_state(msg, self.bounds)
        if not problem and msg.robot_id != robot:
            problem = f"robot_id {msg.robot_id!r} on the state topic of {robot}"
        if not self._accept(topic, msg, problem):
            return
        self._run(self.agent.on_peer_state(robot, int(msg.plan_revision), int(msg.plan_step),
                                           _mono()))

    def _on_test_faults(self, msg: String) -> None:
        try:
            values = json.loads(msg.data)
        except ValueError:
            values = None
        if not isinstance(values, dict) or len(msg.data) > 1000:
            self._accept(TEST_FAULTS_TOPIC, msg, "not a JSON object")
            return
        self._run(self.agent.set_faults(**values))

    # ================================================================= effects

    def _run(self, effects: list) -> None:
        """Carry out what the agent decided, in order."""
        for effect in effects:
            if isinstance(effect, Log):
                self._event(effect.kind, **effect.data)
            elif isinstance(effect, Publish):
                self._publish(effect)
            elif isinstance(effect, PublishState):
                self._publish_state(effect.fields)
            elif isinstance(effect, CallPlanner):
                self._call_planner(effect)
            elif isinstance(effect, Think):
                self._think(effect)
            elif isinstance(effect, ForgetCalls):
                self._epoch += 1
                for call in self._calls.values():
                    if call.future is not None:
                        self._planner.remove_pending_request(call.future)
                self._calls.clear()
            elif isinstance(effect, Crash):
                self._crash(effect.delay)
            elif isinstance(effect, Watch):
                self._watch(effect.robots)

    def _publish(self, effect: Publish) -> None:
        stamp = self.get_clock().now().to_msg()
        if effect.kind == "request":
            msg = _fill(HelpRequest(), effect.fields)
            msg.header.stamp = stamp
            self._request_pub.publish(msg)
            return
        msg_type, inbox = {"offer": (HelpOffer, names.OFFERS),
                           "confirmation": (HelpConfirmation, names.CONFIRMATIONS),
                           "ack": (HelpAck, names.ACKS)}[effect.kind]
        msg = _fill(msg_type(), effect.fields)
        msg.header.stamp = stamp
        self._send(names.robot_topic(effect.target, inbox), msg_type, msg)

    def _publish_state(self, fields: dict | None = None) -> None:
        msg = _fill(RobotState(), fields or self.agent.snapshot())
        msg.header.stamp = self.get_clock().now().to_msg()
        self._state_pub.publish(msg)

    def _event(self, kind: str, **data: Any) -> None:
        record = {"t": round(time.time(), 4), "robot": self.robot_id, "event": kind, **data}
        line = json.dumps(record, default=str, sort_keys=False)
        if kind in ("llm", "llm_overruled"):
            short = {k: v for k, v in record.items() if k not in ("prompt", "grammar")}
            self.get_logger().info(json.dumps(short, default=str))
        elif kind in ("no_feasible_offer", "backend_fallback", "planner_error", "dropped",
                      "callback_error", "commitment_timeout", "helper_lost", "reauction"):
            self.get_logger().warning(line)
        else:
            self.get_logger().info(line)
        self._events_pub.publish(String(data=line))
        path = str(self.values["event_log"])
        if path:
            try:
                with open(path, "a", encoding="utf-8") as fh:
                    fh.write(line + "\n")
            except OSError as exc:
                self.get_logger().error(f"cannot write event_log {path}: {exc}")

    def _llm_log(self, record: dict) -> None:
        """Called from the worker thread: hand the record to the executor thread."""
        record = dict(record)
        kind = record.pop("event", "llm")
        self._results.put(("log", kind, record))
        self._wake.trigger()

    def _think(self, effect: Think) -> None:
        """Reasoning: inline for the template backend, in the worker thread for the LLM."""
        if getattr(self.agent.reasoner, "backend", "template") == "template":
            try:
                result, error = effect.work(), ""
            except Exception as exc:  # noqa: BLE001 - reported as an event by the agent
                result, error = None, repr(exc)
            self._run(self.agent.on_thought(effect.token, result, error, _mono()))
            return
        epoch = self._epoch

        def done(fut: Future) -> None:
            self._results.put(("thought", epoch, effect.token, fut))
            self._wake.trigger()

        if getattr(self, "_offline", False):
            return     # shut down: the pool is gone, and work for a request now is moot
        self._pool.submit(effect.work).add_done_callback(done)

    def _drain_results(self) -> None:
        while True:
            try:
                item = self._results.get_nowait()
            except queue.Empty:
                return
            if item[0] == "log":
                self._event(item[1], **item[2])
                continue
            _, epoch, token, fut = item
            if epoch != self._epoch or fut.cancelled():
                continue
            exc = fut.exception()
            result, error = (None, repr(exc)) if exc is not None else (fut.result(), "")
            self._run(self.agent.on_thought(token, result, error, _mono()))

    def _call_planner(self, effect: CallPlanner) -> None:
        request = PlanPath.Request()
        request.map_yaml = self.grid.to_yaml_text()
        request.extra_regions = regions_to_msgs(effect.regions)
        request.start = cell_to_msg(effect.start)
        request.spec = effect.spec
        request.help_spec = effect.help_spec
        request.horizon = int(self.values["horizon"])
        request.encoding = str(self.values["encoding"])
        request.time_limit = float(self.values["plan_time_limit"])
        now = _mono()
        call = _PendingCall(math.inf, None, request, now + effect.wait, effect.what, now)
        self._calls[effect.token] = call
        if not self._planner.service_is_ready() and effect.wait == math.inf:
            self._event("waiting_for_planner", what=effect.what,
                        service=str(self.values["planner_service"]))
        self._start_call(effect.token, call)

    def _start_call(self, token: int, call: _PendingCall) -> None:
        if not self._planner.service_is_ready():
            return                                      # polled by the tick
        call.deadline = _mono() + float(self.values["planner_timeout"])
        call.future = self._planner.call_async(call.request)
        epoch = self._epoch

        def on_response(fut: Future) -> None:
            if fut.cancelled() or epoch != self._epoch:
                return
            exc = fut.exception()
            if exc is not None:
                self._finish_call(token, None, f"planner call failed: {exc}")
            else:
                r = fut.result()
                self._finish_call(token, PlanOutcome(
                    r.status, r.message, cells_from_msgs(r.path), int(r.makespan),
                    int(r.orig_makespan), int(r.tau_help), int(r.tau_new),
                    float(r.solve_seconds)), "")

        call.future.add_done_callback(self._guarded("planner", on_response))

    def _finish_call(self, token: int, outcome: PlanOutcome | None, error: str) -> None:
        call = self._calls.pop(token, None)
        if call is None:
            return
        self._event("planned", what=call.what, status=outcome.status if outcome else "none",
                    error=error or (outcome.message if outcome else ""),
                    seconds=round(_mono() - call.sent, 3),
                    solve_seconds=outcome.solve_seconds if outcome else None)
        self._run(self.agent.on_planner(token, outcome, error, _mono()))

    def _send(self, topic: str, msg_type: type, msg: Any) -> None:
        """Publish to another robot's inbox; hold it until the topic has a reader."""
        pub = self._publisher(topic, msg_type)
        if pub.get_subscription_count() > 0:
            pub.publish(msg)
        elif len(self._held) < MAX_HELD:
            self._held.append(_Held(_mono() + OUTBOX_HOLD, topic, msg))
        else:
            self._event("undeliverable", topic=topic, type=msg_type.__name__,
                        request_id=getattr(msg, "request_id", ""), why="outbox full")

    def _publisher(self, topic: str, msg_type: type):
        pub = self._inbox_pubs.get(topic)
        if pub is None:
            pub = self._make_publisher(msg_type, topic, PROTOCOL_QOS)
            self._inbox_pubs[topic] = pub
        self._inbox_pubs.move_to_end(topic)
        held = {h.topic for h in self._held}
        while len(self._inbox_pubs) > MAX_INBOX_PUBLISHERS:
            old = next((t for t in self._inbox_pubs if t not in held and t != topic), None)
            if old is None:
                break
            self.destroy_publisher(self._inbox_pubs.pop(old))
        return pub

    def _flush_held(self, now: float) -> None:
        keep = []
        for held in self._held:
            pub = self._inbox_pubs.get(held.topic)
            if pub is not None and pub.get_subscription_count() > 0:
                pub.publish(held.msg)
            elif pub is not None and now < held.deadline:
                keep.append(held)
            else:
                self._event("undeliverable", topic=held.topic, type=type(held.msg).__name__,
                            request_id=getattr(held.msg, "request_id", ""))
        self._held = keep

    def _live_robots(self) -> set[str] | None:
        """Robot ids of the help agents that currently listen to /help/requests."""
        try:
            infos = self.get_subscriptions_info_by_topic(names.HELP_REQUESTS)
        except Exception:  # noqa: BLE001 - graph queries fail during shutdown
            return None
        ids = {i.node_namespace.strip("/") for i in infos if i.node_name == names.ROBOT_NODE_NAME}
        return {r for r in ids if names.is_valid_robot_id(r) and r != self.robot_id}

    def _tick(self) -> None:
        now = _mono()
        if now >= self._next_graph:
            self._next_graph = now + GRAPH_PERIOD
            live = self._live_robots()
            if live is not None:
                for robot in sorted(live - self.agent.live):
                    self._publisher(names.robot_topic(robot, names.OFFERS), HelpOffer)
                    self._publisher(names.robot_topic(robot, names.ACKS), HelpAck)
                    self._publisher(names.robot_topic(robot, names.CONFIRMATIONS),
                                    HelpConfirmation)
                self._run(self.agent.on_peers(live, now))
        for token, call in list(self._calls.items()):
            if call.future is None:
                if self._planner.service_is_ready():
                    self._start_call(token, call)
                elif now >= call.wait_until:
                    self._finish_call(token, None, f"planner service "
                                      f"{self.values['planner_service']} is not available")
            elif now >= call.deadline:
                self._planner.remove_pending_request(call.future)
                self._finish_call(token, None, f"planner did not answer within "
                                  f"{self.values['planner_timeout']} s")
        self._run(self.agent.tick(now))
        if self._held:
            self._flush_held(now)
        self._drain_results()

    def _crash(self, delay: float) -> None:
        """TEST ONLY: SIGKILL this process after ``delay`` (the last messages leave first)."""
        def kill() -> None:
            os.kill(os.getpid(), signal.SIGKILL)

        self._crash_timer = self.create_timer(delay, kill, clock=self._steady)

    def shutdown(self) -> None:
        """Withdraw awards, give up a held help, tell the fleet this robot is offline."""
        self._run(self.agent.shutdown(_mono()))
        self._offline = True
        self._pool.shutdown(wait=False, cancel_futures=True)
        # a shared-model client spins its own context in a thread: stop it (and wake a
        # reasoning call blocked on it) before the process exits, or the C++ side aborts
        close = getattr(getattr(self.agent.reasoner, "model", None), "close", None)
        if callable(close):
            try:
                close()
            except Exception as exc:  # noqa: BLE001 - shutdown goes on
                self.get_logger().warning(f"closing the language model failed: {exc}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: spin one robot until SIGINT/SIGTERM, then shut down cleanly.

    Why not ``help_common.node_main.spin_node``: with rclpy's signal handlers the context is
    already invalid when its ``before_destroy`` runs, so the goodbye (CANCELs to helpers, FAILED
    to a requester, the offline state) could not be published. This main installs its own
    handlers (``SignalHandlerOptions.NO``), leaves the spin loop on a signal, says goodbye and
    spins a little longer so that those messages leave.
    """
    args = list(sys.argv if argv is None else argv)
    test_faults = test_faults_enabled(args)
    args = [a for a in args if a != TEST_FAULTS_ARG]
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = {"flag": False}

    def on_signal(signum, frame) -> None:  # noqa: ARG001
        stop["flag"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = None
    try:
        try:
            node = RobotNode(test_faults=test_faults)
        except SystemExit as exc:
            print(f"robot_node: {exc}", file=sys.stderr)
            return 2
        except Exception as exc:  # noqa: BLE001 - readable start-up errors (bad map file, ...)
            print(f"robot_node: cannot start: {exc}", file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop["flag"] and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        node.shutdown()
        deadline = _mono() + 0.3               # let the offline state and CANCELs go out
        while _mono() < deadline and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
