"""A client of a running fleet: records every protocol message and drives the robots.

For tests, benchmarks and the Experiment-2 trial runner: one rclpy node (own context, spun in a
background thread) that subscribes to the request broadcast and to every robot's inboxes, state
and events, and offers ``set_params``, ``reset_all``, ``raise_conflict`` and waiting helpers.
It talks to the robots only through their public ROS interface. With a ``signer`` (the
fleet's operator key) it drives the robots through their signed ``~/control`` service
(CONFIGURE, RESET), the one way that works in auth mode enforce; without one through
set_parameters and ``~/reset``.
"""

from __future__ import annotations

import json
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import rclpy
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger

from help_common import names
from help_common.convert import cell_to_msg
from help_common.qos import CONFLICT_QOS, EVENTS_QOS, PROTOCOL_QOS, STATE_QOS
from help_msgs.msg import (
    Conflict,
    HelpAck,
    HelpConfirmation,
    HelpOffer,
    HelpRequest,
    RobotState,
)
from help_msgs.srv import Control

#: Parameters whose ROS type must be given explicitly (an empty list has no inferable type).
_STRING_ARRAYS = frozenset({"tasks"})


class FleetClientError(RuntimeError):
    """A callback or the spin thread of the client raised; the first traceback is attached.

    Why: the spin thread runs the callbacks, and an exception there used to end the thread
    silently, so a bug in a callback looked like a robot that never answered (a timeout).
    """


