"""Controlled-UAV kinematics (paper eq. 1, docs/model.md §2).

Pure batched tensor functions: positions ``(E, A, 3)`` in metres, angles in radians, speeds in m/s.
dtype and device follow the inputs.
"""

from __future__ import annotations

import functools
import math

import torch
from torch import Tensor

__all__ = ["YAW_MODES", "direction_vector", "distance", "step_uavs", "wrap_angle"]

YAW_MODES = ("relative", "absolute")
_TWO_PI = 2.0 * math.pi


def wrap_angle(angle: Tensor) -> Tensor:
    """Wrap angles (rad, any shape) into ``[-pi, pi)``.

    ``angle - 2 pi floor((angle + pi) / (2 pi))`` (cheaper than ``remainder`` on CPU); a final clamp to
    ``[-pi, pi)`` in the tensor's dtype removes the rounding of inputs within an ulp of the boundary.
    """
    shifted = angle + math.pi
    wrapped = shifted - _TWO_PI * torch.floor(shifted * (1.0 / _TWO_PI)) - math.pi
    low, high = _pi_bounds(angle.dtype)
    return wrapped.clamp(low, high)


@functools.lru_cache(maxsize=None)
def _pi_bounds(dtype: torch.dtype) -> tuple[float, float]:
    """``(-p, p)``, ``p`` the largest ``dtype`` value below ``pi`` (so the range is inside ``[-pi, pi)``)."""
    pi = torch.tensor(math.pi, dtype=dtype)
    if float(pi) >= math.pi:
        pi = torch.nextafter(pi, torch.zeros_like(pi))
    return -float(pi), float(pi)


def distance(a: Tensor, b: Tensor, dim: int = -1) -> Tensor:
    """Euclidean distance (m) over the coordinate axis ``dim`` (size 3), broadcasting ``a`` against
    ``b``: ``sqrt`` of a sum of squares one coordinate at a time (cheaper than ``norm`` here: a
    broadcast over a size-3 inner dim is about twice as slow on CPU at E = 4096). The env's distances
    (constraints (13e)-(13f), the error) and the planner's UAV-UAV distances use it, so both count
    violations alike; the values do not depend on which axis holds the coordinates."""
    sq = [(a.select(dim, i) - b.select(dim, i)).square_() for i in range(3)]
    return (sq[0] + sq[1]).add_(sq[2]).sqrt_()


def direction_vector(yaw: Tensor, pitch: Tensor) -> Tensor:
    """Unit flight direction of eq. 1: ``[cos(yaw) cos(pitch), sin(yaw) cos(pitch), sin(pitch)]``.

    Args:
        yaw: ``(...)`` heading (rad, from +x towards +y).
        pitch: ``(...)`` flight-path angle (rad, positive = climb); broadcastable with ``yaw``.

    Returns:
        ``(..., 3)`` unit vectors.
    """
    yaw, pitch = torch.broadcast_tensors(yaw, pitch)
    cos_pitch = torch.cos(pitch)
    out = yaw.new_empty((*yaw.shape, 3))
    torch.mul(torch.cos(yaw), cos_pitch, out=out[..., 0])
    torch.mul(torch.sin(yaw), cos_pitch, out=out[..., 1])
    torch.sin(pitch, out=out[..., 2])
    return out


def step_uavs(
    positions: Tensor,
    headings: Tensor,
    yaw_action: Tensor,
    pitch_action: Tensor,
    speed: Tensor | float,
    dt_s: float,
    yaw_mode: str = "relative",
    z_min_m: float = 10.0,
) -> tuple[Tensor, Tensor, Tensor]:
    """Move every controlled UAV one slot (eq. 1, docs/model.md §2).

    ``u_{t+1} = u_t + v dt [cos(yaw) cos(pitch), sin(yaw) cos(pitch), sin(pitch)]``.

    Args:
        positions: ``(E, A, 3)`` current positions (m).
        headings: ``(E, A)`` current headings (rad).
        yaw_action: ``(E, A)`` yaw action (rad). ``yaw_mode="relative"`` **[D]** (default): a heading
            change, ``new heading = wrap(heading + yaw_action)``, and this slot's motion uses the new
            heading. ``"absolute"`` (the paper read literally): ``new heading = wrap(yaw_action)``.
        pitch_action: ``(E, A)`` absolute flight-path angle (rad).
        speed: ``(E, A)`` tensor or a float, flight speed (m/s).
        dt_s: slot duration (s).
        yaw_mode: ``"relative"`` or ``"absolute"`` (config ``kinematics.yaw_mode``).
        z_min_m: altitude floor **[D]** (m): a move ending below it is clipped to it and flagged.

    Returns:
        ``(new_positions (E, A, 3), new_headings (E, A), altitude_clipped (E, A) bool)``.
    """
    if yaw_mode == "relative":
        new_headings = wrap_angle(headings + yaw_action)
    elif yaw_mode == "absolute":
        new_headings = wrap_angle(yaw_action + torch.zeros_like(headings))
    else:
        raise ValueError(f"kinematics.yaw_mode={yaw_mode!r} is not allowed; choose one of {YAW_MODES}")
    step_m = torch.as_tensor(speed, dtype=positions.dtype, device=positions.device) * dt_s
    # eq. 1 written component-wise into one buffer (cheaper than stacking a direction vector).
    level_m = step_m * torch.cos(pitch_action)
    new_positions = torch.empty_like(positions)
    torch.addcmul(positions[..., 0], level_m, torch.cos(new_headings), out=new_positions[..., 0])
    torch.addcmul(positions[..., 1], level_m, torch.sin(new_headings), out=new_positions[..., 1])
    altitude = torch.addcmul(positions[..., 2], step_m, torch.sin(pitch_action))
    altitude_clipped = altitude < z_min_m  # docs/model.md §2 [D] altitude floor
    torch.clamp_min(altitude, z_min_m, out=new_positions[..., 2])
    return new_positions, new_headings, altitude_clipped
