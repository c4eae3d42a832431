"""QTRAN-base (docs/methods.md §2): the three loss terms, where their gradients go, masked maxima.

Each test checks a fact: the terms against hand-computed values on a 2-agent, 3-action example,
the gradient routing that QTRAN's detached ``Q_jt`` prescribes, that no masked action ever wins a
greedy maximum, target-network handling, and the configuration schema.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.objectives import HardUpdate

from uavtrack_rl.config import ConfigError, to_structured, validate_train_config
from uavtrack_rl.envs import compose_config
from uavtrack_rl.modules import JointActionValueNet, make_agents_action_spec, make_q_policies, make_qtran_networks
from uavtrack_rl.objectives import QTranLoss

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

A, U, OBS, STATE = 5, 100, 6, 30
ALLOWED = 25  # agents 1..A-1 allow only the first 25 of the 100 padded actions


# --- hand-set tiny networks: 2 agents, 3 actions ------------------------------------------


class TableUtilities(nn.Module):
    """``Q_m(o_m, u) = table[m, u]`` whatever the observation: ``(*B, A, obs) -> (*B, A, U)``."""

    def __init__(self, table):
        super().__init__()
        self.table = nn.Parameter(torch.as_tensor(table, dtype=torch.float32))

    def forward(self, observation):
        return self.table.expand(*observation.shape[:-1], self.table.shape[-1])


class TableJoint(nn.Module):
    """``Q_jt(s, u) = table[u_1, u_2] + s_0``: ``(*B, S), (*B, 2) -> (*B, 1)``."""

    def __init__(self, table):
        super().__init__()
        self.table = nn.Parameter(torch.as_tensor(table, dtype=torch.float32))

    def forward(self, state, action):
        return self.table[action[..., 0], action[..., 1]].unsqueeze(-1) + state[..., :1]


class LinearStateValue(nn.Module):
    """``V_jt(s) = w s_0 + c``: ``(*B, S) -> (*B, 1)``."""

    def __init__(self, w, c):
        super().__init__()
        self.w = nn.Parameter(torch.tensor(float(w)))
        self.c = nn.Parameter(torch.tensor(float(c)))

    def forward(self, state):
        return self.w * state[..., :1] + self.c


def tiny_loss(**kwargs) -> QTranLoss:
    """Online utilities agent 0: [1, 3, 2], agent 1: [0.5, -1, 4]; target utilities [2, 0, 1],
    [1, 3, -2]; online ``Q_jt = 10 u_1 + u_2 + s_0``, target ``Q_jt^- = u_1 - 2 u_2 + s_0``;
    ``V_jt = 2 s_0 + 1``."""
    utilities = TensorDictModule(TableUtilities([[1.0, 3.0, 2.0], [0.5, -1.0, 4.0]]),
                                 in_keys=[("agents", "observation")], out_keys=[("agents", "action_value")])
    grid = torch.arange(3.0)
    joint = TensorDictModule(TableJoint(10 * grid[:, None] + grid[None, :]),
                             in_keys=["state", ("agents", "action")], out_keys=["joint_action_value"])
    state_value = TensorDictModule(LinearStateValue(2.0, 1.0), in_keys=["state"], out_keys=["state_value"])
    loss = QTranLoss(utilities, joint, state_value, gamma=0.9, **kwargs)
    with torch.no_grad():
        loss.target_local_value_network_params["module", "table"].copy_(
            torch.tensor([[2.0, 0.0, 1.0], [1.0, 3.0, -2.0]]))
        loss.target_joint_value_network_params["module", "table"].copy_(grid[:, None] - 2 * grid[None, :])
    return loss


def tiny_batch() -> TensorDict:
    """Two joint transitions.

    0: ``s_0 = 1``, ``u = (0, 1)``, all allowed; next ``s_0' = 2``, agent 0 may not take action 0;
       ``r = -1``, truncated (done, not terminated).
    1: ``s_0 = -1``, ``u = (2, 0)``, agent 1 may not take action 2; next ``s_0' = 0.5``; ``r = 2``,
       terminated.
    """
    mask = torch.ones(2, 2, 3, dtype=torch.bool)
    mask[1, 1, 2] = False
    next_mask = torch.ones(2, 2, 3, dtype=torch.bool)
    next_mask[0, 0, 0] = False
    return TensorDict({
        "agents": TensorDict({"observation": torch.zeros(2, 2, 1), "action_mask": mask,
                              "action": torch.tensor([[0, 1], [2, 0]])}, [2, 2]),
        "state": torch.tensor([[1.0], [-1.0]]),
        "next": TensorDict({
            "agents": TensorDict({"observation": torch.zeros(2, 2, 1), "action_mask": next_mask}, [2, 2]),
            "state": torch.tensor([[2.0], [0.5]]),
            "reward": torch.tensor([[-1.0], [2.0]]),
            "done": torch.tensor([[True], [True]]),
            "terminated": torch.tensor([[False], [True]]),
        }, [2]),
    }, [2])


# Worked by hand (gamma = 0.9):
#   Q_jt(s, u):       0: 10*0 + 1 + 1 = 2            1: 10*2 + 0 - 1 = 19
#   V_jt(s):          0: 2*1 + 1 = 3                 1: 2*(-1) + 1 = -1
#   u_bar (allowed):  0: (1, 2), sum Q_m = 3 + 4 = 7 1: (1, 0) (agent 1's 4 is masked), 3 + 0.5 = 3.5
#   Q_jt(s, u_bar):   0: 12 + 1 = 13                 1: 10 - 1 = 9
#   u_bar' (target utilities, next mask): 0: (2, 1) (agent 0's 2 at action 0 is masked)
#   y:                0: -1 + 0.9 * ((2 - 2) + 2) = 0.8      1: 2 (terminated)
#   L_td (l2):        ((2 - 0.8)^2 + (19 - 2)^2) / 2 = (1.44 + 289) / 2 = 145.22
#   L_td (smooth_l1): ((1.2 - 0.5) + (17 - 0.5)) / 2 = 8.6
#   L_opt:            ((7 - 13 + 3)^2 + (3.5 - 9 - 1)^2) / 2 = (9 + 42.25) / 2 = 25.625
#   L_nopt:           sum Q_m(u): 0: 1 - 1 = 0, 1: 2 + 0.5 = 2.5
#                     (min(0, 0 - 2 + 3)^2 + min(0, 2.5 - 19 - 1)^2) / 2 = (0 + 306.25) / 2 = 153.125
HAND = {"loss_td": 145.22, "loss_opt": 25.625, "loss_nopt": 153.125}


def test_three_terms_equal_the_hand_computed_values():
    loss = tiny_loss(td_loss="l2")
    td = tiny_batch()
    out = loss(td)
    for key, value in HAND.items():
        assert out[key].item() == pytest.approx(value, rel=1e-6), key
    assert out["loss"].item() == pytest.approx(145.22 + 1.0 * 25.625 + 0.1 * 153.125, rel=1e-6)
    torch.testing.assert_close(td["td_error"], torch.tensor([[1.2], [17.0]]))


def test_weights_and_huber_td_term_by_hand():
    loss = tiny_loss(td_loss="smooth_l1", lambda_opt=2.0, lambda_nopt=0.5)
    out = loss(tiny_batch())
    assert out["loss_td"].item() == pytest.approx(8.6, rel=1e-6)
    assert out["loss_opt"].item() == pytest.approx(25.625, rel=1e-6)  # the constraint terms stay squared
    assert out["loss"].item() == pytest.approx(8.6 + 2.0 * 25.625 + 0.5 * 153.125, rel=1e-6)


def test_double_q_picks_next_action_with_online_utilities():
    # online utilities under the next mask: agent 0 -> 1 (3), agent 1 -> 2 (4): u_bar' = (1, 2),
    # Q_jt^-(s', u_bar') = 1 - 4 + 2 = -1, y_0 = -1 - 0.9 = -1.9; y_1 = 2 (terminated)
    out = tiny_loss(td_loss="l2", double_q=True)(tiny_batch())
    assert out["loss_td"].item() == pytest.approx(((2 + 1.9) ** 2 + 17 ** 2) / 2, rel=1e-6)


def test_terms_are_per_sample_with_reduction_none():
    out = tiny_loss(td_loss="l2", reduction="none")(tiny_batch())
    torch.testing.assert_close(out["loss_opt"], torch.tensor([9.0, 42.25]))
    torch.testing.assert_close(out["loss_nopt"], torch.tensor([0.0, 306.25]))


# --- gradient routing ------------------------------------------------------------------------


def make_batch(batch: int, *, terminated=None) -> TensorDict:
    """A replay-buffer-like batch of joint transitions with the env's layout and masks."""

    def agents() -> TensorDict:
        mask = torch.ones(batch, A, U, dtype=torch.bool)
        mask[:, 1:, ALLOWED:] = False
        return TensorDict({"observation": torch.randn(batch, A, OBS), "action_mask": mask}, [batch, A])

    if terminated is None:
        terminated = torch.rand(batch, 1) < 0.2
    current = agents()
    current["action"] = torch.randint(ALLOWED, (batch, A))
    return TensorDict({
        "agents": current,
        "state": torch.randn(batch, STATE),
        "next": TensorDict({"agents": agents(), "state": torch.randn(batch, STATE),
                            "reward": 10 * torch.randn(batch, 1), "done": terminated.clone(),
                            "terminated": terminated}, [batch]),
    }, [batch])


