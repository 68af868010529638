"""One robot of the fleet: asks for help on a conflict, answers other robots' requests.

Thin rclpy wiring around the plain cores: ``protocol`` (sessions, commitments, selection),
``reasoning`` (template / grammar-constrained LLM) and ``planning`` (help task, pick/place
steps, meaning check). Run one node per robot, named ``help_agent``, in the robot's namespace::

    python -m help_agent.robot_node --ros-args -r __ns:=/forklift_1 --params-file robot.yaml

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
=========================== ===== ===================== =========================================

Nothing blocks the executor: planner calls are asynchronous with a timeout checked by the
20 Hz protocol tick (a dead planner makes the robot decline with a reason), LLM calls run in a
worker thread whose results come back through a guard condition. Protocol time is a steady
clock, so simulated time (/clock) never stalls the protocol.

Changing ``start_cell``, ``tasks``, ``capabilities``, ``robot_type`` or ``map_file`` with
set_parameters resets the robot (all sessions and commitments forgotten, CANCEL sent for awards
it holds, back to the start cell, own tasks re-planned); ``~/reset`` (std_srvs/Trigger) does the
same without changing anything. Other parameters apply to the next request.
"""

from __future__ import annotations

import array
import itertools
import json
import os
import queue
import signal
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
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

from help_agent import planning
from help_agent.parameters import PARAMETERS, READ_ONLY_PARAMS, REASONER_PARAMS, RESET_PARAMS
from help_agent.protocol import (
    STRATEGIES,
    Decision,
    HelperState,
    Offer,
    Phase,
    Rebroadcast,
    Reply,
    RequesterSession,
    SendConfirmation,
    SessionConfig,
    SessionEvent,
)
from help_agent.reasoning import (
    BACKENDS,
    ConflictInfo,
    HelpAnswer,
    HelpSite,
    HelpStl,
    RequestInfo,
    RobotProfile,
    make_reasoner,
)
from help_common import names
from help_common.qos import CONFLICT_QOS, EVENTS_QOS, PROTOCOL_QOS, STATE_QOS, WORLD_QOS
from help_msgs.msg import (
    Conflict,
    GridCell,
    HelpAck,
    HelpConfirmation,
    HelpOffer,
    HelpRequest,
    Region,
    RobotState,
    WorldState,
)
from help_msgs.srv import PlanPath

Cell = tuple[int, int]

TICK_PERIOD = 0.05          # protocol timer (s): window deadlines, re-sends, planner timeouts
GRAPH_PERIOD = 1.0          # how often the live-robot set is refreshed (s)
PLANNER_WAIT = 5.0          # how long a call waits for an undiscovered planner service (s)
OUTBOX_HOLD = 3.0           # how long a message waits for its topic's first reader (s)
PLAN_STATUS = {"optimal": HelpOffer.PLAN_OPTIMAL, "infeasible": HelpOffer.PLAN_INFEASIBLE,
               "timeout": HelpOffer.PLAN_TIMEOUT, "error": HelpOffer.PLAN_ERROR}


def cell_msg(cell: Sequence[int]) -> GridCell:
    return GridCell(x=int(cell[0]), y=int(cell[1]))


def msg_cell(msg: GridCell) -> Cell:
    return (int(msg.x), int(msg.y))


def region_msgs(regions: dict[str, list[Cell]]) -> list[Region]:
    return [Region(name=n, cells=[cell_msg(c) for c in cs]) for n, cs in regions.items()]


@dataclass(frozen=True)
class PlanOutcome:
    """A planner answer (PlanPath response) as plain data."""

    status: str
    message: str
    path: list[Cell]
    makespan: int
    orig_makespan: int
    tau_help: int
    tau_new: int
    solve_seconds: float

    @classmethod
    def from_response(cls, r: PlanPath.Response) -> PlanOutcome:
        return cls(r.status, r.message, [msg_cell(c) for c in r.path], int(r.makespan),
                   int(r.orig_makespan), int(r.tau_help), int(r.tau_new), float(r.solve_seconds))


@dataclass
class OfferedHelp:
    """What a helper remembers about an offer, to execute it on ACCEPT."""

    request_id: str
    requester_id: str
    cell: Cell
    site: HelpSite
    help_stl: str
    stl_source: str
    path: list[Cell]
    offer: HelpOffer


@dataclass
class _PendingCall:
    deadline: float
    future: Future
    finish: Callable[[PlanOutcome | None, str], None]


@dataclass
class _Held:
    deadline: float
    topic: str
    msg: Any


@dataclass
class Config:
    """Parameters as plain values (re-read on every change)."""

    values: dict[str, Any] = field(default_factory=dict)

    def __getattr__(self, name: str) -> Any:
        try:
            return self.values[name]
        except KeyError:
            raise AttributeError(name) from None


def _mono() -> float:
    return time.monotonic()


