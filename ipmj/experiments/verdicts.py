"""Deciding one comparison "a is better than b in an index": holds, does not hold, inconclusive.

The rule (docs/design.md, "Judging a claim"), for a claimed direction "a's index is smaller
than b's" (faster settling, less overshoot):

- **Outcome of a run.** A run that settled has its index; a run that fell, diverged or
  completed without settling has the outcome **never** (``math.inf``) in every index: the
  worst value there is, whichever side it is on, so a rival that falls while the hybrid
  settles counts for the hybrid exactly as the hybrid falling counts against it. A run that
  could not be made (an error, a missing run) has no outcome (None): no evidence either way.
- **Paired differences.** Seed ``s`` of ``a`` is paired with seed ``s`` of ``b`` (the same
  noise realisation); ``d_s = a_s - b_s``, with ``d = -inf`` where only ``b`` never settled,
  ``+inf`` where only ``a`` never did, and ``0`` (a tie) where neither did.
- **Noise (K seeds).** Where every ``d_s`` is finite: the 95% Student-t interval of the mean
  difference. Where some are infinite the mean does not exist: the distribution-free 95%
  interval of the *median* difference from order statistics (the sign test's interval,
  ``[d_(k), d_(n+1-k)]`` with the largest ``k`` whose two-sided binomial coverage is at least
  95%); a fall is then simply the most extreme rank. It needs at least 6 pairs.
- **No noise (one run each).** The difference itself, against a stated resolution
  (``RESOLUTION``: 2 control ticks for times, 0.1 percentage point for overshoot): a
  difference no larger than it decides nothing.
- **Verdict.** ``holds`` where the interval (or the difference, beyond the resolution) lies
  entirely below 0, ``does not hold`` where it lies entirely above 0, ``inconclusive``
  otherwise (an interval across 0, a tie, too few seeds, a run that could not be made).
- **Magnitude.** Beside the direction: our ratio ``a/b`` (noise: the ratio of the means,
  with the interval ``1 + [low, high] / mean(b)`` of the mean difference, clipped at 0; only
  where every pair has both numbers) against the paper's ratio ``r``, and a verdict of its
  own (``decide_magnitude``): the same test of "``a`` smaller than ``r b``", on the pairs
  ``(a_s, r b_s)``. ``reached`` where it holds (our improvement is at least the paper's: the
  interval, or the difference beyond the resolution, lies below ``r b``), ``not reached``
  where it does not hold (above), ``inconclusive`` otherwise. A claim's magnitude is
  ``not reached`` if any of its comparisons is, ``reached`` if all are (``combine_magnitudes``).
- **Over tunes.** A verdict judged under each of several independent tunes is ``holds`` only
  if it holds under every tune, ``does not hold`` only if it does not hold under every tune,
  ``inconclusive`` if every tune is, and otherwise ``depends on the tune`` (``over_tunes``,
  with the count).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

__all__ = ["VERDICTS", "MAGNITUDES", "DEPENDS", "RESOLUTION", "CONFIDENCE", "MIN_ORDER_PAIRS", "paired_difference",
           "t_interval", "median_interval", "decide", "combine", "decide_magnitude", "combine_magnitudes", "over_tunes",
           "over_tunes_magnitude"]

#: The verdict words, exactly.
VERDICTS = ("holds", "does not hold", "inconclusive")
#: The magnitude verdict words: is the paper's size of the improvement reached?
MAGNITUDES = ("reached", "not reached", "inconclusive")
#: The verdict over tunes where the tunes disagree.
DEPENDS = "depends on the tune"
#: Resolution of a noise-free comparison, per index (s; percentage points).
RESOLUTION = {"settling_time": 0.002, "overshoot_pct": 0.1}
#: Level of every interval.
CONFIDENCE = 0.95
#: Fewest pairs that give a distribution-free 95% interval of the median (2 * 0.5**6 < 0.05).
MIN_ORDER_PAIRS = 6


def paired_difference(a: float, b: float) -> float:
    """``a - b`` with ``inf`` meaning never: ``-inf`` if only ``b`` is inf, ``+inf`` if only
    ``a``, 0.0 (a tie) if both."""
    if math.isinf(a) and math.isinf(b):
        return 0.0
    return a - b


def t_interval(values: Sequence[float], level: float = CONFIDENCE) -> tuple[float, float, float] | None:
    """(mean, low, high) of the Student-t interval of the mean of finite ``values``; None for
    none; one value gives that value and no interval (``low = high = nan``)."""
    n = len(values)
    if n == 0:
        return None
    mean = sum(values) / n
    if n == 1:
        return mean, math.nan, math.nan
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = _t_quantile(0.5 + level / 2, n - 1) * sd / math.sqrt(n)
    return mean, mean - half, mean + half


@functools.lru_cache(maxsize=64)
def _t_quantile(p: float, df: int) -> float:
    """Student-t's ``p`` quantile with ``df`` degrees of freedom (scipy; a report asks for the
    same few hundreds of times)."""
    from scipy import stats

    return float(stats.t.ppf(p, df))


def median_interval(values: Sequence[float], level: float = CONFIDENCE) -> tuple[float, float, float] | None:
    """(median, low, high): the distribution-free interval of the median of ``values`` (may
    hold infinities) from order statistics, ``[v_(k), v_(n+1-k)]`` with the largest ``k``
    whose coverage ``1 - 2 P(Binomial(n, 1/2) < k)`` is at least ``level``; None where even
    ``k = 1`` covers less (fewer than ``MIN_ORDER_PAIRS`` values at 95%)."""
    v = sorted(values)
    n = len(v)
    if n == 0:
        return None
    from scipy import stats

    k = 0
    while k + 1 <= n // 2 and 1 - 2 * float(stats.binom.cdf(k, n, 0.5)) >= level:
        k += 1  # coverage of [v_(k+1), v_(n-k)] (1-based) is 1 - 2 P(B <= k)
    if k == 0:
        return None
    mid = v[n // 2] if n % 2 else (v[n // 2 - 1] + v[n // 2]) / 2
    return (0.0 if math.isnan(mid) else mid), v[k - 1], v[n - k]  # nan: -inf and +inf in the middle


def _side(low: float, high: float) -> str:
    if high < 0:
        return "holds"
    if low > 0:
        return "does not hold"
    return "inconclusive"


def decide(a: Sequence[float | None], b: Sequence[float | None], *, index: str, noisy: bool,
           level: float = CONFIDENCE) -> dict[str, Any]:
    """The verdict of "``a`` smaller than ``b`` in ``index``" (module docstring).

    Args:
        a, b: the outcomes, paired by position (seed): a number, ``math.inf`` (never settled,
            fell) or None (no run); one each without noise.
        index: ``settling_time`` or ``overshoot_pct`` (``RESOLUTION``'s keys).
        noisy: K seeds under noise (intervals) or one noise-free run each (resolution).

    Returns ``{"verdict", "method", "n", "estimate", "low", "high", "never_a", "never_b",
    "ratio", "ratio_low", "ratio_high", "why"}``: ``estimate`` (with ``low``, ``high``) is the
    difference ``a - b`` (mean, median or the one difference, in the index's unit; infinite
    where a fall decides it); ``ratio`` is ``a/b`` (None where it is no number).
    """
    if len(a) != len(b) or not a:
        raise ValueError(f"a and b must be paired outcomes of the same non-zero length, got {len(a)} and {len(b)}")
    out: dict[str, Any] = {"verdict": "inconclusive", "method": None, "n": len(a), "estimate": None,
                           "low": None, "high": None, "ratio": None, "ratio_low": None, "ratio_high": None,
                           "never_a": sum(1 for v in a if v is not None and math.isinf(v)),
                           "never_b": sum(1 for v in b if v is not None and math.isinf(v)), "why": ""}
    missing = sum(1 for x, y in zip(a, b) if x is None or y is None)
    if missing:
        out["why"] = f"{missing} of {len(a)} pairs have a run that could not be made"
        return out
    d = [paired_difference(x, y) for x, y in zip(a, b)]
    finite = all(math.isfinite(x) and math.isfinite(y) for x, y in zip(a, b))
    if finite:
        mean_a, mean_b = sum(a) / len(a), sum(b) / len(b)
        out["ratio"] = mean_a / mean_b if mean_b > 0 else None
    if not noisy:
        if len(a) != 1:
            raise ValueError(f"a noise-free comparison has one run each, got {len(a)}")
        res = RESOLUTION[index]
        out.update(method=f"resolution {res:g}", estimate=d[0], low=d[0], high=d[0])
        if math.isinf(a[0]) and math.isinf(b[0]):
            out["why"] = "neither settled"
        elif abs(d[0]) <= res:
            out["why"] = f"|difference| {abs(d[0]):.4g} is within the resolution {res:g}"
        else:
            out["verdict"] = "holds" if d[0] < 0 else "does not hold"
        return out
    if finite:
        ti = t_interval(d, level)
        if ti is None or math.isnan(ti[1]):
            out.update(method="t", estimate=d[0])
            out["why"] = "one seed gives no interval"
            return out
        out.update(method="t", estimate=ti[0], low=ti[1], high=ti[2])
        if out["ratio"] is not None:
            mean_b = sum(b) / len(b)
            # Clipped at 0: a ratio of indices that are never negative is not negative.
            out.update(ratio_low=max(0.0, 1 + ti[1] / mean_b), ratio_high=max(0.0, 1 + ti[2] / mean_b))
    else:
        mi = median_interval(d, level)
        if mi is None:
            out.update(method="median", estimate=sorted(d)[len(d) // 2])
            out["why"] = (f"a run never settled in some pair, and {len(d)} pairs give no distribution-free "
                          f"{level:.0%} interval (needs {MIN_ORDER_PAIRS})")
            return out
        out.update(method="median", estimate=mi[0], low=mi[1], high=mi[2])
    out["verdict"] = _side(out["low"], out["high"])
    if all(math.isinf(x) and math.isinf(y) for x, y in zip(a, b)):
        out["why"] = "neither settled in any pair"
    elif out["verdict"] == "inconclusive":
        out["why"] = f"the {level:.0%} interval of the difference contains 0"
    return out


def combine(verdicts: Sequence[str]) -> str:
    """A claim of several comparisons: ``does not hold`` if any does not hold, ``holds`` if
    all hold, ``inconclusive`` otherwise."""
    if any(v == "does not hold" for v in verdicts):
        return "does not hold"
    if verdicts and all(v == "holds" for v in verdicts):
        return "holds"
    return "inconclusive"


_AS_MAGNITUDE = {"holds": "reached", "does not hold": "not reached", "inconclusive": "inconclusive"}


def decide_magnitude(a: Sequence[float | None], b: Sequence[float | None], paper_ratio: float, *, index: str,
                     noisy: bool, level: float = CONFIDENCE) -> dict[str, Any]:
    """Whether ``a``'s improvement over ``b`` is at least the paper's: "``a`` smaller than
    ``paper_ratio * b``" decided as ``decide`` decides a direction (module docstring).

    Returns ``decide``'s record of that comparison (``estimate``, ``low``, ``high``: the
    difference ``a - paper_ratio * b``) with ``magnitude`` in ``MAGNITUDES`` and
    ``paper_ratio``.
    """
    if not (isinstance(paper_ratio, (int, float)) and math.isfinite(paper_ratio) and paper_ratio > 0):
        raise ValueError(f"paper_ratio must be a positive finite number, got {paper_ratio!r}")
    scaled = [None if y is None else paper_ratio * y for y in b]
    out = decide(a, scaled, index=index, noisy=noisy, level=level)
    return {**out, "magnitude": _AS_MAGNITUDE[out["verdict"]], "paper_ratio": float(paper_ratio)}


def combine_magnitudes(magnitudes: Sequence[str | None]) -> str | None:
    """A claim's magnitude from its comparisons' (None: the paper gives that one no ratio):
    ``not reached`` if any is not reached, ``reached`` if all that have one are, else
    ``inconclusive``; None if none has one."""
    known = [m for m in magnitudes if m is not None]
    if not known:
        return None
    if "not reached" in known:
        return "not reached"
    return "reached" if all(m == "reached" for m in known) else "inconclusive"


def over_tunes(verdicts: Sequence[str]) -> dict[str, Any]:
    """A claim's verdict over independent tunes (one verdict per tune, in ``VERDICTS``):
    ``holds`` if it holds under every tune, ``does not hold`` if it does not under every tune,
    ``inconclusive`` if every tune is inconclusive (the data decide nothing, whatever the tune),
    otherwise ``DEPENDS`` (a split, or a decided tune beside an inconclusive one). Returns ``{"verdict", "holds",
    "does_not_hold", "inconclusive", "tunes", "text"}`` (the counts and ``holds under 3 of 5
    tunes``)."""
    if not verdicts:
        raise ValueError("over_tunes needs the verdict of at least one tune")
    bad = [v for v in verdicts if v not in VERDICTS]
    if bad:
        raise ValueError(f"a verdict must be one of {', '.join(VERDICTS)}, got {bad[0]!r}")
    n = len(verdicts)
    counts = {v: sum(1 for x in verdicts if x == v) for v in VERDICTS}
    same = [v for v in VERDICTS if counts[v] == n]
    verdict = same[0] if same else DEPENDS
    parts = [f"{word} under {counts[v]} of {n} tune{'s' if n != 1 else ''}"
             for v, word in (("holds", "holds"), ("does not hold", "does not hold"),
                             ("inconclusive", "inconclusive")) if counts[v]]
    return {"verdict": verdict, "holds": counts["holds"], "does_not_hold": counts["does not hold"],
            "inconclusive": counts["inconclusive"], "tunes": n, "text": ", ".join(parts)}


def over_tunes_magnitude(magnitudes: Sequence[str | None]) -> str | None:
    """A claim's magnitude over independent tunes: the word every tune gives (``MAGNITUDES``),
    else ``DEPENDS``; None where the paper states no ratio."""
    if all(m is None for m in magnitudes):
        return None
    return magnitudes[0] if len(set(magnitudes)) == 1 else DEPENDS
