"""env.reward.expected_samples (issue 8): the reward is the slot's expected error over fresh noise draws
(the optimal policy is unchanged), the physics and observations are untouched, evaluation stays realised."""

from __future__ import annotations

import pytest
import torch

from uavtrack_rl.algorithms.scripted import PursuitPolicy
from uavtrack_rl.config import ConfigError, evaluation_config, to_structured, validate_env_config
from uavtrack_rl.envs import compose_config, make_env


def _episode(k: int, slots: int = 30, envs: int = 512):
    cfg = to_structured(compose_config(["env=s_curve", f"env.reward.expected_samples={k}"]))
    env = make_env(cfg, num_envs=envs, seed=0)
    policy = PursuitPolicy(env)
    td = policy(env.reset())
    out = []
    for _ in range(slots):
        td = env.step(td)
        out.append(td.get("next").clone())
        td = policy(env.step_mdp(td))
    return cfg, torch.stack(out)


def _cost(step, cfg):  # the reward's tracking cost: minus the reward, without the penalty
    return -step["reward"].squeeze(-1) - cfg.env.reward.violation_penalty * step["violations"].squeeze(-1).float()


def test_physics_observations_and_errors_are_unchanged():
    _, realised = _episode(0)
    _, expected = _episode(16)
    for key in (("agents", "observation"), "error_m", "estimate", "crlb_m", "violations"):
        assert torch.equal(realised[key], expected[key]), key
    assert not torch.equal(realised["reward"], expected["reward"])


def test_the_reward_is_an_unbiased_lower_noise_estimate_of_the_clipped_error():
    cfg, realised = _episode(0)
    _, expected = _episode(32)
    r, e = _cost(realised, cfg), _cost(expected, cfg)
    torch.testing.assert_close(r, realised["error_m"].squeeze(-1).clamp_max(cfg.env.reward.error_clip_m))
    # unbiased: the same mean cost over 15,360 slots, within 3 standard errors of the realised mean
    se = r.std() / r.numel() ** 0.5
    assert abs(e.mean() - r.mean()) < 3 * se
    # realised = expected + zero-mean noise: the noise the option removes is over half the realised
    # cost's std (the rest is the spread over geometries, which the expected cost keeps)
    assert (r - e).std() > 0.5 * r.std()
    assert e.std() < r.std()
    assert (e >= 0).all() and (e <= cfg.env.reward.error_clip_m).all()


def test_the_estimates_noise_variance_falls_as_one_over_k():
    cfg, k2 = _episode(2, slots=10)
    _, k8 = _episode(8, slots=10)
    _, k32 = _episode(32, slots=10)
    _, again = _episode(32, slots=10)
    assert torch.equal(_cost(k32, cfg), _cost(again, cfg))  # a seed gives the same draws
    # var(mean of K) = s^2 / K: var(K2 - K32) / var(K8 - K32) = (1/2 + 1/32) / (1/8 + 1/32) = 3.4
    ratio = (_cost(k2, cfg) - _cost(k32, cfg)).var() / (_cost(k8, cfg) - _cost(k32, cfg)).var()
    assert 2.0 < ratio < 6.0


def test_the_evaluation_config_uses_the_realised_error():
    cfg = to_structured(compose_config(["env.reward.expected_samples=16"]))
    assert evaluation_config(cfg).env.reward.expected_samples == 0
    assert evaluation_config(cfg).algo == cfg.algo and cfg.env.reward.expected_samples == 16


@pytest.mark.parametrize("overrides, allowed", [
    (["env.reward.expected_samples=-1"], "must be >= 0"),
    (["env.reward.expected_samples=4", "env.reward.mode=distance"], "reward.mode=paper"),
    (["env.reward.expected_samples=4", "localization=tracking"], "tracking filter"),
])
def test_bad_expected_samples_is_refused_with_the_key_named(overrides, allowed):
    cfg = to_structured(compose_config(overrides))
    with pytest.raises(ConfigError, match=allowed) as err:
        validate_env_config(cfg.env, cfg.channel)
    assert "env.reward.expected_samples" in str(err.value)


def test_the_potential_key_is_the_geometrys_expected_cost_carried_to_the_next_slot():
    cfg = to_structured(compose_config(["env=s_curve", "env.reward.expected_samples=8"]))
    env = make_env(cfg, num_envs=64, seed=0)
    roll = env.rollout(6, PursuitPolicy(env), break_when_any_done=False)
    now = roll["expected_cost_full_power_m"].squeeze(-1)
    nxt = roll["next", "expected_cost_full_power_m"].squeeze(-1)
    assert torch.equal(now[:, 1:], nxt[:, :-1])  # s' of one slot is s of the next
    assert (now[:, 0] > 0).all()  # the reset's geometry has its own expected cost
    # pursuit transmits at full power, so the reward's draws are the potential's
    torch.testing.assert_close(nxt, _cost(roll["next"], cfg))


def test_expected_cost_shaping_telescopes_over_an_episode():
    from uavtrack_rl.training.loops import learning_rewards

    cfg = to_structured(compose_config(["env=s_curve", "env.reward.expected_samples=4", "env.episode_slots=8",
                                        "algo.shaping=expected_cost", "algo.shaping_scale=3.0"]))
    env = make_env(cfg, num_envs=32, seed=0)
    roll = env.rollout(8, PursuitPolicy(env), break_when_any_done=False)  # one whole episode
    gamma, kappa = cfg.algo.gamma, 3.0
    shaped = learning_rewards(roll.clone(), cfg.algo)["next", "reward"].squeeze(-1)
    disc = gamma ** torch.arange(8, dtype=shaped.dtype)
    phi0 = -kappa * roll["expected_cost_full_power_m"][:, 0, 0]
    phi_end = -kappa * roll["next", "expected_cost_full_power_m"][:, -1, 0]
    expected = (disc * roll["next", "reward"].squeeze(-1)).sum(-1) + gamma ** 8 * phi_end - phi0
    torch.testing.assert_close((disc * shaped).sum(-1), expected, rtol=1e-5, atol=1e-2)


def test_expected_cost_shaping_needs_the_expected_reward():
    from uavtrack_rl.config import validate_train_config

    with pytest.raises(ConfigError, match="expected_samples") as err:
        validate_train_config(to_structured(compose_config(["algo.shaping=expected_cost"])))
    assert "algo.shaping" in str(err.value)
