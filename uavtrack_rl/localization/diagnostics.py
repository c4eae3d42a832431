"""Where the positioning error comes from: a per-slot diagnostic of a BS estimator (docs/model.md §6.5).

`localization_report` takes the slots of an evaluation (what the BS received, what it estimated,
and, for the diagnosis only, the truth) and reports

* the error against the per-slot CRLB (docs/model.md §6.2): mean, median, mean CRLB, quantiles of
  ``error / CRLB``;
* the *outliers*, slots with ``error > outlier_factor x CRLB``: their share of the slots and of
  the summed error; the same for the *flagged* slots (``localization_failed``);
* where the outliers come from: the geometry (bins of the TSWLS stage-1 condition estimate, as
  in `.estimator.tswls`), the range (bins of the mean one-way range ``r_hat / 2``), the stage
  (was the TSWLS stage-1 estimate already an outlier, or did stage 2 make it one), whether the
  BS's previous estimate was already off by ``outlier_factor x`` this slot's CRLB (an error
  carried over), the *fallback age* (how many slots in a row the estimate has been flagged), and
  whether the outlier is a
  *second minimum*: the estimate fits the reports at least as well (weighted residual ``C``) as
  the minimum nearest the truth (found by Levenberg-Marquardt started at the truth: an oracle,
  for this diagnosis only), so that no per-slot estimator could tell them apart, or a *better fit
  missed*: the minimum nearest the truth fits better, and the solver did not reach it or the
  choice between candidates passed it over (a better per-slot estimator can fix those).

Everything is batched over the slots ``N = E x V``.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from .estimator import DEFAULT_COND_MAX, tswls
from .robust import fisher_at, levenberg_marquardt, receiver_frame

__all__ = ["DEFAULT_OUTLIER_FACTOR", "SlotRecord", "fallback_age", "localization_report"]

#: A slot is an outlier when its error exceeds this multiple of its CRLB (docs/model.md §6.5).
DEFAULT_OUTLIER_FACTOR: float = 5.0
#: Bin edges of the TSWLS stage-1 condition estimate (``cond_max`` = 1e3 is TSWLS's failure rule).
DEFAULT_COND_EDGES: tuple[float, ...] = (30.0, 100.0, DEFAULT_COND_MAX)
#: Bin edges (m) of the mean one-way range ``mean_m r_hat_m / 2``.
DEFAULT_RANGE_EDGES_M: tuple[float, ...] = (300.0, 600.0, 1000.0)
#: Levenberg-Marquardt steps of the oracle minimum nearest the truth.
ORACLE_STEPS: int = 20


class SlotRecord(NamedTuple):
    """The slots of an evaluation, flattened to ``N`` slots (float tensors any float dtype).

    ``transmitter`` ``(N, 3)``, ``receivers`` ``(N, M, 3)``, ``range_sums`` and
    ``range_variances`` ``(N, M)``: what the BS received; ``previous`` ``(N, 3)``: its previous
    estimate; ``estimate`` ``(N, 3)`` and ``failed`` ``(N,)``: what it output; ``fallback_age``
    ``(N,)`` long (see `fallback_age`); ``target`` ``(N, 3)`` and ``crlb`` ``(N,)``: the truth and
    the per-slot CRLB (diagnosis only). All in m, m^2.
    """

    transmitter: Tensor
    receivers: Tensor
    range_sums: Tensor
    range_variances: Tensor
    previous: Tensor
    estimate: Tensor
    failed: Tensor
    fallback_age: Tensor
    target: Tensor
    crlb: Tensor


def fallback_age(failed: Tensor) -> Tensor:
    """``(E, V)`` bool -> ``(E, V)`` long: how many slots in a row, up to and including this one,
    have been flagged (0 for a slot that is not). A loop over the V slots, not the scenarios."""
    age = torch.zeros_like(failed, dtype=torch.long)
    running = torch.zeros_like(failed[:, 0], dtype=torch.long)
    for t in range(failed.shape[1]):
        running = torch.where(failed[:, t], running + 1, 0)
        age[:, t] = running
    return age


def _share(mask: Tensor, error: Tensor) -> dict[str, float]:
    total = error.sum().clamp_min(torch.finfo(error.dtype).tiny)
    return {"slots": mask.double().mean().item(), "error_share": (error[mask].sum() / total).item()}


def _binned(values: Tensor, edges: tuple[float, ...], outlier: Tensor, error: Tensor, unit: str = "",
            labels: tuple[str, ...] | None = None) -> list[dict]:
    """Per bin of ``values`` (``len(edges) + 1`` bins): its share of the slots and of the
    outliers, its outlier rate, and its share of the summed error."""
    index = torch.bucketize(values, torch.tensor(edges, dtype=values.dtype, device=values.device))
    bounds = (float("-inf"), *edges, float("inf"))
    total_out = outlier.sum().clamp_min(1)
    total_err = error.sum().clamp_min(torch.finfo(error.dtype).tiny)
    rows = []
    for b in range(len(bounds) - 1):
        mask = index == b
        n = mask.sum().clamp_min(1)
        lo, hi = bounds[b], bounds[b + 1]
        label = f"< {hi:g}{unit}" if b == 0 else (f">= {lo:g}{unit}" if b == len(bounds) - 2 else f"{lo:g}-{hi:g}{unit}")
        rows.append({
            "bin": labels[b] if labels else label, "slots": mask.double().mean().item(),
            "outlier_share": ((mask & outlier).sum() / total_out).item(),
            "outlier_rate": ((mask & outlier).sum() / n).item(),
            "error_share": (error[mask].sum() / total_err).item(),
        })
    return rows


def localization_report(record: SlotRecord, *, outlier_factor: float = DEFAULT_OUTLIER_FACTOR,
                        cond_edges: tuple[float, ...] = DEFAULT_COND_EDGES,
                        range_edges_m: tuple[float, ...] = DEFAULT_RANGE_EDGES_M) -> dict:
    """The diagnostic of the module docstring as a dict of floats and lists (JSON-ready)."""
    f64 = torch.float64
    tx, rx, r, var = (x.to(f64) for x in record[:4])
    target, estimate, previous = record.target.to(f64), record.estimate.to(f64), record.previous.to(f64)
    crlb = record.crlb.to(f64)
    error = (estimate - target).norm(dim=-1)
    ratio = error / crlb
    outlier = error > outlier_factor * crlb
    quantiles = ratio.quantile(torch.tensor([0.5, 0.9, 0.99], dtype=f64))
    report: dict = {
        "slots": int(error.numel()),
        "error_mean_m": error.mean().item(), "error_median_m": error.median().item(),
        "crlb_mean_m": crlb.mean().item(), "error_over_crlb": (error.mean() / crlb.mean()).item(),
        "ratio_q50": quantiles[0].item(), "ratio_q90": quantiles[1].item(), "ratio_q99": quantiles[2].item(),
        "outliers": _share(outlier, error), "flagged": _share(record.failed, error),
    }

    # where the outliers come from
    ts = tswls(tx, rx, r, var, fallback=previous)
    stage1_outlier = (ts.stage1 - target).norm(dim=-1) > outlier_factor * crlb
    previous_outlier = (previous - target).norm(dim=-1) > outlier_factor * crlb
    frame = receiver_frame(tx, rx, r, var, f64)
    origin = frame.origin
    oracle = levenberg_marquardt(frame, (target - origin).T.contiguous(), ORACLE_STEPS)
    _, estimate_cost = fisher_at(frame, (estimate - origin).T.contiguous())
    oracle_far = (oracle.position.T + origin - target).norm(dim=-1) > outlier_factor * crlb
    second_minimum = outlier & (estimate_cost <= oracle.cost * (1 + 1e-9))
    n_out = outlier.sum().clamp_min(1)
    age = record.fallback_age
    report["sources"] = {
        "flagged": ((outlier & record.failed).sum() / n_out).item(),
        "second_minimum": ((second_minimum & ~record.failed).sum() / n_out).item(),
        "better_fit_missed": ((outlier & ~second_minimum & ~record.failed).sum() / n_out).item(),
        "stage1_already_outlier": ((outlier & stage1_outlier).sum() / n_out).item(),
        "previous_already_outlier": ((outlier & previous_outlier).sum() / n_out).item(),
        "truth_minimum_is_outlier": ((outlier & oracle_far).sum() / n_out).item(),
    }
    report["by_condition"] = _binned(ts.cond.to(f64).nan_to_num(posinf=torch.finfo(f64).max), cond_edges,
                                     outlier, error)
    report["by_range"] = _binned(r.mean(dim=-1) / 2, range_edges_m, outlier, error, " m")
    report["by_fallback_age"] = _binned(age.to(f64), (0.5, 1.5, 2.5), outlier, error,
                                        labels=("0 (not flagged)", "1", "2", ">= 3"))
    return report
