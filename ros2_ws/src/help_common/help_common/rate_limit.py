"""Per-sender rate limits as plain values on an injected clock (no rclpy, no threads).

Why: a signed message is not a harmless one. A compromised robot holds a valid key and can
flood the fleet with well-formed requests; every receiver must bound what one sender can make
it do. ``TokenBucket`` is the classic rate + burst limit; ``KeyedLimiter`` keeps one bucket per
sender id, bounded in memory (least recently seen senders forgotten first, which only ever
gives a forgotten sender a fresh, full bucket). Time is a number passed in (seconds on a
monotonic clock), so the rules are tested with a fake clock.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass


@dataclass
class TokenBucket:
    """``burst`` tokens at most, refilled at ``rate`` per second; each event takes one."""

    rate: float
    burst: float
    tokens: float = math.nan
    stamp: float = -math.inf

    def __post_init__(self) -> None:
        if not self.rate >= 0 or not self.burst >= 1:
            raise ValueError(f"need rate >= 0 and burst >= 1, got {self.rate!r}, {self.burst!r}")
        if math.isnan(self.tokens):
            self.tokens = float(self.burst)

    def _refill(self, now: float) -> None:
        if self.stamp == -math.inf or now < self.stamp:   # first use, or a clock step back
            self.stamp = now
            return
        self.tokens = min(float(self.burst), self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now

    def allow(self, now: float, cost: float = 1.0) -> bool:
        """Take ``cost`` tokens if there are that many (True), else take none (False)."""
        self._refill(now)
        if self.tokens + 1e-9 >= cost:
            self.tokens -= cost
            return True
        return False

    def available(self, now: float) -> float:
        self._refill(now)
        return self.tokens


class KeyedLimiter:
    """One ``TokenBucket`` per key (a sender id), at most ``max_keys`` of them."""

    def __init__(self, rate: float, burst: float, max_keys: int = 256) -> None:
        TokenBucket(rate, burst)                      # checks the values once, up front
        self.rate = float(rate)
        self.burst = float(burst)
        self.max_keys = max(1, int(max_keys))
        self._buckets: OrderedDict[str, TokenBucket] = OrderedDict()
        self.allowed = 0
        self.limited = 0

    def __len__(self) -> int:
        return len(self._buckets)

    def allow(self, key: str, now: float) -> bool:
        """Whether ``key`` may do one more thing now (counted either way)."""
        bucket = self._buckets.pop(key, None)
        if bucket is None:
            bucket = TokenBucket(self.rate, self.burst)
        self._buckets[key] = bucket
        while len(self._buckets) > self.max_keys:
            self._buckets.popitem(last=False)
        ok = bucket.allow(now)
        if ok:
            self.allowed += 1
        else:
            self.limited += 1
        return ok

    def clear(self) -> None:
        self._buckets.clear()
