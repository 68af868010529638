"""QoS profiles of every topic of the system, one per topic, used by both ends.

* Protocol messages (requests, offers, confirmations, acks): RELIABLE + VOLATILE, KEEP_LAST 50.
  Reliable because a lost message costs a whole bidding round; volatile because a robot that
  joins late must not act on old requests or awards (they are stale by then, and every message
  is tagged with its request id and sequence anyway); depth 50 absorbs a burst of offers from a
  large fleet and several concurrent requests without dropping any.
* Robot state: RELIABLE + TRANSIENT_LOCAL, depth 1. Late joiners (simulator, trial runner,
  ``ros2 topic echo``) must see the robot's current plan at once; only the latest matters.
* World state: RELIABLE + TRANSIENT_LOCAL, depth 1, for the same reason (a robot or detector
  that starts after the simulator gets the current ground truth at once). ``WORLD_READER_QOS``
  (best effort) was tried for robots and detectors so that a SIGKILLed reader cannot hold up
  the simulator (seen in the fault benchmark), but a best-effort reader missed single
  messages in the tests; it is kept for readers that may die abruptly and is not used yet.
* Conflicts: RELIABLE + VOLATILE, depth 10. The detector re-reports a persisting conflict under a
  stable id, so old reports are worthless to a late joiner.
* Camera image and info: RELIABLE + VOLATILE, depth 2: the detector processes the newest frames;
  reliable so that a trial step's frame is not lost on loopback.
* Clock: RELIABLE + VOLATILE, depth 1.
* Events: RELIABLE + VOLATILE, depth 100 (a JSON log line per protocol step, for observers).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def _profile(depth: int, durability: DurabilityPolicy,
             reliability: ReliabilityPolicy = ReliabilityPolicy.RELIABLE) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


PROTOCOL_QOS = _profile(50, DurabilityPolicy.VOLATILE)
STATE_QOS = _profile(1, DurabilityPolicy.TRANSIENT_LOCAL)
WORLD_QOS = _profile(1, DurabilityPolicy.TRANSIENT_LOCAL)
WORLD_READER_QOS = _profile(1, DurabilityPolicy.VOLATILE, ReliabilityPolicy.BEST_EFFORT)
CONFLICT_QOS = _profile(10, DurabilityPolicy.VOLATILE)
CAMERA_QOS = _profile(2, DurabilityPolicy.VOLATILE)
CLOCK_QOS = _profile(1, DurabilityPolicy.VOLATILE)
EVENTS_QOS = _profile(100, DurabilityPolicy.VOLATILE)
DIAGNOSTICS_QOS = _profile(10, DurabilityPolicy.VOLATILE)
