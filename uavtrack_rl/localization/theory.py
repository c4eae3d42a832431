"""The paper's analytical positioning-error results of section IV (docs/model.md §6.3).

Theorem 2: with equal receiver distances ``d_m`` and the range-sum noise model
``sigma_m^2 = k (d_m + d_0)^2`` (docs/model.md §5), the linearised error is
``e = sqrt(k (d_m + d_0)^2 trace((M^T M)^-1))``, where ``M`` is the ``(M_rx, 3)`` Jacobian of the
range sums w.r.t. the target position (the paper's eq. (29); `range_sum_jacobian`), rows
``g_m = (s - u_m)/d_m + (s - u_0)/d_0``. With equal noise this equals the CRLB of docs/model.md §6.2.

Lemma 2: ``e = 1.5 (L_min + d_0) sqrt(k)``. The paper drops the transmitter term ``(s - u_0)/d_0``
from ``M`` ("``d_0`` is a constant") and takes ``M^T M = (4/3) I`` (a regular tetrahedron of
receivers), giving ``sqrt(trace) = sqrt(9/4) = 1.5``. **1.5 is not the geometric optimum**: with the
transmitter term kept (as the physics requires) a regular tetrahedron of receivers has
``sqrt(trace((M^T M)^-1)) = sqrt(3/16 + 3/4 + 3/4) = 1.299``, and the best 1 + 4 geometry (receiver
unit vectors at 90 degree spacing around the transmitter direction ``e_0`` with
``e_m . e_0 = (2 sqrt(3) - 3)/3 = 0.155``) reaches ``sqrt(1/(4 (1 + c)^2) + 1/(1 - c^2)) = 1.101``.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ._linalg import Sym3, sym3_adjugate
from .crlb import DEFAULT_MAX_RMSE_M

__all__ = ["LEMMA2_GEOMETRY_FACTOR", "lemma2_bound", "theorem2_error"]

#: ``sqrt(trace((M^T M)^-1))`` that Lemma 2 assumes (``M^T M = (4/3) I``): sqrt(9/4).
LEMMA2_GEOMETRY_FACTOR: float = 1.5


def theorem2_error(
    k: float | Tensor,
    d_m: float | Tensor,
    d_0: float | Tensor,
    geometry: Tensor,
    *,
    max_error_m: float = DEFAULT_MAX_RMSE_M,
) -> Tensor:
    """Theorem 2's positioning error ``e = sqrt(k (d_m + d_0)^2 trace((M^T M)^-1))`` (docs/model.md §6.3).

    Args:
        k: noise coefficient of ``sigma_m^2 = k (d_m + d_0)^2`` (dimensionless), scalar or
            broadcastable to ``(...)``.
        d_m: m, the common passive-UAV-to-target distance (Theorem 2 assumes them equal).
        d_0: m, the active-UAV-to-target distance.
        geometry: ``(..., M, 3)`` the matrix ``M`` of eq. (29), e.g. from `range_sum_jacobian`.
        max_error_m: value returned where ``M^T M`` is singular (the error is then unbounded).

    Returns:
        ``(...)`` m, in ``(0, max_error_m]``.
    """
    mtm = geometry.transpose(-1, -2) @ geometry
    info = Sym3(mtm[..., 0, 0], mtm[..., 0, 1], mtm[..., 0, 2],
                mtm[..., 1, 1], mtm[..., 1, 2], mtm[..., 2, 2])
    adj, det = sym3_adjugate(info)
    trace_inv = adj.diagonal_sum() / det  # trace((M^T M)^-1) = trace(adj) / det
    k_t = torch.as_tensor(k, dtype=geometry.dtype, device=geometry.device)
    dist = torch.as_tensor(d_m, dtype=geometry.dtype, device=geometry.device) + torch.as_tensor(
        d_0, dtype=geometry.dtype, device=geometry.device
    )
    err_sq = k_t * dist * dist * trace_inv
    cap_sq = max_error_m * max_error_m
    valid = (det > 0) & torch.isfinite(err_sq) & (err_sq >= 0)
    err_sq = torch.where(valid, err_sq, cap_sq).clamp_max(cap_sq)
    return err_sq.sqrt()


def lemma2_bound(
    l_min: float | Tensor, d0: float | Tensor, k: float | Tensor
) -> float | Tensor:
    """Lemma 2's minimum positioning error ``e = 1.5 (L_min + d_0) sqrt(k)`` (docs/model.md §6.3), in m.

    Args:
        l_min: m, the safety distance ``L_min`` (the common passive-to-target distance).
        d0: m, the active-UAV-to-target distance.
        k: noise coefficient of ``sigma_m^2 = k (d_m + d_0)^2``.

    Returns:
        A float if every argument is a Python number, else a tensor (broadcast).

    The factor 1.5 is the paper's (see the module docstring): it is not the geometric optimum,
    which is 1.101 (a regular tetrahedron of receivers: 1.299).

    Example:
        >>> round(lemma2_bound(100.0, 100.0, 1.547e-5), 2)
        1.18
    """
    if isinstance(k, Tensor):
        return LEMMA2_GEOMETRY_FACTOR * (l_min + d0) * k.sqrt()
    if isinstance(l_min, Tensor) or isinstance(d0, Tensor):
        return LEMMA2_GEOMETRY_FACTOR * (l_min + d0) * math.sqrt(k)
    return LEMMA2_GEOMETRY_FACTOR * (float(l_min) + float(d0)) * math.sqrt(float(k))
