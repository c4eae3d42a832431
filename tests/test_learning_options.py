"""Learning-side options of issue 8: reward scaling and potential-based shaping (neither changes the
optimal policy), and the teammates observation extension."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from uavtrack_rl.algorithms.configs import ZDRLConfig as AlgoConfig  # a learner's keys
from uavtrack_rl.config import to_structured
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.training.loops import BUFFER_KEYS, learning_rewards


def _episode(T: int = 6, A: int = 5, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    crlb = 1 + torch.rand(T + 1, 1, generator=g) * 50  # full-power CRLB(s_0..s_T), m
    reward = -torch.rand(T, 1, generator=g) * 100
    term = torch.zeros(T, 1, dtype=torch.bool)
    nxt = TensorDict({"reward": reward, "crlb_full_power_m": crlb[1:], "terminated": term,
                      "agents": TensorDict({"reward": reward.unsqueeze(1).expand(T, A, 1).clone()}, [T, A])}, [T])
    return TensorDict({"crlb_full_power_m": crlb[:-1], "next": nxt}, [T])


@pytest.mark.parametrize("gamma, kappa", [(0.9, 10.0), (0.0, 3.0), (0.99, 0.5)])
def test_crlb_shaping_is_potential_based(gamma, kappa):
    """sum_t gamma^t r'_t = sum_t gamma^t r_t + gamma^T Phi(s_T) - Phi(s_0), Phi = -kappa ln CRLB (Ng et al. 1999)."""
    td = _episode()
    raw = td.get(("next", "reward")).clone().squeeze(-1)
    cfg = AlgoConfig(gamma=gamma, shaping="log_crlb", shaping_scale=kappa)
    shaped = learning_rewards(td.clone(), cfg)
    r = shaped.get(("next", "reward")).squeeze(-1)
    disc = gamma ** torch.arange(len(r), dtype=r.dtype)
    phi0 = -kappa * td.get("crlb_full_power_m")[0, 0].log()
    phiT = -kappa * td.get(("next", "crlb_full_power_m"))[-1, 0].log()
    expected = (disc * raw).sum() + gamma ** len(r) * phiT - phi0
    torch.testing.assert_close((disc * r).sum(), expected, rtol=1e-5, atol=1e-3)
    # the per-agent copy of the team reward is shaped identically
    torch.testing.assert_close(shaped.get(("next", "agents", "reward"))[:, 0, 0], r)


def test_shaping_stops_at_a_termination_and_scale_multiplies():
    td = _episode(T=1)
    td.set(("next", "terminated"), torch.ones(1, 1, dtype=torch.bool))
    cfg = AlgoConfig(gamma=0.9, shaping="log_crlb", shaping_scale=2.0, reward_scale=0.01)
    r = learning_rewards(td.clone(), cfg).get(("next", "reward"))
    expected = 0.01 * (td.get(("next", "reward")) + 2.0 * td.get("crlb_full_power_m").log())  # Phi(terminal) = 0
    torch.testing.assert_close(r, expected)


def test_defaults_leave_the_reward_untouched():
    td = _episode()
    out = learning_rewards(td.clone(), AlgoConfig())
    assert torch.equal(out.get(("next", "reward")), td.get(("next", "reward")))


def test_buffer_keeps_what_shaping_needs():
    assert "crlb_full_power_m" in BUFFER_KEYS and ("next", "crlb_full_power_m") in BUFFER_KEYS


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


