"""The one-step CRLB-greedy planner's core (docs/methods.md §5 **[D]**), batched over scenarios.

Two users share it: the ``planner`` reference policy (:class:`~uavtrack_rl.algorithms.scripted.
PlannerPolicy`, which adds the tensordict interface and the ``oracle`` option) and the env's
``env.obs.planner_hint`` observation extension (the BS's suggested move, computed from what the BS
knows at that slot: the UAVs' reported positions and headings and its own last estimate). It lives
beside the env because the env needs it; it depends only on the physics (``sim``) and the CRLB
(``localization``).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from uavtrack_rl.localization import crlb_rmse
from uavtrack_rl.localization.crlb import (
    crlb_from_information,
    inverse_variance_rows,
    jacobian_rows,
    unit_rows,
)
from uavtrack_rl.sim import distance, range_variance, step_uavs, wrap_angle

__all__ = ["CRLBPlanner"]


def _fisher(jac: list[Tensor], inv_var: Tensor, reduce) -> tuple[Tensor, ...]:
    """The six distinct entries ``reduce(w g_i g_j)`` of ``J`` (docs/model.md §6.2) from Jacobian rows ``g`` and
    weights ``w = 1 / sigma^2`` of one shape (``reduce`` sums receivers, or keeps one's term)."""
    wj = [inv_var * g for g in jac]
    return tuple(reduce(wj[i] * jac[j]) for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)))