def make_loss(**kwargs):
    nets = make_qtran_networks(OBS, STATE, A, U, make_agents_action_spec(A, U))
    return QTranLoss(nets.utility_network, nets.joint_value_network, nets.state_value_network,
                     gamma=0.9, **kwargs), nets


def _grads(loss: QTranLoss, term: torch.Tensor) -> dict[str, list[torch.Tensor | None]]:
    groups = {name: list(getattr(loss, f"{name}_params").values(True, True))
              for name in ("local_value_network", "joint_value_network", "state_value_network")}
    flat = [p for params in groups.values() for p in params]
    grads = iter(torch.autograd.grad(term, flat, retain_graph=True, allow_unused=True))
    return {name: [next(grads) for _ in params] for name, params in groups.items()}


def _reached(grads: list[torch.Tensor | None]) -> bool:
    return any(g is not None and g.abs().sum() > 0 for g in grads)


def test_constraint_terms_send_no_gradient_to_the_joint_network():
    torch.manual_seed(0)
    loss, _ = make_loss()
    terms = loss.loss_terms(make_batch(256))
    assert terms["loss_opt"] > 0 and terms["loss_nopt"] > 0  # both terms are active on this batch
    for name in ("loss_opt", "loss_nopt"):
        grads = _grads(loss, terms[name])
        assert not _reached(grads["joint_value_network"]), name  # Q_jt is detached in L_opt, L_nopt
        assert _reached(grads["local_value_network"]) and _reached(grads["state_value_network"]), name
    grads = _grads(loss, terms["loss_td"])  # L_td trains Q_jt alone
    assert _reached(grads["joint_value_network"])
    assert not _reached(grads["local_value_network"]) and not _reached(grads["state_value_network"])


