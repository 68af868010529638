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

Services: ``~/reset`` (std_srvs/Trigger; off in auth mode enforce) and ``~/control``
(help_msgs/srv/Control: RESET, and CONFIGURE with a JSON object of parameters), which must be
signed by one of ``control_signers`` (default the fleet's ``operator`` key) in auth warn or
enforce. Parameters (``parameters.PARAMETERS`` and its ``BOUNDS``) are checked by
``robot_config`` at start (exit 2 with the reason), on set_parameters and on CONFIGURE alike;
in auth mode enforce set_parameters changes nothing, a signed CONFIGURE is the one way.

Nothing blocks the executor: planner calls are asynchronous with a deadline checked by the
20 Hz tick (``planner_calls``), LLM calls run in a worker thread whose results come back
through a guard condition (``thinker``), messages to an inbox without a reader yet are held
(``outbox``); message conversions are in ``robot_messages``, parameter rules in
``robot_config``. Protocol time is a steady clock, so simulated time never stalls the protocol.
All publishers and subscriptions are made by ``_make_publisher`` / ``_make_subscription``
(the one place where message signing and verification will hook in), and every callback runs
under a last-resort guard that logs a ``callback_error`` event and keeps the node alive (tests
treat that event as a bug).
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import Future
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

from help_agent import events, robot_config
from help_agent import robot_messages as convert
from help_agent.outbox import Deliver, Outbox
from help_agent.parameters import (
    PARAMETERS,
    READ_ONLY_PARAMS,
    REASONER_PARAMS,
    RESET_PARAMS,
    TEST_FAULTS_ARG,
)
from help_agent.planner_calls import (
    Finished,
    PendingCall,
    PlannerCalls,
    answer_problem,
    check_answer,
)
from help_agent.robot_agent import (
    CallPlanner,
    Crash,
    ForgetCalls,
    Log,
    Publish,
    PublishState,
    RobotAgent,
    Think,
    Watch,
)
from help_agent.thinker import LogLine, Thinker
from help_common import names, validation
from help_common.convert import offer_from_msg
from help_common.qos import CONFLICT_QOS, EVENTS_QOS, PROTOCOL_QOS, STATE_QOS, WORLD_QOS
from help_common.secure_io import (
    AuthContext,
    auth_from_node,
    authorize_request,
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
from help_msgs.srv import Control, PlanPath

TICK_PERIOD = 0.05          # protocol timer (s): window deadlines, re-sends, planner timeouts
GRAPH_PERIOD = 1.0          # how often the live-robot set is refreshed (s)
PLANNER_WAIT = 5.0          # how long an offer waits for an undiscovered planner service (s)
TEST_FAULTS_TOPIC = "~/test_faults"
CONTROL_SERVICE = "~/control"   # help_msgs/srv/Control: signed RESET and CONFIGURE


def _mono() -> float:
    return time.monotonic()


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
        self.robot_id, faults = robot_config.startup(self.values, self.get_namespace(),
                                                     test_faults=test_faults)
        self.test_faults = test_faults
        self.grid = robot_config.load_grid(self.values["map_file"], self.values["map_dir"])
        self.bounds = robot_config.message_bounds(self.grid, self.values)
        self.drops = validation.DropLog()
        self._refusals = validation.DropLog()  # refused parameter changes, for the log
        self._signed_change = False        # True while a signed ~/control CONFIGURE applies
        self._next_grid: Any = None        # the map the last accepted change was checked with
        self.guard_failures = 0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._calls = PlannerCalls(str(self.values["planner_service"]),
                                   float(self.values["planner_timeout"]))
        self._outbox = Outbox(lambda topic, msg_type: self._make_publisher(
            msg_type, topic, PROTOCOL_QOS), self.destroy_publisher)
        self._watches: dict[str, Any] = {}        # committed helper -> its state subscription
        self._next_graph = 0.0
        self._events_pub = self._make_publisher(String, names.EVENTS, EVENTS_QOS)
        self._state_pub = self._make_publisher(RobotState, names.STATE, STATE_QOS)
        self._request_pub = self._make_publisher(HelpRequest, names.HELP_REQUESTS, PROTOCOL_QOS)
        self._wake = self.create_guard_condition(self._guarded("results", self._drain_results))
        self._thinker = Thinker(self._wake.trigger, name=f"{self.robot_id}-llm")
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
        self.create_service(Control, CONTROL_SERVICE, self._guarded("control", self._on_control))
        self._control_name = self.resolve_service_name(CONTROL_SERVICE)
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
        return make_verified_subscription(self, msg_type, topic, self._guarded(topic, callback),
                                          qos, ctx.verifier, mode=ctx.mode, stats=ctx.stats,
                                          claimed_id=convert.claim(msg_type, topic,
                                                                   self.robot_id))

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
                if args and isinstance(args[-1], (SetParametersResult, Trigger.Response,
                                                      Control.Response)):
                    return args[-1]
                return None
        return run

    # ================================================================= configuration

    def _read_values(self) -> dict[str, Any]:
        values = {}
        for name in PARAMETERS:
            try:
                values[name] = self.get_parameter(name).value
            except ParameterUninitializedException:   # a typed list never set ('tasks')
                values[name] = None
        return robot_config.normalized(values)

    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Every change, from set_parameters or a signed CONFIGURE: the bounds table, the map
        and files, read-only rules (all parameters in auth mode enforce, unless signed)."""
        problem, grid = robot_config.evaluate_change(
            self.values, [(p.name, p.value) for p in params],
            enforcing=self._auth_context().enforcing, signed=self._signed_change)
        self._next_grid = grid
        if problem and not self._signed_change:     # a refused CONFIGURE logs in _on_control
            self._refused("set_parameters", problem)
        return SetParametersResult(successful=not problem, reason=problem)

    def _refused(self, what: str, problem: str) -> None:
        """A refused change is logged once a minute per kind at most (anyone may try many)."""
        report = self._refusals.drop(what, what, _mono(), kind=problem.split(" ", 1)[0])
        if report is not None:
            self.get_logger().warning(f"refused {report} {what} request(s): {problem[:300]}")

    def _parameters_applied(self, params: list[Parameter]) -> None:
        changed = {p.name for p in params}
        self.values = self._read_values()
        self._calls.timeout = float(self.values["planner_timeout"])
        self._event("parameters", changed=sorted(changed))
        if changed & REASONER_PARAMS:
            self.agent.reasoner = self._make_reasoner()
        if "map_file" in changed:     # the map the change was checked with (read once)
            self.grid = self._next_grid or robot_config.load_grid(self.values["map_file"],
                                                                  self.values["map_dir"])
        self._next_grid = None
        self.bounds = robot_config.message_bounds(self.grid, self.values)
        reset = bool(changed & RESET_PARAMS)
        why = f"parameters changed: {', '.join(sorted(changed & RESET_PARAMS))}"
        self._run(self.agent.reconfigure(self._agent_config(), self.grid, reset=reset, why=why,
                                         now=_mono(), nonce=self._nonce()))

    def _agent_config(self):
        return robot_config.agent_config(self.robot_id, self.values,
                                         planner_wait=min(PLANNER_WAIT,
                                                          float(self.values["planner_timeout"])))

    def _make_reasoner(self):
        reasoner, error = robot_config.reasoner(self.values, self.robot_id, self._thinker.log)
        if error:     # a missing model must not kill the robot
            self.get_logger().error(
                f"llm backend unavailable ({error}); falling back to the template backend")
            self._event("backend_fallback", requested=str(self.values["llm_backend"]),
                        error=error)
        return reasoner

    @staticmethod
    def _nonce() -> str:
        return f"{int(time.time() * 1000) % 100000000:08d}"

    def _on_reset_service(self, request: Trigger.Request, response: Trigger.Response):
        if self._auth_context().enforcing:
            response.success = False
            response.message = ("~/reset is disabled in auth mode enforce (use the signed "
                                "~/control RESET, or restart the robot)")
            return response
        self._run(self.agent.reset("~/reset called", _mono(), self._nonce()))
        response.success = True
        response.message = f"{self.robot_id} reset to {list(self.agent.cell)}"
        return response

    def _on_control(self, request: Control.Request, response: Control.Response
                    ) -> Control.Response:
        """The signed way to reset or reconfigure the robot (the only one in auth mode
        enforce): signed by one of ``control_signers``, as the simulator's ~/control."""
        refusal = authorize_request(
            self._auth_context(), request, self._control_name, self.values["control_signers"],
            self.get_logger().warning)
        if refusal:
            response.success = False
            response.message = refusal
            return response
        command = int(request.command)
        if command == Control.Request.RESET:
            self._run(self.agent.reset("~/control RESET", _mono(), self._nonce()))
            response.success = True
            response.message = f"{self.robot_id} reset to {list(self.agent.cell)}"
        elif command == Control.Request.CONFIGURE:
            response.message = self._configure(str(request.argument))
            response.success = not response.message
            response.message = response.message or f"{self.robot_id} configured"
        else:
            response.success = False
            response.message = f"unknown command {command} (RESET or CONFIGURE)"
        if not response.success:
            self._refused("control", response.message)
        return response

    def _configure(self, argument: str) -> str:
        """Apply a CONFIGURE's JSON object exactly as set_parameters would (same checks, same
        post-set handling: a reset when needed); '' or the reason it was refused."""
        problem, changes = robot_config.configure_changes(argument)
        if problem:
            return problem
        params = []
        for name, value in changes:
            default = PARAMETERS[name][0]
            if default is None or (isinstance(default, list) and default
                                   and isinstance(default[0], str)):
                params.append(Parameter(name, Parameter.Type.STRING_ARRAY, list(value)))
            elif isinstance(default, list):
                params.append(Parameter(name, Parameter.Type.INTEGER_ARRAY, list(value)))
            else:
                params.append(Parameter(name, value=value))
        self._signed_change = True
        try:
            result = self.set_parameters_atomically(params)
        finally:
            self._signed_change = False
        return "" if result.successful else (result.reason or "refused")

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
        if self._accept(names.HELP_REQUESTS, msg, validation.check_request(msg, self.bounds)):
            self._run(self.agent.on_request(convert.request_in(msg), _mono()))

    def _on_offer(self, msg: HelpOffer) -> None:
        if self._accept(names.OFFERS, msg, validation.check_offer(msg, self.bounds)):
            self._run(self.agent.on_offer(offer_from_msg(msg, keep_payload=False), _mono()))

    def _on_ack(self, msg: HelpAck) -> None:
        if self._accept(names.ACKS, msg, validation.check_ack(msg)):
            self._run(self.agent.on_ack(convert.ack_in(msg), _mono()))

    def _on_confirmation(self, msg: HelpConfirmation) -> None:
        if self._accept(names.CONFIRMATIONS, msg, validation.check_confirmation(msg)):
            self._run(self.agent.on_confirmation(convert.confirmation_in(msg), _mono()))

    def _on_conflict(self, msg: Conflict) -> None:
        if self._accept(names.CONFLICTS, msg, validation.check_conflict(msg, self.bounds)):
            self._run(self.agent.on_conflict(convert.conflict_in(msg), _mono()))

    def _on_world(self, msg: WorldState) -> None:
        if self._accept(names.WORLD_STATE, msg, validation.check_world_state(msg, self.bounds)):
            self._run(self.agent.on_world(*convert.world_in(msg), _mono()))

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
        if self._accept(topic, msg, problem):
            self._run(self.agent.on_peer_state(robot, int(msg.plan_revision),
                                               int(msg.plan_step), _mono()))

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
                self._thinker.forget()
                for future in self._calls.forget():
                    self._planner.remove_pending_request(future)
            elif isinstance(effect, Crash):
                self._crash(effect.delay)
            elif isinstance(effect, Watch):
                self._watch(effect.robots)

    def _publish(self, effect: Publish) -> None:
        stamp = self.get_clock().now().to_msg()
        if effect.kind == "request":
            msg = convert.fill(HelpRequest(), effect.fields)
            msg.header.stamp = stamp
            self._request_pub.publish(msg)
            return
        msg_type, inbox = convert.INBOX[effect.kind]
        msg = convert.fill(msg_type(), effect.fields)
        msg.header.stamp = stamp
        self._deliver(self._outbox.send(names.robot_topic(effect.target, inbox), msg_type, msg,
                                        _mono()))

    def _deliver(self, outs: list) -> None:
        """Publish what the outbox lets go; report what it gave up."""
        for out in outs:
            if isinstance(out, Deliver):
                out.publisher.publish(out.msg)
            else:
                self._event("undeliverable", **out.event())

    def _publish_state(self, fields: dict | None = None) -> None:
        msg = convert.fill(RobotState(), fields or self.agent.snapshot())
        msg.header.stamp = self.get_clock().now().to_msg()
        self._state_pub.publish(msg)

    def _event(self, kind: str, **data: Any) -> None:
        line, warning, text = events.event_line(self.robot_id, kind, data, time.time())
        if warning:     # one call site per severity: rclpy refuses to mix them at one
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)
        self._events_pub.publish(String(data=line))
        error = events.append(str(self.values["event_log"]), line)
        if error:
            self.get_logger().error(error)

    def _think(self, effect: Think) -> None:
        """Reasoning: inline for the template backend, in the worker thread for the LLM."""
        inline = getattr(self.agent.reasoner, "backend", "template") == "template"
        thought = self._thinker.think(effect.token, effect.work, inline=inline)
        if thought is not None:
            self._run(self.agent.on_thought(thought.token, thought.result, thought.error,
                                            _mono()))

    def _drain_results(self) -> None:
        for item in self._thinker.drain():
            if isinstance(item, LogLine):
                self._event(item.kind, **item.data)
            else:
                self._run(self.agent.on_thought(item.token, item.result, item.error, _mono()))

    def _call_planner(self, effect: CallPlanner) -> None:
        request = convert.plan_request(effect, self.grid.to_yaml_text(), self.values,
                                       client_id=self.robot_id)
        call = self._calls.add(effect.token, request, what=effect.what, wait=effect.wait,
                               now=_mono())
        if not self._planner.service_is_ready():
            if effect.wait == math.inf:
                self._event("waiting_for_planner", what=effect.what,
                            service=str(self.values["planner_service"]))
            return                                      # polled by the tick
        self._start_call(call)

    def _planner_service(self) -> str:
        """The resolved planner service name (what requests and answers are signed over)."""
        name = self._planner.srv_name
        try:
            return self.resolve_service_name(name)
        except Exception:  # noqa: BLE001 - an older rclpy: the name as given
            return name

    def _start_call(self, call: PendingCall) -> None:
        signer = self._auth_context().signer
        if signer is not None:                  # signed when sent: a fresh stamp
            signer.sign(call.request, self._planner_service())
        future = self._planner.call_async(call.request)
        request = call.request
        epoch = self._calls.sent(call.token, future, _mono())
        token = call.token

        def on_response(fut: Future) -> None:
            if fut.cancelled():
                return
            exc = fut.exception()
            if exc is not None:
                outcome, error = None, f"planner call failed: {exc}"
            else:
                problem = self._answer_problem(fut.result(), request)
                outcome = None if problem else convert.plan_outcome(fut.result())
                error = problem
            self._finish_call(self._calls.answered(token, epoch, outcome, error, _mono()))

        future.add_done_callback(self._guarded("planner", on_response))

    def _answer_problem(self, response: Any, request: Any) -> str:
        """'' when the planner's answer may be used; in auth mode enforce the reason it is
        not authentic (counted; logged once per sender per minute)."""
        ctx = self._auth_context()
        if ctx.mode == "off" or ctx.verifier is None:
            return ""
        verdict = check_answer(response, request, self._planner_service(), self.robot_id,
                               ctx.verifier)
        if verdict.ok:
            return ""
        if ctx.stats.count(verdict):
            action = "refused" if ctx.enforcing else "used (auth warn)"
            self.get_logger().warning(
                f"{action} a planner answer: {answer_problem(verdict)}; further ones from "
                f"{verdict.signer[:64] or 'an unsigned sender'} are counted, logged again in "
                "60 s")
        return answer_problem(verdict) if ctx.enforcing else ""

    def _finish_call(self, done: Finished | None) -> None:
        if done is None:
            return                                      # stale: timed out or reset meanwhile
        if done.handle is not None:
            self._planner.remove_pending_request(done.handle)
        self._event("planned", **done.event())
        self._run(self.agent.on_planner(done.token, done.outcome, done.error, _mono()))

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
                for robot in sorted(live - self.agent.live):       # readers match early
                    for msg_type, inbox in convert.INBOX.values():
                        self._outbox.publisher(names.robot_topic(robot, inbox), msg_type)
                self._run(self.agent.on_peers(live, now))
        ready = self._planner.service_is_ready()
        for token in self._calls.due(now, ready):
            step = self._calls.check(token, now, ready)
            if isinstance(step, PendingCall):
                self._start_call(step)
            else:
                self._finish_call(step)
        self._run(self.agent.tick(now))
        if self._outbox.held:
            self._deliver(self._outbox.flush(now))
        self._drain_results()

    def _crash(self, delay: float) -> None:
        """TEST ONLY: SIGKILL this process after ``delay`` (the last messages leave first)."""
        def kill() -> None:
            os.kill(os.getpid(), signal.SIGKILL)

        self._crash_timer = self.create_timer(delay, kill, clock=self._steady)

    def shutdown(self) -> None:
        """Withdraw awards, give up a held help, tell the fleet this robot is offline."""
        self._run(self.agent.shutdown(_mono()))
        self._thinker.close()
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
    test_faults = robot_config.test_faults_enabled(args)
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
