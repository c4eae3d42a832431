"""Statistics over seeds (docs/experiments.md): mean, median, interval of the mean, gains, convergence.

Every figure point aggregates one value per seed (the seed's mean, or median, over its evaluation
scenarios and slots). The interval of a mean over seeds is a **Student-t interval** over the
per-seed values, ``mean +- t_{(1+level)/2, n-1} s / sqrt(n)`` (:func:`t_interval`): its coverage is
the stated level when the per-seed values are normal (exactly, for any n >= 2) and close to it for
a moderately skewed distribution. A percentile bootstrap is not used: with 3 seeds its 95 %
interval is exactly ``[min, max]`` of the seeds, whose coverage is ``1 - 2 (1/2)^3 = 75 %``.

A percent gain is a ratio of two means, ``100 (1 - mean(ours) / mean(theirs))``; its interval is
**Fieller's** (:func:`ratio_interval`): the ratios ``R`` for which the t-test of ``mean(ours - R
theirs) = 0`` does not reject, paired by seed where the two methods ran the same seeds (a seed
fixes the training scenarios and the evaluation scenarios are common to all seeds), unpaired with
``min(n) - 1`` degrees of freedom otherwise (conservative).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

#: How a figure, CSV or report states the interval of a mean.
INTERVAL_METHOD = "Student-t over the per-seed values"
GAIN_METHOD_PAIRED = "Fieller, paired by seed"
GAIN_METHOD_UNPAIRED = "Fieller, unpaired"


def interval_note(level: float, n: int | Sequence[int]) -> str:
    """One line for a caption: the interval method, its level and its coverage."""
    ns = sorted({int(v) for v in (n if isinstance(n, (list, tuple, set)) else [n])})
    seeds = "/".join(str(v) for v in ns)
    return (f"{100 * level:g} % interval: {INTERVAL_METHOD} (n = {seeds} seeds; coverage {100 * level:g} % "
            "if the per-seed values are normal)")


def _t_quantile(level: float, df: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.5 + level / 2.0, df))


def t_interval(values: Sequence[float], level: float) -> tuple[float, float]:
    """Student-t interval of the mean of ``values``: ``mean -+ t_{(1+level)/2, n-1} s / sqrt(n)``
    (``s`` with ``ddof=1``). One value gives ``(nan, nan)`` (no interval); no spread gives
    ``(mean, mean)``."""
    arr = np.asarray(values, dtype=float)
    mean = float(arr.mean())
    if arr.size < 2:
        return math.nan, math.nan
    sd = float(arr.std(ddof=1))
    if sd == 0.0:
        return mean, mean
    half = _t_quantile(level, arr.size - 1) * sd / math.sqrt(arr.size)
    return mean - half, mean + half


def summarize(values: Sequence[float], level: float, lower: float | None = None,
              upper: float | None = None) -> dict[str, float]:
    """``n``, ``mean``, ``median``, ``ci_low``, ``ci_high`` over seeds (:func:`t_interval` of the
    mean). ``lower`` / ``upper`` clip the interval to where every value lies by construction (an
    error is >= 0, iterations to converge <= the budget): the mean lies there too, so clipping keeps
    the coverage."""
    arr = np.asarray(values, dtype=float)
    low, high = t_interval(arr, level)
    if lower is not None and not math.isnan(low):
        low, high = max(low, lower), max(high, lower)
    if upper is not None and not math.isnan(high):
        low, high = min(low, upper), min(high, upper)
    return {"n": int(arr.size), "mean": float(arr.mean()), "median": float(np.median(arr)),
            "ci_low": low, "ci_high": high}


def ratio_interval(ours: Sequence[float], theirs: Sequence[float], level: float,
                   paired: bool) -> tuple[float, float]:
    """Fieller's interval of ``mean(ours) / mean(theirs)``: every ``R`` with
    ``(mean(a) - R mean(b))^2 <= t^2 Var(mean(a) - R mean(b))``. Paired: the variance of the
    per-seed ``a_s - R b_s`` (``n - 1`` degrees of freedom); unpaired: ``s_a^2 / n_a + R^2 s_b^2 /
    n_b`` with ``min(n_a, n_b) - 1`` degrees of freedom. ``(-inf, inf)`` when ``mean(theirs)`` is not
    significantly away from zero (the set is then unbounded); ``(nan, nan)`` with fewer than two
    values."""
    a, b = np.asarray(ours, dtype=float), np.asarray(theirs, dtype=float)
    if paired and a.size != b.size:
        raise ValueError(f"paired ratio needs as many values of each: {a.size} and {b.size}")
    if min(a.size, b.size) < 2:
        return math.nan, math.nan
    ma, mb = float(a.mean()), float(b.mean())
    if paired:
        cov = np.cov(a, b, ddof=1)
        q = _t_quantile(level, a.size - 1) ** 2 / a.size
        saa, sab, sbb = q * cov[0, 0], q * cov[0, 1], q * cov[1, 1]
    else:
        t2 = _t_quantile(level, min(a.size, b.size) - 1) ** 2
        saa, sab, sbb = t2 * a.var(ddof=1) / a.size, 0.0, t2 * b.var(ddof=1) / b.size
    qa, qb, qc = mb * mb - sbb, ma * mb - sab, ma * ma - saa  # qa R^2 - 2 qb R + qc <= 0
    if qa <= 0.0:
        return -math.inf, math.inf
    root = math.sqrt(max(qb * qb - qa * qc, 0.0))
    return (qb - root) / qa, (qb + root) / qa


def percent_gain(ours: Sequence[float], theirs: Sequence[float], lower_is_better: bool, level: float,
                 paired: bool) -> dict[str, float | str]:
    """Percent gain of ``ours`` over ``theirs`` from the per-seed values, with Fieller's interval
    (:func:`ratio_interval`): ``100 (mean(theirs) - mean(ours)) / |mean(theirs)|`` for an error
    (lower is better), the opposite sign for a reward; both are ``100 k (1 - R)`` with ``R =
    mean(ours) / mean(theirs)`` and ``k = +-1``."""
    a, b = np.asarray(ours, dtype=float), np.asarray(theirs, dtype=float)
    sign = 1.0 if lower_is_better else -1.0
    k = sign * math.copysign(1.0, float(b.mean()))
    gain = sign * 100.0 * (b.mean() - a.mean()) / abs(b.mean())
    r_low, r_high = ratio_interval(a, b, level, paired)
    ends = sorted((float(100.0 * k * (1.0 - r_low)), float(100.0 * k * (1.0 - r_high))))
    return {"gain_pct": float(gain), "ci_low": ends[0], "ci_high": ends[1], "n_pairs": int(a.size) if paired else "",
            "interval": GAIN_METHOD_PAIRED if paired else GAIN_METHOD_UNPAIRED}


def seed_gain(ours: dict[int, float], theirs: dict[int, float], lower_is_better: bool, level: float
              ) -> dict[str, float | str]:
    """:func:`percent_gain` of two ``{seed: value}`` maps: paired where both ran the same seeds."""
    paired = sorted(ours) == sorted(theirs)
    return percent_gain([ours[s] for s in sorted(ours)], [theirs[s] for s in sorted(theirs)], lower_is_better,
                        level, paired)


def smooth(values: Sequence[float], window: int) -> np.ndarray:
    """Trailing moving average over ``window`` evaluations (fewer at the start)."""
    arr = np.asarray(values, dtype=float)
    csum = np.concatenate(([0.0], np.cumsum(arr)))
    idx = np.arange(1, arr.size + 1)
    start = np.maximum(idx - window, 0)
    return (csum[idx] - csum[start]) / (idx - start)


def convergence_index(rewards: Sequence[float], tolerance: float, window: int) -> int:
    """**[D]** "converged" (docs/experiments.md): the first evaluation after which the smoothed
    evaluation reward (:func:`smooth`) stays within ``tolerance * |final|`` of its final value."""
    smoothed = smooth(rewards, window)
    inside = np.abs(smoothed - smoothed[-1]) <= tolerance * abs(smoothed[-1])
    outside = np.flatnonzero(~inside)
    return int(outside[-1] + 1) if outside.size else 0


__all__ = ["INTERVAL_METHOD", "GAIN_METHOD_PAIRED", "GAIN_METHOD_UNPAIRED", "interval_note", "t_interval",
           "summarize", "ratio_interval", "percent_gain", "seed_gain", "smooth", "convergence_index"]
