"""Token buckets and per-sender limiters on a fake clock."""

from __future__ import annotations

import pytest

from help_common.rate_limit import KeyedLimiter, TokenBucket


def test_bucket_allows_a_burst_then_the_rate():
    bucket = TokenBucket(rate=2.0, burst=3)
    assert [bucket.allow(0.0) for _ in range(4)] == [True, True, True, False]
    assert not bucket.allow(0.2)                 # 0.4 tokens: not yet
    assert bucket.allow(0.5)                     # 1.0 token after 0.5 s at 2/s
    assert not bucket.allow(0.5)
    assert bucket.allow(100.0) and bucket.available(100.0) == pytest.approx(2.0)   # capped


def test_bucket_survives_a_clock_that_steps_back():
    bucket = TokenBucket(rate=1.0, burst=1)
    assert bucket.allow(10.0)
    assert not bucket.allow(5.0)                 # no refill from a backwards step
    assert bucket.allow(6.0)


@pytest.mark.parametrize("rate, burst", [(-1.0, 1), (1.0, 0), (float("nan"), 1)])
def test_bad_bucket_values_are_refused(rate, burst):
    with pytest.raises(ValueError):
        TokenBucket(rate, burst)
    with pytest.raises(ValueError):
        KeyedLimiter(rate, burst)


def test_keyed_limiter_limits_each_sender_on_its_own():
    limiter = KeyedLimiter(rate=1.0, burst=2)
    assert [limiter.allow("flood", 0.0) for _ in range(5)] == [True, True, False, False, False]
    assert limiter.allow("genuine", 0.0)         # another sender is not affected
    assert (limiter.allowed, limiter.limited) == (3, 3)
    assert limiter.allow("flood", 1.0)


def test_keyed_limiter_is_bounded_in_memory():
    limiter = KeyedLimiter(rate=1.0, burst=1, max_keys=8)
    for i in range(1000):
        limiter.allow(f"sender_{i}", 0.0)
    assert len(limiter) == 8
    limiter.clear()
    assert len(limiter) == 0
