"""Messages to other robots' inboxes: publisher cache and held messages (no rclpy).

A robot sends offers, confirmations and acks to ``/<robot>/help/...``, each its own topic.
A message sent before the topic's first reader matched would be lost (the protocol QoS is
volatile), so the outbox holds it until a reader appears, for ``hold`` seconds at most, and
reports it ``undeliverable`` after that. Bounds: ``max_held`` held messages (one more is
undeliverable at once, "outbox full") and ``max_publishers`` cached publishers, least recently
used evicted first, never one that still holds messages nor the one in use.

The node makes and destroys the publishers (``make(topic, msg_type)`` / ``destroy(pub)``,
through its signing hook) and does the actual ``publish``: ``send`` and ``flush`` return, in
order, ``Deliver`` (publish this now) and ``Undeliverable`` (log it). A publisher here is any
object with ``get_subscription_count()``.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

HOLD = 3.0              # how long a message waits for its topic's first reader (s)
MAX_HELD = 256          # messages waiting for a reader at most
MAX_PUBLISHERS = 96     # publishers to other robots' inboxes (LRU, 3 per peer)


@dataclass(frozen=True)
class Deliver:
    """Publish ``msg`` on ``publisher`` now."""

    publisher: Any
    msg: Any


@dataclass(frozen=True)
class Undeliverable:
    """A message that could not be delivered: the ``undeliverable`` event's fields."""

    topic: str
    type: str
    request_id: str
    why: str = ""

    def event(self) -> dict[str, str]:
        data = {"topic": self.topic, "type": self.type, "request_id": self.request_id}
        if self.why:
            data["why"] = self.why
        return data


@dataclass
class _Held:
    deadline: float
    topic: str
    msg: Any


Out = Deliver | Undeliverable


class Outbox:
    """Publisher cache and held messages for the inbox topics of the other robots."""

    def __init__(self, make: Callable[[str, type], Any], destroy: Callable[[Any], None], *,
                 hold: float = HOLD, max_held: int = MAX_HELD,
                 max_publishers: int = MAX_PUBLISHERS) -> None:
        self._make = make
        self._destroy = destroy
        self.hold = hold
        self.max_held = max_held
        self.max_publishers = max_publishers
        self._pubs: OrderedDict[str, Any] = OrderedDict()
        self._held: list[_Held] = []

    @property
    def held(self) -> int:
        """Messages waiting for a reader."""
        return len(self._held)

    @property
    def topics(self) -> list[str]:
        """Topics with a cached publisher, least recently used first."""
        return list(self._pubs)

    def publisher(self, topic: str, msg_type: type) -> Any:
        """The publisher of ``topic`` (made on first use; the least recently used one without
        held messages is destroyed when the cache is full)."""
        pub = self._pubs.get(topic)
        if pub is None:
            pub = self._make(topic, msg_type)
            self._pubs[topic] = pub
        self._pubs.move_to_end(topic)
        held = {h.topic for h in self._held}
        while len(self._pubs) > self.max_publishers:
            old = next((t for t in self._pubs if t not in held and t != topic), None)
            if old is None:
                break
            self._destroy(self._pubs.pop(old))
        return pub

    def send(self, topic: str, msg_type: type, msg: Any, now: float) -> list[Out]:
        """Deliver ``msg`` now if ``topic`` has a reader, else hold it (or refuse: full)."""
        pub = self.publisher(topic, msg_type)
        if pub.get_subscription_count() > 0:
            return [Deliver(pub, msg)]
        if len(self._held) < self.max_held:
            self._held.append(_Held(now + self.hold, topic, msg))
            return []
        return [Undeliverable(topic, msg_type.__name__, getattr(msg, "request_id", ""),
                              "outbox full")]

    def flush(self, now: float) -> list[Out]:
        """Held messages whose topic has a reader now go out; those past their hold are
        undeliverable; the others wait on. Order is kept."""
        out: list[Out] = []
        keep = []
        for held in self._held:
            pub = self._pubs.get(held.topic)
            if pub is not None and pub.get_subscription_count() > 0:
                out.append(Deliver(pub, held.msg))
            elif pub is not None and now < held.deadline:
                keep.append(held)
            else:
                out.append(Undeliverable(held.topic, type(held.msg).__name__,
                                         getattr(held.msg, "request_id", "")))
        self._held = keep
        return out
