"""Statistics over seeds (EXPERIMENTS.md): mean, median, bootstrap interval, gains, convergence.

Every figure point aggregates one value per seed (the seed's mean over its evaluation scenarios and
slots). With 3 to 5 seeds the interval is a percentile bootstrap over seeds
(``scipy.stats.bootstrap(method="percentile")``; BCa needs more samples than the seeds a budget
affords); with one seed, or identical values, it collapses to the value itself.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np


def bootstrap_interval(samples: Sequence[Sequence[float]], statistic: Callable[..., float], level: float,
                       resamples: int, seed: int) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic(*samples)``; each sample is resampled on its own
    (unpaired: different methods' seeds share no randomness worth pairing). Degenerate input (a
    sample of one, or no spread) gives ``(value, value)``."""
    from scipy.stats import bootstrap

    arrays = [np.asarray(s, dtype=float) for s in samples]
    value = float(statistic(*arrays))
    if min(a.size for a in arrays) < 2 or all(np.ptp(a) == 0 for a in arrays):
        return value, value
    res = bootstrap(arrays, statistic, confidence_level=level, n_resamples=resamples, method="percentile",
                    vectorized=False, paired=False, rng=np.random.default_rng(seed))
    low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return (low, high) if np.isfinite(low) and np.isfinite(high) else (value, value)


def summarize(values: Sequence[float], level: float, resamples: int, seed: int) -> dict[str, float]:
    """``n``, ``mean``, ``median``, ``ci_low``, ``ci_high`` (interval of the mean) over seeds."""
    arr = np.asarray(values, dtype=float)
    low, high = bootstrap_interval([arr], np.mean, level, resamples, seed)
    return {"n": int(arr.size), "mean": float(arr.mean()), "median": float(np.median(arr)),
            "ci_low": low, "ci_high": high}


def percent_gain(ours: Sequence[float], theirs: Sequence[float], lower_is_better: bool, level: float,
                 resamples: int, seed: int) -> dict[str, float]:
    """Percent gain of ``ours`` over ``theirs`` from the per-seed means, with its bootstrap interval:
    ``100 (mean(theirs) - mean(ours)) / |mean(theirs)|`` for an error (lower is better), the opposite
    sign for a reward."""
    sign = 1.0 if lower_is_better else -1.0

    def gain(a, b):
        return sign * 100.0 * (np.mean(b) - np.mean(a)) / abs(np.mean(b))

    low, high = bootstrap_interval([ours, theirs], gain, level, resamples, seed)
    return {"gain_pct": float(gain(np.asarray(ours), np.asarray(theirs))), "ci_low": low, "ci_high": high}


def smooth(values: Sequence[float], window: int) -> np.ndarray:
    """Trailing moving average over ``window`` evaluations (fewer at the start)."""
    arr = np.asarray(values, dtype=float)
    csum = np.concatenate(([0.0], np.cumsum(arr)))
    idx = np.arange(1, arr.size + 1)
    start = np.maximum(idx - window, 0)
    return (csum[idx] - csum[start]) / (idx - start)


def convergence_index(rewards: Sequence[float], tolerance: float, window: int) -> int:
    """**[D]** "converged" (EXPERIMENTS.md): the first evaluation after which the smoothed evaluation
    reward (:func:`smooth`) stays within ``tolerance * |final|`` of its final value."""
    smoothed = smooth(rewards, window)
    inside = np.abs(smoothed - smoothed[-1]) <= tolerance * abs(smoothed[-1])
    outside = np.flatnonzero(~inside)
    return int(outside[-1] + 1) if outside.size else 0


__all__ = ["bootstrap_interval", "summarize", "percent_gain", "smooth", "convergence_index"]
