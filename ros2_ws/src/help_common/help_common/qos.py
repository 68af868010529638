"""QoS profiles of the help protocol, chosen on purpose (see docs/protocol.md).

* Protocol messages (requests, offers, confirmations, acks): RELIABLE + VOLATILE, KEEP_LAST 50.
  Reliable because a lost message costs a whole bidding round; volatile because a robot that
  joins late must not act on old requests or awards (they are stale by then, and every message
  is tagged with its request id and sequence anyway); depth 50 absorbs a burst of offers from a
  large fleet and several concurrent requests without dropping any.
* Robot state: RELIABLE + TRANSIENT_LOCAL, depth 1. Late joiners (simulator, trial runner,
  ``ros2 topic echo``) must see the robot's current plan at once; only the latest matters.
* Conflicts: RELIABLE + VOLATILE, depth 10. The detector re-reports a persisting conflict under a
  stable id, so old reports are worthless to a late joiner.
* World state subscription: BEST_EFFORT, depth 1. A high-rate ground-truth stream where only the
  newest sample matters; a best-effort reader matches the simulator whatever reliability and
  durability it publishes with.
* Events: RELIABLE + VOLATILE, depth 100 (a JSON log line per protocol step, for observers).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

PROTOCOL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=50,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
)
STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
CONFLICT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
)
WORLD_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
)
EVENTS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
)
