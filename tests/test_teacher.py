"""algo.teacher: a reference policy labels every collected state, and DQfD's large-margin
loss on the per-UAV values pulls the greedy action toward the label; the method's own loss, its
targets, the reward and the evaluation are unchanged."""

from __future__ import annotations

import pytest
import torch
from torchrl.collectors import Collector

from uavtrack_rl.algorithms import build_algorithm
from uavtrack_rl.algorithms.scripted import PlannerPolicy
from uavtrack_rl.config import ConfigError, to_structured, validate_train_config
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.keys import TEACHER_ACTION
from uavtrack_rl.modules.agent_mlp import StackedMultiAgentMLP
from uavtrack_rl.objectives import TeacherMarginLoss, large_margin_loss, online_action_values
from uavtrack_rl.training.loops import OffPolicyLoop

OBS = ["env.obs.include_estimate=true", "env.obs.include_teammates=true"]


def test_large_margin_loss_is_dqfds_supervised_term():
    values = torch.tensor([[[1.0, 5.0, 2.0, 9.0]], [[20.0, 5.0, 2.0, 0.0]]])  # (B=2, A=1, U=4)
    mask = torch.tensor([[[True, True, True, False]], [[True, True, True, True]]])
    teacher = torch.tensor([[0], [0]])
    # row 0: masked action 3 (value 9) does not count: max(1 + 0, 5 + 3, 2 + 3) - 1 = 7
    # row 1: the teacher's action leads every other by more than the margin: 0
    assert large_margin_loss(values, teacher, mask, margin=3.0).item() == pytest.approx(7.0 / 2)
    assert large_margin_loss(values, teacher, None, margin=3.0).item() == pytest.approx((12.0 - 1.0) / 2)
    # a row whose teacher action is masked is left out of the mean (never pulled toward a masked action)
    bad = torch.tensor([[3], [0]])
    assert large_margin_loss(values, bad, mask, margin=3.0).item() == pytest.approx(0.0)
    # zero margin: max_a Q(a) - Q(a_E) >= 0, zero exactly where the teacher's action is greedy
    assert large_margin_loss(values, torch.tensor([[1], [0]]), mask, margin=0.0).item() == 0.0


def test_minimising_the_margin_loss_makes_the_teachers_action_greedy_by_the_margin():
    torch.manual_seed(0)
    values = torch.randn(64, 5, 25, requires_grad=True)
    mask = torch.rand(64, 5, 25) > 0.3
    teacher = torch.where(mask, torch.rand(64, 5, 25), -1.0).argmax(-1)  # an allowed action per row
    opt = torch.optim.SGD([values], lr=0.05 * 64 * 5)  # the mean's gradient is 1 / rows per entry
    for _ in range(300):
        opt.zero_grad()
        large_margin_loss(values, teacher, mask, margin=1.0).backward()
        opt.step()
    assert large_margin_loss(values, teacher, mask, margin=1.0).item() == 0.0
    masked = torch.where(mask, values.detach(), -torch.inf)
    assert torch.equal(masked.argmax(-1), teacher)


def _algorithm(overrides, envs=16):
    cfg = to_structured(compose_config(["env=s_curve", f"num_envs={envs}", *overrides]))
    env = make_env(cfg, num_envs=envs, seed=0)
    return cfg, env, build_algorithm(env, cfg.algo, 10_000)


def _collect(env, policy, frames):
    collector = Collector(env, policy, frames_per_batch=frames, total_frames=frames,
                          auto_register_policy_transforms=False)
    data = next(iter(collector))
    collector.shutdown()
    return data


def test_every_collected_state_carries_the_planners_action():
    torch.manual_seed(0)
    cfg, env, algo = _algorithm(["algo=zdrl", "algo.teacher=planner", *OBS])
    data = _collect(env, algo.exploration_policy, 16 * 12)  # (E=16, T=12)
    labels = data.get(TEACHER_ACTION)
    assert labels.shape == data.get(("agents", "action")).shape
    planner = PlannerPolicy(env, passes=cfg.algo.passes)
    for t in range(data.shape[1]):  # the planner again on each stored state: the same actions
        again = planner(data[:, t].clone(False)).get(("agents", "action"))
        assert torch.equal(labels[:, t], again)
    assert not torch.equal(data.get(("agents", "action")), labels)  # the epsilon-greedy policy flies, not the teacher


@pytest.mark.parametrize("method", ["zdrl", "vdn", "qmix", "idqn", "qtran"])
def test_the_loss_adds_the_margin_term_to_the_methods_own_loss(method):
    torch.manual_seed(0)
    cfg, env, algo = _algorithm([f"algo={method}", "algo.teacher=planner", "algo.teacher_weight=2.5",
                                 "algo.teacher_margin=4", *OBS])
    assert isinstance(algo.loss, TeacherMarginLoss)
    loop = OffPolicyLoop(algo, torch.optim.Adam(algo.loss.parameters()), cfg, {"iterations": 0},
                         torch.device("cpu"))
    data = _collect(env, algo.exploration_policy, 16 * 8)
    loop._store(data)
    batch = loop.buffer.sample(64)
    if algo.prepare_batch is not None:
        batch = algo.prepare_batch(batch)
    torch.manual_seed(1)
    out = algo.loss(batch.clone())
    torch.manual_seed(1)
    own = algo.loss.base(batch.clone())
    own_total = own["loss"] if "loss" in own.keys() else sum(v for k, v in own.items() if k.startswith("loss_"))
    values = algo.loss._action_values(batch)
    expected = 2.5 * large_margin_loss(values, batch.get(TEACHER_ACTION), batch.get(("agents", "action_mask")), 4.0)
    torch.testing.assert_close(out["loss_teacher"], expected.detach())
    torch.testing.assert_close(out["loss"].detach(), own_total.detach() + expected.detach())
    # the values it ranks are the ones the greedy policy acts on
    greedy = algo.policy(batch.clone()).get(("agents", "action"))
    masked = torch.where(batch.get(("agents", "action_mask")), values.detach(), -torch.inf)
    assert torch.equal(masked.argmax(-1), greedy)
    out["loss"].backward()  # gradients reach the online value network
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in algo.loss.base.parameters())


