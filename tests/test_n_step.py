"""n-step targets (``algo.n_steps``): the stored transitions against a brute-force sum over
the rollout, across batch boundaries and episode ends; every off-policy loss discounts by
``gamma ** k``; bad values are refused with the key named."""

from __future__ import annotations

import pytest
import torch

from uavtrack_rl.algorithms import build_algorithm
from uavtrack_rl.config import ConfigError, to_structured, validate_train_config
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.training.loops import BUFFER_KEYS, STEPS_KEY, OffPolicyLoop

GAMMA, N = 0.9, 3


def _setup(method: str = "vdn", *overrides: str, num_envs: int = 2):
    cfg = to_structured(compose_config(["recipe=paper", f"algo={method}", "env.episode_slots=5", f"algo.n_steps={N}",
                                        f"algo.gamma={GAMMA}", *overrides]))
    torch.manual_seed(0)
    env = make_env(cfg, num_envs=num_envs, seed=0)
    algo = build_algorithm(env, cfg.algo, 10**5)
    loop = OffPolicyLoop(algo, torch.optim.Adam(algo.loss.parameters()), cfg,
                         {"frames": 0, "episodes": 0, "iterations": 0, "batches": 0}, env.device)
    return cfg, env, algo, loop


def _batches(env, policy, lengths):
    """Consecutive collector-like batches ``(E, T)`` of one continuing rollout (auto-reset at done)."""
    td, out = env.reset(), []
    for t in lengths:
        roll = env.rollout(t, policy, auto_reset=False, tensordict=td, break_when_any_done=False)
        td = env.step_mdp(roll[..., -1])
        out.append(roll)
    return out


def test_stored_transitions_are_the_discounted_sums_over_the_rollout_across_batches():
    cfg, env, algo, loop = _setup()
    batches = _batches(env, algo.exploration_policy, [4, 4, 4])  # 12 slots: episodes of 5, cut by batches
    whole = torch.cat([b.clone() for b in batches], -1)  # (E, 12): the one-step truth
    outs = [loop.n_step(b.clone()) for b in batches]
    assert outs[0].shape[-1] == 4 - N and all(o.shape[-1] == 4 for o in outs[1:])  # first batch holds N back
    got = torch.cat(outs, -1)  # slots 0 .. 12 - N - 1
    reward, done = whole["next", "reward"][..., 0], whole["next", "done"][..., 0]
    obs_next = whole["next", "agents", "observation"]
    for e in range(env.num_envs):
        for t in range(got.shape[-1]):
            k = 1
            while k < N and not done[e, t + k - 1]:  # the window ends at the episode's last slot
                k += 1
            expected = sum(GAMMA ** i * reward[e, t + i] for i in range(k))
            assert int(got[e, t][STEPS_KEY]) == k
            torch.testing.assert_close(got[e, t]["next", "reward"][0], expected)
            torch.testing.assert_close(got[e, t]["next", "agents", "reward"][:, 0], expected.expand(5))
            torch.testing.assert_close(got[e, t]["next", "agents", "observation"], obs_next[e, t + k - 1])
            assert bool(got[e, t]["next", "done"]) == bool(done[e, t + k - 1])  # the window's last flags
            assert torch.equal(got[e, t]["agents", "observation"], whole[e, t]["agents", "observation"])
    assert (got[STEPS_KEY] < N).any() and (got[STEPS_KEY] == N).any()  # both kinds occurred


def test_a_termination_inside_the_window_stops_the_bootstrap():
    cfg, env, algo, loop = _setup()
    roll = _batches(env, algo.exploration_policy, [6])[0]
    roll.set(("next", "terminated"), torch.zeros_like(roll["next", "terminated"]))
    roll["next", "terminated"][:, 1] = True  # a termination at slot 1 ends the episode there
    roll["next", "done"][:, 1] = True
    out = loop.n_step(roll)
    assert out[STEPS_KEY][:, 0, 0].tolist() == [2, 2]  # slot 0's window: slots 0 and 1
    assert out["next", "terminated"][:, 0].all()  # and it carries slot 1's termination
    assert out[STEPS_KEY][:, 1, 0].tolist() == [1, 1] and out["next", "terminated"][:, 1].all()
    assert not out["next", "terminated"][:, 2].any()  # the next episode's windows bootstrap


def _loss_value(algo, batch):
    batch = batch if algo.prepare_batch is None else algo.prepare_batch(batch)
    out = algo.loss(batch)
    return out["loss"] if "loss" in out.keys() else sum(v for k, v in out.items() if k.startswith("loss_"))


def _set_gamma(loss, gamma: float) -> None:
    if "gamma" in dict(loss.named_buffers()):  # ZD-RL, QTRAN: their own one-step target
        loss.gamma.fill_(gamma)
    else:  # TorchRL's QMixerLoss / DQNLoss: the TD0 value estimator
        loss.make_value_estimator(gamma=gamma)


@pytest.mark.parametrize("method", ["zdrl", "vdn", "qmix", "idqn", "qtran"])
def test_every_off_policy_loss_discounts_an_n_step_target_by_gamma_to_the_k(method):
    cfg, env, algo, loop = _setup(method, num_envs=16)
    data = _batches(env, algo.exploration_policy, [4])[0].reshape(-1).select(*BUFFER_KEYS)
    base = _loss_value(algo, data.clone())
    with_one = data.clone()
    with_one.set(STEPS_KEY, torch.ones(data.shape[0], 1, dtype=torch.int64))
    torch.testing.assert_close(_loss_value(algo, with_one), base)  # k = 1: the one-step loss
    with_two = data.clone()
    with_two.set(STEPS_KEY, torch.full((data.shape[0], 1), 2, dtype=torch.int64))
    two_step = _loss_value(algo, with_two)
    _set_gamma(algo.loss, GAMMA ** 2)
    torch.testing.assert_close(two_step, _loss_value(algo, data.clone()))  # k = 2: gamma ** 2
    assert not torch.allclose(two_step, base)


def test_the_default_is_one_step_and_stores_no_steps_key():
    cfg = to_structured(compose_config(["algo=zdrl", "recipe=paper"]))
    assert cfg.algo.n_steps == 1
    _, env, algo, _ = _setup("zdrl")
    loop = OffPolicyLoop(algo, torch.optim.Adam(algo.loss.parameters()), cfg, {"iterations": 0}, env.device)
    batch = _batches(env, algo.exploration_policy, [4])[0]
    assert loop.multistep is None and loop.n_step(batch) is batch


@pytest.mark.parametrize("overrides, allowed", [
    (["algo=zdrl", "algo.n_steps=0"], "must be >= 1"),
    (["algo=mappo", "algo.n_steps=3"], "off-policy methods"),
])
def test_bad_n_steps_is_refused_with_the_key_named(overrides, allowed):
    with pytest.raises(ConfigError, match=allowed) as err:
        validate_train_config(to_structured(compose_config(overrides)))
    assert "algo.n_steps" in str(err.value)
