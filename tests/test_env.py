"""The TorchRL environment: specs, masks, physics identities, robustness, seeding, config errors."""

from __future__ import annotations

import math

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from uavtrack_rl.config import ConfigError
from uavtrack_rl.envs import compose_config, make_env

TRAJECTORIES = ["line", "c_curve", "s_curve", "random"]
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def _env(num_envs=8, overrides=(), device="cpu", seed=0):
    cfg = compose_config(list(overrides))
    return make_env(cfg, num_envs=num_envs, device=device, seed=seed)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("trajectory", TRAJECTORIES)
@pytest.mark.parametrize("num_envs", [1, 64])
def test_check_env_specs(trajectory, num_envs, device):
    env = _env(num_envs, [f"env={trajectory}"], device=device)
    check_env_specs(env, seed=0)


def test_action_mask_passive_cannot_choose_power():
    env = _env(16)
    td = env.reset()
    mask = td["agents", "action_mask"]
    assert mask.shape == (16, 5, 100)
    assert mask[:, 0].all()  # the active UAV: 4 powers x 25 moves
    assert mask[:, 1:, :25].all() and not mask[:, 1:, 25:].any()  # passive: moves at power 0 only
    actions = torch.stack([env.full_action_spec["agents", "action"].rand() for _ in range(200)])
    assert actions[:, :, 1:].max() < 25
    assert actions[:, :, 0].max() >= 25  # the active UAV does use power levels


def test_reward_is_minus_clipped_error_minus_penalties():
    env = _env(256)
    td = env.rollout(5, break_when_any_done=False)
    nxt = td["next"]
    cfg = env.cfg.reward
    expected = -nxt["error_m"].clamp_max(cfg.error_clip_m) - cfg.violation_penalty * nxt["violations"]
    torch.testing.assert_close(nxt["reward"], expected)
    torch.testing.assert_close(nxt["agents", "reward"], nxt["reward"].unsqueeze(-2).expand(-1, -1, 5, -1))
    # the error is the distance of the estimate from the true target
    torch.testing.assert_close(nxt["error_m"].squeeze(-1),
                               (nxt["estimate"] - nxt["target_position"]).norm(dim=-1))


def test_line_target_and_uav_step_length():
    env = _env(4, ["env=line"])
    td = env.rollout(30, break_when_any_done=False)
    target = td["next", "target_position"]
    torch.testing.assert_close(target[:, -1], torch.tensor([789.0, 500.0, 116.0]).expand(4, 3),
                               atol=1e-3, rtol=0)
    assert td["next", "truncated"][:, -1].all() and not td["next", "truncated"][:, :-1].any()
    assert not td["next", "terminated"].any()
    # a UAV moves exactly v dt per slot (no altitude clipping at these heights)
    pos = torch.cat([td["agents", "observation"][:, :1, :, :3], td["next", "agents", "observation"][..., :3]], 1)
    step = (pos[:, 1:] - pos[:, :-1]).norm(dim=-1) / env.cfg.obs.position_scale
    clipped = td["next", "altitude_violations"].squeeze(-1) > 0
    assert torch.allclose(step[~clipped], torch.tensor(10.0), atol=1e-3)


def test_fixed_distance_start():
    env = _env(128, ["env.init.mode=distance", "env.init.distance_m=400"])
    env.reset()
    d = (env._uav_pos - env._current_target().unsqueeze(1)).norm(dim=-1)
    torch.testing.assert_close(d, torch.full_like(d, 400.0), atol=1e-2, rtol=0)
    assert (env._uav_pos[..., 2] >= env.cfg.kinematics.z_min_m - 1e-4).all()


def test_ball_start_respects_rules():
    env = _env(512)
    env.reset()
    pos, tgt = env._uav_pos, env._current_target()
    r = (pos - tgt.unsqueeze(1)).norm(dim=-1)
    assert (r <= 1000.0 + 1e-3).all() and (r >= 100.0).all()
    pair = (pos.unsqueeze(1) - pos.unsqueeze(2)).norm(dim=-1) + torch.eye(5) * 1e6
    assert (pair >= 100.0).all()
    assert (pos[..., 2] >= 10.0).all()


def test_coplanar_geometry_is_flagged_and_finite():
    """Every UAV and the target at one altitude with level flight: TSWLS is singular (docs/model.md §6.4)."""
    env = _env(64, ["env=line"])
    td = env.reset()
    env._uav_pos = env._uav_pos.clone()
    env._uav_pos[..., 2] = 100.0
    env._target_path = env._target_path.clone()
    env._target_path[..., 2] = 100.0
    level = torch.full((64, 5), 2 * 5 + 2, dtype=torch.long)  # yaw change 0, pitch 0
    level[:, 0] += 75  # the active UAV at full power
    td["agents", "action"] = level
    out = env.step(td)["next"]
    assert out["localization_failed"].all()
    for key in ("reward", "estimate", "error_m", "crlb_m", "state", ("agents", "observation")):
        assert torch.isfinite(out[key]).all(), key


def test_random_rollout_is_finite():
    env = _env(1024, ["env=random"])
    td = env.rollout(30, break_when_any_done=False)
    for key in td.keys(True, True):
        value = td[key]
        if value.is_floating_point():
            assert torch.isfinite(value).all(), key


