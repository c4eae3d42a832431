"""MAPPO / IPPO (docs/methods.md §2): masked sampling, GAE at a time limit vs a termination, the
log-probabilities ClipPPOLoss uses, and the centralised-critic flag."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from uavtrack_rl.algorithms import build_algorithm
from uavtrack_rl.config import ConfigError, to_structured, validate_train_config
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.training.loops import learning_rewards

GAMMA, LAMBDA = 0.9, 0.95


def _algo(method: str = "mappo", num_envs: int = 4, overrides: tuple[str, ...] = ()):
    cfg = to_structured(compose_config([f"algo={method}", *overrides]))
    env = make_env(cfg, num_envs=num_envs)
    return env, build_algorithm(env, cfg.algo, total_frames=1000), cfg


def test_actor_never_samples_a_masked_action():
    torch.manual_seed(0)
    env, algo, _ = _algo()
    rows, a, u = 20_000, env.n_agents, env.n_actions  # 10^5 draws (20,000 x 5 agents)
    mask = torch.rand(rows, a, u) < 0.3
    mask[..., 0] |= ~mask.any(-1)  # every row allows at least one action
    td = TensorDict({"agents": TensorDict({"observation": torch.randn(rows, a, env.obs_dim), "action_mask": mask},
                                          [rows, a])}, [rows])
    with torch.no_grad():
        action = algo.exploration_policy(td).get(("agents", "action"))
    assert action.numel() == 100_000
    assert mask.gather(-1, action.unsqueeze(-1)).all()


def _constant_critic(algo, value: float) -> None:
    """Make the critic output ``value`` for every agent and state (last layer: zero weights, bias)."""
    with torch.no_grad():
        params = algo.loss.critic_network_params
        last_w = [k for k in params.keys(True, True) if k[-1] == "weight"][-1]
        last_b = last_w[:-1] + ("bias",)
        params.get(last_w).zero_()
        params.get(last_b).fill_(value)


def _two_step_batch(env, end: str) -> TensorDict:
    """One scenario, two slots with reward -1 each; the second slot ends the episode by ``end``."""
    a, d = env.n_agents, env.obs_dim
    flags = {"done": [False, True], "terminated": [False, end == "termination"],
             "truncated": [False, end == "truncation"]}
    nxt = {k: torch.tensor(v).view(1, 2, 1) for k, v in flags.items()}
    nxt["reward"] = torch.full((1, 2, 1), -1.0)
    nxt["agents"] = TensorDict({"observation": torch.randn(1, 2, a, d), "reward": torch.full((1, 2, a, 1), -1.0)},
                               [1, 2, a])
    return TensorDict({"agents": TensorDict({"observation": torch.randn(1, 2, a, d)}, [1, 2, a]),
                       "next": TensorDict(nxt, [1, 2])}, [1, 2])


@pytest.mark.parametrize("end", ["truncation", "termination"])
def test_gae_bootstraps_at_truncation_and_not_at_termination(end):
    env, algo, _ = _algo()
    c = 3.0  # V(s) = c everywhere
    _constant_critic(algo, c)
    data = algo.prepare_batch(_two_step_batch(env, end))
    with torch.no_grad():
        algo.loss.value_estimator(data, params=algo.loss.critic_network_params,
                                  target_params=algo.loss.target_critic_network_params)
    adv = data.get(("agents", "advantage"))[0, :, :, 0]  # (2 slots, A)
    bootstrap = GAMMA * c if end == "truncation" else 0.0
    delta_last = -1.0 + bootstrap - c
    delta_first = -1.0 + GAMMA * c - c
    torch.testing.assert_close(adv[1], torch.full_like(adv[1], delta_last))
    torch.testing.assert_close(adv[0], torch.full_like(adv[0], delta_first + GAMMA * LAMBDA * delta_last))
    target = data.get(("agents", "value_target"))[0, :, :, 0]
    torch.testing.assert_close(target, adv + c)


def test_loss_uses_the_masked_log_probabilities():
    torch.manual_seed(1)
    env, algo, cfg = _algo(num_envs=32)
    with torch.no_grad():
        td = env.rollout(3, algo.exploration_policy, break_when_any_done=False)
    logits = td.get(("agents", "logits"))
    mask = td.get(("agents", "action_mask"))
    action = td.get(("agents", "action"))
    masked = logits.masked_fill(~mask, -math.inf).log_softmax(-1)
    expected = masked.gather(-1, action.unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(td.get(("agents", "action_log_prob")), expected)
    # An unmasked softmax would give a different (smaller) log-probability on the passive rows.
    unmasked = logits.log_softmax(-1).gather(-1, action.unsqueeze(-1)).squeeze(-1)
    assert (unmasked[..., 1:] < expected[..., 1:] - 1e-3).all()
    data = learning_rewards(algo.prepare_batch(td), cfg.algo)
    with torch.no_grad():
        algo.loss.value_estimator(data, params=algo.loss.critic_network_params,
                                  target_params=algo.loss.target_critic_network_params)
        out = algo.loss(data.reshape(-1))
    # Same parameters: the loss's recomputed masked log-probabilities equal the stored ones (ratio 1).
    assert abs(out["max_ratio"].item() - 1.0) < 1e-5 and abs(out["mean_ratio"].item() - 1.0) < 1e-5
    assert abs(out["kl_approx"].item()) < 1e-6


def test_greedy_policy_takes_the_masked_mode():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    env, algo, _ = _algo(num_envs=16)
    td = env.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        out = algo.policy(td)
    logits = out.get(("agents", "logits")).masked_fill(~out.get(("agents", "action_mask")), -math.inf)
    assert torch.equal(out.get(("agents", "action")), logits.argmax(-1))


@pytest.mark.parametrize("method, centralized", [("mappo", True), ("ippo", False)])
def test_critic_is_centralised_for_mappo_only(method, centralized):
    env, algo, _ = _algo(method)
    critic = algo.loss.critic_network.module
    assert critic.centralized is centralized
    td = env.reset()
    with torch.no_grad():
        base = algo.loss.critic_network(td.clone()).get(("agents", "state_value"))
        moved = td.clone()
        moved.get(("agents", "observation"))[:, 1:] += 1.0  # change every agent but the first
        value = algo.loss.critic_network(moved).get(("agents", "state_value"))
    # Agent 0's value depends on the others' observations iff the critic is centralised.
    assert (not torch.allclose(base[:, 0], value[:, 0])) is centralized


@pytest.mark.parametrize("override, key", [
    ("algo.ppo_epochs=0", "algo.ppo_epochs"),
    ("algo.clip_epsilon=1.5", "algo.clip_epsilon"),
    ("algo.num_minibatches=0", "algo.num_minibatches"),
    ("algo.reward_scale=0", "algo.reward_scale"),
    ("algo.gae_lambda=2", "algo.gae_lambda"),
])
def test_bad_ppo_values_are_refused_with_the_key(override, key):
    cfg = to_structured(compose_config(["algo=mappo", override]))
    with pytest.raises(ConfigError) as err:
        validate_train_config(cfg)
    assert key in str(err.value)
