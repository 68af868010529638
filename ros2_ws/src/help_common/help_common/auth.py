"""Signed fleet messages: who sent it, is it fresh, was it changed on the way.

The PyPI Fast DDS has no DDS Security, so any process on the domain can publish anything. Every
protocol and state message therefore carries a ``help_msgs/Auth`` block: the signer's key id
and key version, the signing process's random *epoch*, a counter, a wall-clock timestamp and an
Ed25519 signature over the message's *canonical bytes* (which include the epoch)::

    DOMAIN_TAG | type name | 0 | resolved topic | 0 | encode(message without auth.signature)

``encode`` is this module's own field-by-field encoding (fixed-width little-endian numbers,
length-prefixed strings and sequences, in declaration order). It is not the CDR that rmw
serialises: measured here, ``rclpy.serialization.serialize_message`` of one and the same
message gives different bytes about once in a thousand calls (CDR alignment padding is not
initialised), which made genuine signatures fail. The type and topic are inside the signature
so that a genuine message cannot be replayed on
another topic (an offer to one requester re-sent to another, a conflict of one robot fed to
another). A receiver accepts a message only when

* the signer is one the receiver expects for it (the robot the message speaks for, the
  simulator for world state, a robot's own detector for its conflicts: the caller says who);
* the registry has that signer's key version and the signature checks;
* the timestamp lies within ``max_age_s`` in the past and ``max_skew_s`` in the future;
* the counter is fresh for that signer, topic and epoch: above the highest one seen, or an
  unseen one within the last ``window`` values (messages of one writer can be reordered only
  in small steps; a replayed one has been seen).

Epochs (issue #27): every :class:`Signer` draws a random 64-bit epoch, so two processes that
sign as one key id (the trial runner and a hand-typed ``help-keys sign``, two copies of a
robot) each have their own counter sequence; before, the later one's higher counters made the
earlier one's messages ``replay`` for good. The verifier's epoch state is bounded:

* an epoch whose newest message is older than ``max_age_s + max_skew_s`` is forgotten when the
  next new epoch of that signer and topic arrives: all its messages are ``stale`` by then;
* at most :data:`MAX_EPOCHS` epochs per (signer, topic) are kept. A new epoch beyond that
  evicts the one with the oldest newest message, and the slot keeps that message's timestamp
  as a *floor*: an epoch first seen after the eviction must be signed after the floor. Every
  message of the evicted epoch is no newer than its newest one, so a replay of it is still
  refused (``replay``) although it lies inside the timestamp window. The evicted process
  itself goes on (its next message is newer than the floor); the costs are that its messages
  reordered around the eviction are lost, and that a new process whose clock is behind the
  floor is refused until its clock passes it (seconds, with clocks inside the skew window).

Only genuine signers (the signature is checked before any state changes) create epochs, so
forgeries cannot evict anything.

Plain Python, no node: ``secure_io`` wraps it for publishers and subscriptions.
"""

from __future__ import annotations

import secrets
import struct
import threading
import time
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass, field

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import (
    Ed25519PrivateKey,
    Ed25519PublicKey,
)

#: Fleet-wide authentication modes: enforce drops what fails, warn logs it and lets it through,
#: off neither signs nor checks.
AUTH_MODES = ("enforce", "warn", "off")
DOMAIN_TAG = b"warehouse-help/auth/v1\x00"
SIGNATURE_BYTES = 64

#: Key ids of the fleet's non-robot signers.
SIMULATOR_ID = "warehouse_sim"
PLANNER_ID = "planner"
OPERATOR_ID = "operator"
_DETECTOR_SUFFIX = ".detector"

#: Why a message was dropped (the keys of the drop counters).
REASONS = ("unsigned", "wrong_signer", "unknown_signer", "stale", "future", "bad_signature",
           "replay", "malformed")
#: Live epochs a Verifier keeps per (signer, topic): far more processes than ever sign as one id
#: within one timestamp window (a robot, its restarts, a few operator tools).
MAX_EPOCHS = 16


def detector_id(robot_id: str) -> str:
    """Key id of a robot's conflict detector (``.`` cannot occur in a robot id)."""
    return f"{robot_id}{_DETECTOR_SUFFIX}"


def check_mode(mode: object) -> str:
    """A valid auth mode, lower-cased; ValueError otherwise.

    YAML 1.1 (PyYAML, ROS parameter files) reads an unquoted ``off`` as the boolean false:
    that is taken as ``off``. True (``on``, ``yes``, ``true``) names no mode and is refused."""
    if mode is False:
        return "off"
    if mode is True:
        raise ValueError(f"auth mode true is not a mode: use {', '.join(AUTH_MODES)} "
                         f"(YAML reads unquoted on/yes/true as true)")
    value = str(mode).strip().lower()
    if value not in AUTH_MODES:
        raise ValueError(f"auth mode must be one of {', '.join(AUTH_MODES)}, got {mode!r}")
    return value


