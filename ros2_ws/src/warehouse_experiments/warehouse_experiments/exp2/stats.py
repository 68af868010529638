"""Statistics of Experiment 2: gains under both formulas, per-trial ratios, bootstrap intervals.

Plain Python (no numpy needed). Every figure is a statistic of per-trial pairs
``(o_t, h_t)`` = (added time of ``optimal``, added time of a heuristic) in trial ``t``; its 95%
interval is the percentile bootstrap over trials (trials resampled with replacement, the
statistic recomputed on each resample, ``resamples`` times, seeded so that a rerun gives the
same interval; the same resamples serve every statistic over the same number of trials).

The paper reports "efficiency gains" (26% over H1, 40% over H2) without saying relative to what,
so three readings are given side by side:

* ``gain_h``: (mean h - mean o) / mean h  -- the saving as a share of the heuristic's time;
* ``gain_o``: (mean h - mean o) / mean o  -- the heuristic's excess over the optimum;
* ``ratio``: mean over trials of (h_t - o_t) / h_t (a trial with h_t = 0 counts 0).
"""

from __future__ import annotations

import functools
import math
import random
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass

Pair = tuple[float, float]
DEFAULT_RESAMPLES = 2000
DEFAULT_SEED = 20240514


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its bootstrap 95% interval (``nan`` when undefined)."""

    value: float
    low: float
    high: float
    n: int

    def fmt(self, percent: bool = False, digits: int = 1) -> str:
        """``'26% [19%, 33%]'`` or ``'28.2 [26.1, 30.3]'``; ``'—'`` when undefined."""
        if math.isnan(self.value):
            return "—"
        if percent:
            return (f"{self.value * 100:.0f}% [{self.low * 100:.0f}%, "
                    f"{self.high * 100:.0f}%]")
        return f"{self.value:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"

    def as_dict(self) -> dict[str, float]:
        return {"value": self.value, "low": self.low, "high": self.high, "n": self.n}


def percentile(sorted_values: Sequence[float], q: float) -> float:
    """Linear-interpolated percentile (0 <= q <= 1) of already sorted values."""
    if not sorted_values:
        return math.nan
    pos = q * (len(sorted_values) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(sorted_values) - 1)
    frac = pos - lo
    return sorted_values[lo] * (1 - frac) + sorted_values[hi] * frac


def bootstrap(
    items: Sequence,
    statistic: Callable[[Sequence], float],
    *,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = DEFAULT_SEED,
    level: float = 0.95,
) -> Estimate:
    """``statistic(items)`` with its percentile-bootstrap interval over ``items``."""
    n = len(items)
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    value = statistic(items)
    values = []
    for picks in _resample_indices(n, resamples, seed):
        v = statistic([items[i] for i in picks])
        if not math.isnan(v):
            values.append(v)
    values.sort()
    alpha = (1.0 - level) / 2
    return Estimate(value, percentile(values, alpha), percentile(values, 1 - alpha), n)


@functools.lru_cache(maxsize=16)
def _resample_indices(n: int, resamples: int, seed: int) -> tuple[tuple[int, ...], ...]:
    """The bootstrap's resamples (index lists), the same for every statistic over n items."""
    rng = random.Random(seed)
    return tuple(tuple(rng.randrange(n) for _ in range(n)) for _ in range(resamples))


def mean(values: Sequence[float]) -> float:
    return statistics.fmean(values) if values else math.nan


def gain_h(pairs: Sequence[Pair]) -> float:
    """(mean h - mean o) / mean h."""
    mh = mean([h for _, h in pairs])
    mo = mean([o for o, _ in pairs])
    return (mh - mo) / mh if mh and not math.isnan(mh) else math.nan


def gain_o(pairs: Sequence[Pair]) -> float:
    """(mean h - mean o) / mean o."""
    mh = mean([h for _, h in pairs])
    mo = mean([o for o, _ in pairs])
    return (mh - mo) / mo if mo and not math.isnan(mo) else math.nan


def ratio(pairs: Sequence[Pair]) -> float:
    """Mean of per-trial (h_t - o_t) / h_t (0 where h_t = 0, which forces o_t = 0)."""
    return mean([(h - o) / h if h else 0.0 for o, h in pairs])


def mean_of(index: int) -> Callable[[Sequence[Sequence[float]]], float]:
    """Statistic: the mean of component ``index`` of each item."""
    return lambda items: mean([item[index] for item in items])
