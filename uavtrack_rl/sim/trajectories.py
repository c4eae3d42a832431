"""Scripted target trajectories (docs/model.md §3).

The target's whole episode is precomputed at reset: every function returns ``(E, V+1, 3)`` positions
(m) for slots ``0..V``. Shapes are **[D]** (the paper gives only end points). All curved shapes are
polylines whose every step is exactly ``speed * dt`` long, built with the kinematics of eq. 1:

- ``c_curve``: constant turn rate ``sweep / V`` per slot. The step of slot ``k`` uses the heading
  ``heading0 + (k + 1/2) * rate`` (the chord of the arc), so the vertices lie exactly on a circle of
  radius ``R = v dt / (2 sin(rate / 2))``.
- ``s_curve``: two opposite arcs, each sweeping ``sweep_deg`` **[D]** (so 180 deg gives two
  semicircles), the first over ``ceil(V/2)`` slots turning left (counter-clockwise for positive
  ``sweep_deg``), the second over ``floor(V/2)`` slots turning right at the same turn rate.
- ``random``: each slot draws a yaw change and an absolute pitch uniformly within the given bounds.

Default start of ``line``, ``c_curve`` and ``s_curve`` is ``(500, 500, 100)`` m (the paper's line
start), heading ``+x``; ``random`` starts at ``(0, 0, 333)`` m.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Sequence

import torch
from torch import Tensor

__all__ = [
    "TRAJECTORIES",
    "c_curve_trajectory",
    "line_trajectory",
    "make_trajectory",
    "random_trajectory",
    "s_curve_trajectory",
]

PointLike = Tensor | Sequence[float]

_DEFAULT_START_M = (500.0, 500.0, 100.0)


def _point(value: PointLike, device: torch.device | str | None, dtype: torch.dtype) -> Tensor:
    """A ``(3,)`` or ``(E, 3)`` point as a tensor (accepts lists, tuples, OmegaConf lists)."""
    if isinstance(value, Tensor):
        return value.to(device=device, dtype=dtype)
    return torch.tensor([float(v) for v in value], device=device, dtype=dtype)


def _dtype(dtype: torch.dtype | None) -> torch.dtype:
    return torch.get_default_dtype() if dtype is None else dtype


def _place(relative: Tensor, start: Tensor, offset: Tensor | None, E: int) -> Tensor:
    """``(E, V+1, 3)`` absolute positions: a path relative to its start, shifted to ``start (+ offset)``."""
    origin = start.expand(E, 3)
    if offset is not None:
        origin = origin + offset
    return relative + origin.unsqueeze(1)


def _polyline(headings: Tensor, pitch: Tensor | float, step_m: float) -> Tensor:
    """``(..., V, 3)`` steps of length ``step_m`` along eq. 1 directions (headings ``(..., V)`` rad)."""
    pitch = torch.as_tensor(pitch, dtype=headings.dtype, device=headings.device).expand_as(headings)
    level = step_m * torch.cos(pitch)
    steps = headings.new_empty((*headings.shape, 3))
    torch.mul(level, torch.cos(headings), out=steps[..., 0])
    torch.mul(level, torch.sin(headings), out=steps[..., 1])
    torch.mul(torch.sin(pitch), step_m, out=steps[..., 2])
    return steps


def _rotate_z(path: Tensor, phase: Tensor) -> Tensor:
    """Rotate relative positions ``(V+1, 3)`` or ``(E, V+1, 3)`` about the vertical by ``phase (E,)``.

    Returns ``(E, V+1, 3)``; a rotation keeps every step's length.
    """
    cos_p, sin_p = torch.cos(phase).unsqueeze(-1), torch.sin(phase).unsqueeze(-1)
    x, y = path[..., 0], path[..., 1]
    out = path.new_empty((phase.shape[0], *path.shape[-2:]))
    torch.sub(cos_p * x, sin_p * y, out=out[..., 0])
    torch.add(sin_p * x, cos_p * y, out=out[..., 1])
    out[..., 2] = path[..., 2]
    return out


def _climb_pitch(speed_mps: float, climb_mps: float) -> float:
    """Flight-path angle (rad) that climbs ``climb_mps`` at ``speed_mps`` (the step keeps its length)."""
    if abs(climb_mps) > speed_mps:
        raise ValueError(f"trajectory.climb_mps={climb_mps} exceeds trajectory.speed_mps={speed_mps}; "
                         "the climb rate must satisfy |climb_mps| <= speed_mps")
    return math.asin(climb_mps / speed_mps) if speed_mps > 0 else 0.0


def line_trajectory(
    E: int,
    num_slots: int,
    *,
    start_m: PointLike = _DEFAULT_START_M,
    end_m: PointLike = (789.0, 500.0, 116.0),
    speed_mps: float | None = None,
    dt_s: float = 1.0,
    offset: Tensor | None = None,
    phase: Tensor | None = None,
    device: torch.device | str | None = None,
    dtype: torch.dtype | None = None,
) -> Tensor:
    """Straight line from ``start_m`` towards ``end_m`` (docs/model.md §3, Fig. 4).

    Args:
        E: number of scenarios.
        num_slots: ``V``, number of slots (the path has ``V + 1`` points).
        start_m, end_m: ``(3,)`` (or ``(E, 3)``) points (m).
        speed_mps: ``None`` = reach ``end_m`` exactly at slot ``V`` (about 9.65 m/s for the defaults
            at ``V = 30``); a number = move ``speed * dt`` per slot along the start->end direction.
        dt_s: slot duration (s).
        offset: optional ``(E, 3)`` per-scenario shift of the whole path (m).
        phase: optional ``(E,)`` rotation (rad) of the direction about the vertical through the start.
        device, dtype: of the result (default CPU, default dtype).

    Returns:
        ``(E, V+1, 3)`` positions (m).
    """
    dtype = _dtype(dtype)
    start, end = _point(start_m, device, dtype), _point(end_m, device, dtype)
    chord = (end - start).expand(E, 3).unsqueeze(1)  # (E, 1, 3)
    slot = torch.arange(num_slots + 1, device=device, dtype=dtype).unsqueeze(-1)  # (V+1, 1)
    if speed_mps is None:  # reach end_m at slot V: fraction k / V of the chord (exact end point)
        path = (slot / num_slots) * chord
    else:
        path = slot * (chord / torch.linalg.vector_norm(chord, dim=-1, keepdim=True) * (speed_mps * dt_s))
    if phase is not None:
        path = _rotate_z(path, phase.to(dtype))
    return _place(path, start, offset, E)


def c_curve_trajectory(
    E: int,
    num_slots: int,
    *,
    start_m: PointLike = _DEFAULT_START_M,
    speed_mps: float = 10.0,
    sweep_deg: float = 180.0,
    climb_mps: float = 0.0,
    heading_deg: float = 0.0,
    dt_s: float = 1.0,
    offset: Tensor | None = None,
    phase: Tensor | None = None,
    device: torch.device | str | None = None,
    dtype: torch.dtype | None = None,
) -> Tensor:
    """Constant-turn arc "C" (docs/model.md §3 [D]): turn rate ``sweep / V`` per slot, constant speed.

    Args:
        E: number of scenarios.
        num_slots: ``V``.
        start_m: ``(3,)`` or ``(E, 3)`` start (m), default ``(500, 500, 100)``.
        speed_mps: target speed (m/s); every step is ``speed * dt`` long.
        sweep_deg: total heading change over the episode (deg); positive = counter-clockwise.
        climb_mps: vertical speed (m/s), ``|climb| <= speed``.
        heading_deg: initial heading (deg, from +x).
        dt_s: slot duration (s).
        offset: optional ``(E, 3)`` shift of the path (m).
        phase: optional ``(E,)`` extra initial heading (rad).
        device, dtype: of the result.

    Returns:
        ``(E, V+1, 3)`` positions (m).
    """
    dtype = _dtype(dtype)
    rate = math.radians(sweep_deg) / num_slots
    turns = (torch.arange(num_slots, device=device, dtype=dtype) + 0.5) * rate
    return _curve(E, turns, start_m, speed_mps, climb_mps, heading_deg, dt_s, offset, phase, device, dtype)


def s_curve_trajectory(
    E: int,
    num_slots: int,
    *,
    start_m: PointLike = _DEFAULT_START_M,
    speed_mps: float = 10.0,
    sweep_deg: float = 180.0,
    climb_mps: float = 0.0,
    heading_deg: float = 0.0,
    dt_s: float = 1.0,
    offset: Tensor | None = None,
    phase: Tensor | None = None,
    device: torch.device | str | None = None,
    dtype: torch.dtype | None = None,
) -> Tensor:
    """Two opposite arcs "S" (docs/model.md §3 [D]) at constant speed (the x-axis of Fig. 5).

    The first ``ceil(V/2)`` slots turn one way, the remaining ``floor(V/2)`` the other way, at the same
    turn rate ``sweep / (V/2)`` per slot: each arc sweeps ``sweep_deg`` (180 = two semicircles of
    radius ``v dt / (2 sin(rate/2))``, 47.8 m at 10 m/s, V = 30) and the heading ends where it began
    (for odd ``V`` the first arc is one slot longer).

    Args: as :func:`c_curve_trajectory` (``sweep_deg`` is per arc).

    Returns:
        ``(E, V+1, 3)`` positions (m).
    """
    dtype = _dtype(dtype)
    rate = math.radians(sweep_deg) / (num_slots / 2.0)
    first = (num_slots + 1) // 2
    k = torch.arange(num_slots, device=device, dtype=dtype)
    # Chord headings: first arc (k + 1/2) rate; second arc continues from the first arc's end heading.
    turns = torch.where(k < first, (k + 0.5) * rate, (2 * first - k - 0.5) * rate)
    return _curve(E, turns, start_m, speed_mps, climb_mps, heading_deg, dt_s, offset, phase, device, dtype)


def _curve(E: int, turns: Tensor, start_m: PointLike, speed_mps: float, climb_mps: float,
           heading_deg: float, dt_s: float, offset: Tensor | None, phase: Tensor | None,
           device: torch.device | str | None, dtype: torch.dtype) -> Tensor:
    """Shared body of the C and S curves: ``turns (V,)`` are chord headings relative to the start.

    The path relative to the start is built once (shape ``(V+1, 3)``) and, with a ``phase``, rotated
    per scenario (a rotation keeps every step's length).
    """
    steps = _polyline(turns + math.radians(heading_deg), _climb_pitch(speed_mps, climb_mps),
                      speed_mps * dt_s)  # eq. 1
    relative = torch.cat((steps.new_zeros(1, 3), steps.cumsum(dim=0)), dim=0)
    path = relative.expand(E, -1, -1) if phase is None else _rotate_z(relative, phase.to(dtype))
    return _place(path, _point(start_m, device, dtype), offset, E)


def random_trajectory(
    E: int,
    num_slots: int,
    *,
    start_m: PointLike = (0.0, 0.0, 333.0),
    speed_mps: float = 10.0,
    max_turn_deg: float = 15.0,
    max_pitch_deg: float = 15.0,
    heading_deg: float = 0.0,
    min_altitude_m: float = 10.0,
    dt_s: float = 1.0,
    offset: Tensor | None = None,
    phase: Tensor | None = None,
    generator: torch.Generator | None,
    device: torch.device | str | None = None,
    dtype: torch.dtype | None = None,
) -> Tensor:
    """Random manoeuvres (docs/model.md §3, Fig. 4(j-l)), seeded by ``generator``.

    Each slot draws a yaw change ``U(-max_turn, max_turn)`` (added to the heading before the move, as
    relative yaw in eq. 1) and an absolute pitch ``U(-max_pitch, max_pitch)``; the step is
    ``speed * dt`` long. **[D]** A step that would end below ``min_altitude_m`` climbs instead (its pitch
    is mirrored), which keeps the step length; this needs a loop over the ``V`` slots, run only when
    some scenario would dip below the floor.

    Args:
        E, num_slots: scenarios and slots ``V``.
        start_m: ``(3,)`` or ``(E, 3)`` start (m), default ``(0, 0, 333)``.
        speed_mps: target speed (m/s).
        max_turn_deg, max_pitch_deg: bounds of the per-slot draws (deg).
        heading_deg: initial heading (deg).
        min_altitude_m: altitude floor of the target (m).
        dt_s: slot duration (s).
        offset: optional ``(E, 3)`` shift of the path (m).
        phase: optional ``(E,)`` extra initial heading (rad).
        generator: the random source (``None`` = torch's global generator); must be on ``device``.
        device, dtype: of the result.

    Returns:
        ``(E, V+1, 3)`` positions (m).
    """
    dtype = _dtype(dtype)
    draws = 2.0 * torch.rand((2, E, num_slots), generator=generator, device=device, dtype=dtype) - 1.0
    headings = math.radians(heading_deg) + math.radians(max_turn_deg) * draws[0].cumsum(dim=1)
    if phase is not None:
        headings = headings + phase.to(dtype).unsqueeze(-1)
    steps = _polyline(headings, math.radians(max_pitch_deg) * draws[1], speed_mps * dt_s)  # eq. 1
    relative = torch.cat((torch.zeros_like(steps[:, :1]), steps.cumsum(dim=1)), dim=1)
    path = _place(relative, _point(start_m, device, dtype), offset, E)
    if bool((path[:, :, 2] < min_altitude_m).any()):
        climb = steps[:, :, 2]
        z = path[:, 0, 2].clone()
        heights = [z]
        for k in range(num_slots):  # loop over slots (not scenarios): each mirror depends on the last z
            dz = climb[:, k]
            z = torch.where(z + dz < min_altitude_m, z + dz.abs(), z + dz)
            heights.append(z)
        path = torch.cat((path[:, :, :2], torch.stack(heights, dim=1).unsqueeze(-1)), dim=-1)
    return path


TRAJECTORIES = {
    "line": line_trajectory,
    "c_curve": c_curve_trajectory,
    "s_curve": s_curve_trajectory,
    "random": random_trajectory,
}


def make_trajectory(
    name: str,
    E: int,
    num_slots: int,
    *,
    generator: torch.Generator | None = None,
    device: torch.device | str | None = None,
    dtype: torch.dtype | None = None,
    **params,
) -> Tensor:
    """Dispatch on ``name`` (config ``trajectory.name``): ``line | c_curve | s_curve | random``.

    ``generator`` is used only by ``random`` (ignored by the deterministic shapes); ``params`` are the
    keyword arguments of the chosen shape function.

    Returns:
        ``(E, V+1, 3)`` positions (m).

    Raises:
        ValueError: unknown ``name`` or a parameter the shape does not take.
    """
    try:
        shape_fn = TRAJECTORIES[name]
    except KeyError:
        raise ValueError(f"trajectory.name={name!r} is not allowed; choose one of {tuple(TRAJECTORIES)}") \
            from None
    fixed = {"E", "num_slots", "device", "dtype", "generator"}
    accepted = set(inspect.signature(shape_fn).parameters) - fixed
    unknown = sorted(set(params) - accepted)
    if unknown:
        raise ValueError(f"trajectory {name!r} does not take {unknown}; allowed: {sorted(accepted)}")
    if name == "random":
        params["generator"] = generator
    return shape_fn(E, num_slots, device=device, dtype=dtype, **params)