class RobotNode(Node):
    """The robot: parameters, topics and services wired to the protocol cores."""

    def __init__(self) -> None:
        super().__init__(names.ROBOT_NODE_NAME)
        for name, (default, text) in PARAMETERS.items():
            value = Parameter.Type.STRING_ARRAY if default is None else default
            self.declare_parameter(name, value, ParameterDescriptor(description=text))
        self.cfg = self._read_config()
        namespace = self.get_namespace().strip("/")
        robot_id = str(self.cfg.robot_id or namespace)
        if not robot_id or "/" in robot_id or (namespace and robot_id != namespace):
            raise SystemExit(
                f"robot_id {robot_id!r} and namespace {self.get_namespace()!r} disagree: start "
                "the node in namespace /<robot_id> (--ros-args -r __ns:=/forklift_1)")
        self.robot_id = robot_id
        problem = self._check_values(self.cfg.values)
        if problem:
            raise SystemExit(f"{robot_id}: bad parameters: {problem}")
        self.grid = self._load_grid(self.cfg.map_file)
        self._state_pub = self.create_publisher(RobotState, names.STATE, STATE_QOS)
        self._events_pub = self.create_publisher(String, names.EVENTS, EVENTS_QOS)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"{robot_id}-llm")
        self._results: queue.Queue = queue.Queue()
        self._wake = self.create_guard_condition(self._drain_results)
        self.reasoner = self._make_reasoner()
        self.helper = HelperState(robot_id)
        self.sessions: dict[str, RequesterSession] = {}
        self._request_msgs: dict[str, HelpRequest] = {}
        self._conflicts_seen: dict[str, str] = {}
        self._calls: dict[int, _PendingCall] = {}
        self._scheduled: list[tuple[float, int, Callable[[], None]]] = []
        self._held: list[_Held] = []
        self._inbox_pubs: dict[str, Any] = {}
        self._call_ids = itertools.count()
        self._request_counter = itertools.count()
        self._epoch = 0
        self._plan_token = 0
        self._nonce = f"{int(time.time() * 1000) % 100000000:08d}"
        self._live: set[str] = set()
        self._next_graph = 0.0
        self._drop_confirmations = int(self.cfg.test_drop_confirmations)
        self._world_robots: dict[str, RobotState] = {}
        self._pallets: list[Cell] = []
        self._help_done: tuple[str, int] | None = None      # (request id, plan index)
        self._crashing = False
        self._reset_state()

        self._request_pub = self.create_publisher(HelpRequest, names.HELP_REQUESTS, PROTOCOL_QOS)
        self.create_subscription(HelpRequest, names.HELP_REQUESTS, self._on_request, PROTOCOL_QOS)
        self.create_subscription(HelpOffer, names.OFFERS, self._on_offer, PROTOCOL_QOS)
        self.create_subscription(HelpAck, names.ACKS, self._on_ack, PROTOCOL_QOS)
        self.create_subscription(HelpConfirmation, names.CONFIRMATIONS, self._on_confirmation,
                                 PROTOCOL_QOS)
        self.create_subscription(Conflict, names.CONFLICTS, self._on_conflict, CONFLICT_QOS)
        self.create_subscription(WorldState, names.WORLD_STATE, self._on_world, WORLD_QOS)
        self._planner = self.create_client(PlanPath, self.cfg.planner_service)
        self.create_service(Trigger, names.RESET_SERVICE, self._on_reset_service)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._parameters_applied)
        self.create_timer(TICK_PERIOD, self._tick, clock=self._steady)
        self.create_timer(float(self.cfg.state_period), self._publish_state, clock=self._steady)
        self._event("started", robot_type=self.cfg.robot_type, cell=list(self.cell),
                    capabilities=self.cfg.capabilities, tasks=self.tasks,
                    backend=self.reasoner.backend, strategy=self.cfg.strategy)
        self._publish_state()
        self._plan_own("start")

    # ================================================================= configuration

    def _read_config(self) -> Config:
        values = {}
        for name in PARAMETERS:
            try:
                value = self.get_parameter(name).value
            except ParameterUninitializedException:   # a typed list never set ('tasks')
                value = None
            values[name] = [] if value is None and name == "tasks" else value
        values["tasks"] = [str(t) for t in values["tasks"]]
        values["start_cell"] = list(values["start_cell"])
        return Config(values)

    @staticmethod
    def _load_grid(map_file: str):
        from stl_planner.gridmap import GridMap, default_map_path

        return GridMap.load(map_file or default_map_path())

    def _check_values(self, values: dict[str, Any]) -> str:
        """'' when the parameter values are usable, else a readable reason."""
        from stl_planner.gridmap import MapError

        if values.get("strategy") not in STRATEGIES:
            return f"strategy {values.get('strategy')!r} is not one of {', '.join(STRATEGIES)}"
        if values.get("llm_backend") not in BACKENDS:
            return f"llm_backend {values.get('llm_backend')!r} is not one of {', '.join(BACKENDS)}"
        try:
            grid = self._load_grid(values.get("map_file", ""))
        except MapError as exc:
            return str(exc)
        cell = values.get("start_cell")
        if isinstance(cell, (list, tuple, array.array)):
            cell = list(cell)
        if not isinstance(cell, list) or len(cell) != 2 or not all(
                isinstance(v, int) for v in cell):
            return f"start_cell must be [x, y], got {cell!r}"
        if not grid.is_free((int(cell[0]), int(cell[1]))):
            return f"start_cell {list(cell)} is not a free cell of map {grid.name!r}"
        problem = planning.check_tasks(values.get("tasks") or [], grid.regions)
        if problem:
            return problem
        for name in ("bidding_window", "ack_timeout", "max_ack_wait", "retry_delay",
                     "planner_timeout", "state_period"):
            if not float(values.get(name, 1.0)) > 0:
                return f"{name} must be > 0"
        if float(values.get("ack_backoff", 1.0)) < 1.0:
            return "ack_backoff must be >= 1"
        if int(values.get("max_resends", 0)) < 0 or int(values.get("max_attempts", 1)) < 1:
            return "max_resends must be >= 0 and max_attempts >= 1"
        if int(values.get("horizon", 1)) < 1:
            return "horizon must be >= 1"
        return ""

    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = dict(self.cfg.values)
        for p in params:
            if p.name in READ_ONLY_PARAMS and p.value != self.cfg.values.get(p.name):
                return SetParametersResult(successful=False,
                                           reason=f"{p.name} is read-only after start")
            values[p.name] = p.value
        if values.get("tasks") is None:
            values["tasks"] = []
        problem = self._check_values(values)
        return SetParametersResult(successful=not problem, reason=problem)

    def _parameters_applied(self, params: list[Parameter]) -> None:
        changed = {p.name for p in params}
        self.cfg = self._read_config()
        self._drop_confirmations = int(self.cfg.test_drop_confirmations)
        self._event("parameters", changed=sorted(changed))
        if changed & REASONER_PARAMS:
            self.reasoner = self._make_reasoner()
        if "map_file" in changed:
            self.grid = self._load_grid(self.cfg.map_file)
        if changed & RESET_PARAMS:
            self.reset(f"parameters changed: {', '.join(sorted(changed & RESET_PARAMS))}")

    def _make_reasoner(self):
        backend = str(self.cfg.llm_backend)
        try:
            return make_reasoner(backend, model_path=str(self.cfg.model_path),
                                 log=self._llm_log, n_ctx=int(self.cfg.llm_n_ctx),
                                 n_threads=int(self.cfg.llm_threads) or None)
        except Exception as exc:  # noqa: BLE001 - a missing model must not kill the robot
            self.get_logger().error(
                f"llm backend unavailable ({exc}); falling back to the template backend")
            self._event("backend_fallback", requested=backend, error=str(exc))
            return make_reasoner("template")

    @property
    def tasks(self) -> list[str]:
        return list(self.cfg.tasks)

    def _session_config(self) -> SessionConfig:
        c = self.cfg
        return SessionConfig(strategy=c.strategy, bidding_window=float(c.bidding_window),
                             ack_timeout=float(c.ack_timeout), backoff=float(c.ack_backoff),
                             max_ack_wait=float(c.max_ack_wait), max_resends=int(c.max_resends),
                             max_attempts=int(c.max_attempts), retry_delay=float(c.retry_delay))

    # ================================================================= reset / state

    def _reset_state(self) -> None:
        self.cell: Cell = (int(self.cfg.start_cell[0]), int(self.cfg.start_cell[1]))
        self.plan: list[Cell] = [self.cell]
        self.plan_step = 0
        self.pick_steps: list[int] = []
        self.place_steps: list[int] = []
        self.plan_revision = getattr(self, "plan_revision", 0) + 1
        self.status = "idle"
        self.carrying = False
        self.current_request = ""
        self._help_done = None

    def reset(self, why: str) -> None:
        """Forget every exchange and start over from the start cell (trial runner hook)."""
        for session in list(self.sessions.values()):
            if session.active or session.phase is Phase.COMMITTED:
                self._apply(session, session.cancel(f"{self.robot_id} was reset"))
        self._epoch += 1
        for call in self._calls.values():
            self._planner.remove_pending_request(call.future)
        self._calls.clear()
        self._scheduled.clear()
        self.sessions.clear()
        self._request_msgs.clear()
        self._conflicts_seen.clear()
        self.helper.release_all()
        self._nonce = f"{int(time.time() * 1000) % 100000000:08d}"
        self._reset_state()
        self._event("reset", reason=why, cell=list(self.cell), tasks=self.tasks,
                    capabilities=self.cfg.capabilities)
        self._publish_state()
        self._plan_own("reset")

    def _on_reset_service(self, request: Trigger.Request, response: Trigger.Response):
        self.reset("~/reset called")
        response.success = True
        response.message = f"{self.robot_id} reset to {list(self.cell)}"
        return response

    def _profile(self) -> RobotProfile:
        return RobotProfile(self.robot_id, str(self.cfg.robot_type), str(self.cfg.capabilities),
                            self.cell)

    def _publish_state(self) -> None:
        msg = RobotState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.robot_id = self.robot_id
        msg.robot_type = str(self.cfg.robot_type)
        msg.capabilities = str(self.cfg.capabilities)
        msg.cell = cell_msg(self.cell)
        msg.busy = self.helper.committed is not None
        msg.carrying = bool(self.carrying)
        msg.status = self.status
        msg.current_request_id = self.current_request
        msg.task_specs = self.tasks
        msg.plan = [cell_msg(c) for c in self.plan]
        msg.plan_step = int(self.plan_step)
        msg.pick_steps = [int(s) for s in self.pick_steps]
        msg.place_steps = [int(s) for s in self.place_steps]
        msg.plan_revision = int(self.plan_revision)
        self._state_pub.publish(msg)

    def _adopt(self, path: Sequence[Cell], *, status: str, picks: Sequence[int] = (),
               places: Sequence[int] = (), why: str) -> None:
        """Make ``path`` the robot's plan (plan[0] is its current cell) and publish it."""
        self._plan_token += 1
        self.plan = [tuple(c) for c in path] or [self.cell]
        self.plan_step = 0
        self.pick_steps = list(picks)
        self.place_steps = list(places)
        self.plan_revision += 1
        self.status = status
        self._event("plan_adopted", why=why, revision=self.plan_revision, status=status,
                    length=len(self.plan), picks=self.pick_steps, places=self.place_steps)
        self._publish_state()

    def _halt(self, why: str) -> None:
        """Stop in the current cell (before re-planning from it)."""
        self._adopt([self.cell], status=self.status, why=f"halt: {why}")

    # ================================================================= events / logs

    def _event(self, kind: str, **data: Any) -> None:
        record = {"t": round(time.time(), 4), "robot": self.robot_id, "event": kind, **data}
        line = json.dumps(record, default=str, sort_keys=False)
        if kind in ("llm", "llm_overruled"):
            short = {k: v for k, v in record.items() if k not in ("prompt", "grammar")}
            self.get_logger().info(json.dumps(short, default=str))
        elif kind in ("no_feasible_offer", "backend_fallback", "planner_error"):
            self.get_logger().warning(line)
        else:
            self.get_logger().info(line)
        self._events_pub.publish(String(data=line))
        path = str(self.cfg.event_log)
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
        self._results.put((None, lambda _r: self._event(kind, **record), None))
        self._wake.trigger()

    # ================================================================= async helpers

    def _think(self, work: Callable[[], Any], then: Callable[[Any], None], what: str) -> None:
        """Run reasoning: inline for the template backend, in the worker thread for the LLM."""
        if self.reasoner.backend == "template":
            then(work())
            return
        epoch = self._epoch

        def done(fut: Future) -> None:
            self._results.put((epoch, then, fut))
            self._wake.trigger()

        self._pool.submit(work).add_done_callback(done)

    def _drain_results(self) -> None:
        while True:
            try:
                epoch, then, fut = self._results.get_nowait()
            except queue.Empty:
                return
            if fut is None:
                then(None)
                continue
            if epoch != self._epoch:
                continue
            exc = fut.exception()
            if exc is not None:
                self.get_logger().error(f"reasoning failed: {exc!r}")
                continue
            then(fut.result())

    def _plan(self, *, start: Cell, spec: str, help_spec: str, regions: dict[str, list[Cell]],
              then: Callable[[PlanOutcome | None, str], None], what: str,
              _waiting_since: float | None = None) -> None:
        """Call the planner service asynchronously; ``then(outcome, error)`` runs exactly once.

        A planner not (yet) discovered is waited for up to PLANNER_WAIT seconds, polled by the
        protocol tick, so a freshly started fleet does not decline for discovery lag.
        """
        if not self._planner.service_is_ready():
            waited = _mono() - (_waiting_since if _waiting_since is not None else _mono())
            if waited >= min(PLANNER_WAIT, float(self.cfg.planner_timeout)):
                then(None, f"planner service {self.cfg.planner_service} is not available")
                return
            since = _mono() if _waiting_since is None else _waiting_since
            self._after(0.2, lambda: self._plan(start=start, spec=spec, help_spec=help_spec,
                                                regions=regions, then=then, what=what,
                                                _waiting_since=since))
            return
        request = PlanPath.Request()
        request.map_yaml = self.grid.to_yaml_text()
        request.extra_regions = region_msgs(regions)
        request.start = cell_msg(start)
        request.spec = spec
        request.help_spec = help_spec
        request.horizon = int(self.cfg.horizon)
        request.encoding = str(self.cfg.encoding)
        request.time_limit = float(self.cfg.plan_time_limit)
        call_id = next(self._call_ids)
        epoch = self._epoch
        sent = _mono()

        def finish(outcome: PlanOutcome | None, error: str) -> None:
            if self._calls.pop(call_id, None) is None or epoch != self._epoch:
                return
            self._event("planned", what=what, status=outcome.status if outcome else "none",
                        error=error or (outcome.message if outcome else ""),
                        seconds=round(_mono() - sent, 3),
                        solve_seconds=outcome.solve_seconds if outcome else None)
            then(outcome, error)

        def on_response(fut: Future) -> None:
            if fut.cancelled():
                return
            exc = fut.exception()
            if exc is not None:
                finish(None, f"planner call failed: {exc}")
            else:
                finish(PlanOutcome.from_response(fut.result()), "")

        future = self._planner.call_async(request)
        self._calls[call_id] = _PendingCall(sent + float(self.cfg.planner_timeout), future, finish)
        future.add_done_callback(on_response)

    def _after(self, delay: float, action: Callable[[], None]) -> None:
        epoch = self._epoch

        def guarded() -> None:
            if epoch == self._epoch:
                action()

        self._scheduled.append((_mono() + delay, next(self._call_ids), guarded))

    def _send(self, topic: str, msg_type: type, msg: Any) -> None:
        """Publish to another robot's inbox; hold it until the topic has a reader."""
        pub = self._publisher(topic, msg_type)
        if pub.get_subscription_count() > 0:
            pub.publish(msg)
        else:
            self._held.append(_Held(_mono() + OUTBOX_HOLD, topic, msg))

    def _publisher(self, topic: str, msg_type: type):
        pub = self._inbox_pubs.get(topic)
        if pub is None:
            pub = self.create_publisher(msg_type, topic, PROTOCOL_QOS)
            self._inbox_pubs[topic] = pub
        return pub

    def _flush_held(self, now: float) -> None:
        keep = []
        for held in self._held:
            pub = self._inbox_pubs[held.topic]
            if pub.get_subscription_count() > 0:
                pub.publish(held.msg)
            elif now < held.deadline:
                keep.append(held)
            else:
                self._event("undeliverable", topic=held.topic,
                            type=type(held.msg).__name__,
                            request_id=getattr(held.msg, "request_id", ""))
        self._held = keep

    def _live_robots(self) -> set[str]:
        """Robot ids of the help agents that currently listen to /help/requests."""
        try:
            infos = self.get_subscriptions_info_by_topic(names.HELP_REQUESTS)
        except Exception:  # noqa: BLE001 - graph queries fail during shutdown
            return set(self._live)
        ids = {i.node_namespace.strip("/") for i in infos if i.node_name == names.ROBOT_NODE_NAME}
        return {r for r in ids if r and "/" not in r and r != self.robot_id}

    def _refresh_graph(self, now: float) -> None:
        live = self._live_robots()
        gone = self._live - live
        self._live = live
        for robot in sorted(live):
            self._publisher(names.robot_topic(robot, names.OFFERS), HelpOffer)
            self._publisher(names.robot_topic(robot, names.ACKS), HelpAck)
            self._publisher(names.robot_topic(robot, names.CONFIRMATIONS), HelpConfirmation)
        for robot in sorted(gone):
            self._event("robot_lost", robot_id=robot)
            for session in list(self.sessions.values()):
                self._apply(session, session.helper_lost(robot, now))

    def _tick(self) -> None:
        now = _mono()
        if now >= self._next_graph:
            self._next_graph = now + GRAPH_PERIOD
            self._refresh_graph(now)
        for call in list(self._calls.values()):
            if now >= call.deadline:
                self._planner.remove_pending_request(call.future)
                call.finish(None, f"planner did not answer within {self.cfg.planner_timeout} s")
        if self._scheduled:
            due = sorted(s for s in self._scheduled if s[0] <= now)
            self._scheduled = [s for s in self._scheduled if s[0] > now]
            for _, _, action in due:
                action()
        for session in list(self.sessions.values()):
            if session.active:
                self._apply(session, session.tick(now))
        if self._held:
            self._flush_held(now)
        self._drain_results()

    # ================================================================= world

    def _on_world(self, msg: WorldState) -> None:
        self._pallets = [msg_cell(c) for c in msg.pallets]
        robots = {}
        for r in msg.robots:
            robots[r.robot_id] = r
            if r.robot_id != self.robot_id:
                continue
            self.cell = msg_cell(r.cell)
            self.carrying = bool(r.carrying)
            if int(r.plan_revision) == self.plan_revision:
                self.plan_step = int(r.plan_step)
        self._world_robots = robots
        self._check_help_done()

    def _known_paths(self) -> list[list[Cell]]:
        """Remaining paths of the other robots (from /world/state).

        The helper's own plan is left out on purpose: the help plan replaces it.
        """
        paths = []
        for rid, r in self._world_robots.items():
            if rid != self.robot_id:
                plan = [msg_cell(c) for c in r.plan]
                paths.append(plan[int(r.plan_step):] or [msg_cell(r.cell)])
        return paths

    def _occupied(self) -> list[Cell]:
        cells = list(self._pallets)
        cells += [msg_cell(r.cell) for rid, r in self._world_robots.items()
                  if rid != self.robot_id]
        return cells

    def _check_help_done(self) -> None:
        if self._help_done is None or self.helper.committed is None:
            return
        request_id, step = self._help_done
        if request_id != self.helper.committed or self.plan_step < step:
            return
        self._help_done = None
        reply = self.helper.complete()
        self._send_ack(reply)
        self.status = "executing"
        self.current_request = ""
        self._event("help_completed", request_id=request_id)
        self._publish_state()

    # ================================================================= own tasks

    def _plan_own(self, why: str, _waiting: bool = False) -> None:
        """(Re-)plan the robot's own tasks from its current cell and adopt the plan.

        Skipped while the robot holds a help commitment: the help plan already contains its
        own tasks, and a late own plan must never replace it.
        """
        if self.helper.busy:
            self._event("own_plan_skipped", why=why, request_id=self.helper.holder())
            return
        spec = planning.task_spec(self.tasks)
        if not spec:
            if len(self.plan) > 1 or self.status not in ("idle", "blocked"):
                self._adopt([self.cell], status=self._rest_status("idle"), why=f"{why}: no tasks")
            self._event("ready", why=why, revision=self.plan_revision, planned=False)
            return
        if not self._planner.service_is_ready():
            if not _waiting:
                self._event("waiting_for_planner", why=why,
                            service=str(self.cfg.planner_service))
            self._after(1.0, lambda: self._plan_own(why, _waiting=True))
            return
        token = self._plan_token
        start = self.cell

        def then(outcome: PlanOutcome | None, error: str) -> None:
            if token != self._plan_token or self.helper.busy:
                return                        # a help plan (or a halt) came first
            if outcome is None or outcome.status != "optimal":
                self._event("planner_error", what="own tasks", error=error or outcome.message,
                            status=outcome.status if outcome else "none")
                self._event("ready", why=why, revision=self.plan_revision, planned=False)
                return
            picks, places = planning.carry_steps(outcome.path, spec, self.grid.regions)
            status = self._rest_status("executing" if len(outcome.path) > 1 else "idle")
            self._adopt(outcome.path, status=status, picks=picks, places=places,
                        why=f"{why}: own tasks")
            self._event("ready", why=why, revision=self.plan_revision, planned=True)

        self._plan(start=start, spec=spec, help_spec="", regions={}, then=then,
                   what="own tasks")

    # ================================================================= requester side

    def _rest_status(self, status: str) -> str:
        """``status``, unless the robot is blocked waiting for help or executing a help."""
        if self._blocking_session() is not None:
            return "blocked"
        if self.helper.committed is not None:
            return "helping"
        return status

    def _blocking_session(self) -> RequesterSession | None:
        for session in self.sessions.values():
            if session.phase not in (Phase.COMPLETED, Phase.CANCELLED):
                return session
        return None

    def _on_conflict(self, msg: Conflict) -> None:
        if msg.robot_id and msg.robot_id != self.robot_id:
            self._event("ignored", what="conflict of another robot", robot_id=msg.robot_id)
            return
        key = msg.conflict_id or f"cell-{msg.cell.x}-{msg.cell.y}"
        if key in self._conflicts_seen:
            return                                  # the detector re-reports while it persists
        self._conflicts_seen[key] = ""
        conflict = ConflictInfo(key, msg.description, msg.object_type, msg_cell(msg.cell),
                                int(msg.duration))
        if not self.grid.is_free(conflict.cell):
            self._event("ignored", what="conflict outside the free map", conflict_id=key,
                        cell=list(conflict.cell))
            return
        self._event("conflict", conflict_id=key, cell=list(conflict.cell),
                    description=msg.description, object_type=msg.object_type)
        profile = self._profile()
        self._think(lambda: self.reasoner.need_help(conflict, profile),
                    lambda need: self._after_need(conflict, need), "need_help")

    def _after_need(self, conflict: ConflictInfo, need) -> None:
        self._event("need_help", conflict_id=conflict.conflict_id, needed=need.needed,
                    required=list(need.required), reason=need.reason, source=need.source)
        if not need.needed:
            return
        request_id = f"{self.robot_id}-{self._nonce}-{next(self._request_counter)}"
        self._conflicts_seen[conflict.conflict_id] = request_id
        now = _mono()
        self._live = self._live_robots()
        session = RequesterSession(request_id, self.robot_id, conflict.cell, now=now,
                                   config=self._session_config(), expected_helpers=self._live,
                                   distance=self.grid.distance)
        msg = HelpRequest()
        msg.request_id = request_id
        msg.requester_id = self.robot_id
        msg.attempt = 0
        msg.description = need.description
        msg.conflict_id = conflict.conflict_id
        msg.conflict_description = conflict.description
        msg.conflict_cell = cell_msg(conflict.cell)
        msg.conflict_duration = int(conflict.duration)
        msg.required_capabilities = list(need.required)
        msg.requester_capabilities = str(self.cfg.capabilities)
        msg.bidding_window = float(self.cfg.bidding_window)
        self.sessions[request_id] = session
        self._request_msgs[request_id] = msg
        self.status = "blocked"
        self.current_request = request_id
        self._publish_state()
        self._broadcast(msg, 0)
        self._event("request", request_id=request_id, conflict_id=conflict.conflict_id,
                    cell=list(conflict.cell), expected=sorted(session.expected),
                    strategy=session.config.strategy.value, description=need.description)

    def _broadcast(self, msg: HelpRequest, attempt: int) -> None:
        msg.attempt = attempt
        msg.header.stamp = self.get_clock().now().to_msg()
        self._request_pub.publish(msg)

    def _on_offer(self, msg: HelpOffer) -> None:
        session = self.sessions.get(msg.request_id)
        if session is None:
            self._event("ignored", what="offer for an unknown request",
                        request_id=msg.request_id, helper_id=msg.helper_id)
            return
        offer = Offer(helper_id=msg.helper_id, can_help=bool(msg.can_help),
                      tau_help=int(msg.tau_help), tau_new=int(msg.tau_new),
                      helper_cell=msg_cell(msg.helper_cell),
                      distance_to_conflict=int(msg.distance_to_conflict),
                      request_id=msg.request_id, decline_reason=msg.decline_reason, payload=msg)
        self._apply(session, session.on_offer(offer, _mono()))

    def _on_ack(self, msg: HelpAck) -> None:
        session = self.sessions.get(msg.request_id)
        if session is None:
            self._event("ignored", what="ack for an unknown request", request_id=msg.request_id,
                        helper_id=msg.helper_id)
            return
        self._apply(session, session.on_ack(msg.helper_id, msg.result, int(msg.sequence),
                                            msg.reason, _mono(), request_id=msg.request_id))

    def _apply(self, session: RequesterSession, actions: list) -> None:
        """Carry out what the requester session decided."""
        for action in actions:
            if isinstance(action, SendConfirmation):
                conf = HelpConfirmation()
                conf.header.stamp = self.get_clock().now().to_msg()
                conf.request_id = session.request_id
                conf.requester_id = self.robot_id
                conf.helper_id = action.helper_id
                conf.decision = int(action.decision)
                conf.strategy = action.strategy
                conf.sequence = int(action.sequence)
                conf.reason = action.reason
                self._send(names.robot_topic(action.helper_id, names.CONFIRMATIONS),
                           HelpConfirmation, conf)
                self._event("confirmation", request_id=session.request_id,
                            helper_id=action.helper_id, decision=action.decision.name,
                            sequence=action.sequence, reason=action.reason)
            elif isinstance(action, Rebroadcast):
                msg = self._request_msgs.get(session.request_id)
                if msg is not None:
                    session.expected = self._live_robots()
                    self._broadcast(msg, action.attempt)
            elif isinstance(action, SessionEvent):
                self._event(action.kind, request_id=session.request_id, text=action.text,
                            **action.data)
                if action.kind == "completed" and self.current_request == session.request_id:
                    self.current_request = ""
                    self.status = "executing" if len(self.plan) > 1 else "idle"
                    self._publish_state()

    # ================================================================= helper side

    def _unavailable(self) -> str:
        """Why this robot cannot take any help task now ('' when it can)."""
        blocking = self._blocking_session()
        if blocking is not None:
            return f"blocked myself, waiting for help ({blocking.request_id})"
        holder = self.helper.holder()
        if holder is not None:
            return f"busy: committed to {holder}"
        if self.carrying:
            return "carrying a load"
        return ""

    def _on_request(self, msg: HelpRequest) -> None:
        if msg.requester_id == self.robot_id:
            return
        if not self.helper.is_new_request(msg.request_id, int(msg.attempt), msg.requester_id):
            self._event("ignored", what="duplicate request", request_id=msg.request_id,
                        attempt=int(msg.attempt), requester_id=msg.requester_id)
            return
        self.helper.reserve(msg.request_id, msg.requester_id, int(msg.attempt))
        self._event("request_received", request_id=msg.request_id, attempt=int(msg.attempt),
                    requester_id=msg.requester_id, cell=[msg.conflict_cell.x,
                                                         msg.conflict_cell.y])
        unavailable = self._unavailable()
        if unavailable:
            self._decline(msg, unavailable)
            return
        conflict_cell = msg_cell(msg.conflict_cell)
        requester = self._world_robots.get(msg.requester_id)
        try:
            site = planning.help_site(
                self.grid, conflict_cell, known_paths=self._known_paths(),
                occupied=self._occupied(),
                requester_cell=msg_cell(requester.cell) if requester is not None else None,
                helper_cell=self.cell)
        except ValueError as exc:
            self._decline(msg, str(exc))
            return
        info = RequestInfo(msg.request_id, msg.requester_id, msg.description,
                           msg.conflict_description, conflict_cell,
                           tuple(msg.required_capabilities), msg.requester_capabilities)
        distance = self.grid.distance(self.cell, conflict_cell)
        profile = self._profile()
        regions = sorted(self.grid.regions)

        def work() -> tuple[HelpAnswer, HelpStl | None]:
            answer = self.reasoner.can_help(info, profile, distance=distance, site=site)
            if not answer.can_help:
                return answer, None
            return answer, self.reasoner.help_stl(info, answer, profile, site=site,
                                                  regions=regions)

        self._think(work, lambda result: self._after_can_help(msg, site, distance, *result),
                    "can_help")

    def _after_can_help(self, msg: HelpRequest, site: HelpSite, distance: int | None,
                        answer: HelpAnswer, stl: HelpStl | None) -> None:
        self._event("can_help", request_id=msg.request_id, can_help=answer.can_help,
                    uses=list(answer.uses), reason=answer.reason, source=answer.source,
                    help_stl=stl.text if stl else "", stl_source=stl.source if stl else "",
                    stl_error=stl.error if stl else "")
        if not answer.can_help or stl is None:
            self._decline(msg, answer.reason or "cannot help", distance=distance)
            return
        if distance is None:
            self._decline(msg, f"cannot reach the conflict cell {list(site.help_cell)}")
            return
        start = self.cell
        spec = planning.planner_spec(self.tasks)
        regions = planning.site_regions(site)

        def planned(outcome: PlanOutcome | None, error: str, help_stl: str, source: str) -> None:
            if outcome is None or outcome.status != "optimal":
                status = outcome.status if outcome else "timeout"
                why = error or f"plan {status}: {outcome.message}"
                self._decline(msg, why, distance=distance,
                              plan_status=PLAN_STATUS.get(status, HelpOffer.PLAN_ERROR),
                              help_stl=help_stl, stl_source=source)
                return
            if source == "llm":
                problem = planning.validate_help_path(outcome.path, site, self.grid)
                if problem:
                    self._event("stl_fallback", request_id=msg.request_id, llm_stl=help_stl,
                                reason=problem, canonical=site.canonical_stl)
                    self._plan(start=start, spec=spec, help_spec=site.canonical_stl,
                               regions=regions, what="offer (canonical fallback)",
                               then=lambda o, e: planned(o, e, site.canonical_stl,
                                                         "template-fallback"))
                    return
            self._make_offer(msg, site, distance, answer, help_stl, source, start, outcome)

        self._plan(start=start, spec=spec, help_spec=stl.text, regions=regions,
                   what="offer", then=lambda o, e: planned(o, e, stl.text, stl.source))

    def _make_offer(self, msg: HelpRequest, site: HelpSite, distance: int, answer: HelpAnswer,
                    help_stl: str, source: str, start: Cell, outcome: PlanOutcome) -> None:
        offer = HelpOffer()
        offer.request_id = msg.request_id
        offer.helper_id = self.robot_id
        offer.can_help = True
        offer.offer_text = answer.offer_text
        offer.capabilities_used = list(answer.uses)
        offer.helper_cell = cell_msg(start)
        offer.distance_to_conflict = int(distance)
        offer.help_stl = help_stl
        offer.stl_source = source
        offer.tau_help = int(outcome.tau_help)
        offer.tau_new = int(outcome.tau_new)
        offer.orig_makespan = int(outcome.orig_makespan)
        offer.new_makespan = int(outcome.makespan)
        offer.solve_seconds = float(outcome.solve_seconds)
        offer.plan_status = HelpOffer.PLAN_OPTIMAL
        offer.plan = [cell_msg(c) for c in outcome.path]
        offer.help_regions = region_msgs(planning.site_regions(site))
        payload = OfferedHelp(msg.request_id, msg.requester_id, start, site, help_stl, source,
                              list(outcome.path), offer)
        self.helper.record_answer(msg.request_id, msg.requester_id, int(msg.attempt), True,
                                  payload)
        delay = float(self.cfg.test_offer_delay)
        if delay > 0:
            self._after(delay, lambda: self._publish_offer(offer))
        else:
            self._publish_offer(offer)

    def _publish_offer(self, offer: HelpOffer) -> None:
        offer.header.stamp = self.get_clock().now().to_msg()
        requester = self.helper.requester_of(offer.request_id) or offer.request_id
        self._send(names.robot_topic(requester, names.OFFERS), HelpOffer, offer)
        self._event("offer", request_id=offer.request_id, can_help=offer.can_help,
                    tau_help=offer.tau_help, tau_new=offer.tau_new,
                    distance=offer.distance_to_conflict, help_stl=offer.help_stl,
                    stl_source=offer.stl_source, decline_reason=offer.decline_reason)
        if offer.can_help and bool(self.cfg.test_crash_after_offer):
            # dead from now on: nothing more is processed, the process is killed once the
            # offer (and this event) had time to leave
            self._crashing = True
            self._event("test_crash", request_id=offer.request_id)
            self._after(0.3, lambda: os.kill(os.getpid(), signal.SIGKILL))

    def _decline(self, msg: HelpRequest, reason: str, *, distance: int | None = None,
                 plan_status: int = HelpOffer.PLAN_NONE, help_stl: str = "",
                 stl_source: str = "") -> None:
        offer = HelpOffer()
        offer.request_id = msg.request_id
        offer.helper_id = self.robot_id
        offer.can_help = False
        offer.helper_cell = cell_msg(self.cell)
        offer.distance_to_conflict = int(distance) if distance is not None else 0
        offer.plan_status = plan_status
        offer.help_stl = help_stl
        offer.stl_source = stl_source
        offer.decline_reason = reason
        self.helper.record_answer(msg.request_id, msg.requester_id, int(msg.attempt), False)
        self._publish_offer(offer)

    def _on_confirmation(self, msg: HelpConfirmation) -> None:
        if self._crashing:
            return
        if self._drop_confirmations > 0:
            self._drop_confirmations -= 1
            self._event("test_dropped_confirmation", request_id=msg.request_id,
                        sequence=int(msg.sequence), decision=int(msg.decision))
            return
        reply = self.helper.on_confirmation(msg.request_id, msg.requester_id, msg.helper_id,
                                            int(msg.decision), int(msg.sequence))
        self._event("confirmation_received", request_id=msg.request_id,
                    decision=Decision(int(msg.decision)).name if msg.decision in (1, 2, 3)
                    else int(msg.decision), sequence=int(msg.sequence), reply=reply.kind.value,
                    reason=reply.reason)
        if reply.kind is Reply.IGNORE:
            return
        if reply.kind is Reply.ACK:
            self._send_ack(reply)
            if reply.released_commitment:
                self._help_done = None
                self.current_request = ""
                self.status = "idle"
                self._halt("help cancelled")
                self._plan_own("help cancelled")
            return
        self._adopt_help(msg.request_id)

    def _adopt_help(self, request_id: str) -> None:
        payload: OfferedHelp | None = self.helper.payload(request_id)
        if payload is None:
            self._send_ack(self.helper.refuse(request_id, "the offer was forgotten"))
            return
        if payload.cell == self.cell:
            self._commit_help(payload, payload.path)
            return
        # moved since the offer: stop here and re-plan the same help task from this cell
        self._halt(f"re-plan for {request_id}")
        start = self.cell

        def then(outcome: PlanOutcome | None, error: str) -> None:
            if self.helper.pending != request_id:
                return                                # cancelled meanwhile
            if outcome is None or outcome.status != "optimal":
                why = error or f"re-plan {outcome.status}: {outcome.message}"
                self._send_ack(self.helper.refuse(request_id, why))
                self._plan_own("re-plan for help failed")
                return
            self._commit_help(payload, outcome.path)

        self._plan(start=start, spec=planning.planner_spec(self.tasks),
                   help_spec=payload.help_stl, regions=planning.site_regions(payload.site),
                   then=then, what=f"re-plan for {request_id}")

    def _commit_help(self, payload: OfferedHelp, path: list[Cell]) -> None:
        own = planning.task_spec(self.tasks)
        joint = f"({payload.help_stl}) & ({own})" if own else payload.help_stl
        regions = dict(self.grid.regions)
        regions.update(planning.site_regions(payload.site))
        picks, places = planning.carry_steps(path, joint, regions)
        done = planning.help_done_step(path, payload.site)
        self.current_request = payload.request_id
        reply = self.helper.commit(payload.request_id)
        self._help_done = (payload.request_id, done) if done is not None else None
        self._adopt(path, status="helping", picks=picks, places=places,
                    why=f"help {payload.request_id}")
        self._send_ack(reply)

    def _send_ack(self, reply) -> None:
        if reply.kind is not Reply.ACK or reply.result is None:
            return
        ack = HelpAck()
        ack.header.stamp = self.get_clock().now().to_msg()
        ack.request_id = reply.request_id
        ack.helper_id = self.robot_id
        ack.requester_id = reply.requester_id
        ack.result = int(reply.result)
        ack.sequence = int(reply.sequence)
        ack.reason = reply.reason
        if not reply.requester_id:
            return
        self._send(names.robot_topic(reply.requester_id, names.ACKS), HelpAck, ack)
        self._event("ack", request_id=reply.request_id, result=reply.result.name,
                    sequence=reply.sequence, reason=reply.reason)

    # ================================================================= shutdown

    def shutdown(self) -> None:
        """Withdraw awards, tell the fleet this robot is offline, stop the worker thread."""
        for session in list(self.sessions.values()):
            if session.active or session.phase is Phase.COMMITTED:
                self._apply(session, session.cancel(f"{self.robot_id} shut down"))
        self.status = "offline"
        self._publish_state()
        self._pool.shutdown(wait=False, cancel_futures=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: spin one robot until SIGINT/SIGTERM, then shut down cleanly."""
    args = list(sys.argv if argv is None else argv)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = {"flag": False}

    def on_signal(signum, frame) -> None:  # noqa: ARG001
        stop["flag"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = None
    try:
        try:
            node = RobotNode()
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