def test_body_frame_rotates_the_offsets_by_minus_the_heading():
    """env.obs.frame=body: the estimate and teammate offsets in the UAV's heading frame (x ahead, y
    left): the world offsets rotated by -heading about z, lengths and heights kept, a flight straight
    at the estimate reads (d, 0, dz); the world frame is the default and unchanged."""
    over = ["env.obs.include_estimate=true", "env.obs.include_teammates=true"]
    world = make_env(to_structured(compose_config(["recipe=paper", *over])), num_envs=8, seed=2)
    body = make_env(to_structured(compose_config(["recipe=paper", *over, "env.obs.frame=body"])), num_envs=8, seed=2)
    spec = world.full_action_spec["agents", "action"]
    tw, tb = world.reset(), body.reset()
    for _ in range(3):  # after some turns, headings differ between UAVs
        action = spec.rand()
        tw["agents", "action"], tb["agents", "action"] = action, action.clone()
        tw, tb = world.step(tw)["next"], body.step(tb)["next"]
    ow, ob = tw["agents", "observation"], tb["agents", "observation"]
    torch.testing.assert_close(ob[..., :6], ow[..., :6])
    cos, sin = ow[..., 3:4], ow[..., 4:5]
    vw, vb = ow[..., 6:].unflatten(-1, (-1, 3)), ob[..., 6:].unflatten(-1, (-1, 3))
    torch.testing.assert_close(vb[..., 0], cos * vw[..., 0] + sin * vw[..., 1])
    torch.testing.assert_close(vb[..., 1], cos * vw[..., 1] - sin * vw[..., 0])
    torch.testing.assert_close(vb[..., 2], vw[..., 2])
    torch.testing.assert_close(vb.norm(dim=-1), vw.norm(dim=-1))
    heading = torch.atan2(sin, cos)[..., 0]
    ahead = torch.stack([heading.cos(), heading.sin()], -1)  # a unit offset straight ahead, world frame
    assert torch.allclose(cos[..., 0] * ahead[..., 0] + sin[..., 0] * ahead[..., 1], torch.ones(()), atol=1e-5)
    from uavtrack_rl.config import ConfigError
    with pytest.raises(ConfigError, match="env.obs.frame"):
        make_env(to_structured(compose_config(["env.obs.frame=north"])), num_envs=1)


def test_full_power_crlb_is_the_crlb_of_the_same_geometry_at_full_power():
    from uavtrack_rl.localization import crlb_rmse
    from uavtrack_rl.sim import range_variance

    cfg = to_structured(compose_config([]))
    env = make_env(cfg, num_envs=32, seed=3)
    spec = env.full_action_spec["agents", "action"]
    td = env.reset()
    td.set(("agents", "action"), spec.rand())
    td["agents", "action"][:, 0] = td["agents", "action"][:, 0] % env.n_moves  # lowest power: 0.125 W
    nxt = env.step(td).get("next")
    pos = nxt.get(("agents", "observation"))[..., :3] / cfg.env.obs.position_scale
    target = nxt.get("target_position")
    d = (pos - target.unsqueeze(1)).norm(dim=-1)
    n = cfg.env.noise
    full = max(cfg.env.sensing.power_levels_w)
    variance, _ = range_variance(n.model, torch.full((32,), full), d[:, 0], d[:, 1:], k_ref=n.k_ref, p_ref_w=n.p_ref_w)
    expected = crlb_rmse(target, pos[:, 0], pos[:, 1:], variance)
    torch.testing.assert_close(nxt.get("crlb_full_power_m").squeeze(-1), expected, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(nxt.get("crlb_m") / nxt.get("crlb_full_power_m"),
                               torch.full_like(nxt.get("crlb_m"), (full / 0.125) ** 0.5), rtol=1e-4, atol=1e-4)


def test_guided_exploration_flies_the_first_scenarios_by_the_planner():
    """algo.guide=planner: the first round(guide_fraction * E) scenarios of the collection take the
    planner's actions, the others the method's epsilon-greedy ones; evaluation stays the learned
    greedy policy; algo.guide=none leaves the exploration policy as it is; bad values are refused."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from uavtrack_rl.algorithms import build_algorithm
    from uavtrack_rl.algorithms.guided import GuidedExploration
    from uavtrack_rl.algorithms.scripted import PlannerPolicy
    from uavtrack_rl.config import ConfigError, validate_train_config

    cfg = to_structured(compose_config(["recipe=paper", "algo=zdrl", "algo.guide=planner", "algo.guide_fraction=0.25"]))
    env = make_env(cfg, num_envs=16, seed=0)
    algo = build_algorithm(env, cfg.algo, total_frames=1000)
    assert isinstance(algo.exploration_policy, GuidedExploration) and algo.exploration_policy.n_guided == 4
    assert not isinstance(algo.policy, GuidedExploration)
    td = env.reset()
    algo.exploration.eps.fill_(1.0)  # every unguided action random
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        action = algo.exploration_policy(td.clone())["agents", "action"]
    planned = PlannerPolicy(env)(td.clone())["agents", "action"]
    assert torch.equal(action[:4], planned[:4])
    assert not torch.equal(action[4:], planned[4:])  # random actions elsewhere
    plain = build_algorithm(env, to_structured(compose_config(["recipe=paper", "algo=zdrl"])).algo, total_frames=1000)
    assert not isinstance(plain.exploration_policy, GuidedExploration)
    for key, value in (("algo.guide", "teacher"), ("algo.guide_fraction", "1.5")):
        with pytest.raises(ConfigError, match=key):
            validate_train_config(to_structured(compose_config([f"{key}={value}"])))
