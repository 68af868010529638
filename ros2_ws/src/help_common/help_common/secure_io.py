"""Signed publishers and verified subscriptions for nodes: the node-facing side of ``auth``.

``make_signed_publisher`` and ``make_verified_subscription`` take the arguments of
``node.create_publisher`` / ``node.create_subscription`` plus the signer or verifier, so a node
that creates its I/O through one helper switches by changing that helper. Types without an
``auth`` field (camera images, events) pass through unsigned and unchecked.

Modes (``auth_mode`` parameter, default from ``$HELP_AUTH_MODE``, else ``off``):

* ``enforce``: publishers sign; a message that fails verification is dropped and counted.
* ``warn``: the same checks, but a failing message is delivered after it is counted and logged
  (for switching a fleet over).
* ``off``: nothing is signed or checked (what the hand-run walkthroughs without keys use).

Every drop is counted by reason and signer (:class:`DropStats`) and logged at most once per
sender per minute, so a flood from an outsider cannot flood the log. Nothing raises out of a
callback.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor

from help_common import auth
from help_common.keystore import Keystore, KeystoreError

ENV_MODE = "HELP_AUTH_MODE"
ENV_KEYSTORE = "HELP_KEYSTORE"
LOG_EVERY_S = 60.0
MAX_SENDERS = 256            # distinct senders counted by name; the rest count as "<other>"
MAX_SENDER_CHARS = 80
#: Node-private topic with the node's drop counters (std_msgs/String, JSON), when auth is on.
DROPS_TOPIC = "~/auth_drops"

#: Who may sign each message type, from the message itself (receivers with more context -- a
#: robot's own conflicts topic, the simulator's per-robot state topics -- pass their own).
Claim = Callable[[Any], "str | Collection[str] | None"]
DEFAULT_CLAIMS: dict[str, Claim] = {
    "HelpRequest": lambda m: m.requester_id,
    "HelpOffer": lambda m: m.helper_id,
    "HelpConfirmation": lambda m: m.requester_id,
    "HelpAck": lambda m: m.helper_id,
    "RobotState": lambda m: m.robot_id,
    "WorldState": lambda m: auth.SIMULATOR_ID,
    "Conflict": lambda m: (auth.detector_id(m.robot_id), auth.OPERATOR_ID),
}


def has_auth(msg_type: type) -> bool:
    fields = getattr(msg_type, "get_fields_and_field_types", None)
    return fields is not None and fields().get("auth") == "help_msgs/Auth"


def default_claim(msg_type: type) -> Claim | None:
    return DEFAULT_CLAIMS.get(msg_type.__name__)


def qos_for_type(msg_type: type):
    """The fleet's QoS profile of a message type (for tools that publish one message)."""
    from help_common import qos

    return {"HelpRequest": qos.PROTOCOL_QOS, "HelpOffer": qos.PROTOCOL_QOS,
            "HelpConfirmation": qos.PROTOCOL_QOS, "HelpAck": qos.PROTOCOL_QOS,
            "RobotState": qos.STATE_QOS, "WorldState": qos.WORLD_QOS,
            "Conflict": qos.CONFLICT_QOS}.get(msg_type.__name__, qos.PROTOCOL_QOS)


@dataclass
class DropStats:
    """Counts of rejected messages, by reason and by signer; rate-limits the log lines."""

    by_reason: dict[str, int] = field(default_factory=dict)
    by_signer: dict[str, int] = field(default_factory=dict)
    accepted: int = 0
    _last_log: dict[str, float] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def count(self, verdict: auth.Verdict, clock: Callable[[], float] = time.monotonic) -> bool:
        """Count a failed verdict; True when this sender's log line is due."""
        sender = (verdict.signer or "<unsigned>")[:MAX_SENDER_CHARS]
        with self._lock:
            self.by_reason[verdict.reason] = self.by_reason.get(verdict.reason, 0) + 1
            if sender not in self.by_signer and len(self.by_signer) >= MAX_SENDERS:
                sender = "<other>"          # forged signer ids must not grow the counters
            self.by_signer[sender] = self.by_signer.get(sender, 0) + 1
            now = clock()
            last = self._last_log.get(sender)
            if last is not None and now - last < LOG_EVERY_S:
                return False
            if len(self._last_log) > MAX_SENDERS:   # forged signer ids must not grow it
                self._last_log.clear()
            self._last_log[sender] = now
            return True

    def total(self) -> int:
        with self._lock:
            return sum(self.by_reason.values())

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            return {"accepted": self.accepted, "dropped": sum(self.by_reason.values()),
                    "by_reason": dict(self.by_reason), "by_signer": dict(self.by_signer)}