def type_name(msg: object) -> str:
    """``help_msgs/msg/RobotState`` for a RobotState instance."""
    cls = type(msg)
    parts = cls.__module__.split(".")
    kind = parts[1] if len(parts) > 2 else "msg"
    return f"{parts[0]}/{kind}/{cls.__name__}"


_NUMBERS = {"boolean": "?", "octet": "B", "byte": "B", "char": "B", "uint8": "B", "int8": "b",
            "uint16": "H", "int16": "h", "uint32": "I", "int32": "i", "uint64": "Q",
            "int64": "q", "float": "f", "float32": "f", "double": "d", "float64": "d"}
_U32 = struct.Struct("<I")
_PLANS: dict[type, list[tuple[str, str, object]]] = {}
_FLAT: dict[type, tuple[tuple[str, ...], str] | None] = {}


def _element_kind(slot: str) -> tuple[str, object]:
    """('num', fmt) | ('str', None) | ('msg', None) for one element type."""
    base = slot.split("<", 1)[0]
    if base in _NUMBERS:
        return "num", _NUMBERS[base]
    if base in ("string", "wstring"):
        return "str", None
    return "msg", None


def _plan(cls: type) -> list[tuple[str, str, object]]:
    """(field, kind, detail) per field of ``cls``, kind: num, str, msg, seq_num, seq_str,
    seq_msg (fixed arrays are encoded like sequences)."""
    plan = _PLANS.get(cls)
    if plan is None:
        plan = []
        for name, slot in cls.get_fields_and_field_types().items():
            inner = None
            if slot.startswith("sequence<"):
                inner = slot[len("sequence<"):-1].split(",")[0].strip()
            elif slot.endswith("]") and "[" in slot:
                inner = slot[:slot.index("[")]
            if inner is None:
                kind, detail = _element_kind(slot)
            else:
                kind, detail = _element_kind(inner)
                kind = f"seq_{kind}"
            plan.append((name, kind, struct.Struct("<" + detail) if kind == "num" else detail))
        _PLANS[cls] = plan
    return plan


def _flat(cls: type) -> tuple[tuple[str, ...], str] | None:
    """(fields, struct codes) of a message type made only of numbers (GridCell), else None:
    a sequence of them is packed in one call (plans are most of a state's bytes)."""
    if cls not in _FLAT:
        plan = _plan(cls)
        if plan and all(kind == "num" for _, kind, _ in plan):
            _FLAT[cls] = (tuple(name for name, _, _ in plan),
                          "".join(detail.format[1:] for _, _, detail in plan))
        else:
            _FLAT[cls] = None
    return _FLAT[cls]


def _encode(msg, out: list[bytes], skip: str | None = None) -> None:
    for name, kind, detail in _plan(type(msg)):
        if name != skip:
            _encode_field(getattr(msg, name), kind, detail, out)


def _encode_field(value, kind: str, detail, out: list[bytes]) -> None:
    if kind == "num":
        out.append(detail.pack(value))
    elif kind == "str":
        raw = value.encode()
        out.append(_U32.pack(len(raw)))
        out.append(raw)
    elif kind == "msg":
        _encode(value, out)
    elif kind == "seq_num":
        values = list(value)
        out.append(_U32.pack(len(values)))
        out.append(struct.pack(f"<{len(values)}{detail}", *values))
    elif kind == "seq_str":
        out.append(_U32.pack(len(value)))
        for item in value:
            raw = item.encode()
            out.append(_U32.pack(len(raw)))
            out.append(raw)
    else:
        out.append(_U32.pack(len(value)))
        flat = _flat(type(value[0])) if len(value) else None
        if flat is not None:
            names, codes = flat
            out.append(struct.pack("<" + codes * len(value),
                                   *[getattr(item, n) for item in value for n in names]))
            return
        for item in value:
            _encode(item, out)


def canonical_bytes(msg, topic: str) -> bytes:
    """The bytes the signature covers (see the module docstring): every field of ``msg``,
    its ``auth`` block without the signature. ``msg`` is not changed."""
    out = [DOMAIN_TAG, type_name(msg).encode(), b"\x00", topic.encode(), b"\x00"]
    for name, kind, detail in _plan(type(msg)):
        value = getattr(msg, name)
        if name == "auth":
            _encode(value, out, skip="signature")
        else:
            _encode_field(value, kind, detail, out)
    return b"".join(out)


