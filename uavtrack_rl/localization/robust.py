"""Robust per-slot maximum-likelihood localisation at the BS (docs/model.md §6.5; beside TSWLS, docs/model.md §6.1).

Model (eq. 2): ``r_hat_m = r_m(s) + n_m`` with ``r_m(s) = ||s - u_0|| + ||s - u_m||`` and
independent ``n_m ~ N(0, sigma_m^2)``. The maximum-likelihood (ML) estimate minimises the weighted
residual

    ``C(s) = sum_m (r_hat_m - r_m(s))^2 / sigma_m^2``,

whose value at the minimum is, to first order, chi-square distributed with ``M - 3`` degrees of
freedom. TSWLS (docs/model.md §6.1) is a closed-form approximation of this minimiser that is efficient at small
noise; at the paper's noise (``sigma / r`` up to about 4e-3) and in the geometries policies fly it is
not (docs/model.md §6.5): its linearisation leaves tens of metres in thin geometries, and with ``M = 4`` the
range-sum ellipsoids, which share the focus ``u_0``, often intersect twice, so that ``C`` has a second
minimum hundreds of metres away with an equally small (sometimes smaller) residual. `ml_localize`:

1. *Candidates*: the TSWLS stage-2 estimate (without TSWLS's failure rule) and, when given, the
   BS's previous estimate (the target moves ``v dt`` per slot; a tracking filter passes its
   prediction instead).
2. *Refinement*: ``max_steps`` Levenberg-Marquardt steps on ``C`` from each candidate,
   ``(N + lambda diag(N)) delta = J^T W res`` with ``N = J^T W J``, ``W = diag(1 / sigma_m^2)``
   and Jacobian rows ``g_m`` (docs/model.md §6.2). A step is kept only where it lowers ``C`` (divergence
   check: otherwise ``lambda`` grows tenfold, and shrinks tenfold after a kept step); a candidate
   has *converged* when its last Gauss-Newton step, estimated as ``(1 + lambda) |delta|``, is
   shorter than ``step_tol_m``.
3. *Outlier gate*: a candidate with ``C > chi2_{M-3}(gate_prob)`` is inconsistent with the reports.
4. *Choice*: among the gated-in candidates the smallest ``C + (||s - s_prev|| / motion_scale_m)^2``
   (the motion term only with a previous estimate): it settles the two-minimum ambiguity toward the
   branch the target is on, which the residual alone cannot (both minima fit the reports). If no
   candidate passes the gate, the smallest score over all, flagged.
5. *Flags* (``failed``, docs/model.md §6.4): no candidate passes the gate, the UAVs are (nearly) coplanar
   (the TSWLS stage-1 condition estimate exceeds ``cond_max``: the mirror image of the target
   through the UAVs' plane then fits the reports as well), the Fisher information at the estimate
   is singular (the target is not observable), or the input is not finite. The estimate of a
   flagged row is still the chosen candidate (it is never worse in ``C`` than the previous
   estimate when that is a candidate); it is always finite.

Everything is batched in the "structure of arrays" layout of `._linalg` (one ``(M, E)`` tensor per
receiver quantity, one ``(E,)`` tensor per matrix entry, closed-form 3x3 solves), with a fixed
number of kernels per call: no Python loop over scenarios, no LAPACK call and no host-device
synchronisation. The TSWLS candidate is computed in float64 (its normal equations square the
condition number), the refinement in the reports' own dtype (``refine_dtype``).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import torch
from torch import Tensor

from ._linalg import Sym3, receiver_rows, sym3_adjugate, sym3_apply, wdot
from .estimator import DEFAULT_COND_MAX, MIN_DISTANCE_M, MIN_VARIANCE_M2, TSWLSResult, tswls

__all__ = [
    "DEFAULT_GATE_PROB",
    "DEFAULT_MAX_STEPS",
    "DEFAULT_MOTION_SCALE_M",
    "DEFAULT_STEP_TOL_M",
    "Refined",
    "RobustResult",
    "chi_square_quantile",
    "fisher_at",
    "levenberg_marquardt",
    "ml_localize",
    "receiver_frame",
    "ReceiverFrame",
]

#: Levenberg-Marquardt steps per candidate (config ``localization.ml_max_steps``). The starts are
#: close: with pursuit on s_curve (``benchmarks/localization_diagnostic.py --overrides
#: env.localization.ml_max_steps=N``) the mean error / mean CRLB is 0.92, 1.00, 0.96, 0.99 for
#: N = 1, 2, 3, 5 (the spread between runs of the closed loop). With 3 steps about half of the
#: chosen candidates have converged to 1 mm (``converged``; nearly 90 % after 5), and the env step
#: costs about 1.6x the ``tswls`` one at E = 4096.
DEFAULT_MAX_STEPS: int = 3
#: Probability of the chi-square residual gate (config ``localization.residual_gate_prob``).
DEFAULT_GATE_PROB: float = 0.999
#: Length scale of the motion term of the candidate choice (config
#: ``localization.motion_scale_m``); measured insensitive to it (pursuit / s_curve: mean error /
#: mean CRLB 0.960, 0.960, 0.976, 0.985 at 10, 20, 40, 80 m): the second minimum lies hundreds of
#: metres away.
DEFAULT_MOTION_SCALE_M: float = 20.0
#: Convergence tolerance on the last step length (config ``localization.ml_step_tol_m``).
DEFAULT_STEP_TOL_M: float = 1.0e-3
#: Marquardt's damping schedule: initial ``lambda``, and its factor after a rejected step (its
#: inverse after a kept one); ``lambda`` is clamped to ``[LM_LAMBDA_MIN, LM_LAMBDA_MAX]``.
LM_LAMBDA_INIT: float = 1.0e-3
LM_LAMBDA_FACTOR: float = 10.0
LM_LAMBDA_MIN: float = 1.0e-9
LM_LAMBDA_MAX: float = 1.0e9


@functools.lru_cache(maxsize=64)
def chi_square_quantile(prob: float, dof: int) -> float:
    """The ``prob`` quantile of the chi-square distribution with ``dof`` degrees of freedom.

    Bisection on the regularised lower incomplete gamma function,
    ``P(chi2_k <= x) = gammainc(k / 2, x / 2)``, to float64 precision (cached: a few ms a call).

    Example:
        >>> round(chi_square_quantile(0.999, 1), 3), round(chi_square_quantile(0.95, 2), 3)
        (10.828, 5.991)
    """
    if not 0.0 < prob < 1.0:
        raise ValueError(f"prob must lie in (0, 1), got {prob}")
    if dof < 1:
        raise ValueError(f"dof must be >= 1, got {dof}")
    half = torch.tensor(0.5 * dof, dtype=torch.float64)

    def cdf(x: float) -> float:
        return torch.special.gammainc(half, torch.tensor(0.5 * x, dtype=torch.float64)).item()

    lo, hi = 0.0, float(dof)
    while cdf(hi) < prob:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if cdf(mid) < prob else (lo, mid)
    return hi


class ReceiverFrame(NamedTuple):
    """Per-receiver data in the transmitter-centred frame, each ``(M, E)`` (docs/model.md §6.1).

    ``p``: m, the coordinates of ``u'_m = u_m - u_0``; ``r``: m, ``r_hat_m``; ``inv_var``: m^-2,
    ``1 / sigma_m^2``; ``origin``: ``(E, 3)`` m, ``u_0`` (non-finite entries replaced by 0).
    """

    p: tuple[Tensor, Tensor, Tensor]
    r: Tensor
    inv_var: Tensor
    origin: Tensor


def receiver_frame(transmitter: Tensor, receivers: Tensor, range_sums: Tensor,
                   range_variances: Tensor, dtype: torch.dtype) -> ReceiverFrame:
    """`ReceiverFrame` of ``(E, 3)``, ``(E, M, 3)``, ``(E, M)``, ``(E, M)`` inputs in ``dtype``."""
    u0 = transmitter.to(dtype)
    p = tuple(receiver_rows(receivers[:, :, i], dtype).sub_(u0[:, i]) for i in range(3))
    inv_var = receiver_rows(range_variances, dtype).clamp_min_(MIN_VARIANCE_M2).reciprocal_()
    origin = torch.nan_to_num(u0, nan=0.0, posinf=0.0, neginf=0.0)
    return ReceiverFrame(p, receiver_rows(range_sums, dtype), inv_var, origin)


class _Fit(NamedTuple):
    """``C(s)`` ``(E,)``, residuals ``r_hat - r(s)`` ``(M, E)`` and Jacobian rows ``g_m`` (3 x ``(M, E)``)."""

    cost: Tensor
    residual: Tensor
    jac: tuple[Tensor, Tensor, Tensor]


def _fit(frame: ReceiverFrame, pos: Tensor) -> _Fit:
    """Residuals and Jacobian at ``pos`` ``(3, E)`` (transmitter frame), eq. 2 and docs/model.md §6.2."""
    d0_sq = (pos * pos).sum(dim=0).clamp_min(MIN_DISTANCE_M**2)
    d0_inv = d0_sq.rsqrt()
    off = [pos[i] - frame.p[i] for i in range(3)]  # s' - u'_m
    dm_sq = torch.addcmul(torch.addcmul(off[0] * off[0], off[1], off[1]), off[2], off[2])
    dm_inv = dm_sq.clamp_min_(MIN_DISTANCE_M**2).rsqrt()
    residual = frame.r - dm_sq * dm_inv - d0_sq * d0_inv  # r_hat_m - r_m(s), eq. 2
    cost = wdot(residual * frame.inv_var, residual)
    # g_m = (s - u_0)/||s - u_0|| + (s - u_m)/||s - u_m|| (docs/model.md §6.2)
    jac = tuple(torch.addcmul(off[i] * dm_inv, pos[i], d0_inv) for i in range(3))
    return _Fit(cost, residual, jac)


def _normal(frame: ReceiverFrame, jac: tuple[Tensor, Tensor, Tensor]) -> tuple[Sym3, list[Tensor]]:
    """``J^T W J`` (the Fisher information, docs/model.md §6.2) and the weighted rows ``W g``."""
    wj = [frame.inv_var * g for g in jac]
    info = Sym3(wdot(wj[0], jac[0]), wdot(wj[0], jac[1]), wdot(wj[0], jac[2]),
                wdot(wj[1], jac[1]), wdot(wj[1], jac[2]), wdot(wj[2], jac[2]))
    return info, wj


def _sym3_add(a: Sym3, b: Sym3) -> Sym3:
    return Sym3(*(x + y for x, y in zip(a, b)))


def _quadratic(a: Sym3, v: Tensor) -> tuple[Tensor, Tensor]:
    """``A v`` ``(3, E)`` and ``v^T A v`` ``(E,)`` for symmetric ``A`` and ``v`` ``(3, E)``."""
    av = torch.stack(sym3_apply(a, v[0], v[1], v[2]))
    return av, (av * v).sum(dim=0)


class Refined(NamedTuple):
    """One candidate after `levenberg_marquardt`, transmitter frame: ``position`` ``(3, E)`` m,
    ``cost`` ``(E,)`` (``C`` plus the prior term, if any), ``data_cost`` ``(E,)`` (``C`` alone),
    ``converged`` ``(E,)`` bool."""

    position: Tensor
    cost: Tensor
    data_cost: Tensor
    converged: Tensor


def levenberg_marquardt(frame: ReceiverFrame, start: Tensor, steps: int, *,
                        step_tol_m: float = DEFAULT_STEP_TOL_M,
                        prior: tuple[Tensor, Sym3] | None = None) -> Refined:
    """``steps`` Levenberg-Marquardt steps on ``C(s)`` (+ a Gaussian prior), batched.

    Minimises ``C(s) + (s - mu)^T Lambda (s - mu)`` where ``prior = (mu, Lambda)`` (``(3, E)`` m in
    the transmitter frame and the information ``Lambda`` in m^-2; the maximum a posteriori update
    of a tracking filter) or ``C(s)`` alone. Each step solves
    ``(N + lambda diag(N)) delta = J^T W res - Lambda (s - mu)``, ``N = J^T W J + Lambda``, and is
    kept per scenario only where the cost does not increase (and is not NaN).

    Args:
        frame: the reports, see `receiver_frame`.
        start: ``(3, E)`` m, the starting positions (transmitter frame); finite.
        steps: number of steps (fixed: no data-dependent control flow).
        step_tol_m: convergence tolerance on the last step length.
        prior: optional ``(mu, Lambda)``.
    """
    e = start.shape[-1]
    lam = torch.full((e,), LM_LAMBDA_INIT, dtype=start.dtype, device=start.device)
    converged = torch.zeros(e, dtype=torch.bool, device=start.device)

    def total(fit: _Fit, pos: Tensor) -> Tensor:
        if prior is None:
            return fit.cost
        return fit.cost + _quadratic(prior[1], pos - prior[0])[1]

    pos, fit = start, _fit(frame, start)
    cost = total(fit, pos)
    for _ in range(steps):
        normal, wj = _normal(frame, fit.jac)
        grad = torch.stack([wdot(w, fit.residual) for w in wj])  # J^T W res
        if prior is not None:
            normal = _sym3_add(normal, prior[1])
            grad = grad - _quadratic(prior[1], pos - prior[0])[0]
        scale = 1.0 + lam
        damped = normal._replace(a00=normal.a00 * scale, a11=normal.a11 * scale,
                                 a22=normal.a22 * scale)
        adj, det = sym3_adjugate(damped)
        step = torch.stack(sym3_apply(adj, grad[0], grad[1], grad[2])) / det
        candidate = pos + step
        new_fit = _fit(frame, candidate)
        new_cost = total(new_fit, candidate)
        accept = new_cost <= cost  # False where NaN: the divergence check
        # (1 + lambda) |delta| approximates the undamped Gauss-Newton step (exact for diagonal N)
        small = (step * step).sum(dim=0) * (scale * scale) <= step_tol_m * step_tol_m
        converged = torch.where(accept, small, converged | small)
        pos = torch.where(accept, candidate, pos)
        cost = torch.where(accept, new_cost, cost)
        fit = _Fit(*(torch.where(accept, n, o) for n, o in zip(new_fit[:2], fit[:2])),
                   tuple(torch.where(accept, n, o) for n, o in zip(new_fit.jac, fit.jac)))
        lam = torch.where(accept, lam / LM_LAMBDA_FACTOR, lam * LM_LAMBDA_FACTOR)
        lam = lam.clamp_(LM_LAMBDA_MIN, LM_LAMBDA_MAX)
    return Refined(pos, cost, fit.cost, converged)


def fisher_at(frame: ReceiverFrame, position: Tensor) -> tuple[Sym3, Tensor]:
    """Fisher information ``J = sum_m g_m g_m^T / sigma_m^2`` at ``position`` ``(3, E)``
    (transmitter frame; docs/model.md §6.2) and ``C`` there."""
    fit = _fit(frame, position)
    return _normal(frame, fit.jac)[0], fit.cost


class RobustResult(NamedTuple):
    """Output of `ml_localize`; ``position`` is always finite and has the input's dtype.

    Attributes:
        position: ``(E, 3)`` m, the estimate (world frame).
        failed: ``(E,)`` bool, the ``localization_failed`` flag (see the module docstring).
        cost: ``(E,)`` ``C`` at ``position`` (refine dtype).
        gated: ``(E,)`` bool, some candidate passed the residual gate.
        candidate: ``(E,)`` long, the chosen candidate: 0 TSWLS stage 2, 1 previous estimate.
        converged: ``(E,)`` bool, the chosen candidate converged.
        fisher: `Sym3` of ``(E,)`` m^-2, the Fisher information at ``position`` (refine dtype).
        tswls: the `TSWLSResult` of the stage-2 candidate (its ``cond``, ``stage1``).
    """

    position: Tensor
    failed: Tensor
    cost: Tensor
    gated: Tensor
    candidate: Tensor
    converged: Tensor
    fisher: Sym3
    tswls: TSWLSResult


def ml_localize(
    transmitter: Tensor,
    receivers: Tensor,
    range_sums: Tensor,
    range_variances: Tensor,
    *,
    previous: Tensor | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
    gate_prob: float = DEFAULT_GATE_PROB,
    motion_scale_m: float = DEFAULT_MOTION_SCALE_M,
    step_tol_m: float = DEFAULT_STEP_TOL_M,
    cond_max: float = DEFAULT_COND_MAX,
    compute_dtype: torch.dtype | None = torch.float64,
    refine_dtype: torch.dtype | None = None,
) -> RobustResult:
    """Robust ML localisation from bistatic range sums (module docstring; docs/model.md §6.5).

    Args:
        transmitter: ``(E, 3)`` m, the active UAV ``u_0``.
        receivers: ``(E, M, 3)`` m, the passive UAVs, ``M >= 4``.
        range_sums: ``(E, M)`` m, the measured ``r_hat_m`` (eq. 2).
        range_variances: ``(E, M)`` m^2, ``sigma_m^2`` (a dropped report: a huge variance).
        previous: ``(E, 3)`` m, the BS's previous estimate (or a filter's prediction): a
            candidate and the reference of the motion term. None: neither.
        max_steps: Levenberg-Marquardt steps per candidate (``localization.ml_max_steps``).
        gate_prob: probability of the chi-square residual gate (``localization.residual_gate_prob``).
        motion_scale_m: length scale of the motion term (``localization.motion_scale_m``).
        step_tol_m: convergence tolerance (``localization.ml_step_tol_m``).
        cond_max: flag rows whose TSWLS stage-1 condition estimate exceeds it (coplanar UAVs).
        compute_dtype: dtype of the TSWLS candidate's arithmetic (None: the input dtype); float64
            by default, as `tswls`: its normal equations square the condition number.
        refine_dtype: dtype of the refinement, the gate and the choice (None: the input dtype,
            i.e. the reports' own precision). Levenberg-Marquardt iterates on the residuals, so
            rounding in one step is corrected by the next; in float32 (the env's dtype) it is
            about twice as fast as in float64 at E = 4096 and moves the estimate by a median of
            0.1 mm (paper noise, pursuit geometries; measured).

    Returns:
        `RobustResult`.

    Example:
        >>> s = torch.tensor([[0.0, 0.0, 100.0]], dtype=torch.float64)
        >>> u0 = torch.tensor([[300.0, 0.0, 150.0]], dtype=torch.float64)
        >>> u = torch.tensor([[[0.0, 300.0, 50.0], [-300.0, 0.0, 250.0],
        ...                    [0.0, -300.0, 120.0], [100.0, 100.0, 400.0]]], dtype=torch.float64)
        >>> r = (s - u0).norm(dim=-1, keepdim=True) + (s.unsqueeze(1) - u).norm(dim=-1)
        >>> out = ml_localize(u0, u, r, torch.full_like(r, 1e-4))
        >>> torch.allclose(out.position, s, atol=1e-6), bool(out.failed)
        (True, False)
    """
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    out_dtype = transmitter.dtype
    work = refine_dtype or out_dtype
    num_receivers = receivers.shape[1]
    # the stage-2 candidate: TSWLS without its failure rule (non-finite rows: previous or ridge)
    ts = tswls(transmitter, receivers, range_sums, range_variances, fallback=previous,
               cond_max=math.inf, max_range_ratio=math.inf, compute_dtype=compute_dtype)
    frame = receiver_frame(transmitter, receivers, range_sums, range_variances, work)
    origin = frame.origin

    def local(x: Tensor) -> Tensor:  # (E, 3) world -> contiguous (3, E) transmitter frame, finite
        return torch.nan_to_num(x.to(work) - origin, nan=0.0, posinf=0.0, neginf=0.0).T.contiguous()

    starts = [local(ts.position)]
    if previous is not None:
        starts.append(local(previous))
    fits = [levenberg_marquardt(frame, s, max_steps, step_tol_m=step_tol_m) for s in starts]
    # outlier gate and choice (module docstring, steps 3-4), candidate by candidate (K <= 2)
    gate = chi_square_quantile(gate_prob, max(num_receivers - 3, 1))
    reference = starts[1] if previous is not None else None

    def score(fit: Refined) -> Tensor:
        value = fit.cost
        if reference is not None:
            moved = fit.position - reference
            value = value + (moved * moved).sum(dim=0) / (motion_scale_m * motion_scale_m)
        return torch.nan_to_num(value, nan=torch.inf)

    best, best_score, best_gated = fits[0], score(fits[0]), fits[0].cost <= gate  # NaN -> False
    choice = torch.zeros_like(best_gated, dtype=torch.long)
    for k, fit in enumerate(fits[1:], start=1):
        value, gated = score(fit), fit.cost <= gate
        # a gated-in candidate beats one that is not; otherwise the smaller score wins
        better = (gated & ~best_gated) | ((gated == best_gated) & (value < best_score))
        best = Refined(*(torch.where(better, n, o) for n, o in zip(fit, best)))
        best_score = torch.where(better, value, best_score)
        best_gated = best_gated | gated
        choice = torch.where(better, k, choice)
    position, cost, converged, any_gated = best.position, best.cost, best.converged, best_gated

    fisher, _ = fisher_at(frame, position)
    _, det = sym3_adjugate(fisher)
    total = position.sum(dim=0) + cost
    finite = (total - total) == 0  # False where any entry is NaN or infinite
    failed = ~any_gated | ~(ts.cond.to(work) <= cond_max) | ~(det > 0) | ~finite
    estimate = torch.add(origin, torch.nan_to_num(position, nan=0.0, posinf=0.0, neginf=0.0).T)
    return RobustResult(
        position=estimate.to(out_dtype), failed=failed, cost=cost, gated=any_gated,
        candidate=choice, converged=converged, fisher=fisher, tswls=ts,
    )

