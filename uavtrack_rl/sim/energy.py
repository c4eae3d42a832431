"""Rotary-wing flight power and energy (paper eq. 32 in Sec. VI, Fig. 11; docs/model.md §8).

The paper's flight-energy equation (eq. 32 counting the LaTeX's numbered equations) is the
rotary-wing model of Zeng, Xu, Zhang (2019), written with ``C1 = sqrt(2) P_i v0``:

``P(v, pitch) = C1 / sqrt(vL^2 + sqrt(vL^4 + 4 vH^4)) + M g v max(sin(pitch), 0) + C2 vL^3``
``            [+ P0 (1 + 3 vL^2 / U_tip^2)]``,   ``vL = v cos(pitch)``,  ``v >= 0``.

The induced term equals Zeng's ``P_i (sqrt(1 + vL^4 / (4 v0^4)) - vL^2 / (2 v0^2))^(1/2)``, so it is
``P_i = 88.63 W`` at hover (``vH`` is the hover induced *velocity* ``v0 = 4.03 m/s``; the paper's text
calls it "the power needed for hovering"). The bracketed blade-profile term is the option
``energy.include_blade_profile`` (the full Zeng model: 168.5 W at hover, minimum 126.0 W at 10.2 m/s
in level flight). Notes **[D]**: the paper multiplies only the first term by ``dt``; here the whole
power is, so every term is energy. The climb term is clipped at 0 (descent recovers nothing).

Speeds in m/s, angles in rad, powers in W, energies in J; any shape, dtype/device follow the inputs.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["capped_speed", "flight_energy", "flight_power"]

# Start of the induced term's convex region: g(x) = x / (sqrt(x^4 + 4) sqrt(x^2 + sqrt(x^4 + 4)))
# (minus the induced slope over C1, x = vL / vH) peaks at x^4 = 4/3; beyond it the induced power is
# convex in vL, and so is the whole flight power (the other terms are convex or linear in v).
_CONVEX_FROM = (4.0 / 3.0) ** 0.25

_NEWTON_STEPS = 12  # from the commanded speed; converges from above in the convex region
_GRID_POINTS = 257  # fallback scan of [0, commanded] (rare: low-speed or infeasible caps)
_BISECTION_STEPS = 60


def _power_terms(speed: Tensor, cos_pitch: Tensor, climb_coeff: Tensor, include_blade_profile: bool,
                 induced_power_w: float, hover_induced_velocity_mps: float, parasite_coeff: float,
                 blade_profile_power_w: float, tip_speed_mps: float,
                 with_slope: bool = False) -> tuple[Tensor, Tensor | None]:
    """Flight power (W) and, if ``with_slope``, its derivative in speed (W s/m).

    ``climb_coeff = M g max(sin(pitch), 0)`` (N), so the climb term is ``climb_coeff * v`` (v >= 0).
    """
    v_level = speed * cos_pitch
    v_level_sq = v_level.square()
    root = torch.sqrt(v_level_sq.square() + 4.0 * hover_induced_velocity_mps**4)
    c1 = math.sqrt(2.0) * induced_power_w * hover_induced_velocity_mps  # C1 = 505.1 W m/s
    induced = c1 * torch.rsqrt(v_level_sq + root)
    power = induced + climb_coeff * speed + parasite_coeff * v_level_sq * v_level
    blade_k = 3.0 * blade_profile_power_w / tip_speed_mps**2
    if include_blade_profile:
        power = power + (blade_profile_power_w + blade_k * v_level_sq)
    if not with_slope:
        return power, None
    # d(induced)/d(vL) = -induced vL / root; chain rule through vL = v cos(pitch).
    slope_level = 3.0 * parasite_coeff * v_level_sq - induced * v_level / root
    if include_blade_profile:
        slope_level = slope_level + 2.0 * blade_k * v_level
    return power, cos_pitch * slope_level + climb_coeff


def _pitch_terms(pitch: Tensor, weight_n: float) -> tuple[Tensor, Tensor]:
    """``(cos(pitch), M g max(sin(pitch), 0))``: the climb term never goes negative (docs/model.md §8 [D])."""
    return torch.cos(pitch), weight_n * torch.clamp_min(torch.sin(pitch), 0.0)


def flight_power(
    speed: Tensor,
    pitch: Tensor,
    include_blade_profile: bool = False,
    *,
    induced_power_w: float = 88.63,
    hover_induced_velocity_mps: float = 4.03,
    parasite_coeff: float = 9.243e-3,
    weight_n: float = 20.0,
    blade_profile_power_w: float = 79.86,
    tip_speed_mps: float = 120.0,
) -> Tensor:
    """Propulsion power (W) at ``speed`` (m/s) and flight-path angle ``pitch`` (rad), docs/model.md §8.

    Args:
        speed, pitch: broadcastable tensors, e.g. ``(E, A)``.
        include_blade_profile: add ``P0 (1 + 3 vL^2 / U_tip^2)`` (the full Zeng model).
        induced_power_w: ``P_i`` (W), the induced power at hover.
        hover_induced_velocity_mps: ``v0 = vH`` (m/s), mean rotor induced velocity at hover.
        parasite_coeff: ``C2 = d0 rho s A / 2`` (kg/m).
        weight_n: ``M g`` (N).
        blade_profile_power_w: ``P0`` (W).
        tip_speed_mps: ``U_tip`` (m/s).

    Returns:
        Power (W), the broadcast shape.
    """
    cos_pitch, climb_coeff = _pitch_terms(pitch, weight_n)
    power, _ = _power_terms(speed, cos_pitch, climb_coeff, include_blade_profile, induced_power_w,
                            hover_induced_velocity_mps, parasite_coeff, blade_profile_power_w, tip_speed_mps)
    return power


def flight_energy(speed: Tensor, pitch: Tensor, dt_s: float, include_blade_profile: bool = False,
                  **consts: float) -> Tensor:
    """Flight energy of one slot ``E_F = P(v, pitch) dt`` (J); ``consts`` as :func:`flight_power`."""
    return flight_power(speed, pitch, include_blade_profile, **consts) * dt_s


def capped_speed(
    commanded_speed: Tensor,
    pitch: Tensor,
    dt_s: float,
    cap_j: float | None,
    include_blade_profile: bool = False,
    **consts: float,
) -> Tensor:
    """Largest speed ``<= commanded`` whose slot energy meets ``E_F <= cap_j`` (docs/model.md §8 [D], Fig. 11).

    ``cap_j=None`` returns the commanded speed. Where no speed in ``[0, commanded]`` meets the cap,
    **[D]** the energy-minimising speed in ``[0, commanded]`` is returned (the caller can flag it by
    ``flight_energy(result) > cap_j``).

    Method: the common case (commanded speed feasible) costs one energy evaluation. Otherwise Newton
    steps start at the commanded speed; where the power is convex (``vL >= (4/3)^(1/4) vH``) and
    increasing they converge monotonically from above to the largest root of ``E_F = cap`` (at most
    12 steps, stopping once all have converged; typically 4-6), and the result is moved 16 ulps to the
    feasible side. Elements
    where that does not succeed (the largest feasible speed is on the slow, non-convex side, or none is
    feasible) are solved by a 257-point scan of ``[0, commanded]`` refined by bisection; a feasible
    interval narrower than one scan step there could be missed.

    Args:
        commanded_speed: ``(E, A)`` (or any shape) commanded speed (m/s), ``>= 0``.
        pitch: broadcastable flight-path angle (rad).
        dt_s: slot duration (s).
        cap_j: per-slot flight-energy cap (J) or ``None``.
        include_blade_profile, consts: as :func:`flight_power`.

    Returns:
        Speed (m/s), the broadcast shape; ``flight_energy(result) <= cap_j`` wherever feasible.
    """
    if cap_j is None:
        return commanded_speed
    speed, pitch = torch.broadcast_tensors(commanded_speed, pitch)
    ok = flight_energy(speed, pitch, dt_s, include_blade_profile, **consts) <= cap_j
    if bool(ok.all()):
        return speed.contiguous()
    weight_n, params = _consts(include_blade_profile, consts)
    cos_pitch, climb_coeff = _pitch_terms(pitch, weight_n)
    power_cap = cap_j / dt_s
    tiny, eps = torch.finfo(speed.dtype).tiny, torch.finfo(speed.dtype).eps
    hover_v = params[2]  # (include_blade_profile, induced_power_w, hover_induced_velocity_mps, ...)
    convex_from = _CONVEX_FROM * hover_v / cos_pitch.clamp_min(tiny)
    v = speed
    for _ in range(_NEWTON_STEPS):  # E_F(v) = cap from the right, monotone where P is convex
        power, slope = _power_terms(v, cos_pitch, climb_coeff, *params, with_slope=True)
        newton = v - (power - power_cap) / slope.clamp_min(tiny)
        new_v = torch.minimum(torch.maximum(newton, convex_from), speed)
        converged = bool(((new_v - v).abs() <= 4.0 * eps * speed).all())
        v = new_v
        if converged:
            break
    v = v * (1.0 - 16.0 * eps)  # land on the feasible side of the root
    done = ok | (flight_energy(v, pitch, dt_s, include_blade_profile, **consts) <= cap_j)
    result = torch.where(ok, speed, v)
    if bool(done.all()):
        return result
    todo = (~done).nonzero(as_tuple=True)
    result = result.clone()
    result[todo] = _scan_solve(speed[todo], cos_pitch[todo], climb_coeff[todo], power_cap, params)
    return result


def _consts(include_blade_profile: bool, consts: dict[str, float]) -> tuple[float, tuple]:
    """``(weight_n, positional tail of _power_terms)`` from ``flight_power``'s keyword defaults."""
    names = ("induced_power_w", "hover_induced_velocity_mps", "parasite_coeff", "weight_n",
             "blade_profile_power_w", "tip_speed_mps")
    defaults = flight_power.__kwdefaults__
    unknown = set(consts) - set(names)
    if unknown:
        raise TypeError(f"unknown flight-energy constants {sorted(unknown)}; allowed: {list(names)}")
    c = {n: float(consts.get(n, defaults[n])) for n in names}
    return c["weight_n"], (include_blade_profile, c["induced_power_w"], c["hover_induced_velocity_mps"],
                           c["parasite_coeff"], c["blade_profile_power_w"], c["tip_speed_mps"])