@dataclass
class AuthContext:
    """A node's authentication set-up: mode, its signer (None when off) and a verifier."""

    mode: str = "off"
    signer: auth.Signer | None = None
    verifier: auth.Verifier | None = None
    keystore: Keystore | None = None
    stats: DropStats = field(default_factory=DropStats)

    @property
    def enforcing(self) -> bool:
        return self.mode == "enforce"


def authorize_request(ctx: AuthContext, request: Any, service: str,
                      allowed: Collection[str], warn: Callable[[str], None]) -> str:
    """'' when a signed service ``request`` (e.g. help_msgs/srv/Control) may be served, else
    the refusal message (auth mode enforce only; warn serves it, off checks nothing).

    Its signature must verify over ``service`` by one of ``allowed``; a failure is counted in
    ``ctx.stats`` and reported through ``warn`` once per sender per minute. The one check of
    the simulator's and the robots' ``~/control``.
    """
    if ctx.mode == "off" or ctx.verifier is None:
        return ""
    try:
        verdict = ctx.verifier.verify(request, service, [str(s) for s in allowed])
    except Exception as exc:  # noqa: BLE001 - a malformed request must not kill the node
        verdict = auth.Verdict(False, "malformed", detail=str(exc)[:200])
    if verdict.ok:
        return ""
    if ctx.stats.count(verdict):
        warn(f"control request from {verdict.signer[:80] or 'an unsigned caller'} "
             f"{'refused' if ctx.enforcing else 'accepted (auth warn)'}: "
             f"{verdict.reason} {verdict.detail}".rstrip())
    return f"not authorised: {verdict.reason}" if ctx.enforcing else ""


def load_context(mode: str, keystore_dir: str, signer_id: str | None, **verifier_args
                 ) -> AuthContext:
    """Mode + keystore path -> AuthContext; KeystoreError/ValueError when unusable."""
    mode = auth.check_mode(mode)
    if mode == "off":
        return AuthContext()
    if not keystore_dir:
        raise KeystoreError(f"auth mode {mode} needs a keystore (parameter keystore or "
                            f"${ENV_KEYSTORE}; scripts/fleet_keys.sh creates one)")
    store = Keystore(keystore_dir)
    signer = store.load_signer(signer_id) if signer_id else None
    return AuthContext(mode, signer, store.verifier(**verifier_args), store)


def auth_from_node(node, signer_id: str | None) -> AuthContext:
    """Declare the read-only parameters ``auth_mode`` and ``keystore`` (defaults from the
    environment) and load the node's keys. Raises SystemExit with the reason when the keys
    are unusable (a node must not run unprotected when it was told to enforce)."""
    read_only = ParameterDescriptor(read_only=True)
    # dynamic typing: ``-p auth_mode:=off`` arrives as the boolean false (check_mode: off)
    mode = node.declare_parameter("auth_mode", os.environ.get(ENV_MODE) or "off",
                                  ParameterDescriptor(read_only=True, dynamic_typing=True)
                                  ).value
    path = node.declare_parameter("keystore", os.environ.get(ENV_KEYSTORE, ""),
                                  read_only).value
    try:
        ctx = load_context(auth.check_mode(mode), str(path), signer_id)
    except (KeystoreError, ValueError, OSError) as exc:
        raise SystemExit(f"{node.get_name()}: {exc}") from None
    if ctx.mode != "off":
        node.get_logger().info(
            f"auth {ctx.mode}: signing as {signer_id or '-'}, keystore {path}")
        publish_drop_stats(node, ctx.stats)
    return ctx


def publish_drop_stats(node, stats: DropStats, period_s: float = 1.0):
    """Publish ``stats`` as JSON on ``~/auth_drops`` (latched) whenever the drop count
    changed, at most every ``period_s``: the operator's (and the tests') view of rejections."""
    from std_msgs.msg import String

    from help_common.qos import STATE_QOS

    pub = node.create_publisher(String, DROPS_TOPIC, STATE_QOS)
    last = {"dropped": -1}

    def tick() -> None:
        snap = stats.snapshot()
        if snap["dropped"] != last["dropped"]:
            last["dropped"] = snap["dropped"]
            pub.publish(String(data=json.dumps(snap, sort_keys=True)))

    return node.create_timer(period_s, tick)


class SignedPublisher:
    """A publisher whose ``publish`` signs (when it has a signer and the type has ``auth``);
    everything else is the wrapped rclpy publisher's."""

    def __init__(self, publisher, signer: auth.Signer | None) -> None:
        self._publisher = publisher
        self._signer = signer

    def publish(self, msg) -> None:
        if self._signer is not None:
            self._signer.sign(msg, self._publisher.topic_name)
        self._publisher.publish(msg)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._publisher, name)