def test_total_loss_gradient_on_the_joint_network_is_the_td_gradient():
    torch.manual_seed(0)
    loss, _ = make_loss(lambda_opt=3.0, lambda_nopt=2.0)
    td = make_batch(128)
    total = _grads(loss, loss(td.clone())["loss"])["joint_value_network"]
    td_only = _grads(loss, loss.loss_terms(td.clone())["loss_td"])["joint_value_network"]
    for g_total, g_td in zip(total, td_only, strict=True):
        torch.testing.assert_close(g_total, g_td)


def test_gradient_reaches_every_agents_utility_network():
    torch.manual_seed(0)
    loss, _ = make_loss()
    loss(make_batch(256))["loss"].backward()
    for key, param in loss.local_value_network_params.items(True, True):
        assert param.grad is not None, key
        assert (param.grad.reshape(A, -1).abs().sum(-1) > 0).all(), key  # each UAV's own weights
    for param in loss.target_local_value_network_params.values(True, True):
        assert param.grad is None and not param.requires_grad
    for param in loss.target_joint_value_network_params.values(True, True):
        assert param.grad is None and not param.requires_grad


# --- masked actions never win a maximum -----------------------------------------------------


class PrefersMasked(nn.Module):
    """Adversarial utilities: random values plus 1000 on every masked action."""

    def forward(self, observation, action_mask):
        return observation.sum(-1, keepdim=True) * torch.linspace(-1, 1, action_mask.shape[-1]) \
            + 1000.0 * (~action_mask).float()


class RecordingJoint(nn.Module):
    """A joint network that records the joint actions it is evaluated at."""

    def __init__(self):
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(()))
        self.seen: list[torch.Tensor] = []

    def forward(self, state, action):
        self.seen.append(action.clone())
        return self.weight * state[..., :1]


