"""Reference policies evaluated at the start of every run: ``random``, ``pursuit`` and ``planner``
(ALGORITHMS.md 5)."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torch import Tensor

from uavtrack_rl.config import AlgoConfig
from uavtrack_rl.localization import crlb_rmse
from uavtrack_rl.sim import range_variance, step_uavs, wrap_angle


class RandomPolicy:
    """Uniform over each UAV's allowed actions (the env's masked action spec)."""

    def __init__(self, env):
        self.spec = env.full_action_spec["agents", "action"]

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        td.set(("agents", "action"), self.spec.rand())
        return td


class PursuitPolicy:
    """Scripted pursuit of the BS's previous estimate (issue 3's reference).

    Each UAV turns toward the estimate within its yaw grid; once within ``circle_factor * L_min``
    horizontally it flies tangentially (circles at about ``L_min``). Its pitch keeps the altitude
    offset to the target that it had at the episode's start, so the formation does not collapse
    into a plane (which TSWLS cannot solve). The active UAV transmits at full power. Reads the
    root ``estimate`` and ``step_count`` and the UAVs' own positions and headings from the
    observation; works for both ``yaw_mode`` values.
    """

    def __init__(self, env, circle_factor: float = 1.5):
        cfg = env.cfg
        self.scale = cfg.obs.position_scale
        self.v_dt = cfg.kinematics.speed_mps * cfg.kinematics.dt_s
        self.relative = cfg.kinematics.yaw_mode == "relative"
        self.yaw_grid = env._yaw_grid
        self.pitch_grid = env._pitch_grid
        self.n_pitch = len(cfg.kinematics.pitch_grid_deg)
        self.full_power = (len(cfg.sensing.power_levels_w) - 1) * env.n_moves
        self.circle_radius = circle_factor * cfg.constraints.l_min_m
        self.offset: torch.Tensor | None = None

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        obs = td.get(("agents", "observation"))
        pos = obs[..., :3] / self.scale  # (E, A, 3)
        heading = torch.atan2(obs[..., 4], obs[..., 3])
        estimate = td.get("estimate").unsqueeze(-2)  # (E, 1, 3)
        start = td.get("step_count").squeeze(-1) == 0
        offset = pos[..., 2] - estimate[..., 2]
        if self.offset is None or self.offset.shape != offset.shape:
            self.offset = offset.clone()
        self.offset = torch.where(start.unsqueeze(-1), offset, self.offset)
        delta = estimate - pos
        horizontal = delta[..., :2].norm(dim=-1)
        bearing = torch.atan2(delta[..., 1], delta[..., 0])
        desired = torch.where(horizontal > self.circle_radius, bearing, bearing + math.pi / 2)
        target_yaw = wrap_angle(desired - heading) if self.relative else wrap_angle(desired)
        yaw_idx = (wrap_angle(target_yaw.unsqueeze(-1) - self.yaw_grid)).abs().argmin(-1)
        climb = (estimate[..., 2] + self.offset - pos[..., 2]) / self.v_dt
        pitch = torch.asin(climb.clamp(-1.0, 1.0))
        pitch_idx = (pitch.unsqueeze(-1) - self.pitch_grid).abs().argmin(-1)
        action = yaw_idx * self.n_pitch + pitch_idx
        action[..., 0] += self.full_power
        td.set(("agents", "action"), action)
        return td


class PlannerPolicy:
    """One-step CRLB-greedy model-predictive control (ALGORITHMS.md 5 **[D]**), batched over scenarios.

    Each slot the planner predicts the target at ``s_hat``, the BS's last estimate (root ``estimate``;
    ``oracle=True``: the true next position ``s_{t+1}``, for analysis only), and picks every UAV's move
    (yaw x pitch, ``U = n_yaw * n_pitch`` candidates) to minimise the cost of the geometry the UAVs
    will fly to,

        ``cost(u_0', ..., u_M') = CRLB(s_hat; u_0', u_1..M', sigma^2) + violation_penalty * n_violated``,

    the CRLB RMSE of SPEC 6.2 (``crlb_rmse``) with the ranging variances of the env's noise model
    (``range_variance``, SPEC 5) at full power, plus the reward's ``violation_penalty``
    per violated distance constraint (6e-6f: UAV-target and UAV-UAV distances outside
    ``[l_min_m, l_max_m]``, counted against ``s_hat``). The joint minimum over ``U^A`` moves is
    approximated by coordinate descent: starting from "hold course" (the move keeping the heading
    nearest, pitch nearest 0), the UAVs in turn pick their best move given the others' current
    picks, ``passes`` times over all UAVs. Every candidate position comes from the env's own
    kinematics (``step_uavs``, eq. 1, with its speed table and altitude floor), so the planner
    predicts exactly the geometry the env will fly. The active UAV transmits at full power; masked
    actions get an infinite cost. Ties go to the lowest move index, so the policy is deterministic.

    It reads what the BS knows: the UAVs' positions and headings (from ``("agents",
    "observation")``), the estimate and ``step_count``; only ``oracle=True`` reads the env's true
    target path. Cost per slot: ``passes * A`` batched CRLB evaluations of ``E * U`` geometries
    (no Python loop over scenarios).

    Args:
        env: the :class:`~uavtrack_rl.envs.UAVTrackingEnv` it acts in (grids, speed table, noise
            and constraint constants; the target path only with ``oracle``).
        oracle: config ``algo.oracle``.
        passes: config ``algo.passes``, coordinate-descent sweeps over the UAVs (>= 1).
    """

    def __init__(self, env, oracle: bool = AlgoConfig.oracle, passes: int = AlgoConfig.passes):
        if passes < 1:
            raise ValueError(f"invalid config value algo.passes={passes!r}: must be >= 1")
        cfg = env.cfg
        self.env, self.oracle, self.passes = env, bool(oracle), int(passes)
        self.scale = cfg.obs.position_scale
        self.dt_s = cfg.kinematics.dt_s
        self.yaw_mode = cfg.kinematics.yaw_mode
        self.z_min_m = cfg.kinematics.z_min_m
        self.noise, self.sensing, self.constraints = cfg.noise, cfg.sensing, cfg.constraints
        self.penalty = cfg.reward.violation_penalty
        self.episode_slots = cfg.episode_slots
        n_pitch = len(cfg.kinematics.pitch_grid_deg)
        self.n_moves = env.n_moves
        moves = torch.arange(self.n_moves, device=env.device)  # move = yaw_idx * n_pitch + pitch_idx (SPEC 10)
        self.move_yaw = env._yaw_grid[moves // n_pitch]  # (U,) rad
        self.move_pitch = env._pitch_grid[moves % n_pitch]  # (U,) rad
        self.move_speed = env._speed_by_pitch[moves % n_pitch]  # (U,) m/s, the env's (capped) speed
        self.full_power_w = env._power_levels[-1]
        self.full_power = (len(cfg.sensing.power_levels_w) - 1) * self.n_moves  # action offset of p_max

    # -------------------------------------------------------------- pieces
    def target_prediction(self, td: TensorDictBase) -> Tensor:
        """``(E, 3)`` m: where the target is assumed next slot (the estimate, or the truth if oracle)."""
        if not self.oracle:
            return td.get("estimate")
        nxt = (td.get("step_count").squeeze(-1) + 1).clamp_max(self.episode_slots)
        return self.env._target_path[torch.arange(nxt.shape[0], device=nxt.device), nxt]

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
        """``(E, K)`` m: CRLB RMSE (SPEC 6.2) of ``K`` geometries ``(E, K, A, 3)`` at full power (SPEC 5).

        ``target_distance`` ``(E, K, A)`` holds ``||u_m - target||`` (m), ``target`` is ``(E, 3)``.
        """
        e, k, a, _ = geometry.shape
        flat = geometry.reshape(e * k, a, 3)
        d = target_distance.reshape(e * k, a)
        n = self.noise
        variance, _ = range_variance(  # SPEC 5, at full power
            n.model, self.full_power_w, d[:, 0], d[:, 1:], k_ref=n.k_ref, p_ref_w=n.p_ref_w,
            bandwidth_hz=self.sensing.bandwidth_hz, processing_gain=n.processing_gain,
            fixed_snr_db=n.fixed_snr_db, noise_dbm=self.sensing.noise_dbm, calib_distance_m=n.calib_distance_m)
        s = target.unsqueeze(1).expand(e, k, 3).reshape(e * k, 3)
        return crlb_rmse(s, flat[:, 0], flat[:, 1:], variance).view(e, k)

    def _outside(self, distance: Tensor) -> Tensor:
        """Distance constraint 6e-6f violated: ``distance`` outside ``[l_min_m, l_max_m]`` (bool)."""
        c = self.constraints
        return (distance < c.l_min_m) | (distance > c.l_max_m)

    def cost(self, geometry: Tensor, target: Tensor) -> Tensor:
        """``(E, K)`` cost of ``K`` candidate geometries ``(E, K, A, 3)`` for the target ``(E, 3)``.

        ``CRLB(target) + violation_penalty * violations`` (SPEC 6.2, 5; 6e-6f: the A UAV-target and
        the A (A - 1) / 2 UAV-UAV distances), active UAV at full power. The reference form of what
        :meth:`plan` evaluates incrementally.
        """
        a = geometry.shape[-2]
        d = (geometry - target.view(-1, 1, 1, 3)).norm(dim=-1)  # (E, K, A)
        i, j = torch.triu_indices(a, a, offset=1, device=geometry.device)
        pair = (geometry[..., i, :] - geometry[..., j, :]).norm(dim=-1)  # (E, K, A (A - 1) / 2)
        violations = self._outside(d).sum(-1) + self._outside(pair).sum(-1)
        return self.crlb(geometry, d, target) + self.penalty * violations

    def allowed_moves(self, mask: Tensor) -> Tensor:
        """``(E, A, U)`` which moves each UAV may take: the action mask ``(E, A, n_actions)`` at the
        moves' actions (the active UAV's at full power)."""
        e, a, _ = mask.shape
        offset = torch.zeros(a, dtype=torch.long, device=mask.device)
        offset[0] = self.full_power
        moves = torch.arange(self.n_moves, device=mask.device)
        return mask.gather(-1, (offset.unsqueeze(-1) + moves).expand(e, a, self.n_moves))

    def to_action(self, moves: Tensor) -> Tensor:
        """``(E, A)`` move indices -> the env's actions (the active UAV at full power); a new tensor."""
        action = moves.clone()
        action[..., 0] += self.full_power
        return action

    # ---------------------------------------------------------------- policy
    def plan(self, td: TensorDictBase, return_costs: bool = False) -> Tensor | tuple[Tensor, Tensor]:
        """``(E, A)`` chosen move indices (in ``[0, U)``) by coordinate descent on :meth:`cost`.

        When UAV m picks, only the distances involving m change: its U candidates' distances to
        the target and to the other UAVs' current picks are computed, the rest is counted once.
        ``return_costs``: also ``(E, A, U)`` the last sweep's cost of each UAV's candidate moves
        given the others' picks at its turn (``inf`` where masked).
        """
        obs = td.get(("agents", "observation"))
        position = obs[..., :3] / self.scale  # (E, A, 3)
        heading = torch.atan2(obs[..., 4], obs[..., 3])  # (E, A)
        target = self.target_prediction(td)  # (E, 3)
        cand_pos, cand_heading = self.candidates(position, heading)  # (E, A, U, 3), (E, A, U)
        cand_d = (cand_pos - target.view(-1, 1, 1, 3)).norm(dim=-1)  # (E, A, U)
        e, a, u, _ = cand_pos.shape
        mask = td.get(("agents", "action_mask"))  # (E, A, n_actions)
        allowed = self.allowed_moves(mask)  # (E, A, U)
        turn = wrap_angle(cand_heading - heading.unsqueeze(-1)).abs()
        hold = torch.where(allowed, turn + self.move_pitch.abs(), math.inf).argmin(-1)  # "hold course" start
        choice = hold  # (E, A), a new tensor: written in place below
        rows = torch.arange(e, device=mask.device)
        plan = cand_pos.gather(2, choice.view(e, a, 1, 1).expand(e, a, 1, 3)).squeeze(2)  # (E, A, 3)
        plan_d = cand_d.gather(2, choice.unsqueeze(-1)).squeeze(-1)  # (E, A)
        eye = torch.eye(a, dtype=torch.bool, device=mask.device)
        costs: list[Tensor] = [None] * a  # the last sweep's (E, U) per UAV
        for _ in range(self.passes):
            for m in range(a):
                # violations not involving m: the others' target distances and their pairs (6e-6f)
                pair_out = (self._outside((plan.unsqueeze(1) - plan.unsqueeze(2)).norm(dim=-1)) & ~eye).long()
                target_out = self._outside(plan_d).long()  # (E, A, A), (E, A)
                fixed = (pair_out.sum((-1, -2)) // 2 - pair_out[:, m].sum(-1)
                         + target_out.sum(-1) - target_out[:, m])  # (E,)
                mine = (self._outside(cand_d[:, m]).long()  # (E, U): m's candidates vs the target and the others
                        + (self._outside((cand_pos[:, m].unsqueeze(2) - plan.unsqueeze(1)).norm(dim=-1))
                           & ~eye[m]).sum(-1))
                geometry = plan.unsqueeze(1).expand(e, u, a, 3).clone()  # (E, U, A, 3)
                geometry[:, :, m] = cand_pos[:, m]
                distance = plan_d.unsqueeze(1).expand(e, u, a).clone()  # (E, U, A)
                distance[:, :, m] = cand_d[:, m]
                cost = self.crlb(geometry, distance, target) + self.penalty * (fixed.unsqueeze(-1) + mine)
                cost = torch.where(allowed[:, m], cost, math.inf)
                best = cost.argmin(-1)  # (E,), the first of equal costs
                costs[m] = cost
                choice[:, m] = best
                plan[:, m] = cand_pos[rows, m, best]
                plan_d[:, m] = cand_d[rows, m, best]
        return (choice, torch.stack(costs, 1)) if return_costs else choice

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        td.set(("agents", "action"), self.to_action(self.plan(td)))
        return td
