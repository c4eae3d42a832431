"""Learning-side options: reward scaling (it does not change the optimal policy) and the teammates
observation extension."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from uavtrack_rl.config import AlgoConfig, to_structured
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.training.loops import learning_rewards


def _episode(T: int = 6, A: int = 5, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    reward = -torch.rand(T, 1, generator=g) * 100
    term = torch.zeros(T, 1, dtype=torch.bool)
    nxt = TensorDict({"reward": reward, "terminated": term,
                      "agents": TensorDict({"reward": reward.unsqueeze(1).expand(T, A, 1).clone()}, [T, A])}, [T])
    return TensorDict({"next": nxt}, [T])


def test_reward_scale_multiplies_the_team_and_per_agent_rewards():
    td = _episode()
    out = learning_rewards(td.clone(), AlgoConfig(reward_scale=0.01))
    torch.testing.assert_close(out.get(("next", "reward")), 0.01 * td.get(("next", "reward")))
    torch.testing.assert_close(out.get(("next", "agents", "reward")), 0.01 * td.get(("next", "agents", "reward")))


def test_defaults_leave_the_reward_untouched():
    td = _episode()
    out = learning_rewards(td.clone(), AlgoConfig())
    assert torch.equal(out.get(("next", "reward")), td.get(("next", "reward")))
    assert torch.equal(out.get(("next", "agents", "reward")), td.get(("next", "agents", "reward")))


def test_teammates_observation_is_the_others_relative_positions():
    cfg = to_structured(compose_config(["recipe=paper", "env.obs.include_teammates=true"]))
    env = make_env(cfg, num_envs=4)
    obs = env.reset().get(("agents", "observation"))
    assert obs.shape[-1] == 6 + 3 * 4
    pos = obs[..., :3] / cfg.env.obs.position_scale
    for i in range(5):
        others = [j for j in range(5) if j != i]
        rel = (pos[:, others] - pos[:, i:i + 1]).reshape(4, -1) * cfg.env.obs.position_scale
        torch.testing.assert_close(obs[:, i, 6:18], rel)
