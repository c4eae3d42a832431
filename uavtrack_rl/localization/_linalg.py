"""Closed-form batched solves of the tiny symmetric systems used by localisation.

The estimators here solve one 3x3 or 4x4 symmetric system per scenario, for E in the thousands,
every environment step. Measured at E = 4096, float64, on the project's 2-core CPU:
``torch.linalg.solve`` on ``(E, 4, 4)`` costs about 0.65 ms (per-matrix LAPACK overhead),
``torch.linalg.eigvalsh`` 5 ms, a Cholesky ``cholesky_ex`` 0.5 ms; vectorised ``(3, 3, E)``
formulas lose to gathers and broadcasts over large temporaries. The cheapest route is the
"structure of arrays" one used below: each matrix entry is one contiguous ``(E,)`` tensor and a
solve is a few dozen elementwise kernels (about 4 us each), fused with ``addcmul`` where possible.

The formulas are exact for non-singular systems; singular or non-finite systems give zero
determinants or non-finite outputs, which the callers detect and flag (docs/model.md §6.4).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

__all__ = [
    "Sym3",
    "Sym4Solution",
    "receiver_rows",
    "sqrt_pos",
    "sym3_adjugate",
    "sym3_apply",
    "sym3_solve",
    "sym4_solve",
    "wdot",
]


class Sym3(NamedTuple):
    """The six distinct entries of a batch of symmetric 3x3 matrices, each of shape ``(E,)``."""

    a00: Tensor
    a01: Tensor
    a02: Tensor
    a11: Tensor
    a12: Tensor
    a22: Tensor

    def diagonal_sum(self) -> Tensor:
        """Trace, ``(E,)``."""
        return self.a00 + self.a11 + self.a22


def _mul_sub(a: Tensor, b: Tensor, c: Tensor, d: Tensor) -> Tensor:
    """``a * b - c * d`` in two kernels."""
    return torch.addcmul(a * b, c, d, value=-1.0)


def _dot3(a0: Tensor, a1: Tensor, a2: Tensor, b0: Tensor, b1: Tensor, b2: Tensor) -> Tensor:
    """``a0 b0 + a1 b1 + a2 b2`` in three kernels."""
    return torch.addcmul(torch.addcmul(a0 * b0, a1, b1), a2, b2)


def sym3_adjugate(a: Sym3) -> tuple[Sym3, Tensor]:
    """Adjugate and determinant of a batch of symmetric 3x3 matrices: ``A^-1 = adj / det``."""
    c00 = _mul_sub(a.a11, a.a22, a.a12, a.a12)
    c01 = _mul_sub(a.a02, a.a12, a.a01, a.a22)
    c02 = _mul_sub(a.a01, a.a12, a.a02, a.a11)
    c11 = _mul_sub(a.a00, a.a22, a.a02, a.a02)
    c12 = _mul_sub(a.a01, a.a02, a.a00, a.a12)
    c22 = _mul_sub(a.a00, a.a11, a.a01, a.a01)
    det = _dot3(a.a00, a.a01, a.a02, c00, c01, c02)  # Laplace expansion along row 0
    return Sym3(c00, c01, c02, c11, c12, c22), det


def sym3_apply(m: Sym3, v0: Tensor, v1: Tensor, v2: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Matrix-vector product ``m @ v`` for a batch of symmetric 3x3 ``m`` (9 kernels)."""
    return (
        _dot3(m.a00, m.a01, m.a02, v0, v1, v2),
        _dot3(m.a01, m.a11, m.a12, v0, v1, v2),
        _dot3(m.a02, m.a12, m.a22, v0, v1, v2),
    )


def sym3_solve(a: Sym3, v0: Tensor, v1: Tensor, v2: Tensor) -> Tensor:
    """Solve ``A x = v`` by the adjugate; ``(3, E)``, non-finite where ``A`` is singular."""
    adj, det = sym3_adjugate(a)
    return torch.stack(sym3_apply(adj, v0, v1, v2)) / det


class Sym4Solution(NamedTuple):
    """Solution ``x`` ``(4, E)`` of a symmetric 4x4 system and ``diag(F^-1)`` ``(4, E)``."""

    x: Tensor
    inverse_diagonal: Tensor