@pytest.mark.parametrize("double_q", [False, True])
def test_masked_actions_never_win_a_qtran_maximum(double_q):
    torch.manual_seed(0)
    batch = 512
    td = make_batch(batch)
    for key in (("agents", "action_mask"), ("next", "agents", "action_mask")):
        mask = torch.rand(batch, A, U) < 0.3  # random masks, at least one allowed action per agent
        mask[torch.arange(batch)[:, None], torch.arange(A), torch.randint(U, (batch, A))] = True
        td[key] = mask
    allowed = torch.distributions.Categorical(probs=td["agents", "action_mask"].float()).sample()
    td["agents", "action"] = allowed
    utilities = TensorDictModule(PrefersMasked(), in_keys=[("agents", "observation"), ("agents", "action_mask")],
                                 out_keys=[("agents", "action_value")])
    recorder = RecordingJoint()
    joint = TensorDictModule(recorder, in_keys=["state", ("agents", "action")], out_keys=["joint_action_value"])
    state_value = TensorDictModule(nn.Linear(STATE, 1), in_keys=["state"], out_keys=["state_value"])
    loss = QTranLoss(utilities, joint, state_value, gamma=0.9, double_q=double_q)
    out = loss(td)
    # Q_jt is evaluated at u (taken), u_bar (now) and u_bar' (next), in that order
    taken, greedy, next_greedy = recorder.seen
    assert torch.equal(taken, allowed)
    for action, mask, observation in ((greedy, td["agents", "action_mask"], td["agents", "observation"]),
                                      (next_greedy, td["next", "agents", "action_mask"],
                                       td["next", "agents", "observation"])):
        assert mask.gather(-1, action.unsqueeze(-1)).all()
        # and each is the allowed argmax of the utilities
        values = PrefersMasked()(observation, mask)
        best = torch.where(mask, values, -torch.inf).max(-1).values
        torch.testing.assert_close(values.gather(-1, action.unsqueeze(-1)).squeeze(-1), best)
    # the greedy sum in L_opt is the allowed maximum: never the +1000 of a masked action
    assert out["loss_opt"] < 1000.0


# --- target networks, keys, configuration ---------------------------------------------------


def test_hard_update_copies_utilities_and_joint_network_only():
    torch.manual_seed(0)
    loss, _ = make_loss()
    updater = HardUpdate(loss, value_network_update_interval=0)
    with torch.no_grad():
        for params in (loss.local_value_network_params, loss.joint_value_network_params):
            params.apply_(lambda p: p.add_(1.0))
    before = loss.target_joint_value_network_params.clone()
    assert not torch.equal(next(iter(before.values(True, True))),
                           next(iter(loss.joint_value_network_params.values(True, True))).data)
    updater.step()
    for online, target in (("local_value_network_params", "target_local_value_network_params"),
                           ("joint_value_network_params", "target_joint_value_network_params")):
        for key, value in getattr(loss, online).items(True, True):
            assert torch.equal(getattr(loss, target).get(key), value.data), (target, key)
    assert sorted(updater._target_names) == ["target_joint_value_network_params",
                                             "target_local_value_network_params"]


def test_loss_keys_any_batch_shape_and_no_side_effects():
    torch.manual_seed(0)
    loss, nets = make_loss()
    td = make_batch(32)
    keys_before = set(td.keys(True, True))
    out = loss(td)
    assert set(out.keys()) == {"loss", "loss_td", "loss_opt", "loss_nopt"}
    assert all(not out[k].requires_grad for k in ("loss_td", "loss_opt", "loss_nopt"))
    assert set(td.keys(True, True)) == keys_before | {"td_error"}
    assert td["td_error"].shape == (32, 1) and not td["td_error"].requires_grad
    assert ("next", "agents", "action_mask") in loss.in_keys and ("next", "state") in loss.in_keys
    assert ("next", "agents", "action") not in loss.in_keys
    torch.testing.assert_close(loss(td.reshape(4, 8))["loss"], out["loss"])  # (T, E) batches
    # utilities + QValueModule (same parameters) as the utility network: same loss
    value_policy, _ = make_q_policies(nets.utility_network, make_agents_action_spec(A, U))
    policy_loss = QTranLoss(value_policy, nets.joint_value_network, nets.state_value_network, gamma=0.9)
    policy_loss.load_state_dict(loss.state_dict())
    torch.testing.assert_close(policy_loss(td)["loss"], out["loss"])


