"""The PettingZoo adapter: PettingZoo's own API and seed tests, its spaces, and a TorchRL
``PettingZooWrapper`` round trip against the native env at the same seed."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("pettingzoo")

from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

from uavtrack_rl.envs import compose_config, make_env  # noqa: E402
from uavtrack_rl.envs.pettingzoo_adapter import UAVTrackingParallelEnv, paper_overrides  # noqa: E402

SHORT = ["env.episode_slots=12"]


def test_parallel_api_test_passes():
    parallel_api_test(UAVTrackingParallelEnv(overrides=SHORT), num_cycles=100)


def test_parallel_seed_test_passes():
    parallel_seed_test(lambda: UAVTrackingParallelEnv(overrides=SHORT), num_cycles=100)


def test_agents_spaces_and_paper_default():
    env = UAVTrackingParallelEnv()
    native = env.native
    assert env.possible_agents == ["active", "passive_0", "passive_1", "passive_2", "passive_3"]
    assert native.cfg.obs.planner_hint == "none"  # the paper's observation by default
    n_moves = len(native.cfg.kinematics.yaw_grid_deg) * len(native.cfg.kinematics.pitch_grid_deg)
    n_power = len(native.cfg.sensing.power_levels_w)
    assert env.action_space("active").n == n_power * n_moves
    for agent in env.possible_agents[1:]:
        assert env.action_space(agent).n == n_moves  # no padding
    obs, infos = env.reset(seed=1)
    for agent in env.possible_agents:
        assert env.observation_space(agent).contains(obs[agent])
        assert obs[agent]["action_mask"].shape == (env.action_space(agent).n,)
        for key in ("error_m", "crlb_m", "violations", "position_m"):
            assert key in infos[agent]
    assert env.state().shape == (native.n_agents * native.obs_dim,)
    # another recipe only when asked for
    assert paper_overrides(["env=line"]) == ["recipe=paper", "env=line"]
    assert paper_overrides(["recipe=planner_hint"]) == ["recipe=planner_hint"]


def test_episode_ends_with_truncation_and_empty_agents():
    env = UAVTrackingParallelEnv(overrides=["env.episode_slots=3"])
    env.reset(seed=0)
    for slot in range(3):
        _, rewards, terms, truncs, _ = env.step({a: 0 for a in env.agents})
        assert set(rewards) == set(env.possible_agents)
        assert all(truncs.values()) == (slot == 2)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_bad_action_names_agent_and_range():
    env = UAVTrackingParallelEnv(overrides=SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"passive_0=25: must be in \[0, 25\)"):
        env.step({"active": 0, "passive_0": 25, "passive_1": 0, "passive_2": 0, "passive_3": 0})


def test_torchrl_pettingzoo_wrapper_round_trip_matches_native_env():
    """Two episodes through ``PettingZooWrapper`` (the second without re-seeding) equal the native
    env seeded the same, stepped with the same joint actions: observations, positions, rewards,
    errors and CRLBs to float tolerance, the done flags exactly."""
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    slots, seed = 12, 5
    wrapped = PettingZooWrapper(UAVTrackingParallelEnv(overrides=SHORT), return_state=True,
                                categorical_actions=True)
    assert wrapped.group_map == {"active": ["active"], "passive": [f"passive_{i}" for i in range(4)]}
    native = make_env(compose_config(paper_overrides(SHORT)), num_envs=1, seed=seed)
    scale = native.cfg.obs.position_scale
    gen = torch.Generator().manual_seed(0)
    td, nt = wrapped.reset(seed=seed), native.reset()
    compared = 0
    for episode in range(2):
        if episode:
            td, nt = wrapped.reset(), native.reset()
        obs = torch.cat([td["active", "observation", "observation"], td["passive", "observation", "observation"]])
        torch.testing.assert_close(obs, nt["agents", "observation"][0])
        for slot in range(slots):
            joint = torch.cat([torch.randint(native.n_actions, (1,), generator=gen),
                               torch.randint(native.n_moves, (native.n_passive,), generator=gen)])
            td["active", "action"], td["passive", "action"] = joint[:1], joint[1:]
            nt["agents", "action"] = joint.view(1, -1)
            out, no = wrapped.step(td)["next"], native.step(nt)["next"]
            obs = torch.cat([out["active", "observation", "observation"],
                             out["passive", "observation", "observation"]])
            torch.testing.assert_close(obs, no["agents", "observation"][0])
            position = torch.cat([out["active", "info", "position_m"], out["passive", "info", "position_m"]])
            torch.testing.assert_close(position * scale, no["agents", "observation"][0, :, :3])
            reward = torch.cat([out["active", "reward"], out["passive", "reward"]])
            torch.testing.assert_close(reward, no["agents", "reward"][0])
            for key in ("error_m", "crlb_m", "violations"):
                for group in ("active", "passive"):
                    value = out[group, "info", key]
                    torch.testing.assert_close(value, no[key][0].expand_as(value))
            torch.testing.assert_close(out["state"], no["state"][0])
            assert bool(out["done"]) == bool(no["done"]) == (slot == slots - 1)
            td, nt = out, no
            compared += 1
    assert compared == 2 * slots


def test_plain_loop_from_the_docs_runs_an_episode():
    """A plain masked random loop until every agent is done (docs/ecosystem.md)."""
    env = UAVTrackingParallelEnv(overrides=SHORT)
    obs, infos = env.reset(seed=42)
    steps, errors = 0, []
    while env.agents:
        actions = {a: env.action_space(a).sample(mask=obs[a]["action_mask"]) for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)
        errors.append(infos["active"]["error_m"])
        steps += 1
    assert steps == 12 and all(np.isfinite(errors))


def test_training_loop_of_the_docs_updates_every_uavs_network():
    """docs/ecosystem.md §2's plain PettingZoo training loop, run as written for two episodes: every
    UAV's network gets a gradient and two Adam steps, each episode's return sums 30 team rewards."""
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "docs" / "ecosystem.md").read_text()
    section = text.split("## 2. Training it with a plain PettingZoo loop", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    assert "range(10)" in code
    scope: dict = {}
    exec(compile(code.replace("range(10)", "range(2)"), "docs/ecosystem.md", "exec"), scope)
    assert len(scope["returns"]) == 2 and all(np.isfinite(scope["returns"]))
    assert len(scope["rewards"]) == 30 and scope["returns"][-1] == pytest.approx(sum(scope["rewards"]))
    for agent, net in scope["nets"].items():
        assert net.weight.grad is not None and bool(net.weight.grad.abs().sum() > 0), agent
        assert scope["optimizer"].state[net.weight]["step"] == 2
