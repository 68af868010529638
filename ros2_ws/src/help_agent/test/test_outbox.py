"""The robot node's outbox on a fake clock with fake publishers (no ROS)."""

from __future__ import annotations

from dataclasses import dataclass

from help_agent.outbox import HOLD, Deliver, Outbox, Undeliverable


class FakePub:
    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.readers = 0

    def get_subscription_count(self) -> int:
        return self.readers


@dataclass
class Msg:
    request_id: str


class Offer(Msg):
    pass


def _outbox(**kwargs):
    made: dict[str, FakePub] = {}
    destroyed: list[str] = []

    def make(topic, msg_type):
        made[topic] = FakePub(topic)
        return made[topic]

    box = Outbox(make, lambda pub: destroyed.append(pub.topic), **kwargs)
    return box, made, destroyed


def test_message_to_a_topic_with_a_reader_goes_out_at_once():
    box, made, _ = _outbox()
    pub = box.publisher("/a/help/offers", Offer)
    pub.readers = 1
    msg = Offer("r-1")
    assert box.send("/a/help/offers", Offer, msg, 0.0) == [Deliver(pub, msg)]
    assert box.held == 0 and list(made) == ["/a/help/offers"]      # publisher made once


def test_held_message_goes_out_once_a_reader_appears_in_order():
    box, made, _ = _outbox()
    first, second = Offer("r-1"), Offer("r-2")
    assert box.send("/a/help/offers", Offer, first, 0.0) == []
    assert box.send("/a/help/offers", Offer, second, 1.0) == []
    assert box.held == 2
    assert box.flush(2.0) == [] and box.held == 2                  # still no reader
    made["/a/help/offers"].readers = 1
    pub = made["/a/help/offers"]
    assert box.flush(2.5) == [Deliver(pub, first), Deliver(pub, second)]
    assert box.held == 0 and box.flush(3.0) == []                  # sent once


def test_held_message_is_undeliverable_exactly_at_its_hold():
    box, _, _ = _outbox(hold=3.0)
    box.send("/a/help/acks", Msg, Msg("r-9"), 10.0)
    assert box.flush(12.999) == [] and box.held == 1
    out = box.flush(13.0)
    assert out == [Undeliverable("/a/help/acks", "Msg", "r-9")]
    assert out[0].event() == {"topic": "/a/help/acks", "type": "Msg", "request_id": "r-9"}
    assert box.held == 0


def test_outbox_bound_is_respected():
    box, _, _ = _outbox(max_held=2)
    assert box.send("/a/help/offers", Offer, Offer("r-1"), 0.0) == []
    assert box.send("/b/help/offers", Offer, Offer("r-2"), 0.0) == []
    out = box.send("/c/help/offers", Offer, Offer("r-3"), 0.0)
    assert out == [Undeliverable("/c/help/offers", "Offer", "r-3", "outbox full")]
    assert out[0].event()["why"] == "outbox full"
    assert box.held == 2


def test_message_without_a_request_id_is_reported_with_an_empty_one():
    box, _, _ = _outbox(max_held=0)
    out = box.send("/a/help/offers", object, object(), 0.0)
    assert out == [Undeliverable("/a/help/offers", "object", "", "outbox full")]


def test_publisher_cache_evicts_the_least_recently_used():
    box, _, destroyed = _outbox(max_publishers=2)
    box.publisher("/a", Msg)
    box.publisher("/b", Msg)
    box.publisher("/a", Msg)                                       # /b is now the oldest
    box.publisher("/c", Msg)
    assert destroyed == ["/b"] and box.topics == ["/a", "/c"]


def test_publisher_with_held_messages_is_never_evicted():
    box, made, destroyed = _outbox(max_publishers=2)
    box.send("/a", Msg, Msg("r-1"), 0.0)                           # held: /a has no reader
    box.publisher("/b", Msg)
    box.publisher("/c", Msg)
    assert destroyed == ["/b"] and box.topics == ["/a", "/c"]
    made["/a"].readers = 1
    assert box.flush(1.0) == [Deliver(made["/a"], Msg("r-1"))]     # still there to send


def test_cache_grows_past_its_bound_rather_than_drop_held_messages():
    box, _, destroyed = _outbox(max_publishers=1)
    box.send("/a", Msg, Msg("r-1"), 0.0)
    box.send("/b", Msg, Msg("r-2"), 0.0)
    assert destroyed == [] and box.topics == ["/a", "/b"]
    assert box.flush(HOLD) == [Undeliverable("/a", "Msg", "r-1"),
                               Undeliverable("/b", "Msg", "r-2")]
    box.publisher("/c", Msg)                                       # now they may go
    assert destroyed == ["/a", "/b"] and box.topics == ["/c"]