class FleetClient:
    """Observer and remote control of the robots ``robots`` (ids = namespaces)."""

    def __init__(self, robots: Iterable[str], *, domain_id: int | None = None,
                 node_name: str = "fleet_client", signer: Any = None) -> None:
        self.robots = list(robots)
        #: help_common.auth.Signer for test conflicts (the fleet's operator key), or None
        self.signer = signer
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(node_name, context=self.context)
        self.lock = threading.RLock()   # wait_for predicates may call the query methods
        self.requests: list[tuple[float, HelpRequest]] = []
        self.offers: list[tuple[float, HelpOffer]] = []
        self.acks: list[tuple[float, HelpAck]] = []
        self.confirmations: list[tuple[float, HelpConfirmation]] = []
        self.states: dict[str, RobotState] = {}
        self.events: list[dict] = []
        #: Tracebacks of exceptions raised in callbacks or the spin thread; re-raised by every
        #: waiting call (wait_for, call, ...) as FleetClientError.
        self.errors: list[str] = []
        self._closing = False
        n = self.node
        n.create_subscription(HelpRequest, names.HELP_REQUESTS, self._add(self.requests),
                              PROTOCOL_QOS)
        self._conflict_pubs = {}
        self._param_clients = {}
        self._reset_clients = {}
        self._control_clients = {}
        #: robot -> the client's readers of its volatile protocol and event topics
        self._protocol_subs: dict[str, list[Any]] = {}
        for robot in self.robots:
            self._protocol_subs[robot] = [
                n.create_subscription(HelpOffer, names.robot_topic(robot, names.OFFERS),
                                      self._add(self.offers), PROTOCOL_QOS),
                n.create_subscription(HelpAck, names.robot_topic(robot, names.ACKS),
                                      self._add(self.acks), PROTOCOL_QOS),
                n.create_subscription(HelpConfirmation,
                                      names.robot_topic(robot, names.CONFIRMATIONS),
                                      self._add(self.confirmations), PROTOCOL_QOS)]
            n.create_subscription(RobotState, names.robot_topic(robot, names.STATE),
                                  self._guarded(lambda m, r=robot: self._state(r, m)),
                                  STATE_QOS)
            self._protocol_subs[robot].append(
                n.create_subscription(String, names.robot_topic(robot, names.EVENTS),
                                      self._guarded(self._event), EVENTS_QOS))
            self._conflict_pubs[robot] = n.create_publisher(
                Conflict, names.robot_topic(robot, names.CONFLICTS), CONFLICT_QOS)
            self._param_clients[robot] = n.create_client(
                SetParameters, f"/{robot}/{names.ROBOT_NODE_NAME}/set_parameters")
            self._reset_clients[robot] = n.create_client(
                Trigger, f"/{robot}/{names.ROBOT_NODE_NAME}/reset")
            self._control_clients[robot] = n.create_client(
                Control, f"/{robot}/{names.ROBOT_NODE_NAME}/control")
        self.request_pub = n.create_publisher(HelpRequest, names.HELP_REQUESTS, PROTOCOL_QOS)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(n)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ plumbing

    def _spin(self) -> None:
        while self.context.ok() and not self._closing:
            try:
                self._executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - recorded, re-raised by the waiting calls
                if self._closing or not self.context.ok():
                    return           # the context went down during close()
                with self.lock:
                    self.errors.append(traceback.format_exc())
        if not self._closing and not self.context.ok():
            with self.lock:
                self.errors.append("the client's context was shut down while spinning")

    def check(self) -> None:
        """Raise FleetClientError if a callback or the spin thread failed."""
        with self.lock:
            errors = list(self.errors)
        if errors:
            raise FleetClientError(f"{len(errors)} error(s) in the fleet client's callbacks; "
                                   f"first:\n{errors[0]}")
        if not self._closing and not self._thread.is_alive():
            raise FleetClientError("the fleet client's spin thread has stopped")

    def _guarded(self, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        """Record a callback's exception (the executor would otherwise end the spin loop)."""
        def wrapper(msg: Any) -> None:
            try:
                callback(msg)
            except Exception:  # noqa: BLE001 - recorded, re-raised by the waiting calls
                with self.lock:
                    self.errors.append(traceback.format_exc())
        return wrapper

    def _add(self, target: list) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            with self.lock:
                target.append((time.monotonic(), msg))
        return self._guarded(callback)

    def _state(self, robot: str, msg: RobotState) -> None:
        with self.lock:
            self.states[robot] = msg

    def _event(self, msg: String) -> None:
        try:
            record = json.loads(msg.data)
        except ValueError:
            with self.lock:
                self.errors.append(f"an event that is not JSON: {msg.data[:200]!r}")
            return
        record["_received"] = time.monotonic()
        with self.lock:
            self.events.append(record)

    def close(self) -> None:
        """Stop spinning and release the node and its context."""
        self._closing = True
        self._thread.join(timeout=2.0)
        self._executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        if self.context.ok():
            rclpy.shutdown(context=self.context)
        self._thread.join(timeout=2.0)

    def clear(self) -> None:
        """Forget every recorded message (states are kept)."""
        with self.lock:
            for store in (self.requests, self.offers, self.acks, self.confirmations,
                          self.events):
                store.clear()

    # ------------------------------------------------------------------ waiting

    def wait_for(self, predicate: Callable[[], Any], timeout: float, what: str) -> Any:
        """Poll ``predicate`` (called under the lock) until it is truthy; raise on timeout, or
        FleetClientError at once if a callback of the client failed."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.check()
            with self.lock:
                value = predicate()
            if value:
                return value
            time.sleep(0.02)
        self.check()
        raise TimeoutError(f"timed out after {timeout} s waiting for {what}")

    def unwired(self) -> list[str]:
        """What of the fleet's wiring to this client is not matched yet (empty: all of it).

        One readiness check for every driver: each robot's node subscribes to the request
        broadcast, each of the client's readers of a robot's offers, acks, confirmations and
        events is matched with that robot's writer, and each conflict writer with the
        robot's reader (states are latched: wait_for_robots waits for them). The protocol
        topics are volatile: a message sent before its reader matched is lost, so a driver
        that injects a conflict right after start-up waits here.

        Matched is counted on the client's side only: DDS matches each side on its own, so
        the robot's reader of a conflict may match the client's writer a moment after the
        client's writer matched it. A driver that cannot afford to lose one first copy sends
        it again until its effect is seen (warehouse_testing.republishing).
        """
        gaps: list[str] = []
        infos = self.node.get_subscriptions_info_by_topic(names.HELP_REQUESTS)
        listening = {i.node_namespace.strip("/") for i in infos
                     if i.node_name == names.ROBOT_NODE_NAME}
        gaps += [f"{r} not subscribed to {names.HELP_REQUESTS}" for r in self.robots
                 if r not in listening]
        for robot in self.robots:
            gaps += [f"no writer on {sub.topic_name}" for sub in self._protocol_subs[robot]
                     if sub.get_publisher_count() < 1]
            pub = self._conflict_pubs[robot]
            if pub.get_subscription_count() < 1:
                gaps.append(f"no reader of {pub.topic_name}")
        return gaps

    def wait_for_wiring(self, timeout: float = 60.0) -> None:
        """Until unwired() is empty; the timeout names what is still missing."""
        gaps: list[str] = []

        def wired() -> bool:
            gaps[:] = self.unwired()
            return not gaps

        try:
            self.wait_for(wired, timeout, "the fleet's topics matched with the client")
        except TimeoutError as err:
            raise TimeoutError(f"{err}; still missing: {'; '.join(gaps)}") from None

    def wait_for_robots(self, timeout: float = 60.0) -> None:
        """Until every robot published its state and the fleet is wired (wait_for_wiring)."""
        deadline = time.monotonic() + timeout
        self.wait_for(lambda: set(self.states) >= set(self.robots), timeout,
                      "every robot's state")
        self.wait_for_wiring(max(0.0, deadline - time.monotonic()))

    def start_simulation(self, requester: str, timeout: float = 120.0) -> None:
        """Unpause a simulator that runs on its own, once the fleet is wired to this client
        (wait_for_wiring: ``requester``'s acks and every robot's events and inboxes) and the
        simulator's pause service is up.

        The protocol topics are volatile: an observer matched after a round has begun would
        miss it. Fleets whose simulator steps by itself start it paused for this.
        """
        from std_srvs.srv import SetBool

        if requester not in self.robots:
            raise ValueError(f"{requester!r} is not one of the client's robots {self.robots}")
        deadline = time.monotonic() + timeout
        pause = self.node.create_client(SetBool, names.SIM_PAUSE)
        self.wait_for_wiring(timeout)
        self.wait_for(pause.service_is_ready, max(0.0, deadline - time.monotonic()),
                      "the simulator's pause service")
        self.call(pause, SetBool.Request(data=False), timeout=20)

    def call(self, client, request, timeout: float = 20.0):
        """A service call from the caller's thread (the node spins in the background)."""
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {client.srv_name} is not available")
        self.check()
        future = client.call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            self.check()
            time.sleep(0.01)
        if not future.done():
            raise TimeoutError(f"service {client.srv_name} did not answer in {timeout} s")
        return future.result()

    # ------------------------------------------------------------------ driving

    def control(self, robot: str, command: int, argument: str = "", *,
                timeout: float = 20.0) -> Any:
        """One request to ``robot``'s ``~/control`` (signed when the client has a signer);
        the response (success, message)."""
        client = self._control_clients[robot]
        request = Control.Request(command=command, argument=argument)
        if self.signer is not None:
            self.signer.sign(request, client.srv_name)
        return self.call(client, request, timeout=timeout)

    def set_params(self, robot: str, *, call_timeout: float = 20.0, signed: bool | None = None,
                   **values: Any) -> None:
        """Change parameters of one robot (a signed CONFIGURE with a signer, else
        set_parameters; ``signed`` chooses explicitly); raises ValueError with the robot's
        reason if refused, TimeoutError if no answer came within ``call_timeout`` s."""
        if signed is None:
            signed = self.signer is not None
        if signed:
            response = self.control(robot, Control.Request.CONFIGURE, json.dumps(values),
                                    timeout=call_timeout)
            if not response.success:
                raise ValueError(f"{robot} refused {sorted(values)}: {response.message}")
            return
        request = SetParameters.Request()
        for key, value in values.items():
            if key in _STRING_ARRAYS:
                param = Parameter(key, Parameter.Type.STRING_ARRAY, [str(v) for v in value])
            else:
                param = Parameter(key, value=value)
            request.parameters.append(param.to_parameter_msg())
        result = self.call(self._param_clients[robot], request, timeout=call_timeout)
        refused = [r.reason for r in result.results if not r.successful]
        if refused:
            raise ValueError(f"{robot} refused {sorted(values)}: {'; '.join(refused)}")

    def reset(self, robots: Sequence[str] | None = None, timeout: float = 15.0) -> None:
        """``~/reset`` the robots and wait until their states show it."""
        targets = list(robots or self.robots)
        with self.lock:
            before = {r: self.states[r].plan_revision for r in targets if r in self.states}
        for robot in targets:
            if self.signer is not None:
                response = self.control(robot, Control.Request.RESET)
            else:
                response = self.call(self._reset_clients[robot], Trigger.Request())
            if not response.success:
                raise RuntimeError(f"{robot} refused the reset: {response.message}")
        self.wait_for(lambda: all(self.states[r].plan_revision > before.get(r, -1)
                                  for r in targets), timeout, "the states after the reset")

    def wait_ready(self, robots: Sequence[str] | None = None, *, since: float,
                   timeout: float = 60.0) -> None:
        """Until each robot reported ``ready`` (own tasks planned and adopted, or nothing to
        plan) after the monotonic time ``since`` -- the signal to wait for after a reset or a
        set_params that resets."""
        targets = list(robots or self.robots)

        def ready() -> bool:
            done = {e.get("robot") for e in self.events
                    if e.get("event") == "ready" and e.get("_received", 0.0) >= since}
            return done >= set(targets)

        self.wait_for(ready, timeout, f"'ready' from {', '.join(targets)}")

    def reset_all(self, timeout: float = 60.0) -> None:
        """Reset every robot, wait until each is ``ready``, forget the recorded messages."""
        since = time.monotonic()
        self.reset(timeout=timeout)
        self.wait_ready(since=since, timeout=timeout)
        self.clear()

    def raise_conflict(self, robot: str, conflict_id: str, cell: Sequence[int],
                       description: str = "A pallet blocks the aisle",
                       object_type: str = "pallet") -> None:
        """Publish a Conflict on ``robot``'s conflicts topic, as its detector would."""
        msg = Conflict(conflict_id=conflict_id, robot_id=robot, description=description,
                       object_type=object_type, cell=cell_to_msg(cell),
                       confidence=1.0, detector="fleet_client")
        pub = self._conflict_pubs[robot]
        if self.signer is not None:
            self.signer.sign(msg, pub.topic_name)
        pub.publish(msg)

    # ------------------------------------------------------------------ queries

    def request_of(self, robot: str, timeout: float = 15.0) -> HelpRequest:
        """The first recorded request of ``robot``."""
        return self.wait_for(lambda: next((m for _, m in self.requests
                                           if m.requester_id == robot), None),
                             timeout, f"a request from {robot}")

    def answers(self, request_id: str) -> dict[str, HelpOffer]:
        """helper id -> its (first) offer or decline for ``request_id``."""
        with self.lock:
            out: dict[str, HelpOffer] = {}
            for _, o in self.offers:
                if o.request_id == request_id:
                    out.setdefault(o.helper_id, o)
            return out

    def arrival_order(self, request_id: str) -> list[str]:
        with self.lock:
            return list(dict.fromkeys(o.helper_id for _, o in self.offers
                                      if o.request_id == request_id))

    def confs(self, request_id: str, helper: str | None = None) -> list[HelpConfirmation]:
        with self.lock:
            return [c for _, c in self.confirmations if c.request_id == request_id
                    and (helper is None or c.helper_id == helper)]

    def acks_of(self, request_id: str, result: int | None = None) -> list[HelpAck]:
        with self.lock:
            return [a for _, a in self.acks if a.request_id == request_id
                    and (result is None or a.result == result)]

    def committed(self, request_id: str, timeout: float = 90.0) -> HelpAck:
        """Wait for the COMMITTED ack of ``request_id``."""
        def found():
            return next((a for _, a in self.acks if a.request_id == request_id
                         and a.result == HelpAck.COMMITTED), None)
        return self.wait_for(found, timeout, f"a COMMITTED ack for {request_id}")

    def first_time(self, store: str, predicate: Callable[[Any], bool]) -> float | None:
        """Receipt time (monotonic) of the first message in ``store`` matching ``predicate``."""
        with self.lock:
            return next((t for t, m in getattr(self, store) if predicate(m)), None)

    def robot_events(self, robot: str, kind: str | None = None) -> list[dict]:
        with self.lock:
            return [e for e in self.events if e.get("robot") == robot
                    and (kind is None or e.get("event") == kind)]