class Signer:
    """Signs messages as one key id. Thread-safe.

    Each instance draws a random 64-bit ``epoch`` (``secrets``): receivers keep counters per
    (signer, topic, epoch), so another process signing as the same id -- or this one after a
    restart -- never makes this one's messages look replayed. The counter counts up by one per
    message from the wall clock in nanoseconds (unique across restarts in logs and bags).
    """

    def __init__(self, signer_id: str, private_key: Ed25519PrivateKey, key_version: int = 1,
                 clock: Callable[[], int] = time.time_ns, epoch: int | None = None) -> None:
        self.signer_id = signer_id
        self.key_version = int(key_version)
        self.epoch = secrets.randbits(64) if epoch is None else int(epoch) & (2**64 - 1)
        self._key = private_key
        self._clock = clock
        self._lock = threading.Lock()
        self._counter = int(clock())

    @property
    def public_key(self) -> Ed25519PublicKey:
        return self._key.public_key()

    def next_counter(self) -> int:
        with self._lock:
            self._counter += 1
            return self._counter

    def sign(self, msg, topic: str):
        """Fill ``msg.auth`` for publication on ``topic`` and return ``msg``."""
        auth = msg.auth
        auth.signer_id = self.signer_id
        auth.key_version = self.key_version
        auth.epoch = self.epoch
        auth.counter = self.next_counter()
        auth.stamp_ns = int(self._clock())
        auth.signature = []
        auth.signature = list(self._key.sign(canonical_bytes(msg, topic)))
        return msg


class Registry:
    """Public keys of the fleet: key id -> {key version -> key}. Several versions of one id may
    be valid at once while a key is being rotated."""

    def __init__(self, keys: dict[str, dict[int, Ed25519PublicKey]] | None = None) -> None:
        self._keys: dict[str, dict[int, Ed25519PublicKey]] = {
            k: dict(v) for k, v in (keys or {}).items()}

    def add(self, signer_id: str, version: int, key: Ed25519PublicKey) -> None:
        self._keys.setdefault(signer_id, {})[int(version)] = key

    def key(self, signer_id: str, version: int) -> Ed25519PublicKey | None:
        return self._keys.get(signer_id, {}).get(int(version))

    def ids(self) -> list[str]:
        return sorted(self._keys)

    def replace(self, other: Registry) -> None:
        """Take over another registry's keys (a reloaded registry file)."""
        self._keys = {k: dict(v) for k, v in other._keys.items()}

    def __contains__(self, signer_id: object) -> bool:
        return signer_id in self._keys


@dataclass
class Verdict:
    """Outcome of one check: ``ok`` or the reason (one of REASONS) it failed."""

    ok: bool
    reason: str = "ok"
    signer: str = ""
    detail: str = ""


@dataclass
class _Freshness:
    """Counters of one (signer, topic, epoch)."""

    floor_ns: int                 # its messages must be signed after this (see _Slot)
    highest: int = -1
    seen: set[int] = field(default_factory=set)
    newest_ns: int = 0            # timestamp of its newest accepted message


@dataclass
class _Slot:
    """Epochs of one (signer, topic). ``floor_ns``: the newest timestamp of any epoch evicted
    while its messages were still inside the timestamp window (none: -2**63)."""

    epochs: dict[int, _Freshness] = field(default_factory=dict)
    floor_ns: int = -(2**63)


