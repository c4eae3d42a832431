"""Reference policies evaluated at the start of every run: ``random`` and ``pursuit``."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase

from uavtrack_rl.sim import wrap_angle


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