def test_set_keys_renames_inputs():
    torch.manual_seed(0)
    loss, _ = make_loss()
    td = make_batch(16)
    reference = loss(td.clone())["loss"]
    td["next", "team_reward"] = td["next"].pop("reward")
    loss.set_keys(reward="team_reward")
    torch.testing.assert_close(loss(td)["loss"], reference)
    assert ("next", "team_reward") in loss.in_keys


def test_joint_network_reads_the_one_hot_joint_action():
    net = JointActionValueNet(state_dim=2, n_agents=2, n_actions=3, depth=0)
    with torch.no_grad():  # depth 0: one Linear on [s, one_hot(u_1), one_hot(u_2)]
        net.mlp[0].weight.copy_(torch.tensor([[0.0, 0.0, 1.0, 2.0, 3.0, 10.0, 20.0, 30.0]]))
        net.mlp[0].bias.zero_()
    value = net(torch.zeros(3, 2), torch.tensor([[0, 0], [1, 2], [2, 1]]))
    torch.testing.assert_close(value, torch.tensor([[11.0], [32.0], [23.0]]))
    # the column gather equals the MLP on the explicit [s, one-hot joint action] input, values and gradients
    torch.manual_seed(0)
    net = JointActionValueNet(state_dim=STATE, n_agents=A, n_actions=U)
    state, action = torch.randn(64, STATE), torch.randint(U, (64, A))
    explicit = net.mlp(torch.cat([state, torch.nn.functional.one_hot(action, U).float().flatten(-2)], -1))
    gathered = net(state, action)
    torch.testing.assert_close(gathered, explicit)
    params = list(net.parameters())
    for g_gathered, g_explicit in zip(torch.autograd.grad(gathered.square().sum(), params),
                                      torch.autograd.grad(explicit.square().sum(), params), strict=True):
        torch.testing.assert_close(g_gathered, g_explicit)


@pytest.mark.parametrize("override, key", [
    ("algo.lambda_opt=-1.0", "algo.lambda_opt"),
    ("algo.lambda_nopt=-0.1", "algo.lambda_nopt"),
    ("algo.joint_hidden_units=0", "algo.joint_hidden_units"),
    ("algo.td_loss=huber", "algo.td_loss"),
])
def test_bad_qtran_values_are_rejected_with_the_key_named(override, key):
    cfg = to_structured(compose_config(["algo=qtran", override]))
    with pytest.raises(ConfigError) as err:
        validate_train_config(cfg)
    assert key in str(err.value)


def test_unknown_qtran_key_is_rejected_with_the_key_named():
    from omegaconf import OmegaConf

    cfg = OmegaConf.to_container(compose_config(["algo=qtran"]))
    cfg["algo"]["lambda_optt"] = 1.0
    with pytest.raises(ConfigError) as err:
        to_structured(cfg)
    assert "algo.lambda_optt" in str(err.value)


def test_qtran_yaml_defaults():
    cfg = to_structured(compose_config(["algo=qtran"]))
    validate_train_config(cfg)
    assert (cfg.algo.name, cfg.algo.lambda_opt, cfg.algo.lambda_nopt) == ("qtran", 1.0, 0.1)


def test_qtran_variant_trains_under_smoke(tmp_path):
    """The double-Q target and the soft target update (``SoftUpdate`` finds QTRAN's two target
    copies unchanged) through the off-policy trainer; every loss term is logged."""
    import math

    from uavtrack_rl.training import Trainer

    cfg = compose_config(["algo=qtran", "algo.double_q=true", "algo.soft_update_tau=0.05", "preset=smoke", "recipe=paper"])
    trainer = Trainer(cfg, tmp_path)
    logged: list[dict[str, float]] = []
    step = trainer.loop._gradient_step  # one gradient step of the off-policy loop, returns its logs
    trainer.loop._gradient_step = lambda out: logged.append(step(out)) or logged[-1]
    results = trainer.train()
    assert results["iterations"] == 4 and math.isfinite(results["eval"]["error_m"])
    assert len(logged) == 4 and {"loss", "loss_td", "loss_opt", "loss_nopt"} <= set(logged[-1])
    assert all(math.isfinite(v) for row in logged for v in row.values())
