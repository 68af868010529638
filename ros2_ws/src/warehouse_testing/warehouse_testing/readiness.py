"""Wait, with a deadline, until named conditions hold -- instead of sleeping.

Why: a fixed sleep is either too short under load (the test flakes) or wastes time when idle.
``wait_for`` polls graph facts (nodes, topics, services, matched publisher/subscriber counts)
and arbitrary predicates (an event in a robot's event stream) until all hold, fails fast when
a watched process dies, and on timeout raises :class:`NotReady` naming every unmet condition
together with what *was* seen, so a failure log says why.

    wait_for(probe.node, nodes("/planner/planner"), services("/planner/plan_path"),
             subscribers("/help/requests", 2), timeout=60, processes=fleet)
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from rclpy.node import Node

#: How often conditions are re-checked.
POLL = 0.05


class NotReady(AssertionError):
    """A wait ran past its deadline; the message lists unmet conditions and what was seen."""


@dataclass(frozen=True)
class Condition:
    """A named fact about the system: ``check(node)`` -> (holds, what was seen)."""

    what: str
    check: Callable[[Node | None], tuple[bool, str]]


def _full(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def nodes(*names: str) -> Condition:
    """Every fully qualified node name (``/ns/name``) is in the graph."""
    wanted = [_full(n) for n in names]

    def check(node: Node | None) -> tuple[bool, str]:
        seen = sorted({(ns.rstrip("/") + "/" + n) for n, ns in
                       node.get_node_names_and_namespaces()})
        return all(w in seen for w in wanted), f"nodes seen: {seen}"
    return Condition(f"nodes {wanted}", check)


def topics(*names: str) -> Condition:
    """Every topic exists in the graph (has a publisher or a subscriber)."""
    wanted = [_full(n) for n in names]

    def check(node: Node | None) -> tuple[bool, str]:
        seen = sorted(n for n, _ in node.get_topic_names_and_types())
        return all(w in seen for w in wanted), f"topics seen: {seen}"
    return Condition(f"topics {wanted}", check)


def services(*names: str) -> Condition:
    """Every service has a server in the graph."""
    wanted = [_full(n) for n in names]

    def check(node: Node | None) -> tuple[bool, str]:
        seen = sorted(n for n, _ in node.get_service_names_and_types())
        return all(w in seen for w in wanted), f"services seen: {seen}"
    return Condition(f"services {wanted}", check)


def publishers(topic: str, at_least: int = 1) -> Condition:
    """``topic`` has at least ``at_least`` publishers (e.g. a recorder must see a talker)."""
    topic = _full(topic)

    def check(node: Node | None) -> tuple[bool, str]:
        count = node.count_publishers(topic)
        return count >= at_least, f"{count} publisher(s) on {topic}"
    return Condition(f">= {at_least} publisher(s) on {topic}", check)


def subscribers(topic: str, at_least: int = 1) -> Condition:
    """``topic`` has at least ``at_least`` subscribers (e.g. an echo before the publish)."""
    topic = _full(topic)

    def check(node: Node | None) -> tuple[bool, str]:
        count = node.count_subscribers(topic)
        return count >= at_least, f"{count} subscriber(s) on {topic}"
    return Condition(f">= {at_least} subscriber(s) on {topic}", check)


def matched(endpoint: Any, at_least: int = 1) -> Condition:
    """A publisher (or subscription) of the test itself is matched with ``at_least`` peers."""
    def check(_node: Node | None) -> tuple[bool, str]:
        count = (endpoint.get_subscription_count() if hasattr(endpoint, "get_subscription_count")
                 else endpoint.get_publisher_count())
        return count >= at_least, f"{count} matched peer(s) on {endpoint.topic_name}"
    return Condition(f">= {at_least} matched peer(s) on {endpoint.topic_name}", check)


def predicate(what: str, fn: Callable[[], Any],
              seen: Callable[[], str] | None = None) -> Condition:
    """Any test-side fact; ``seen`` describes the current state for the failure message."""
    def check(_node: Node | None) -> tuple[bool, str]:
        return bool(fn()), (seen() if seen else "")
    return Condition(what, check)


def republishing(condition: Condition, sent: Sequence[tuple[Any, Any]],
                 period: float = 1.0) -> Condition:
    """``condition``, while every (publisher, message) of ``sent`` is published again each
    ``period`` seconds until it holds -- for a volatile or best-effort message whose first copy
    may be lost (a matched writer does not prove that the reader has matched it too).

    A message is only published once its writer has a matched reader; the first check
    publishes at once.
    """
    last = [-float("inf")] * len(sent)          # when each message was last published

    def check(node: Node | None) -> tuple[bool, str]:
        ok, seen = condition.check(node)
        if not ok:
            now = time.monotonic()
            for i, (pub, msg) in enumerate(sent):
                if now - last[i] >= period and pub.get_subscription_count() > 0:
                    last[i] = now
                    pub.publish(msg)
        return ok, seen

    return Condition(f"{condition.what} (re-publishing {len(sent)} message(s))", check)


class EventLog:
    """Every JSON event of some robots' ``/<robot>/help/events`` streams, for conditions.

    Subscribes on ``node`` (which must be spun, e.g. a :class:`~warehouse_testing.ros.TestNode`).
    """

    def __init__(self, node: Node, robots: Iterable[str]) -> None:
        from std_msgs.msg import String

        from help_common import names
        from help_common.qos import EVENTS_QOS

        self._lock = threading.Lock()
        self.records: list[dict[str, Any]] = []
        self.subscriptions = [
            node.create_subscription(String, names.robot_topic(r, names.EVENTS),
                                     self._add, EVENTS_QOS)
            for r in robots]

    def _add(self, msg: Any) -> None:
        record = json.loads(msg.data)
        record["_received"] = time.monotonic()
        with self._lock:
            self.records.append(record)

    def find(self, robot: str | None = None, event: str | None = None,
             since: float = 0.0, **fields: Any) -> list[dict[str, Any]]:
        """Recorded events matching robot, event kind, receipt time and exact field values."""
        with self._lock:
            return [r for r in self.records
                    if (robot is None or r.get("robot") == robot)
                    and (event is None or r.get("event") == event)
                    and r["_received"] >= since
                    and all(r.get(k) == v for k, v in fields.items())]

    def has(self, robot: str | None = None, event: str | None = None, since: float = 0.0,
            count: int = 1, **fields: Any) -> Condition:
        """Condition: at least ``count`` matching events arrived."""
        def check(_node: Node | None) -> tuple[bool, str]:
            found = len(self.find(robot, event, since, **fields))
            kinds = [r.get("event") for r in self.find(robot, None, since)]
            return found >= count, f"{found} match(es); events of {robot or 'all'}: {kinds[-30:]}"
        return Condition(f"{count} x event {event!r} of {robot or 'any robot'} {fields or ''}",
                         check)


def _process_failure(processes: Sequence[Any]) -> str | None:
    for proc in processes:
        code = proc.poll()
        if code is not None and not getattr(proc, "may_exit", False):
            tail = proc.log_tail() if hasattr(proc, "log_tail") else ""
            return f"process {getattr(proc, 'name', proc)} exited with {code}\n{tail}"
    return None


def _unwrap(node: Any, check: Callable[[], None] | None
            ) -> tuple[Node | None, Callable[[], None] | None]:
    """Accept a TestNode too: query its node, and surface its callback errors each poll."""
    if node is not None and not isinstance(node, Node) and hasattr(node, "node"):
        return node.node, check or node.check
    return node, check


def wait_for(node: Any, *conditions: Condition, timeout: float = 30.0,
             processes: Sequence[Any] = (), spin: Callable[[], None] | None = None,
             check: Callable[[], None] | None = None) -> float:
    """Block until every condition holds; return the seconds it took.

    node: the node graph conditions query -- an rclpy Node or a TestNode (whose callback
    exceptions are then re-raised) -- or ``None`` if there are only predicates.
    processes: objects with ``poll()`` (Popen, ManagedProcess); one that exits fails the wait
    at once with its log tail instead of letting it run into the deadline.
    spin: called each poll when nothing spins the node in the background.
    check: called each poll, e.g. ``TestNode.check`` to surface callback exceptions.
    """
    node, check = _unwrap(node, check)
    start = time.monotonic()
    deadline = start + timeout
    while True:
        if check is not None:
            check()
        states = [(c, *c.check(node)) for c in conditions]
        if all(ok for _, ok, _ in states):
            return time.monotonic() - start
        failure = _process_failure(processes)
        if failure:
            raise NotReady(f"while waiting for {[c.what for c, ok, _ in states if not ok]}: "
                           f"{failure}")
        if time.monotonic() >= deadline:
            lines = [f"  - {c.what}: {seen}" for c, ok, seen in states if not ok]
            raise NotReady(f"not ready after {timeout:.1f} s:\n" + "\n".join(lines))
        if spin is not None:
            spin()
        else:
            time.sleep(POLL)


def assert_never(node: Any, condition: Condition, duration: float, *,
                 spin: Callable[[], None] | None = None,
                 check: Callable[[], None] | None = None) -> None:
    """Fail as soon as ``condition`` holds within ``duration`` seconds.

    For negative checks: pass a duration at least as long as the positive path took (e.g. the
    value ``wait_for`` returned for the comparable positive event), not a short fixed window.
    """
    node, check = _unwrap(node, check)
    deadline = time.monotonic() + duration
    while time.monotonic() < deadline:
        if check is not None:
            check()
        ok, seen = condition.check(node)
        if ok:
            raise AssertionError(f"forbidden: {condition.what} ({seen})")
        if spin is not None:
            spin()
        else:
            time.sleep(POLL)