def sym4_solve(a: Sym3, g: tuple[Tensor, Tensor, Tensor], phi: Tensor, b: Tensor) -> Sym4Solution:
    """Solve ``F x = b``, ``F = [[A, g], [g^T, phi]]``, by the 3x3 / 1x1 Schur complement.

    ``schur = phi - g^T A^-1 g``, ``x_3 = (b_3 - g^T A^-1 b_{0:3}) / schur``,
    ``x_{0:3} = A^-1 (b_{0:3} - g x_3)``, ``diag(F^-1) = [diag(A^-1) + (A^-1 g)^2 / schur,
    1 / schur]``. For symmetric positive (semi-)definite ``F``, eigenvalue interlacing gives
    ``cond(A) <= cond(F)``: the block route is no worse conditioned than ``F`` itself.

    Args:
        a: the leading symmetric 3x3 block, entries ``(E,)``.
        g: ``F[0:3, 3]``, three ``(E,)`` tensors.
        phi: ``F[3, 3]``, ``(E,)``.
        b: ``(4, E)`` right-hand side.
    """
    adj, det = sym3_adjugate(a)
    # det * A^-1 g and det * A^-1 b_{0:3}
    yg0, yg1, yg2 = sym3_apply(adj, *g)
    yb0, yb1, yb2 = sym3_apply(adj, b[0], b[1], b[2])
    schur_det = torch.addcmul(-_dot3(*g, yg0, yg1, yg2), phi, det)  # det(A) * schur = det(F)
    x3 = torch.addcmul(-_dot3(*g, yb0, yb1, yb2), b[3], det) / schur_det
    inv_det = det.reciprocal()
    inv_fdet = schur_det.reciprocal()
    x = torch.stack(
        [
            torch.addcmul(yb0, yg0, x3, value=-1.0) * inv_det,
            torch.addcmul(yb1, yg1, x3, value=-1.0) * inv_det,
            torch.addcmul(yb2, yg2, x3, value=-1.0) * inv_det,
            x3,
        ]
    )
    inv_diag = torch.stack(
        [
            torch.addcmul(adj.a00, yg0 * yg0, inv_fdet) * inv_det,
            torch.addcmul(adj.a11, yg1 * yg1, inv_fdet) * inv_det,
            torch.addcmul(adj.a22, yg2 * yg2, inv_fdet) * inv_det,
            det * inv_fdet,
        ]
    )
    return Sym4Solution(x, inv_diag)


def sqrt_pos(x: Tensor, floor: float) -> Tensor:
    """``sqrt(max(x, floor**2))`` computed as ``x * rsqrt(x)``.

    Equal to ``torch.sqrt`` up to rounding. It exists because ATen runs ``sqrt`` (an MKL VML op)
    through an OpenMP parallel region from 2048 elements on, which stalls for milliseconds when
    the other cores are busy (measured on the 2-core CPU: 15 us with 1 thread, 7.8 ms with 2
    threads under load, for 4096 doubles); ``rsqrt`` and multiplication do not.
    ``floor`` (> 0, same unit as the result) keeps the result finite and positive for ``x <= 0``;
    NaN stays NaN.
    """
    x = x.clamp_min(floor * floor)
    return x * x.rsqrt()


def receiver_rows(x: Tensor, dtype: torch.dtype) -> Tensor:
    """``x.T`` as a new contiguous tensor of ``dtype``, ``(E, M)`` (any strides) -> ``(M, E)``.

    One copy kernel that converts and transposes; note that ``x.to(dtype)`` returns ``x`` itself
    (possibly strided) when the dtype already matches.
    """
    out = torch.empty((x.shape[1], x.shape[0]), dtype=dtype, device=x.device)
    return out.copy_(x.T)


def wdot(weighted: Tensor, other: Tensor) -> Tensor:
    """``sum_m weighted[m] * other[m]``: ``(M, E), (M, E) -> (E,)`` (a weighted Gram entry)."""
    return (weighted * other).sum(dim=0)
