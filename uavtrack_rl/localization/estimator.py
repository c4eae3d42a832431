"""Two-stage weighted least squares (TSWLS) localisation of the target at the BS (docs/model.md §6.1, §6.4).

One active UAV ``u_0`` transmits, ``M >= 4`` passive UAVs ``u_m`` measure the bistatic range sums
``r_hat_m = ||u_0 - s|| + ||s - u_m|| + n_m`` (eq. 2), ``n_m ~ N(0, sigma_m^2)``. The BS estimates
the target ``s`` in closed form:

* stage 1 (docs/model.md §6.1): in the transmitter-centred frame ``s' = s - u_0``, ``u'_m = u_m - u_0``,
  unknown ``theta1 = [s'; d_0]``, squaring ``||s' - u'_m|| = r_hat_m - d_0`` gives the linear rows
  ``[-2 u'_m^T, 2 r_hat_m] theta1 = r_hat_m^2 - ||u'_m||^2`` with equation error ``2 d_m n_m``,
  hence ``W1 = diag(1 / (4 d_m^2 sigma_m^2))``; ``d_m = r_hat_m / 2`` first, then re-estimated from
  the stage-1 solution (the solve is repeated for ``M > 4``; for ``M = 4`` the system is square
  and ``W1`` does not move ``theta1``) and ``cov1 = (G1^T W1 G1)^-1`` is recomputed with it;
* stage 2 (docs/model.md §6.1, linearised correction): ``Delta = s' - s'_1`` from the rows ``0 = Delta`` and
  ``d_1^2 - ||s'_1||^2 = 2 s'_1^T Delta`` with ``W2 = (B2 cov1 B2)^-1``,
  ``B2 = diag(1, 1, 1, 2 d_1)``;
* optionally ``refine_steps`` Gauss-Newton steps on the weighted range residuals.

Implementation (measured choices, see `._linalg`): everything is batched in a "structure of
arrays" layout, one contiguous ``(M, E)`` tensor per coordinate of the receivers and one ``(E,)``
tensor per matrix entry, and the 4x4 / 3x3 systems are solved by explicit formulas: a call is a
fixed number (about 280) of elementwise kernels, with no LAPACK call, no Python loop over
scenarios and no host-device synchronisation. At E = 4096, M = 4 no kernel touches more than
``M * E`` elements, which keeps ATen's OpenMP parallel regions (from 32768 elements) out of the hot
path: on a loaded 2-core CPU a parallel region waits for the busy core and costs milliseconds
(measured: 170 ms instead of 3 ms per call for an earlier version with ``(5, M, E)`` temporaries).
Arithmetic is in ``compute_dtype``, float64 by default: the normal equations square the
condition number, and with float32 arithmetic the 90th percentile of RMSE/CRLB at sigma / r = 1e-4
rises from 1.02 to 1.04 (the test geometries) or 1.11 (thinner ones), measured.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from ._linalg import Sym3, Sym4Solution, receiver_rows, sqrt_pos, sym3_solve, sym4_solve, wdot

__all__ = [
    "DEFAULT_COND_MAX",
    "DEFAULT_MAX_RANGE_RATIO",
    "DEFAULT_RIDGE",
    "MIN_DISTANCE_M",
    "MIN_VARIANCE_M2",
    "TSWLSResult",
    "tswls",
]

#: Default bound on the stage-1 condition estimate (see `tswls`, ``cond_max``). Measured on 4000
#: random starts of docs/model.md §4 (UAVs uniform in a 1 km ball, L_min = 100 m) at the default
#: noise (``k = 1.547e-5``): cond < 100 for 90 % of them, > 1e3 for 1 %, where TSWLS errors have
#: a median of ~500 m against a CRLB of ~20 m. UAVs within +-10 m (+-1 m) of a common plane at a
#: 1 km scale give cond ~1e3 (~1e4); exactly coplanar or coincident UAVs give >= 1e7 or inf.
DEFAULT_COND_MAX: float = 1.0e3
#: Default bound on ``||s_hat - u_0|| / min_m r_hat_m`` (physically ``d_0 <= r_m`` for every m).
DEFAULT_MAX_RANGE_RATIO: float = 1.5
#: Default relative Tikhonov weight of the regularised stage-1 solve used when no fallback is given.
DEFAULT_RIDGE: float = 1.0e-6
#: Floor on distances used as weights or divisors (m); keeps degenerate inputs finite.
MIN_DISTANCE_M: float = 1.0e-6
#: Floor on range-sum variances (m^2); a zero variance would give infinite weights.
MIN_VARIANCE_M2: float = 1.0e-12


class TSWLSResult(NamedTuple):
    """Output of `tswls`; ``position`` and ``stage1`` are always finite. Float tensors have the
    dtype of ``transmitter``; all are on its device.

    Attributes:
        position: ``(E, 3)`` m, the estimate of the target position (world frame): TSWLS (plus
            refinement) where ``failed`` is False, the fallback (or the regularised solve) where
            it is True.
        failed: ``(E,)`` bool, the per-scenario ``localization_failed`` flag of docs/model.md §6.4.
        stage1: ``(E, 3)`` m, the stage-1 estimate ``u_0 + s'_1`` (diagnostics, e.g. to show that
            stage 1 alone does not reach the CRLB); replaced by ``position`` where non-finite.
        cond: ``(E,)`` dimensionless, the stage-1 condition estimate compared with ``cond_max``
            (``inf`` where the stage-1 matrix is singular). Not sanitised: meant for logs.
    """

    position: Tensor
    failed: Tensor
    stage1: Tensor
    cond: Tensor


class _Columns(NamedTuple):
    """Per-receiver quantities in the transmitter frame, each ``(M, E)`` (docs/model.md §6.1)."""

    p: tuple[Tensor, Tensor, Tensor]  # m, the coordinates of u'_m = u_m - u_0
    neg_r: Tensor  # m, -r_hat_m
    r: Tensor  # m, r_hat_m
    inv_var: Tensor  # m^-2, 1 / sigma_m^2


class _Stage1System(NamedTuple):
    """Stage-1 normal equations ``F1 theta1 = b1`` in blocks, entries ``(E,)`` (docs/model.md §6.1)."""

    block: Sym3  # F1[0:3, 0:3]
    coupling: tuple[Tensor, Tensor, Tensor]  # F1[0:3, 3]
    corner: Tensor  # F1[3, 3]
    rhs: Tensor  # b1, (4, E)

    def trace(self) -> Tensor:
        return self.block.diagonal_sum() + self.corner

    def solve(self, ridge: float = 0.0) -> Sym4Solution:
        """``theta1`` and ``diag(F1^-1)``; ``ridge > 0``: ``(F1 + lambda I)``,
        ``lambda = ridge * trace(F1) / 4``."""
        if ridge <= 0:
            return sym4_solve(self.block, self.coupling, self.corner, self.rhs)
        lam = (0.25 * ridge) * self.trace()
        a = self.block
        a = a._replace(a00=a.a00 + lam, a11=a.a11 + lam, a22=a.a22 + lam)
        return sym4_solve(a, self.coupling, self.corner + lam, self.rhs)


def _stage1_system(cols: _Columns, k: Tensor, omega: Tensor) -> _Stage1System:
    """Stage-1 normal equations (docs/model.md §6.1).

    With ``a_m = [u'_m; -r_hat_m]`` the design rows are ``G1_m = -2 a_m^T`` and ``h1_m = -2 k_m``
    (``k_m = (||u'_m||^2 - r_hat_m^2) / 2``), so ``F1 = G1^T W1 G1 = sum_m omega_m a_m a_m^T`` and
    ``b1 = G1^T W1 h1 = sum_m omega_m k_m a_m`` with ``omega_m = 4 W1_m = 1 / (d_m^2 sigma_m^2)``
    (a constant factor in ``omega`` cancels in ``theta1`` and in the condition estimate).
    """
    a = (*cols.p, cols.neg_r)
    wa = [omega * x for x in a]
    f = {(i, j): wdot(wa[i], a[j]) for i in range(4) for j in range(i, 4)}
    return _Stage1System(
        block=Sym3(f[0, 0], f[0, 1], f[0, 2], f[1, 1], f[1, 2], f[2, 2]),
        coupling=(f[0, 3], f[1, 3], f[2, 3]),
        corner=f[3, 3],
        rhs=torch.stack([wdot(w, k) for w in wa]),
    )


def _stage2_correction(cols: _Columns, theta: Tensor, omega: Tensor) -> Tensor:
    """Linearised stage-2 correction ``Delta`` ``(3, E)`` (docs/model.md §6.1).

    With ``P = B2^-1 G2 = [I3; q^T]``, ``q = s'_1 / d_1`` and ``cov1 = F1^-1`` (re-estimated
    ``d_m``): ``G2^T W2 G2 = P^T F1 P = sum_m omega_m c_m c_m^T`` with ``c_m = u'_m - r_hat_m q``,
    and ``G2^T W2 h2 = eta sum_m omega_m c_m (-r_hat_m)`` with
    ``eta = (d_1^2 - ||s'_1||^2) / (2 d_1)``; ``omega = 4 W1`` scales both sides alike.
    """
    s1, d1 = theta[:3], theta[3]
    inv_d1 = d1.reciprocal()
    q = s1 * inv_d1
    c = [torch.addcmul(cols.p[i], cols.neg_r, q[i]) for i in range(3)]
    wc = [omega * x for x in c]
    normal = Sym3(wdot(wc[0], c[0]), wdot(wc[0], c[1]), wdot(wc[0], c[2]),
                  wdot(wc[1], c[1]), wdot(wc[1], c[2]), wdot(wc[2], c[2]))
    eta = torch.addcmul(-(s1 * s1).sum(dim=0), d1, d1).mul_(inv_d1).mul_(0.5)
    rhs = torch.stack([wdot(w, cols.neg_r) for w in wc]).mul_(eta)
    return sym3_solve(normal, rhs[0], rhs[1], rhs[2])


def _gauss_newton(cols: _Columns, position: Tensor, steps: int) -> Tensor:
    """``steps`` Gauss-Newton steps on ``sum_m (r_hat_m - r_m(s))^2 / sigma_m^2`` (docs/model.md §6.1).

    A step is kept, per scenario, only where the weighted cost does not increase (and is not
    NaN), so the refinement never makes the fit worse. ``position``: ``(3, E)`` m in the
    transmitter frame; returns the same.
    """

    def evaluate(pos: Tensor) -> tuple[Tensor, Tensor, Tensor, list[Tensor]]:
        """Cost, residuals ``(M, E)``, ``s'/||s'||`` and ``(s' - u'_m)/||s' - u'_m||``."""
        d0_sq = (pos * pos).sum(dim=0).clamp_min(MIN_DISTANCE_M**2)
        d0_inv = d0_sq.rsqrt()
        offsets = [pos[i] - cols.p[i] for i in range(3)]  # s' - u'_m
        dm_sq = torch.addcmul(torch.addcmul(offsets[0] * offsets[0], offsets[1], offsets[1]),
                              offsets[2], offsets[2]).clamp_min_(MIN_DISTANCE_M**2)
        dm_inv = dm_sq.rsqrt()
        residual = cols.r - dm_sq * dm_inv - d0_sq * d0_inv  # r_hat_m - r_m(s), eq. 2
        cost = wdot(residual * cols.inv_var, residual)
        return cost, residual, pos * d0_inv, [o * dm_inv for o in offsets]

    cost, residual, unit_tx, unit_rx = evaluate(position)
    for _ in range(steps):
        # Jacobian rows g_m = s'/||s'|| + (s' - u'_m)/||s' - u'_m|| (docs/model.md §6.2)
        jac = [unit_rx[i] + unit_tx[i] for i in range(3)]
        wj = [cols.inv_var * x for x in jac]
        normal = Sym3(wdot(wj[0], jac[0]), wdot(wj[0], jac[1]), wdot(wj[0], jac[2]),
                      wdot(wj[1], jac[1]), wdot(wj[1], jac[2]), wdot(wj[2], jac[2]))
        step = sym3_solve(normal, wdot(wj[0], residual), wdot(wj[1], residual),
                          wdot(wj[2], residual))
        candidate = position + step
        new_cost, new_residual, new_unit_tx, new_unit_rx = evaluate(candidate)
        accept = new_cost <= cost  # False where the new cost is NaN
        position = torch.where(accept, candidate, position)
        cost = torch.where(accept, new_cost, cost)
        residual = torch.where(accept, new_residual, residual)
        unit_tx = torch.where(accept, new_unit_tx, unit_tx)
        unit_rx = [torch.where(accept, n, o) for n, o in zip(new_unit_rx, unit_rx)]
    return position


def _finite_columns(x: Tensor) -> Tensor:
    """``(E,)`` True where the ``(K, E)`` tensor is finite in every row (NaN, +-inf propagate)."""
    total = x.sum(dim=0)
    return (total - total) == 0


def tswls(
    transmitter: Tensor,
    receivers: Tensor,
    range_sums: Tensor,
    range_variances: Tensor,
    *,
    refine_steps: int = 0,
    fallback: Tensor | None = None,
    cond_max: float = DEFAULT_COND_MAX,
    stage2: bool = True,
    max_range_ratio: float = DEFAULT_MAX_RANGE_RATIO,
    ridge: float = DEFAULT_RIDGE,
    compute_dtype: torch.dtype | None = torch.float64,
) -> TSWLSResult:
    """Locate the target from bistatic range sums by TSWLS (docs/model.md §6.1) with failure handling (6.4).

    Args:
        transmitter: ``(E, 3)`` m, the active UAV ``u_0``.
        receivers: ``(E, M, 3)`` m, the passive UAVs ``u_m``, ``M >= 4``.
        range_sums: ``(E, M)`` m, measured ``r_hat_m = ||u_0 - s|| + ||s - u_m|| + n_m`` (eq. 2).
        range_variances: ``(E, M)`` m^2, ``sigma_m^2`` (floored at `MIN_VARIANCE_M2`).
        refine_steps: Gauss-Newton steps on the weighted range residuals after stage 2 (config
            ``localization.refine_steps``); each step is kept only where it lowers the cost.
        fallback: ``(E, 3)`` m, the estimate to return where localisation fails (the BS's
            previous estimate). Without it, failed rows get a ridge-regularised stage-1 solve.
        cond_max: failure threshold on the stage-1 condition estimate
            ``cond = sqrt(trace(F1) max_i (F1^-1)_ii)``, ``F1 = G1^T W1 G1``, which lies within a
            factor 2 of the 2-norm condition number of the weighted design ``W1^1/2 G1`` (its
            columns all have units of metres, so no column scaling is applied: a coordinate the
            geometry does not resolve, e.g. near-coplanar UAVs, shows as a tiny eigenvalue);
            ``inf`` where ``F1`` is singular.
        stage2: apply the stage-2 correction (False: return the stage-1 estimate).
        max_range_ratio: an estimate farther than ``max_range_ratio * min_m r_hat_m`` from the
            transmitter is absurd (noise-free, ``d_0 <= r_m`` for every m) and flagged failed.
        ridge: relative Tikhonov weight ``lambda = ridge * trace(F1) / 4`` of the regularised
            solve used for failed rows when ``fallback`` is None.
        compute_dtype: dtype of the internal arithmetic (None: the input dtype). The result is
            cast back to the dtype of ``transmitter``.

    Returns:
        `TSWLSResult` ``(position, failed, stage1, cond)``.

    A row is ``failed`` when (docs/model.md §6.4): the estimate is non-finite (any non-finite input makes
    it so; an infinite variance makes ``F1`` singular instead); ``cond > cond_max``
    (near-coplanar, coincident or otherwise ill-conditioned geometry); the stage-1 ``d_0``
    estimate is not positive; or the estimate is absurd (``max_range_ratio``). Failed rows get
    ``fallback`` (non-finite entries replaced by 0), else the ridge solve, else ``u_0``.

    Example:
        >>> s = torch.tensor([[0.0, 0.0, 100.0]])
        >>> u0 = torch.tensor([[300.0, 0.0, 150.0]])
        >>> u = torch.tensor([[[0.0, 300.0, 50.0], [-300.0, 0.0, 250.0],
        ...                    [0.0, -300.0, 120.0], [100.0, 100.0, 400.0]]])
        >>> r = (s - u0).norm(dim=-1, keepdim=True) + (s.unsqueeze(1) - u).norm(dim=-1)
        >>> out = tswls(u0, u, r, torch.full_like(r, 1e-4))
        >>> torch.allclose(out.position, s, atol=1e-3), bool(out.failed)
        (True, False)
    """
    if receivers.ndim != 3 or receivers.shape[-1] != 3:
        raise ValueError(f"receivers must have shape (E, M, 3), got {tuple(receivers.shape)}")
    num_receivers = receivers.shape[1]
    if num_receivers < 4:
        raise ValueError(
            f"tswls needs M >= 4 receivers for 3D localisation (config `n_passive` >= 4), "
            f"got receivers.shape[1] = {num_receivers}"
        )
    if refine_steps < 0:
        raise ValueError(f"refine_steps must be >= 0, got {refine_steps}")
    out_dtype = transmitter.dtype
    work = compute_dtype or out_dtype

    # per-receiver columns, (M, E) each (docs/model.md §6.1)
    u0 = transmitter.to(work)  # (E, 3)
    r = receiver_rows(range_sums, work)
    inv_var = receiver_rows(range_variances, work).clamp_min_(MIN_VARIANCE_M2).reciprocal_()
    p = tuple(receiver_rows(receivers[:, :, i], work).sub_(u0[:, i]) for i in range(3))  # u'_m
    cols = _Columns(p, -r, r, inv_var)
    # k_m = (||u'_m||^2 - r_hat_m^2) / 2 = -h1_m / 2
    k = torch.addcmul(torch.addcmul(p[0] * p[0], p[1], p[1]), p[2], p[2])
    k = k.addcmul_(r, r, value=-1.0).mul_(0.5)

    # Stage 1, first pass with d_m = r_hat_m / 2: omega ~ 1 / (r_hat_m^2 sigma_m^2)
    first = _stage1_system(cols, k, inv_var / (r * r).clamp_min(MIN_DISTANCE_M**2))
    system, sol = first, first.solve()
    theta = sol.x  # theta1 = [s'_1; d_1], (4, E)
    # re-estimated d_m = ||s'_1 - u'_m||; W1 and cov1 = F1^-1 are recomputed with it
    offsets = [theta[i] - p[i] for i in range(3)]
    dm_sq = torch.addcmul(torch.addcmul(offsets[0] * offsets[0], offsets[1], offsets[1]),
                          offsets[2], offsets[2])
    omega = inv_var / dm_sq.clamp_min_(MIN_DISTANCE_M**2)  # 1 / (d_m^2 sigma_m^2) = 4 W1
    if num_receivers > 4:  # second solve; for M = 4 the square system gives the same theta1
        system = _stage1_system(cols, k, omega)
        sol = system.solve()
        theta = sol.x
    # condition estimate of F1 (see cond_max): trace(F1) max_i (F1^-1)_ii, scale-free
    cond_sq = system.trace() * sol.inverse_diagonal.amax(dim=0)
    cond_ok = (sol.inverse_diagonal.amin(dim=0) > 0) & (cond_sq < torch.inf)  # False for NaN
    cond = torch.where(cond_ok, sqrt_pos(cond_sq, 1.0), torch.inf)

    s1, d1 = theta[:3], theta[3]
    position = s1 + _stage2_correction(cols, theta, omega) if stage2 else s1
    if refine_steps > 0:
        position = _gauss_newton(cols, position, refine_steps)

    # Failure detection (docs/model.md §6.4). Any non-finite input makes theta1 non-finite (an infinite
    # variance instead makes F1 singular: cond = inf).
    range_limit = (-max_range_ratio) * cols.neg_r.amax(dim=0)  # max_range_ratio * min_m r_hat_m
    failed = (
        ~_finite_columns(position)
        | ~(cond <= cond_max)
        | ~(d1 > 0)
        | ((position * position).sum(dim=0) > range_limit * range_limit)
    )

    safe_u0 = torch.nan_to_num(u0, nan=0.0, posinf=0.0, neginf=0.0)
    if fallback is not None:
        replacement = torch.nan_to_num(fallback.to(work), nan=0.0, posinf=0.0, neginf=0.0)
    else:
        # regularised stage-1 solve (F1 + lambda I) theta = b1, lambda = ridge * trace(F1) / 4
        # (first-pass weights: the re-estimated ones come from the failed solution)
        replacement = torch.add(safe_u0, first.solve(ridge).x[:3].T)
        usable = _finite_columns(replacement.T).unsqueeze(-1)
        replacement = torch.where(usable, replacement, safe_u0)
    estimate = torch.where(failed.unsqueeze(-1), replacement, torch.add(safe_u0, position.T))
    stage1 = torch.where(_finite_columns(s1).unsqueeze(-1), torch.add(safe_u0, s1.T), estimate)
    return TSWLSResult(
        position=estimate.to(out_dtype),
        failed=failed,
        stage1=stage1.to(out_dtype),
        cond=cond.to(out_dtype),
    )
