"""Reference policies evaluated at the start of every run: ``random``, ``pursuit`` and ``planner``
(docs/methods.md §5), and the open-loop ``fixed move`` family the report adds beside them."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torch import Tensor

from uavtrack_rl.algorithms.configs import AlgoConfig, PlannerConfig
from uavtrack_rl.envs.planning import CRLBPlanner
from uavtrack_rl.sim import wrap_angle


class RandomPolicy:
    """Uniform over each UAV's allowed actions (the env's masked action spec)."""

    def __init__(self, env):
        self.spec = env.full_action_spec["agents", "action"]

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        td.set(("agents", "action"), self.spec.rand())
        return td


class PursuitPolicy:
    """Scripted pursuit of the BS's previous estimate (the reference every learned method is measured against).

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
        self.yaw_grid = env.yaw_grid_rad
        self.pitch_grid = env.pitch_grid_rad
        self.n_pitch = len(cfg.kinematics.pitch_grid_deg)
        self.full_power = env.full_power_offset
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


class PlannerPolicy(CRLBPlanner):
    """One-step CRLB-greedy model-predictive control (docs/methods.md §5 **[D]**), batched over scenarios.

    Each slot the planner predicts the target at ``s_hat``, the BS's last estimate (root ``estimate``;
    ``oracle=True``: the true next position ``s_{t+1}``, for analysis only), and picks every UAV's
    move by :meth:`~uavtrack_rl.envs.planning.CRLBPlanner.plan_moves` (coordinate descent on the
    CRLB of the geometry the UAVs will fly to, plus the reward's violation penalty). The active UAV
    transmits at full power.

    It reads what the BS knows: the UAVs' positions and headings (from ``("agents",
    "observation")``), the estimate and ``step_count``; only ``oracle=True`` reads the env's true
    target (``env.true_target``).

    Args:
        env: the :class:`~uavtrack_rl.envs.UAVTrackingEnv` it acts in (grids, speed table, noise
            and constraint constants; the target path only with ``oracle``).
        oracle: config ``algo.oracle``.
        passes: config ``algo.passes``, coordinate-descent sweeps over the UAVs (>= 1).
    """

    def __init__(self, env, oracle: bool = PlannerConfig.oracle, passes: int = PlannerConfig.passes):
        super().__init__(env, passes, "algo.passes")
        self.env, self.oracle = env, bool(oracle)

    def target_prediction(self, td: TensorDictBase) -> Tensor:
        """``(E, 3)`` m: where the target is assumed next slot (the estimate, or the truth if oracle)."""
        if not self.oracle:
            return td.get("estimate")
        return self.env.true_target(td.get("step_count").squeeze(-1) + 1)

    def plan(self, td: TensorDictBase, return_costs: bool = False) -> Tensor | tuple[Tensor, Tensor]:
        """``(E, A)`` chosen move indices (in ``[0, U)``) for the tensordict's state; ``return_costs``:
        also ``(E, A, U)`` the last sweep's candidate costs (see ``plan_moves``)."""
        position, heading = self.observed_pose(td.get(("agents", "observation")))
        return self.plan_moves(position, heading, self.target_prediction(td), td.get(("agents", "action_mask")),
                               return_costs=return_costs)

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        td.set(("agents", "action"), self.to_action(self.plan(td)))
        return td


class SuggestedMovePolicy:
    """The BS's suggestion flown as it is: each UAV takes the move its ``env.obs.planner_hint=move``
    columns (the observation's last ``U``) mark, the active UAV at full power.

    On the env it was built for this is :class:`PlannerPolicy` with ``passes =
    env.obs.planner_hint_passes`` and ``oracle=False``, action for action (tested), without planning
    a second time; the registry uses it for ``algo.teacher=planner`` when the
    observation already carries that suggestion. The suggestion is planned under the env's own
    action mask, not under a mask written into the tensordict.
    """

    def __init__(self, env):
        if env.cfg.obs.planner_hint != "move":
            raise ValueError(f"SuggestedMovePolicy needs env.obs.planner_hint=move, got {env.cfg.obs.planner_hint!r}")
        self.planner = env.hint_planner  # the env's own CRLBPlanner: its move -> action mapping

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        moves = td.get(("agents", "observation"))[..., -self.planner.n_moves:].argmax(-1)
        td.set(("agents", "action"), self.planner.to_action(moves))
        return td


class FixedMovePolicy:
    """Open loop: in every slot the active UAV flies ``active_move`` at full power and every passive
    UAV flies ``passive_move`` (move indices in ``[0, n_moves)``, move = yaw index * n_pitch + pitch
    index). It reads nothing of the state: the floor a policy that ignores its observation reaches."""

    def __init__(self, env, active_move: int, passive_move: int):
        for key, move in (("active_move", active_move), ("passive_move", passive_move)):
            if not 0 <= int(move) < env.n_moves:
                raise ValueError(f"invalid value {key}={move!r}: must lie in [0, {env.n_moves})")
        action = torch.full((env.n_agents,), int(passive_move), dtype=torch.long, device=env.device)
        action[0] = env.full_power_offset + int(active_move)
        self.action = action

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        td.set(("agents", "action"), self.action.expand(*td.batch_size, -1).clone())
        return td


def estimate_planner(env, passes: int = AlgoConfig.passes):
    """The estimate-based planner (``oracle=False``) with ``passes`` sweeps on ``env``: the env's own
    suggestion (:class:`SuggestedMovePolicy`) when ``env.obs.planner_hint=move`` plans with the same
    passes, so the planner does not run twice per step; else :class:`PlannerPolicy`."""
    o = env.cfg.obs
    if o.planner_hint == "move" and o.planner_hint_passes == passes:
        return SuggestedMovePolicy(env)
    return PlannerPolicy(env, oracle=False, passes=passes)
