"""Episode-start placement of the controlled UAVs (docs/model.md §4), batched rejection sampling."""

from __future__ import annotations

import math

import torch
from torch import Tensor


def planarity(points: Tensor) -> Tensor:
    """Scale-free flatness of a point set: ``sqrt(l_min / l_max)`` of its scatter matrix.

    Args:
        points: ``(E, A, 3)`` positions (m).

    Returns:
        ``(E,)`` in ``[0, 1]``; 0 for exactly coplanar (or collinear) points.
    """
    centred = points - points.mean(dim=-2, keepdim=True)
    scatter = centred.transpose(-1, -2) @ centred
    eig = torch.linalg.eigvalsh(scatter.double()).clamp_min(0.0)
    return torch.sqrt(eig[..., 0] / eig[..., -1].clamp_min(1e-30)).to(points.dtype)


def pairwise_distances(points: Tensor) -> Tensor:
    """``(E, A, 3) -> (E, A, A)`` Euclidean distances."""
    diff = points.unsqueeze(-2) - points.unsqueeze(-3)
    return diff.norm(dim=-1)


def _uniform(shape, generator, device, dtype, lo=0.0, hi=1.0) -> Tensor:
    return lo + (hi - lo) * torch.rand(shape, generator=generator, device=device, dtype=dtype)


def _draw_offsets(n: int, a: int, target_z: Tensor, *, mode: str, radius_m: float, distance_m: float,
                  l_min_m: float, z_min_m: float, generator: torch.Generator, inner_tries: int) -> Tensor:
    """Per-UAV offsets from the target meeting the per-UAV rules (altitude, target distance)."""
    device, dtype = target_z.device, target_z.dtype
    tz = target_z.view(n, 1)
    if mode == "distance":
        # Exactly distance d, direction uniform on the spherical cap whose altitude stays >= z_min.
        lo = ((z_min_m - tz) / distance_m).clamp(-1.0, 1.0).expand(n, a)
        cos_polar = lo + (1.0 - lo) * _uniform((n, a), generator, device, dtype)
        azimuth = _uniform((n, a), generator, device, dtype, -math.pi, math.pi)
        sin_polar = (1.0 - cos_polar**2).clamp_min(0.0).sqrt()
        unit = torch.stack((sin_polar * azimuth.cos(), sin_polar * azimuth.sin(), cos_polar), dim=-1)
        return distance_m * unit
    # Uniform in the ball, redrawing each UAV that is below z_min or closer than L_min to the target.
    offsets = torch.zeros(n, a, 3, device=device, dtype=dtype)
    bad = torch.ones(n, a, dtype=torch.bool, device=device)
    for _ in range(inner_tries):
        k = int(bad.sum())
        if k == 0:
            break
        cand = _uniform((k, 3), generator, device, dtype, -radius_m, radius_m)
        offsets[bad] = cand
        z = offsets[..., 2] + tz
        r = offsets.norm(dim=-1)
        bad = (r > radius_m) | (r < l_min_m) | (z < z_min_m)
    return offsets


def sample_start(target_start: Tensor, n_uavs: int, *, mode: str, radius_m: float, distance_m: float,
                 l_min_m: float, z_min_m: float, min_planarity: float, max_tries: int,
                 generator: torch.Generator) -> tuple[Tensor, Tensor, Tensor]:
    """Draw the controlled UAVs' start positions and headings (docs/model.md §4).

    ``mode="ball"``: uniform in a ball of ``radius_m`` around the target; ``mode="distance"``: exactly
    ``distance_m`` from the target in uniform directions. Starts are redrawn (whole scenario) while any
    pairwise distance is below ``l_min_m`` or the UAVs are nearly coplanar (:func:`planarity` below
    ``min_planarity``); per UAV while below ``z_min_m`` or closer than ``l_min_m`` to the target.

    Args:
        target_start: ``(E, 3)`` target position at slot 0 (m).

    Returns:
        positions ``(E, A, 3)`` (m), headings ``(E, A)`` (rad), accepted ``(E,)`` bool (False where
        ``max_tries`` ran out; those keep their last draw).
    """
    e = target_start.shape[0]
    device, dtype = target_start.device, target_start.dtype
    positions = torch.zeros(e, n_uavs, 3, device=device, dtype=dtype)
    todo = torch.ones(e, dtype=torch.bool, device=device)
    eye = torch.eye(n_uavs, dtype=torch.bool, device=device)
    for _ in range(max_tries):
        idx = todo.nonzero().squeeze(-1)
        if idx.numel() == 0:
            break
        tgt = target_start[idx]
        cand = tgt.unsqueeze(-2) + _draw_offsets(
            idx.numel(), n_uavs, tgt[:, 2], mode=mode, radius_m=radius_m, distance_m=distance_m,
            l_min_m=l_min_m, z_min_m=z_min_m, generator=generator, inner_tries=max_tries)
        too_close = (pairwise_distances(cand) < l_min_m) & ~eye
        ok = ~too_close.flatten(1).any(dim=1) & (planarity(cand) >= min_planarity)
        positions[idx] = cand
        todo[idx[ok]] = False
    headings = _uniform((e, n_uavs), generator, device, dtype, -math.pi, math.pi)
    return positions, headings, ~todo
