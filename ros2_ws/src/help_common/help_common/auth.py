"""Signed fleet messages: who sent it, is it fresh, was it changed on the way.

The PyPI Fast DDS has no DDS Security, so any process on the domain can publish anything. Every
protocol and state message therefore carries a ``help_msgs/Auth`` block: the signer's key id
and key version, a per-signer counter, a wall-clock timestamp and an Ed25519 signature over the
message's *canonical bytes*::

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
* the counter is fresh for that signer on that topic: above the highest one seen, or an unseen
  one within the last ``window`` values (messages of one writer can be reordered only in
  small steps; a replayed one has been seen).

Plain Python, no node: ``secure_io`` wraps it for publishers and subscriptions.
"""

from __future__ import annotations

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


def detector_id(robot_id: str) -> str:
    """Key id of a robot's conflict detector (``.`` cannot occur in a robot id)."""
    return f"{robot_id}{_DETECTOR_SUFFIX}"


def check_mode(mode: str) -> str:
    """A valid auth mode, lower-cased; ValueError otherwise."""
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

    The counter starts at the wall clock in nanoseconds and counts up by one per message, so a
    restarted signer continues above everything it sent before (it would have to send more
    than one message per nanosecond of downtime to catch up with itself) without a counter
    file to keep safe.
    """

    def __init__(self, signer_id: str, private_key: Ed25519PrivateKey, key_version: int = 1,
                 clock: Callable[[], int] = time.time_ns) -> None:
        self.signer_id = signer_id
        self.key_version = int(key_version)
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
    highest: int = -1
    seen: set[int] = field(default_factory=set)


class Verifier:
    """Checks signed messages against a registry and remembers counters per (signer, topic).

    Counter state is updated only after the signature checked, so forged messages cannot push a
    signer's counter ahead and lock the genuine one out. Thread-safe.
    """

    def __init__(self, registry: Registry, *, max_age_s: float = 30.0, max_skew_s: float = 5.0,
                 window: int = 1024, clock: Callable[[], int] = time.time_ns,
                 refresh: Callable[[], None] | None = None) -> None:
        self.registry = registry
        self.max_age_ns = int(max_age_s * 1e9)
        self.max_skew_ns = int(max_skew_s * 1e9)
        self.window = max(0, int(window))
        self._clock = clock
        self._refresh = refresh
        self._lock = threading.Lock()
        self._fresh: dict[tuple[str, str], _Freshness] = {}

    def verify(self, msg, topic: str, allowed: str | Collection[str] | None) -> Verdict:
        """Check ``msg`` as received on ``topic``; ``allowed``: the signer id(s) it may come
        from (None: any registered signer)."""
        try:
            auth = msg.auth
            signer = str(auth.signer_id)
            signature = bytes(auth.signature)
            counter, stamp, version = int(auth.counter), int(auth.stamp_ns), int(auth.key_version)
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
        slot = (signer, topic)
        with self._lock:
            if not self._is_fresh(self._fresh.get(slot), counter):
                return Verdict(False, "replay", signer, f"counter {counter}")
        try:
            key.verify(signature, canonical_bytes(msg, topic))
        except InvalidSignature:
            return Verdict(False, "bad_signature", signer)
        with self._lock:
            state = self._fresh.setdefault(slot, _Freshness())
            if not self._is_fresh(state, counter):   # a concurrent copy won the race
                return Verdict(False, "replay", signer, f"counter {counter}")
            self._remember(state, counter)
        return Verdict(True, "ok", signer)

    def _is_fresh(self, state: _Freshness | None, counter: int) -> bool:
        if state is None or counter > state.highest:
            return True
        return counter > state.highest - self.window and counter not in state.seen

    def _remember(self, state: _Freshness, counter: int) -> None:
        state.seen.add(counter)
        state.highest = max(state.highest, counter)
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
