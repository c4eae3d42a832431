"""Cramer-Rao bound of bistatic range-sum localisation (docs/model.md §6.2), batched and always finite.

Range-sum model (eq. 2): ``r_m(s) = ||s - u_0|| + ||s - u_m||``, independent Gaussian noise with
variance ``sigma_m^2``. Its Jacobian rows are
``g_m = (s - u_0)/||s - u_0|| + (s - u_m)/||s - u_m||`` (the matrix ``M`` of the paper's
eq. (29)), the Fisher information is
``J = sum_m g_m g_m^T / sigma_m^2`` and every unbiased estimator has
``RMSE >= sqrt(trace(J^-1))``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from ._linalg import Sym3, receiver_rows, sqrt_pos, sym3_adjugate, wdot
from .estimator import MIN_DISTANCE_M, MIN_VARIANCE_M2

__all__ = [
    "DEFAULT_MAX_RMSE_M",
    "crlb_from_information",
    "crlb_from_rows",
    "crlb_rmse",
    "fisher_information",
    "inverse_variance_rows",
    "jacobian_rows",
    "range_sum_jacobian",
    "unit_rows",
]

#: Cap (m) returned by `crlb_rmse` where the Fisher information is singular (coplanar geometry,
#: coincident UAVs): the bound is then infinite, and the cap keeps logs and means finite.
DEFAULT_MAX_RMSE_M: float = 1.0e6


def range_sum_jacobian(target: Tensor, transmitter: Tensor, receivers: Tensor) -> Tensor:
    """Jacobian ``d r / d s`` of the range sums w.r.t. the target position (eq. (29), docs/model.md §6.2).

    Args:
        target: ``(E, 3)`` m, the target ``s``.
        transmitter: ``(E, 3)`` m, the active UAV ``u_0``.
        receivers: ``(E, M, 3)`` m, the passive UAVs ``u_m``.

    Returns:
        ``(E, M, 3)`` dimensionless, rows ``g_m``; a unit vector of zero length (a UAV exactly at
        the target) contributes zero.
    """
    to_tx = target - transmitter
    to_rx = target.unsqueeze(-2) - receivers
    unit_tx = to_tx / to_tx.norm(dim=-1, keepdim=True).clamp_min(MIN_DISTANCE_M)
    unit_rx = to_rx / to_rx.norm(dim=-1, keepdim=True).clamp_min(MIN_DISTANCE_M)
    return unit_tx.unsqueeze(-2) + unit_rx


def fisher_information(
    target: Tensor, transmitter: Tensor, receivers: Tensor, range_variances: Tensor
) -> Tensor:
    """Fisher information of the target position, ``J = sum_m g_m g_m^T / sigma_m^2`` (docs/model.md §6.2).

    Args:
        target: ``(E, 3)`` m. transmitter: ``(E, 3)`` m. receivers: ``(E, M, 3)`` m.
        range_variances: ``(E, M)`` m^2, ``sigma_m^2`` (floored at ``MIN_VARIANCE_M2``).

    Returns:
        ``(E, 3, 3)`` m^-2, symmetric positive semi-definite.
    """
    jac = range_sum_jacobian(target, transmitter, receivers)
    weighted = jac / range_variances.clamp_min(MIN_VARIANCE_M2).unsqueeze(-1)
    return weighted.transpose(-1, -2) @ jac


def crlb_rmse(
    target: Tensor,
    transmitter: Tensor,
    receivers: Tensor,
    range_variances: Tensor,
    *,
    max_rmse_m: float = DEFAULT_MAX_RMSE_M,
    compute_dtype: torch.dtype | None = torch.float64,
) -> Tensor:
    """Root of the CRLB on the 3D position error, ``sqrt(trace(J^-1))`` (docs/model.md §6.2).

    Args:
        target: ``(E, 3)`` m, the true target position ``s``.
        transmitter: ``(E, 3)`` m, the active UAV ``u_0``.
        receivers: ``(E, M, 3)`` m, the passive UAVs ``u_m``.
        range_variances: ``(E, M)`` m^2, ``sigma_m^2`` (floored at ``MIN_VARIANCE_M2``).
        max_rmse_m: cap (m) returned where ``J`` is singular or the bound exceeds it, so the
            result is always finite (degenerate geometry, non-finite inputs).
        compute_dtype: internal dtype (None: the input dtype); the output has the input's dtype.
            float64 by default: the cofactors of an ill-conditioned ``J`` cancel, and in float32
            ``det(J) ~ sigma^-6`` overflows for sigma below ~1e-6 m.

    Returns:
        ``(E,)`` m, the smallest RMSE any unbiased estimator can reach, in ``(0, max_rmse_m]``.

    Example:
        >>> s = torch.zeros(1, 3)
        >>> u0 = torch.tensor([[0.0, 0.0, 100.0]])
        >>> # a regular tetrahedron of receivers at 100 m: sqrt(trace((G^T G)^-1)) = 1.299
        >>> tetra = torch.tensor([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / 3**0.5
        >>> u = 100.0 * tetra.unsqueeze(0)
        >>> crlb_rmse(s, u0, u, torch.ones(1, 4))
        tensor([1.2990])
    """
    out_dtype = target.dtype
    work = compute_dtype or out_dtype
    # structure-of-arrays layout, see `._linalg`: rows g_m per coordinate, (M, E) each
    s = target.to(work)
    unit_tx = unit_rows(receiver_rows(s - transmitter.to(work), work))  # (3, E)
    to_rx = [torch.sub(s[:, i], receiver_rows(receivers[:, :, i], work)) for i in range(3)]
    jac = jacobian_rows(unit_tx, to_rx)
    inv_var = inverse_variance_rows(receiver_rows(range_variances, work))
    return crlb_from_rows(jac, inv_var, max_rmse_m=max_rmse_m).to(out_dtype)


def unit_rows(to: Tensor) -> Tensor:
    """``to / ||to||`` for ``(3, ...)`` coordinate rows (the norm over dim 0, floored at
    ``MIN_DISTANCE_M``): the transmitter's unit vector ``(s - u_0)/||s - u_0||`` of ``g_m``."""
    return to * (to * to).sum(dim=0).clamp_min(MIN_DISTANCE_M**2).rsqrt()


def jacobian_rows(unit_tx: Tensor | list[Tensor], to_rx: list[Tensor]) -> list[Tensor]:
    """The rows ``g_m = unit_tx + to_rx / ||to_rx||`` (docs/model.md §6.2) per coordinate, from the three
    coordinates of ``unit_tx`` and of ``to_rx = s - u_m``; the shapes broadcast (``(M, E)`` in
    :func:`crlb_rmse`; the CRLB planner's per-scenario and per-candidate parts)."""
    inv_dm = torch.addcmul(torch.addcmul(to_rx[0] * to_rx[0], to_rx[1], to_rx[1]),
                           to_rx[2], to_rx[2]).clamp_min_(MIN_DISTANCE_M**2).rsqrt_()
    return [torch.addcmul(unit_tx[i], to_rx[i], inv_dm) for i in range(3)]


def inverse_variance_rows(variance: Tensor) -> Tensor:
    """``1 / sigma_m^2`` with the variance floored at ``MIN_VARIANCE_M2``; overwrites ``variance``,
    a fresh tensor of the working dtype."""
    return variance.clamp_min_(MIN_VARIANCE_M2).reciprocal_()


def crlb_from_rows(jac: list[Tensor], inv_var: Tensor, *, max_rmse_m: float = DEFAULT_MAX_RMSE_M) -> Tensor:
    """``sqrt(trace(J^-1))`` from the Jacobian rows (three ``(M, N)`` tensors) and ``1 / sigma_m^2``
    ``(M, N)``: ``J = sum_m g_m g_m^T / sigma_m^2`` summed over dim 0; ``(N,)`` in the rows' dtype
    (the tail of :func:`crlb_rmse`)."""
    wj = [inv_var * g for g in jac]
    return crlb_from_information(Sym3(wdot(wj[0], jac[0]), wdot(wj[0], jac[1]), wdot(wj[0], jac[2]),
                                      wdot(wj[1], jac[1]), wdot(wj[1], jac[2]), wdot(wj[2], jac[2])),
                                 max_rmse_m=max_rmse_m)


def crlb_from_information(info: Sequence[Tensor], *, max_rmse_m: float = DEFAULT_MAX_RMSE_M) -> Tensor:
    """``sqrt(trace(J^-1))`` of the Fisher information's six distinct entries ``J_00, J_01, J_02,
    J_11, J_12, J_22`` (any common shape), the cap ``max_rmse_m`` where ``J`` is singular, the bound
    exceeds it or the entries are not finite."""
    adj, det = sym3_adjugate(Sym3(*info))
    trace_inv = adj.diagonal_sum() / det  # trace(J^-1) = trace(adj J) / det J
    cap_sq = max_rmse_m * max_rmse_m
    # NaN compares False: singular, negative (rounding) or non-finite -> the cap
    valid = (det > 0) & (trace_inv > 0) & (trace_inv < cap_sq)
    trace_inv = torch.where(valid, trace_inv, cap_sq)
    return sqrt_pos(trace_inv, MIN_DISTANCE_M)