class Verifier:
    """Checks signed messages against a registry; remembers counters per (signer, topic, epoch).

    Counter and epoch state is updated only after the signature checked, so forged messages
    cannot push a signer's counter ahead, lock the genuine one out or evict its epoch. Epoch
    state is bounded (module docstring: expiry after the timestamp window, at most MAX_EPOCHS
    per signer and topic, eviction floor). Thread-safe.
    """

    def __init__(self, registry: Registry, *, max_age_s: float = 30.0, max_skew_s: float = 5.0,
                 window: int = 1024, clock: Callable[[], int] = time.time_ns,
                 refresh: Callable[[], None] | None = None,
                 max_epochs: int = MAX_EPOCHS) -> None:
        self.registry = registry
        self.max_age_ns = int(max_age_s * 1e9)
        self.max_skew_ns = int(max_skew_s * 1e9)
        self.window = max(0, int(window))
        self.max_epochs = max(1, int(max_epochs))
        self._clock = clock
        self._refresh = refresh
        self._lock = threading.Lock()
        self._slots: dict[tuple[str, str], _Slot] = {}

    def verify(self, msg, topic: str, allowed: str | Collection[str] | None) -> Verdict:
        """Check ``msg`` as received on ``topic``; ``allowed``: the signer id(s) it may come
        from (None: any registered signer)."""
        try:
            auth = msg.auth
            signer = str(auth.signer_id)
            signature = bytes(auth.signature)
            counter, stamp, version = int(auth.counter), int(auth.stamp_ns), int(auth.key_version)
            epoch = int(auth.epoch)
        except (AttributeError, TypeError, ValueError) as exc:
            return Verdict(False, "malformed", detail=str(exc))
        if not signer or not signature:
            return Verdict(False, "unsigned", signer)
        if len(signature) != SIGNATURE_BYTES:
            return Verdict(False, "malformed", signer, f"signature of {len(signature)} bytes")
        if allowed is not None:
            expected = {allowed} if isinstance(allowed, str) else set(allowed)
            if signer not in expected:
                return Verdict(False, "wrong_signer", signer,
                               f"expected {' or '.join(sorted(expected))}")
        if self._refresh is not None:
            self._refresh()
        key = self.registry.key(signer, version)
        if key is None:
            return Verdict(False, "unknown_signer", signer, f"key version {version}")
        now = int(self._clock())
        if stamp > now + self.max_skew_ns:
            return Verdict(False, "future", signer, f"{(stamp - now) / 1e9:.1f} s ahead")
        if stamp < now - self.max_age_ns:
            return Verdict(False, "stale", signer, f"{(now - stamp) / 1e9:.1f} s old")
        slot_key = (signer, topic)
        with self._lock:      # cheap refusal of replays before the signature check
            why = self._stale_reason(self._slots.get(slot_key), epoch, counter, stamp)
        if why:
            return Verdict(False, "replay", signer, why)
        try:
            key.verify(signature, canonical_bytes(msg, topic))
        except InvalidSignature:
            return Verdict(False, "bad_signature", signer)
        with self._lock:
            slot = self._slots.setdefault(slot_key, _Slot())
            why = self._stale_reason(slot, epoch, counter, stamp)   # a concurrent copy won?
            if why:
                return Verdict(False, "replay", signer, why)
            self._remember(slot, epoch, counter, stamp, now)
        return Verdict(True, "ok", signer)

    def epochs(self, signer: str, topic: str) -> list[int]:
        """The epochs kept for (signer, topic), oldest newest message first (tests, logs)."""
        with self._lock:
            slot = self._slots.get((signer, topic))
            if slot is None:
                return []
            return sorted(slot.epochs, key=lambda e: slot.epochs[e].newest_ns)

    def _stale_reason(self, slot: _Slot | None, epoch: int, counter: int, stamp: int) -> str:
        """Why (epoch, counter, stamp) is not fresh in ``slot``; "" when it is."""
        if slot is None:
            return ""
        state = slot.epochs.get(epoch)
        floor = state.floor_ns if state is not None else slot.floor_ns
        if stamp <= floor:
            return f"epoch {epoch:#x}: signed before an evicted epoch's newest message"
        if state is None or counter > state.highest:
            return ""
        if counter > state.highest - self.window and counter not in state.seen:
            return ""
        return f"counter {counter} of epoch {epoch:#x}"

    def _remember(self, slot: _Slot, epoch: int, counter: int, stamp: int, now: int) -> None:
        state = slot.epochs.get(epoch)
        if state is None:
            horizon = now - self.max_age_ns - self.max_skew_ns
            for old in [e for e, s in slot.epochs.items() if s.newest_ns < horizon]:
                del slot.epochs[old]          # all its messages are stale by now
            if len(slot.epochs) >= self.max_epochs:
                oldest = min(slot.epochs, key=lambda e: slot.epochs[e].newest_ns)
                slot.floor_ns = max(slot.floor_ns, slot.epochs.pop(oldest).newest_ns)
            state = slot.epochs[epoch] = _Freshness(floor_ns=slot.floor_ns)
        state.seen.add(counter)
        state.highest = max(state.highest, counter)
        state.newest_ns = max(state.newest_ns, stamp)
        if len(state.seen) > 2 * self.window + 8:   # counters below the window need no memory
            floor = state.highest - self.window
            state.seen = {c for c in state.seen if c > floor}


def generate_key() -> Ed25519PrivateKey:
    """A new Ed25519 private key."""
    return Ed25519PrivateKey.generate()


def registry_of(signers: Iterable[Signer]) -> Registry:
    """A registry of the signers' public keys (tests, benchmarks)."""
    registry = Registry()
    for signer in signers:
        registry.add(signer.signer_id, signer.key_version, signer.public_key)
    return registry