class CRLBPlanner:
    """Picks every UAV's move (yaw x pitch, ``U = n_yaw * n_pitch`` candidates) to minimise the cost
    of the geometry the UAVs will fly to, for a predicted target position ``s_hat``,

        ``cost(u_0', ..., u_M') = CRLB(s_hat; u_0', u_1..M', sigma^2) + violation_penalty * n_violated``,

    the CRLB RMSE of docs/model.md §6.2 (``crlb_rmse``) with the ranging variances of the env's noise model
    (``range_variance``, docs/model.md §5) at full power, plus the reward's ``violation_penalty``
    per violated distance constraint ((13e)-(13f): UAV-target and UAV-UAV distances outside
    ``[l_min_m, l_max_m]``, counted against ``s_hat``). The joint minimum over ``U^A`` moves is
    approximated by coordinate descent: starting from "hold course" (the move keeping the heading
    nearest, pitch nearest 0), the UAVs in turn pick their best move given the others' current
    picks, ``passes`` times over all UAVs. Every candidate position comes from the env's own
    kinematics (``step_uavs``, eq. 1, with its speed table and altitude floor), so the planner
    predicts exactly the geometry the env will fly. Masked moves get an infinite cost. Ties go to
    the lowest move index, so the planner is deterministic. Cost per slot: ``passes * A`` batched
    CRLB evaluations of ``E * U`` geometries (no Python loop over scenarios).

    Args:
        env: the :class:`~uavtrack_rl.envs.UAVTrackingEnv` whose move tables (``move_yaw_rad``,
            ``move_pitch_rad``, ``move_speed_mps``), full power (``power_levels_w``), ``n_moves``,
            ``n_agents``, ``device`` and config (kinematics, noise, constraint constants) it uses
            (read once, here).
        passes: coordinate-descent sweeps over the UAVs (>= 1).
        passes_key: the config key ``passes`` comes from, for the error message.
    """

    def __init__(self, env, passes: int = 2, passes_key: str = "passes"):
        if passes < 1:
            raise ValueError(f"invalid config value {passes_key}={passes!r}: must be >= 1")
        cfg = env.cfg
        self.passes = int(passes)
        self.scale = cfg.obs.position_scale
        self.dt_s = cfg.kinematics.dt_s
        self.yaw_mode = cfg.kinematics.yaw_mode
        self.z_min_m = cfg.kinematics.z_min_m
        self.noise, self.sensing, self.constraints = cfg.noise, cfg.sensing, cfg.constraints
        self.penalty = cfg.reward.violation_penalty
        self.n_moves = u = env.n_moves
        # the env's move tables (its public interface; docs/model.md §10)
        self.move_yaw = env.move_yaw_rad  # (U,) rad
        self.move_pitch = env.move_pitch_rad  # (U,) rad
        self.move_speed = env.move_speed_mps  # (U,) m/s, the env's (capped) speed
        self.full_power_w = env.power_levels_w[-1]
        self.full_power = env.full_power_offset  # action offset of p_max
        # index tables: each UAV's move actions (the active UAV's at full power), the other UAVs at
        # each UAV's turn, and the pairs among them
        n, device = env.n_agents, env.device
        offset = torch.zeros(n, 1, dtype=torch.long, device=device)
        offset[0] = self.full_power
        self._move_actions = offset + torch.arange(self.n_moves, device=device)  # (A, U)
        self._others = [torch.tensor([k for k in range(n) if k != m], device=device) for m in range(n)]
        self._pairs = torch.triu_indices(n - 1, n - 1, offset=1, device=device)

    # -------------------------------------------------------------- pieces
    def candidates(self, position: Tensor, heading: Tensor) -> tuple[Tensor, Tensor]:
        """Every UAV's ``U`` next positions ``(E, A, U, 3)`` m and headings ``(E, A, U)`` rad (eq. 1)."""
        e, a = heading.shape
        shape = (e, a, self.n_moves)
        pos = position.unsqueeze(-2).expand(*shape, 3).contiguous()
        head = heading.unsqueeze(-1).expand(shape)
        yaw, pitch, speed = (x.expand(shape) for x in (self.move_yaw, self.move_pitch, self.move_speed))
        new_pos, new_heading, _ = step_uavs(pos, head, yaw, pitch, speed, self.dt_s, yaw_mode=self.yaw_mode,
                                            z_min_m=self.z_min_m)
        return new_pos, new_heading

    def crlb(self, geometry: Tensor, target_distance: Tensor, target: Tensor) -> Tensor:
        """``(E, K)`` m: CRLB RMSE (docs/model.md §6.2) of ``K`` geometries ``(E, K, A, 3)`` at full power (docs/model.md §5).

        ``target_distance`` ``(E, K, A)`` holds ``||u_m - target||`` (m), ``target`` is ``(E, 3)``.
        """
        e, k, a, _ = geometry.shape
        flat = geometry.reshape(e * k, a, 3)
        d = target_distance.reshape(e * k, a)
        s = target.unsqueeze(1).expand(e, k, 3).reshape(e * k, 3)
        return crlb_rmse(s, flat[:, 0], flat[:, 1:], self._variance(d[:, 0], d[:, 1:])).view(e, k)

    def _variance(self, d0: Tensor, dm: Tensor) -> Tensor:
        """docs/model.md §5 ranging variances (m^2) at full power, in float64, for active-target ``d0`` and
        passive-target ``dm`` distances (m; ``d0`` one dim fewer than ``dm``, as
        :func:`range_variance` broadcasts)."""
        n = self.noise
        return range_variance(
            n.model, self.full_power_w, d0, dm, k_ref=n.k_ref, p_ref_w=n.p_ref_w,
            bandwidth_hz=self.sensing.bandwidth_hz, processing_gain=n.processing_gain,
            fixed_snr_db=n.fixed_snr_db, noise_dbm=self.sensing.noise_dbm, calib_distance_m=n.calib_distance_m,
            with_snr=False)[0].to(torch.float64, memory_format=torch.contiguous_format, copy=True)

    def turn_crlb(self, m: int, s: Tensor, plan: Tensor, plan_d: Tensor, cand: Tensor, cand_d: Tensor) -> Tensor:
        """``(E, U)`` m: :meth:`crlb` of the ``U`` geometries in which UAV ``m`` flies to its
        candidates and the others keep their current picks, all in float64 coordinate rows:
        ``s`` ``(3, E, 1)`` the target, ``plan`` ``(3, E, A)`` the picks, ``cand`` ``(3, E, U)``
        UAV ``m``'s candidates; ``plan_d`` ``(E, A)`` and ``cand_d`` ``(E, U)`` (float32) their
        target distances.

        The formulas of :func:`crlb_rmse` (its row functions), but what does not depend on ``m``'s
        candidate is computed once per scenario: for the active UAV the receivers' rays, for a
        passive UAV the other receivers' whole Fisher sum, to which each candidate adds its own
        term. That reorders the float64 Fisher sum, so the result can differ from :meth:`crlb` in
        the last bits of float64 (so rarely in float32); ``tests/test_planner.py`` holds them
        together.
        """
        to_rx = (s - plan[..., 1:]).unbind(0)  # 3 x (E, M): the picked receivers' rays s - u_m
        if m == 0:  # the transmitter moves: every ray s - u_0 and every variance changes
            jac = jacobian_rows(unit_rows(s - cand).unsqueeze(2), [t.unsqueeze(-1) for t in to_rx])  # 3 x (E, M, U)
            inv_var = inverse_variance_rows(self._variance(cand_d.unsqueeze(1), plan_d[:, 1:].unsqueeze(-1)))
            info = _fisher(jac, inv_var, lambda x: x.sum(1))  # 6 x (E, U)
            return crlb_from_information(info).to(plan_d.dtype)
        # receiver r = m - 1 moves: J = (the other receivers' sum, once per scenario) + its own term
        unit_tx = unit_rows(s[..., 0] - plan[..., 0]).unsqueeze(-1)  # (3, E, 1)
        inv_var = inverse_variance_rows(self._variance(plan_d[:, 0], plan_d[:, 1:]))  # (E, M)
        inv_var[:, m - 1] = 0.0  # receiver r's current pick leaves the others' sum
        others = _fisher(jacobian_rows(unit_tx, to_rx), inv_var, lambda x: x.sum(-1, keepdim=True))  # 6 x (E, 1)
        mine = _fisher(jacobian_rows(unit_tx, (s - cand).unbind(0)),
                       inverse_variance_rows(self._variance(plan_d[:, 0], cand_d)), lambda x: x)  # 6 x (E, U)
        return crlb_from_information([torch.add(o, x, out=x) for o, x in zip(others, mine)]).to(plan_d.dtype)

    def _outside(self, distance: Tensor) -> Tensor:
        """Distance constraint (13e)-(13f) violated: ``distance`` outside ``[l_min_m, l_max_m]`` (bool)."""
        c = self.constraints
        return (distance < c.l_min_m) | (distance > c.l_max_m)

    def cost(self, geometry: Tensor, target: Tensor) -> Tensor:
        """``(E, K)`` cost of ``K`` candidate geometries ``(E, K, A, 3)`` for the target ``(E, 3)``.

        ``CRLB(target) + violation_penalty * violations`` (docs/model.md §6.2, §5; (13e)-(13f): the A UAV-target and
        the A (A - 1) / 2 UAV-UAV distances), active UAV at full power. The reference form of what
        :meth:`plan_moves` evaluates incrementally.
        """
        a = geometry.shape[-2]
        d = (geometry - target.view(-1, 1, 1, 3)).norm(dim=-1)  # (E, K, A)
        i, j = torch.triu_indices(a, a, offset=1, device=geometry.device)
        pair = distance(geometry[..., i, :], geometry[..., j, :])  # (E, K, A (A - 1) / 2), as the env counts
        violations = self._outside(d).sum(-1) + self._outside(pair).sum(-1)
        return self.crlb(geometry, d, target) + self.penalty * violations

    def allowed_moves(self, mask: Tensor) -> Tensor:
        """``(E, A, U)`` which moves each UAV may take: the action mask ``(E, A, n_actions)`` at the
        moves' actions (the active UAV's at full power)."""
        return mask.gather(-1, self._move_actions.expand(mask.shape[0], -1, -1))

    def hold_moves(self, heading: Tensor, cand_heading: Tensor, allowed: Tensor) -> Tensor:
        """``(E, A)`` the coordinate descent's start: each UAV's allowed move that keeps its heading
        ``(E, A)`` nearest, pitch nearest 0 ("hold course"), from :meth:`candidates`' headings."""
        turn = wrap_angle(cand_heading - heading.unsqueeze(-1)).abs()
        return torch.where(allowed, turn + self.move_pitch.abs(), math.inf).argmin(-1)

    def to_action(self, moves: Tensor) -> Tensor:
        """``(E, A)`` move indices -> the env's actions (the active UAV at full power); a new tensor."""
        action = moves.clone()
        action[..., 0] += self.full_power
        return action

    def observed_pose(self, observation: Tensor) -> tuple[Tensor, Tensor]:
        """``(E, A, 3)`` m positions and ``(E, A)`` rad headings as the observation reports them
        (its first five columns, docs/model.md §10): what the BS and the planner read."""
        return observation[..., :3] / self.scale, torch.atan2(observation[..., 4], observation[..., 3])

    # ---------------------------------------------------------------- planning
    def plan_moves(self, position: Tensor, heading: Tensor, target: Tensor, mask: Tensor,
                   return_costs: bool = False) -> Tensor | tuple[Tensor, Tensor]:
        """``(E, A)`` chosen move indices (in ``[0, U)``) by coordinate descent on :meth:`cost`.

        ``position`` ``(E, A, 3)`` m, ``heading`` ``(E, A)`` rad, ``target`` ``(E, 3)`` m (the
        predicted target), ``mask`` ``(E, A, n_actions)`` the action mask. When UAV m picks, only
        the distances involving m change: its U candidates' distances to the target and to the
        other UAVs' current picks are computed, the rest is counted once. ``return_costs``: also
        ``(E, A, U)`` the last sweep's cost of each UAV's candidate moves given the others' picks
        at its turn (``inf`` where masked).
        """
        cand_pos, cand_heading = self.candidates(position, heading)  # (E, A, U, 3), (E, A, U)
        cand_d = (cand_pos - target.view(-1, 1, 1, 3)).norm(dim=-1)  # (E, A, U)
        e, a = heading.shape
        allowed = self.allowed_moves(mask)  # (E, A, U)
        choice = self.hold_moves(heading, cand_heading, allowed)  # (E, A), a new tensor: written in place below
        rows = torch.arange(e, device=mask.device)
        plan = cand_pos.gather(2, choice.view(e, a, 1, 1).expand(e, a, 1, 3)).squeeze(2)  # (E, A, 3)
        plan_d = cand_d.gather(2, choice.unsqueeze(-1)).squeeze(-1)  # (E, A)
        others, (i, j) = self._others, self._pairs  # the other UAVs at m's turn, the pairs among them
        cand_soa = cand_pos.permute(3, 0, 1, 2)  # (3, E, A, U): coordinate rows, the moves innermost
        cand64 = cand_soa.to(torch.float64, memory_format=torch.contiguous_format)  # exact; the CRLB works in float64
        cand_soa = cand_soa.contiguous()
        s = target.T.to(torch.float64).unsqueeze(-1)  # (3, E, 1)
        costs: list[Tensor] = [None] * a  # the last sweep's (E, U) per UAV
        for _ in range(self.passes):
            for m in range(a):
                # violations not involving m: the others' target distances and their pairs ((13e)-(13f))
                plan_o = plan.index_select(1, others[m])  # (E, A - 1, 3)
                fixed = (self._outside(plan_d.index_select(1, others[m])).sum(-1)
                         + self._outside(distance(plan_o.index_select(1, i), plan_o.index_select(1, j))).sum(-1))
                mine = (self._outside(cand_d[:, m]).long()  # (E, U): m's candidates vs the target and the others
                        + self._outside(distance(cand_soa[:, :, m].unsqueeze(-2), plan_o.permute(2, 0, 1).unsqueeze(-1),
                                                 dim=0)).sum(-2))
                crlb = self.turn_crlb(m, s, plan.permute(2, 0, 1).to(torch.float64), plan_d, cand64[:, :, m], cand_d[:, m])
                cost = crlb + self.penalty * (fixed.unsqueeze(-1) + mine)
                cost = torch.where(allowed[:, m], cost, math.inf)
                best = cost.argmin(-1)  # (E,), the first of equal costs
                costs[m] = cost
                choice[:, m] = best
                plan[:, m] = cand_pos[rows, m, best]
                plan_d[:, m] = cand_d[rows, m, best]
        return (choice, torch.stack(costs, 1)) if return_costs else choice
