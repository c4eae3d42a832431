"""A PettingZoo ``ParallelEnv`` view of one scenario, for multi-agent libraries other than TorchRL.

Needs the optional extra ``pettingzoo`` (``pip install -e ".[pettingzoo]"``). The agents are named
for their role: ``"active"`` (transmits; chooses a power level and a move) and ``"passive_0"`` ..
``"passive_{M-1}"`` (receive; choose a move). Each agent has its own spaces, without padding:

- ``action_space("active")``: ``Discrete(n_power * n_moves)``, ``action = power_index * n_moves +
  move``; ``action_space("passive_i")``: ``Discrete(n_moves)``, ``action = move``; in both ``move =
  yaw_index * n_pitch + pitch_index`` over ``env.kinematics.yaw_grid_deg`` / ``pitch_grid_deg``
  (the native env's encoding, docs/model.md §10);
- ``observation_space(agent)``: ``Dict(observation=Box(obs_dim), action_mask=Box(0, 1, (n,), int8))``,
  the agent's row of the native observation and its mask (every action allowed in this env; the
  mask is there as PettingZoo's own masked environments carry it, so generic code can honour it);
- ``rewards``: the team reward for every agent (the native per-agent reward); ``terminations``:
  a violated constraint with ``env.reward.terminate_on_violation``; ``truncations``: the end of the
  episode at ``env.episode_slots``; after either ``agents`` is empty until the next ``reset``;
- ``infos[agent]``: ``error_m``, ``crlb_m``, ``violations``, ``altitude_violations``,
  ``localization_failed``, ``transmit_energy_j``, ``estimate`` and ``target_position`` (the team's
  slot) and the agent's own ``position_m`` and ``flight_energy_j``;
- ``state()``: the native ``"state"`` (every observation, concatenated).

``reset(seed=s)`` re-seeds the native env's generator (the same starts, paths and noise as
``UAVTrackingEnv(..., seed=s)``); ``reset()`` without a seed continues its stream.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from uavtrack_rl.envs.factory import compose_config, make_env
from uavtrack_rl.envs.roles import ACTIVE, agent_names
_TEAM_INFO = ("error_m", "crlb_m", "violations", "altitude_violations", "localization_failed",
              "transmit_energy_j")
_TEAM_VECTORS = ("estimate", "target_position")


def paper_overrides(overrides: list[str] | None) -> list[str]:
    """``overrides`` with ``recipe=paper`` first unless they choose a recipe themselves."""
    overrides = list(overrides or [])
    if any(o.lstrip("+~").startswith("recipe=") for o in overrides):
        return overrides
    return ["recipe=paper", *overrides]


class UAVTrackingParallelEnv(ParallelEnv):
    """One scenario of :class:`~uavtrack_rl.envs.UAVTrackingEnv` behind PettingZoo's parallel API.

    Args:
        cfg: a composed root config; ``None`` composes ``conf/config.yaml`` with ``overrides``
            (the paper's setting, ``recipe=paper``, unless an override names another recipe).
        overrides: Hydra override strings, e.g. ``["env=line", "env.episode_slots=60"]``.
        seed: the native env's seed before the first ``reset(seed=...)``.

    Examples:
        >>> env = UAVTrackingParallelEnv(overrides=["env.episode_slots=5"])
        >>> obs, infos = env.reset(seed=0)
        >>> actions = {a: env.action_space(a).sample(obs[a]["action_mask"]) for a in env.agents}
        >>> obs, rewards, terminations, truncations, infos = env.step(actions)
    """

    metadata = {"name": "uavtrack_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, cfg: Any = None, overrides: list[str] | None = None, seed: int | None = None):
        cfg = compose_config(paper_overrides(overrides)) if cfg is None else cfg
        self._env = make_env(cfg, num_envs=1, device="cpu", seed=seed)
        env = self._env
        self.possible_agents = agent_names(env.n_passive)
        self.agents: list[str] = []
        self.render_mode = None
        self.n_moves = env.n_moves
        self._n_actions = {a: env.n_actions if a == ACTIVE else env.n_moves for a in self.possible_agents}
        self._observation_spaces = {a: spaces.Dict({
            "observation": spaces.Box(-np.inf, np.inf, shape=(env.obs_dim,), dtype=np.float32),
            "action_mask": spaces.Box(0, 1, shape=(n,), dtype=np.int8),
        }) for a, n in self._n_actions.items()}
        self._action_spaces = {a: spaces.Discrete(n) for a, n in self._n_actions.items()}
        self.state_space = spaces.Box(-np.inf, np.inf, shape=(env.n_agents * env.obs_dim,), dtype=np.float32)
        self._td = None

    @property
    def native(self):
        """The wrapped :class:`~uavtrack_rl.envs.UAVTrackingEnv` (one scenario)."""
        return self._env

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Dict:
        return self._observation_spaces[agent]

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Discrete:
        return self._action_spaces[agent]

    # ----------------------------------------------------------- conversion
    def _observations(self, td) -> dict[str, dict[str, np.ndarray]]:
        obs = td["agents", "observation"][0].numpy()
        mask = td["agents", "action_mask"][0].numpy()
        return {a: {"observation": obs[i].astype(np.float32, copy=True),
                    "action_mask": mask[i, : self._n_actions[a]].astype(np.int8)}
                for i, a in enumerate(self.possible_agents)}

    def _infos(self, td) -> dict[str, dict[str, Any]]:
        team = {k: float(td[k][0, 0]) for k in _TEAM_INFO}
        team.update({k: td[k][0].numpy().astype(np.float64) for k in _TEAM_VECTORS})
        position = self._env._uav_pos[0].double().numpy()
        flight = td["agents", "flight_energy_j"][0, :, 0].double().numpy()
        return {a: {**{k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in team.items()},
                    "position_m": position[i].copy(), "flight_energy_j": float(flight[i])}
                for i, a in enumerate(self.possible_agents)}

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._env.set_seed(int(seed))
        self._td = self._env.reset()
        self.agents = list(self.possible_agents)
        return self._observations(self._td), self._infos(self._td)

    def step(self, actions: dict[str, int]):
        if self._td is None or not self.agents:
            raise RuntimeError("call reset() before step() (and again after the episode ends)")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"invalid actions: no action for {missing}; every live agent acts each slot")
        joint = []
        for a in self.possible_agents:
            value = int(np.asarray(actions[a]).reshape(()))
            if not 0 <= value < self._n_actions[a]:
                raise ValueError(f"invalid action {a}={value}: must be in [0, {self._n_actions[a]})")
            joint.append(value)
        td = self._td.clone(False)
        td["agents", "action"] = torch.tensor([joint], dtype=torch.long)
        out = self._env.step(td)["next"]
        self._td = out
        reward = out["agents", "reward"][0, :, 0].double().numpy()
        terminated, truncated = bool(out["terminated"][0, 0]), bool(out["truncated"][0, 0])
        rewards = {a: float(reward[i]) for i, a in enumerate(self.possible_agents)}
        terminations = dict.fromkeys(self.possible_agents, terminated)
        truncations = dict.fromkeys(self.possible_agents, truncated)
        observations, infos = self._observations(out), self._infos(out)
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        if self._td is None:
            raise RuntimeError("call reset() before state()")
        return self._td["state"][0].numpy().astype(np.float32, copy=True)

    def render(self) -> None:
        return None

    def close(self) -> None:
        pass


def parallel_env(**kwargs) -> UAVTrackingParallelEnv:
    """PettingZoo's conventional constructor name: ``UAVTrackingParallelEnv(**kwargs)``."""
    return UAVTrackingParallelEnv(**kwargs)


__all__ = ["UAVTrackingParallelEnv", "parallel_env", "agent_names", "ACTIVE"]