def make_signed_publisher(node, msg_type: type, topic: str, qos, signer: auth.Signer | None,
                          **kwargs) -> SignedPublisher:
    """``node.create_publisher(msg_type, topic, qos)`` whose publish signs as ``signer``."""
    publisher = node.create_publisher(msg_type, topic, qos, **kwargs)
    return SignedPublisher(publisher, signer if has_auth(msg_type) else None)


def make_verified_subscription(node, msg_type: type, topic: str, callback: Callable[[Any], None],
                               qos, verifier: auth.Verifier | None, *,
                               claimed_id: Claim | None = None, mode: str = "enforce",
                               stats: DropStats | None = None, **kwargs):
    """``node.create_subscription`` that checks every message before ``callback`` sees it.

    ``claimed_id(msg)`` names the signer(s) the message may come from (default: the one it
    speaks for, DEFAULT_CLAIMS). Mode off or no verifier: a plain subscription.
    """
    mode = auth.check_mode(mode)
    if mode == "off" or verifier is None or not has_auth(msg_type):
        return node.create_subscription(msg_type, topic, callback, qos, **kwargs)
    claim = claimed_id or default_claim(msg_type)
    counts = stats if stats is not None else DropStats()
    holder: dict[str, Any] = {}

    def checked(msg) -> None:
        sub = holder.get("sub")
        resolved = sub.topic_name if sub is not None else topic
        try:
            allowed = claim(msg) if claim is not None else None
            verdict = verifier.verify(msg, resolved, allowed)
        except Exception as exc:  # noqa: BLE001 - a malformed message must not kill the node
            verdict = auth.Verdict(False, "malformed", detail=str(exc))
        if verdict.ok:
            with counts._lock:
                counts.accepted += 1
            callback(msg)
            return
        if counts.count(verdict):
            action = "dropped" if mode == "enforce" else "accepted (auth warn)"
            node.get_logger().warning(
                f"{action} {msg_type.__name__} on {resolved} from "
                f"{verdict.signer[:MAX_SENDER_CHARS] or 'an unsigned sender'}: {verdict.reason}"
                f"{' (' + verdict.detail + ')' if verdict.detail else ''}; further ones from "
                f"this sender are counted, logged again in {LOG_EVERY_S:.0f} s")
        if mode == "warn":
            callback(msg)

    sub = node.create_subscription(msg_type, topic, checked, qos, **kwargs)
    holder["sub"] = sub
    return sub


# ---------------------------------------------------------------------- message <-> dict
def message_to_dict(msg: Any) -> Any:
    """A message as plain Python data (for printing as YAML)."""
    fields = getattr(msg, "get_fields_and_field_types", None)
    if fields is None:
        if isinstance(msg, (bytes, bytearray)):
            return list(msg)
        if hasattr(msg, "tolist"):
            return msg.tolist()
        if isinstance(msg, (list, tuple)) or type(msg).__name__ == "array":
            return [message_to_dict(v) for v in msg]
        return msg
    return {name: message_to_dict(getattr(msg, name)) for name in fields()}


def fill_message(msg: Any, values: dict[str, Any]) -> Any:
    """Set ``msg``'s fields from a nested dict (unknown field: ValueError)."""
    fields = msg.get_fields_and_field_types()
    for name, value in (values or {}).items():
        if name not in fields:
            raise ValueError(f"{type(msg).__name__} has no field {name!r}")
        current = getattr(msg, name)
        if hasattr(current, "get_fields_and_field_types") and isinstance(value, dict):
            fill_message(current, value)
            continue
        slot = fields[name]
        if slot.startswith("sequence<") and isinstance(value, list) and "/" in slot:
            inner = slot[len("sequence<"):].split(",")[0].rstrip(">")
            cls = message_type(inner)
            setattr(msg, name, [fill_message(cls(), v) for v in value])
            continue
        setattr(msg, name, value)
    return msg


def message_type(name: str) -> type:
    """``help_msgs/msg/Conflict``, ``help_msgs/Conflict`` or a service request such as
    ``help_msgs/srv/Control_Request`` -> the class."""
    import importlib

    parts = name.split("/")
    if len(parts) not in (2, 3):
        raise ValueError(f"not a message type: {name!r}")
    kind = parts[1] if len(parts) == 3 else "msg"
    if kind not in ("msg", "srv"):
        raise ValueError(f"not a message type: {name!r}")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{kind}"), parts[-1])
    except (ImportError, AttributeError):
        raise ValueError(f"unknown message type {name!r}") from None