def _seeded_rollout(env_seed, policy_seed=0):
    env = _env(32, seed=env_seed)
    torch.manual_seed(policy_seed)  # random actions come from the global generator
    return env.rollout(10, break_when_any_done=False)


def test_same_seed_same_rollout():
    a, b, c = _seeded_rollout(7), _seeded_rollout(7), _seeded_rollout(8)
    assert (a["next", "estimate"] == b["next", "estimate"]).all()
    assert not torch.equal(a["next", "estimate"], c["next", "estimate"])


def test_partial_reset_touches_only_masked_scenarios():
    env = _env(8)
    td = env.reset()
    td["agents", "action"] = env.full_action_spec["agents", "action"].rand()
    td = env.step(td)["next"]
    before = env._uav_pos.clone()
    reset = torch.zeros(8, 1, dtype=torch.bool)
    reset[3] = True
    out = env.reset(td.set("_reset", reset))
    assert torch.equal(env._uav_pos[~reset.squeeze(-1)], before[~reset.squeeze(-1)])
    assert not torch.equal(env._uav_pos[3], before[3])
    assert out["step_count"][3].item() == 0 and (out["step_count"][~reset.squeeze(-1)] == 1).all()


def test_relative_yaw_wraps_and_pitch_is_bounded():
    env = _env(4, ["env.init.radius_m=3000"])
    env.reset()
    turn = torch.full((4, 5), 4 * 5 + 2, dtype=torch.long)  # max right turn (+15 deg), pitch 0
    td = env.reset()
    heading0 = env._heading.clone()
    for _ in range(30):
        td["agents", "action"] = turn
        td = env.step(td)["next"]
    assert (env._heading >= -math.pi).all() and (env._heading < math.pi).all()
    expected = torch.remainder(heading0 + 30 * math.radians(15.0) + math.pi, 2 * math.pi) - math.pi
    torch.testing.assert_close(env._heading, expected, atol=1e-4, rtol=0)


@pytest.mark.parametrize(
    "override, key",
    [
        ("env.kinematics.speed_mps=-1", "env.kinematics.speed_mps"),
        ("env.n_passive=3", "env.n_passive"),
        ("env.constraints.l_min_m=20000", "env.constraints.l_min_m"),
        ("env.sensing.power_levels_w=[]", "env.sensing.power_levels_w"),
        ("env.trajectory.name=zigzag", "env.trajectory.name"),
        ("env.noise.model=gaussian", "env.noise.model"),
    ],
)
def test_bad_config_names_key(override, key):
    cfg = compose_config([override])
    with pytest.raises(ConfigError) as err:
        make_env(cfg, num_envs=2)
    assert key in str(err.value) and "must" in str(err.value)


def test_unknown_config_key_fails_before_anything_runs():
    with pytest.raises(Exception) as err:  # Hydra refuses to override a key the schema lacks
        compose_config(["env.kinematics.sped_mps=3"])
    assert "sped_mps" in str(err.value)
    cfg = compose_config(["+env.kinematics.sped_mps=3"])  # forced in with '+': the factory refuses it
    with pytest.raises(Exception) as err:
        make_env(cfg, num_envs=2)
    assert "sped_mps" in str(err.value)


def test_gymnasium_adapter_passes_env_checker():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from uavtrack_rl.envs.gym_adapter import GYM_ID

    env = gym.make(GYM_ID)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    # the default recipe (paper): the observation of docs/model.md §10, six entries per UAV
    assert obs["observation"].shape == (5, 6) and env.action_space.nvec.tolist() == [100, 25, 25, 25, 25]
    total, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total += reward
        steps += 1
        done = terminated or truncated
    assert steps == 30 and math.isfinite(total) and info["error_m"].shape == (1,)


def test_flight_energy_cap_slows_the_uavs():
    """docs/model.md §8 [D]: under a 500 J cap a UAV flies the largest speed <= commanded that meets it."""
    over = ["env.kinematics.speed_mps=40", "env.energy.include_blade_profile=true", "env.init.radius_m=3000"]
    free = _env(16, over).rollout(3, break_when_any_done=False)
    capped_env = _env(16, over + ["env.energy.flight_cap_j=500"])
    capped = capped_env.rollout(3, break_when_any_done=False)
    assert free["next", "agents", "flight_energy_j"].max() > 500.0  # 40 m/s costs 707 J and more
    assert capped["next", "agents", "flight_energy_j"].max() <= 500.0 + 1e-3
    assert (capped_env._speed_by_pitch < 40.0).all() and (capped_env._speed_by_pitch > 0).all()


def test_terminate_on_violation_ends_the_episode():
    env = _env(8, ["env.reward.terminate_on_violation=true", "env.constraints.l_max_m=150"])
    td = env.rollout(3, break_when_any_done=False)
    first = td["next"][:, 0]
    assert (first["violations"] > 0).all()  # UAVs start up to 1000 m apart: l_max = 150 m is violated
    assert first["terminated"].all() and first["done"].all() and not first["truncated"].any()
    assert torch.allclose(first["reward"], -first["error_m"].clamp_max(1000.0) - 100.0 * first["violations"])