@pytest.mark.parametrize("method", ["zdrl", "vdn", "qmix", "idqn"])
def test_the_teacher_term_shares_the_methods_body_pass(monkeypatch, method):
    """The margin term ranks the values the method's own forward computes (ZD-RL hands them out,
    TorchRL's QMixerLoss / DQNLoss's first network call is kept by a hook): one fewer forward with
    gradients through the agents' network than a separate pass, the same values, the same loss and,
    up to the order of the gradient sums, the same gradients."""
    torch.manual_seed(0)
    cfg, env, algo = _algorithm([f"algo={method}", "algo.teacher=planner", "algo.teacher_weight=2.5",
                                 "algo.teacher_margin=4", *OBS])
    loop = OffPolicyLoop(algo, torch.optim.Adam(algo.loss.parameters()), cfg, {"iterations": 0},
                         torch.device("cpu"))
    loop._store(_collect(env, algo.exploration_policy, 16 * 8))
    batch = loop.buffer.sample(64)
    if algo.prepare_batch is not None:
        batch = algo.prepare_batch(batch)
    shared = algo.loss
    separate = TeacherMarginLoss(shared.base, 2.5, 4.0, action_values=online_action_values(shared.base))
    assert shared._share and not separate._share
    passes = []
    hidden = StackedMultiAgentMLP.hidden
    monkeypatch.setattr(StackedMultiAgentMLP, "hidden",
                        lambda net, *a, **k: passes.append(torch.is_grad_enabled()) or hidden(net, *a, **k))
    results = []
    for loss in (shared, separate):
        passes.clear()
        shared.base.zero_grad(set_to_none=True)
        out = loss(batch.clone())
        out["loss"].backward()
        results.append((out, sum(passes), {n: p.grad.clone() for n, p in shared.base.named_parameters()
                                            if p.grad is not None}))
    (out_s, passes_s, grad_s), (out_2, passes_2, grad_2) = results
    assert passes_s == passes_2 - 1 >= 1
    for key in ("loss", "loss_value", "loss_teacher"):
        assert torch.equal(out_s[key].detach(), out_2[key].detach())
    assert grad_s.keys() == grad_2.keys() and grad_s
    for name in grad_s:
        torch.testing.assert_close(grad_s[name], grad_2[name], rtol=1e-5, atol=1e-7)
    if method != "zdrl":  # the hook's values are the separate forward's, tensor for tensor
        _, values = shared._base_and_values(batch.clone())
        assert torch.equal(values, online_action_values(shared.base)(batch.clone()))


def test_config_refuses_what_it_cannot_do():
    base = ["env=s_curve"]
    for extra, key in ((["algo=zdrl", "algo.teacher=oracle"], "algo.teacher"),
                       (["algo=zdrl", "algo.teacher=planner", "algo.teacher_weight=-1"], "algo.teacher_weight"),
                       (["algo=zdrl", "algo.teacher=planner", "algo.teacher_margin=-0.5"], "algo.teacher_margin")):
        with pytest.raises(ConfigError, match=key):
            validate_train_config(to_structured(compose_config(base + extra)))


def test_methods_without_a_replay_loss_ignore_the_teacher():
    """The default recipe sets ``algo.teacher=planner``; MAPPO and the references run unchanged."""
    from uavtrack_rl.algorithms.teacher import TeacherLabels

    for name in ("mappo", "pursuit"):
        cfg, _, algo = _algorithm([f"algo={name}", "algo.teacher=planner"], envs=4)
        validate_train_config(cfg)
        assert not isinstance(algo.exploration_policy, TeacherLabels)
        assert not isinstance(algo.loss, TeacherMarginLoss)


def test_a_teacher_run_checkpoints_and_reloads(tmp_path):
    """The wrapped loss (its ``base.*`` parameters) and the stored labels survive a checkpoint: the
    resumed trainer and the evaluation command's loader act as the trained policy does."""
    from uavtrack_rl.evaluate import load_policy_factory
    from uavtrack_rl.training import Trainer
    from uavtrack_rl.training.trainer import read_checkpoint

    cfg = compose_config(["algo=zdrl", "preset=smoke", "algo.teacher=planner", "train.save_buffer=true", *OBS])
    trainer = Trainer(cfg, tmp_path)
    assert trainer.train()["iterations"] > 0
    state = read_checkpoint(tmp_path)
    assert any(key.startswith("base.") for key in state["loss"])
    labels = state["loop"]["buffer"]["agents"]["teacher_action"]
    assert labels.shape == state["loop"]["buffer"]["agents"]["action"].shape
    resumed = Trainer(cfg, tmp_path, resume=True)
    assert len(resumed.loop.buffer) == len(trainer.loop.buffer) == labels.shape[0]  # one row per transition
    for key in (TEACHER_ACTION, ("agents", "observation"), ("next", "reward")):
        assert torch.equal(resumed.loop.buffer[:].get(key), trainer.loop.buffer[:].get(key))
    _, policy_for = load_policy_factory(tmp_path)
    env = make_env(to_structured(cfg), num_envs=64, seed=3)
    td = env.reset()
    trained = trainer.algo.policy(td.clone()).get(("agents", "action"))
    for policy in (resumed.algo.policy, policy_for(env)):
        assert torch.equal(policy(td.clone()).get(("agents", "action")), trained)