def _scan_solve(speed: Tensor, cos_pitch: Tensor, climb_coeff: Tensor, power_cap: float,
                params: tuple) -> Tensor:
    """Fallback of :func:`capped_speed` for ``(n,)`` elements whose commanded speed is infeasible.

    Scans ``[0, commanded]``; the largest feasible grid point (its right neighbour infeasible) is
    refined by bisection on ``P <= cap``. Without a feasible grid point, the grid minimiser is refined
    by bisection on the sign of ``dP/dv`` and returned.
    """
    frac = torch.linspace(0.0, 1.0, _GRID_POINTS, dtype=speed.dtype, device=speed.device)
    grid = speed.unsqueeze(-1) * frac
    power, _ = _power_terms(grid, cos_pitch.unsqueeze(-1), climb_coeff.unsqueeze(-1), *params)
    feasible = power <= power_cap
    any_feasible = feasible.any(dim=-1)
    index = torch.arange(_GRID_POINTS, device=speed.device)
    last = torch.where(feasible, index, -1).amax(dim=-1).clamp_min(0)
    best = power.argmin(dim=-1)
    left = torch.where(any_feasible, last, (best - 1).clamp_min(0))
    right = torch.where(any_feasible, last + 1, best + 1).clamp_max(_GRID_POINTS - 1)
    lo = grid.gather(-1, left.unsqueeze(-1)).squeeze(-1)
    hi = grid.gather(-1, right.unsqueeze(-1)).squeeze(-1)
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        p_mid, slope = _power_terms(mid, cos_pitch, climb_coeff, *params, with_slope=True)
        go_right = torch.where(any_feasible, p_mid <= power_cap, slope < 0)
        lo = torch.where(go_right, mid, lo)
        hi = torch.where(go_right, hi, mid)
    return torch.where(any_feasible, lo, 0.5 * (lo + hi))
