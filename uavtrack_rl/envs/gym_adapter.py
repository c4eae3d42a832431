"""A Gymnasium view of one scenario, for users of other RL libraries.

Observation: ``Dict(observation=Box(A, obs_dim), state=Box(A*obs_dim))``; action:
``MultiDiscrete([U, n_moves, ..., n_moves])`` (the active UAV's joint power/yaw/pitch index, then each
passive UAV's yaw/pitch index), so no action mask is needed. Reward is the team reward; ``info`` holds
the per-slot physics outputs (error, CRLB, SNRs, violations, flags, energies).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from uavtrack_rl.envs.factory import compose_config, make_env

GYM_ID = "UAVTracking-v0"
_INFO_KEYS = ("target_position", "estimate", "error_m", "crlb_m", "snr_db", "bs_snr_db", "outage",
              "localization_failed", "violations", "altitude_violations", "transmit_energy_j")


class UAVTrackingGymEnv(gym.Env):
    """One scenario of :class:`~uavtrack_rl.envs.UAVTrackingEnv` behind the Gymnasium API.

    Args:
        cfg: a composed root config; ``None`` composes ``conf/config.yaml`` with ``overrides``.
        overrides: Hydra override strings, e.g. ``["env=line", "env.episode_slots=60"]``.
    """

    metadata = {"render_modes": []}

    def __init__(self, cfg: Any = None, overrides: list[str] | None = None):
        super().__init__()
        cfg = compose_config(overrides) if cfg is None else cfg
        self._env = make_env(cfg, num_envs=1, device="cpu")
        a, d = self._env.n_agents, self._env.obs_dim
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(-np.inf, np.inf, shape=(a, d), dtype=np.float32),
            "state": spaces.Box(-np.inf, np.inf, shape=(a * d,), dtype=np.float32),
        })
        self.action_space = spaces.MultiDiscrete([self._env.n_actions] + [self._env.n_moves] * (a - 1))
        self._td = None

    def _obs(self, td) -> dict[str, np.ndarray]:
        return {"observation": td["agents", "observation"][0].numpy().astype(np.float32),
                "state": td["state"][0].numpy().astype(np.float32)}

    @staticmethod
    def _info(td) -> dict[str, Any]:
        return {k: td[k][0].numpy().copy() for k in _INFO_KEYS}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.set_seed(seed)
        self._td = self._env.reset()
        return self._obs(self._td), self._info(self._td)

    def step(self, action):
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        act = torch.as_tensor(np.asarray(action, dtype=np.int64)).view(1, -1)
        td = self._td.clone(False)
        td["agents", "action"] = act
        out = self._env.step(td)["next"]
        self._td = out
        reward = float(out["reward"][0, 0])
        terminated, truncated = bool(out["terminated"][0, 0]), bool(out["truncated"][0, 0])
        return self._obs(out), reward, terminated, truncated, self._info(out)


def register() -> None:
    """Register :data:`GYM_ID` with Gymnasium (idempotent)."""
    if GYM_ID not in gym.registry:
        gym.register(id=GYM_ID, entry_point="uavtrack_rl.envs.gym_adapter:UAVTrackingGymEnv")


register()
