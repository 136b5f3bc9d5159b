"""Statistics of a study: per-condition means with confidence intervals, paired comparisons and
rankings with their confidence (pure numpy/scipy).

* **Condition summary**: mean, 95 % confidence interval ``mean +- t(0.975, n-1) s / sqrt(n)``
  (Student's t) and ``n`` of one metric over the runs of one condition.
* **Paired comparison** of two levels ``a`` and ``b`` of a factor (say two robot laws): the
  differences ``metric(a) - metric(b)`` over the blocks both were run on (the same subject and
  seed), their mean, 95 % interval, the paired t-test's two-sided p-value and the fraction of
  blocks in which ``a`` had the lower value ("for how many humans does law A beat law B").
  Pairing removes the between-subject spread that an unpaired comparison would leave in.
* **Ranking** of the levels by mean (lower is better: every ranked metric is an error) and its
  confidence: the fraction of bootstrap resamples of the blocks (with replacement, seeded) that
  give the same order.  Levels with exactly equal means are tied (``a = b``, not ``a < b``): a
  factor that does not change the metric, say a grid over a parameter the law ignores, gives
  equal values on every block, and "the same order" then means equal again in the resample.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import special as _sp  # Student's t without scipy.stats' 1-2 s import

#: Coverage of every interval.
CONFIDENCE = 0.95

#: Bootstrap resamples for a ranking's confidence.
BOOTSTRAP_RESAMPLES = 2000


@dataclass(frozen=True)
class Interval:
    """Mean and confidence interval of a sample.

    Attributes:
        n: Number of finite values.
        mean: Their mean (NaN for none).
        low / high: The 95 % interval (NaN for fewer than 2 values).
        sd: Sample standard deviation (ddof 1).
    """

    n: int
    mean: float
    low: float
    high: float
    sd: float


def mean_ci(values: Sequence[float] | np.ndarray, confidence: float = CONFIDENCE) -> Interval:
    """Mean and Student-t confidence interval of the finite ``values``."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return Interval(0, math.nan, math.nan, math.nan, math.nan)
    mean = float(np.mean(x))
    if n < 2:
        return Interval(1, mean, math.nan, math.nan, math.nan)
    sd = float(np.std(x, ddof=1))
    half = float(_sp.stdtrit(n - 1, 0.5 + confidence / 2.0)) * sd / math.sqrt(n)
    return Interval(n, mean, mean - half, mean + half, sd)


@dataclass(frozen=True)
class Paired:
    """A paired comparison of ``a`` against ``b`` (differences ``a - b``).

    Attributes:
        a / b: The two levels.
        diff: Mean and interval of the differences.
        p_value: Two-sided paired t-test (NaN for fewer than 2 pairs or no spread).
        a_better: Fraction of pairs in which ``a`` is lower than ``b``.
    """

    a: str
    b: str
    diff: Interval
    p_value: float
    a_better: float


def paired(
    a_name: str,
    a: Mapping[Any, float],
    b_name: str,
    b: Mapping[Any, float],
    confidence: float = CONFIDENCE,
) -> Paired:
    """Compare ``a`` and ``b``, each a mapping block -> value, on the blocks both have."""
    keys = [k for k in a if k in b and math.isfinite(a[k]) and math.isfinite(b[k])]
    d = np.array([a[k] - b[k] for k in keys], dtype=float)
    ci = mean_ci(d, confidence)
    p = math.nan
    if d.size >= 2 and float(np.std(d)) > 0.0:
        t = ci.mean / (ci.sd / math.sqrt(d.size))
        p = float(2.0 * _sp.stdtr(d.size - 1, -abs(t)))
    better = float(np.mean(d < 0.0)) if d.size else math.nan
    return Paired(a_name, b_name, ci, p, better)


@dataclass(frozen=True)
class Ranking:
    """Levels ordered by mean (best, i.e. lowest, first) and how sure the order is.

    Attributes:
        order: Level names, lowest mean first.
        means: Their means, in that order.
        confidence: Fraction of bootstrap resamples of the blocks with the same order, every
            ``<`` still strict and every ``=`` still exactly equal (1 for one level; NaN for
            fewer than 2 blocks, which no resampling can judge).
        blocks: Number of blocks every level was run on.
        tied: ``tied[i]``: level ``i + 1`` has exactly the mean of level ``i`` (one entry fewer
            than ``order``).  Tied levels are listed by name, so the same tie reads the same
            whatever order the levels came in.  Only identical values tie reliably: equal means
            of different values can differ in the last bit with the order of summation.
    """

    order: tuple[str, ...]
    means: tuple[float, ...]
    confidence: float
    blocks: int
    tied: tuple[bool, ...]

    @property
    def text(self) -> str:
        """The order as a line, ``a < b = c`` (``=`` between tied levels)."""
        if not self.order:
            return ""
        out = [self.order[0]]
        for name, tie in zip(self.order[1:], self.tied, strict=True):
            out += ["=" if tie else "<", name]
        return " ".join(out)

    def strictly_before(self) -> set[tuple[str, str]]:
        """Pairs ``(a, b)`` with ``a`` ranked strictly before ``b`` (tied pairs are in neither
        order): two rankings flip where one has ``(a, b)`` and the other ``(b, a)``."""
        rank, r = {}, 0
        for i, name in enumerate(self.order):
            r += 1 if i and not self.tied[i - 1] else 0
            rank[name] = r
        return {(a, b) for a in rank for b in rank if rank[a] < rank[b]}


def ranking(
    by_level: Mapping[str, Mapping[Any, float]],
    *,
    seed: int = 0,
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> Ranking:
    """Rank levels on the blocks all of them have (paired), with a bootstrap confidence.

    Args:
        by_level: Level name -> (block -> value).
        seed: Seed of the bootstrap's generator (the result is deterministic).
        resamples: Bootstrap resamples.
    """
    names = list(by_level)
    common = [
        k
        for k in (by_level[names[0]] if names else {})
        if all(k in by_level[n] and math.isfinite(by_level[n][k]) for n in names)
    ]
    if not names or not common:
        none = (False,) * max(0, len(names) - 1)
        return Ranking(tuple(names), tuple(math.nan for _ in names), math.nan, 0, none)
    table = np.array([[by_level[n][k] for k in common] for n in names])  # levels x blocks
    means = table.mean(axis=1)
    # Lowest mean first; tied levels by name, so the same tie reads the same whatever order the
    # levels came in.
    order = np.array(sorted(range(len(names)), key=lambda i: (means[i], names[i])), dtype=int)
    tied = np.diff(means[order]) == 0.0
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(common), size=(resamples, len(common)))
    boot = table[:, idx].mean(axis=2)  # levels x resamples
    steps = np.diff(boot[order, :], axis=0)  # (levels - 1) x resamples
    # A resample keeps the order when every strict step stays strict and every tie stays a tie.
    kept = np.where(tied[:, None], steps == 0.0, steps > 0.0)
    same = np.all(kept, axis=0) if len(names) > 1 else None
    if same is None:
        conf = 1.0  # one level: one order
    elif len(common) < 2:
        conf = math.nan  # every resample of one block is that block: no evidence either way
    else:
        conf = float(np.mean(same))
    return Ranking(
        tuple(names[i] for i in order),
        tuple(float(means[i]) for i in order),
        conf,
        len(common),
        tuple(bool(t) for t in tied),
    )
