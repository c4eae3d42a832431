"""ZD-RL learning pieces: quantile networks, the ZD mixer (eq. 17) and the loss (eq. 18).

Each test checks a fact: an identity, a hand-computed number, a masking guarantee, where the
gradient goes, when the target network moves, or that learning recovers a known mean.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MultiAgentMLP
from torchrl.modules.models.multiagent import QMixer
from torchrl.objectives import HardUpdate, SoftUpdate

from uavtrack_rl.modules import (
    QuantileAgentNet,
    ZDMixer,
    make_agents_action_spec,
    make_zd_mixer_module,
    make_zdrl_actor,
)
from uavtrack_rl.objectives import ZDRLLoss, quantile_fractions, quantile_huber_loss

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

A, U, N, OBS, STATE = 5, 100, 8, 6, 30
ALLOWED = 25  # agents 1..A-1 allow only the first 25 of the 100 padded actions


def make_mask(batch: int, n_agents: int = A, n_actions: int = U) -> torch.Tensor:
    """``(B, A, U)``: agent 0 allows all actions, the others only the first ``ALLOWED``."""
    mask = torch.ones(batch, n_agents, n_actions, dtype=torch.bool)
    mask[:, 1:, ALLOWED:] = False
    return mask


def make_batch(batch: int, *, n_agents: int = A, n_actions: int = U, terminated=None) -> TensorDict:
    """A replay-buffer-like batch of joint transitions with the trainer's layout."""

    def agents() -> TensorDict:
        return TensorDict(
            {
                "observation": torch.randn(batch, n_agents, OBS),
                "action_mask": make_mask(batch, n_agents, n_actions),
            },
            [batch, n_agents],
        )

    if terminated is None:
        terminated = torch.rand(batch, 1) < 0.2
    current = agents()
    current["action"] = torch.randint(min(ALLOWED, n_actions), (batch, n_agents))
    return TensorDict(
        {
            "agents": current,
            "state": torch.randn(batch, STATE),
            "next": TensorDict(
                {
                    "agents": agents(),
                    "state": torch.randn(batch, STATE),
                    "reward": torch.randn(batch, 1),
                    "done": terminated.clone(),
                    "terminated": terminated,
                },
                [batch],
            ),
        },
        [batch],
    )


def make_loss(*, mean_mixer: str = "sum", n_agents: int = A, n_actions: int = U,
              action_quantiles: bool = False, **kwargs):
    actor = make_zdrl_actor(OBS, n_agents, n_actions, N, make_agents_action_spec(n_agents, n_actions),
                            action_quantiles=action_quantiles)
    mixer = make_zd_mixer_module(n_agents, N, mean_mixer=mean_mixer, state_shape=(STATE,))
    return ZDRLLoss(actor.value_network, mixer, gamma=kwargs.pop("gamma", 0.9), **kwargs), actor


def head(params: TensorDict) -> TensorDict:
    """The stacked per-agent head (layer "4") inside the loss's functional params."""
    return params.get(("module", "0", "module", "mlp", "params", "4"))


def assert_same(actual: TensorDict, expected: TensorDict) -> None:
    """Every leaf equal, bit for bit."""
    assert set(actual.keys(True, True)) == set(expected.keys(True, True))
    for key in expected.keys(True, True):
        assert torch.equal(actual.get(key), expected.get(key)), key


def set_constant_quantiles(params: TensorDict, quantiles: torch.Tensor) -> None:
    """Make ``Z_m(o, a, tau_i) = quantiles[m, a, i]`` for every observation."""
    layer = head(params)
    layer["weight"].data.zero_()
    layer["bias"].data.copy_(quantiles.reshape(layer["bias"].shape))


# --- quantile fractions and the quantile Huber loss (eq. 18) -------------------------------


def test_quantile_fractions_both_grids():
    torch.testing.assert_close(quantile_fractions(4, "paper"), torch.tensor([0.25, 0.5, 0.75, 1.0]))
    torch.testing.assert_close(
        quantile_fractions(4, "midpoint"), torch.tensor([0.125, 0.375, 0.625, 0.875])
    )
    with pytest.raises(ValueError, match="tau_grid='uniform'.*allowed"):
        quantile_fractions(4, "uniform")


# pred = [0, 1], target = [0.5, 3]: u_1j = [0.5, 3], u_2j = [-0.5, 2];
# G_1 = [0.125, 2.5], [0.125, 1.5]; G_2 = [0.125, 2.0], [0.125, 2.0] (eta = 2, |u| <= 2 quadratic).
# paper (tau = 1/2, 1), eta 1: i=1: mean(.5*.125, .5*2.5) = .65625; i=2: mean(0*.125, 1*1.5) = .75
# midpoint (tau = 1/4, 3/4), eta 1: i=1: mean(.25*.125, .25*2.5) = .328125;
#                                   i=2: mean(.25*.125, .75*1.5) = .578125
# paper, eta 2: i=1: mean(.5*.125, .5*4) = 1.03125; i=2: mean(0, 1*2) = 1; sum / eta = 1.015625
@pytest.mark.parametrize(
    "grid, eta, expected",
    [("paper", 1.0, 1.40625), ("midpoint", 1.0, 0.90625), ("paper", 2.0, 1.015625)],
)
def test_quantile_huber_loss_hand_computed(grid, eta, expected):
    taus = quantile_fractions(2, grid)
    pred = torch.tensor([[0.0, 1.0], [0.0, 0.0]])
    target = torch.tensor([[0.5, 3.0], [0.0, 0.0]])  # the second sample has zero loss
    per_sample = quantile_huber_loss(pred, target, taus, eta, reduction="none")
    torch.testing.assert_close(per_sample, torch.tensor([expected, 0.0]))
    assert quantile_huber_loss(pred, target, taus, eta) == pytest.approx(expected / 2)


def test_quantile_huber_loss_gradient_is_the_quantile_regression_weight():
    # d loss / d pred_i = -sum_j |tau_i - 1{u_ij<0}| G'(u_ij) / (N eta); far from the target
    # (|u| > eta) G' = eta sign(u), so pred far below every target gets -tau_i per unit.
    taus = quantile_fractions(4, "midpoint")
    pred = torch.full((1, 4), -10.0, requires_grad=True)
    quantile_huber_loss(pred, torch.zeros(1, 4), taus, 1.0).backward()
    torch.testing.assert_close(pred.grad, -taus.unsqueeze(0))


@pytest.mark.parametrize("n", [2, 8])
def test_the_paper_grids_top_atom_is_only_ever_pushed_up(n):
    """With the paper's grid ``tau_N = 1`` the top atom's weight ``|1 - 1{u < 0}|`` is 0 whenever a
    target sample lies below it: its gradient is never positive, so descent can only raise it (it
    regresses on the targets' maximum). The midpoint grid's top atom is pushed both ways."""
    g = torch.Generator().manual_seed(0)
    pred = (torch.randn(4096, n, generator=g) * 5).requires_grad_(True)
    target = torch.randn(4096, n, generator=g) * 5
    quantile_huber_loss(pred, target, quantile_fractions(n, "paper"), 1.0, reduction="sum").backward()
    top = pred.grad[:, -1]
    assert (top <= 0).all() and (top < 0).any()  # one-sided: only upward steps
    above_every_target = pred.detach()[:, -1] > target.max(-1).values
    assert (top[above_every_target] == 0).all() and above_every_target.any()  # nothing pulls it down
    pred.grad = None
    quantile_huber_loss(pred, target, quantile_fractions(n, "midpoint"), 1.0, reduction="sum").backward()
    assert (pred.grad[:, -1] > 0).any() and (pred.grad[:, -1] < 0).any()


# --- the ZD mixer (eq. 17) ------------------------------------------------------------------


def test_zd_mixer_sum_is_the_quantilewise_sum_of_agents():
    mixer = ZDMixer(A, N)
    z = torch.randn(3, 7, A, N)
    out = mixer(z)
    assert out.shape == (3, 7, N)
    torch.testing.assert_close(out, z.sum(-2))  # sum_m M_m + sum_m (Z_m - M_m) = sum_m Z_m
    # the global mean is the sum of the agents' means
    torch.testing.assert_close(out.mean(-1), z.mean(-1).sum(-1))


def test_zd_mixer_qmix_mixes_means_and_sums_shapes():
    torch.manual_seed(0)
    mixer = ZDMixer(A, N, mean_mixer="qmix", state_shape=(STATE,))
    assert isinstance(mixer.qmixer, QMixer)
    z, state = torch.randn(16, A, N), torch.randn(16, STATE)
    out = mixer(z, state)
    assert out.shape == (16, N)
    agent_mean = z.mean(-1, keepdim=True)
    mixed_mean = mixer.qmixer(agent_mean, state)  # (16, 1)
    torch.testing.assert_close(out, mixed_mean + (z - agent_mean).sum(-2))
    # equal (here: flat) shapes: Z_T is flat and equals QMIX of the agents' values
    flat = agent_mean.expand(16, A, N)
    torch.testing.assert_close(mixer(flat, state), mixed_mean.expand(16, N))


def test_zd_mixer_rejects_wrong_shapes_and_options():
    with pytest.raises(ValueError, match="mean_mixer='max'"):
        ZDMixer(A, N, mean_mixer="max")
    with pytest.raises(ValueError, match="state_shape"):
        ZDMixer(A, N, mean_mixer="qmix")
    with pytest.raises(ValueError, match="n_agents, n_quantiles"):
        ZDMixer(A, N)(torch.zeros(4, A, N + 1))


# --- quantile networks and policies ---------------------------------------------------------


def test_quantile_net_matches_torchrl_multiagent_mlp_and_cheap_heads():
    torch.manual_seed(0)
    net = QuantileAgentNet(OBS, A, U, N)
    assert isinstance(net.mlp, MultiAgentMLP) and not net.mlp.share_params
    obs = torch.randn(4, 3, A, OBS)
    full = net(obs)
    assert full.shape == (4, 3, A, U, N)
    # the batched evaluation is TorchRL's vmapped MultiAgentMLP, reshaped action-major
    torch.testing.assert_close(full, net.mlp(obs).unflatten(-1, (U, N)))
    action = torch.randint(U, (4, 3, A))
    index = action[..., None, None].expand(4, 3, A, 1, N)
    torch.testing.assert_close(net.chosen_quantiles(obs, action), full.gather(-2, index).squeeze(-2))
    torch.testing.assert_close(net.action_means(obs), full.mean(-1))


def test_gathered_head_gradient_is_exact():
    """The chosen-action head (gather before the matmul, scatter-add backward) passes gradcheck."""
    from uavtrack_rl.modules.quantile import _GatheredHead

    torch.manual_seed(0)
    n_agents, batch, n_actions, n_quantiles, n_hidden = 3, 7, 5, 4, 6
    hidden = torch.randn(n_agents, batch, n_hidden, dtype=torch.double, requires_grad=True)
    weight = torch.randn(n_agents, n_actions, n_quantiles, n_hidden, dtype=torch.double, requires_grad=True)
    bias = torch.randn(n_agents, n_actions, n_quantiles, dtype=torch.double, requires_grad=True)
    action = torch.randint(n_actions, (n_agents, batch))
    assert torch.autograd.gradcheck(
        lambda h, w, b: _GatheredHead.apply(h, w, b, action), (hidden, weight, bias)
    )


def test_quantile_net_agents_have_separate_weights():
    torch.manual_seed(0)
    net = QuantileAgentNet(OBS, A, U, N)
    obs = torch.randn(1, OBS).expand(1, A, OBS)  # every agent sees the same observation
    out = net(obs)
    assert not torch.allclose(out[0, 0], out[0, 1])


def test_greedy_policy_never_chooses_a_masked_action():
    torch.manual_seed(0)
    actor = make_zdrl_actor(OBS, A, U, N, make_agents_action_spec(A, U), action_quantiles=True)
    layer = actor.value_network[0].module.mlp.params["4"]
    with torch.no_grad():  # make the padded actions the most valuable ones
        layer["bias"].view(A, U, N)[:, ALLOWED:] += 1e3
    batch = 256
    mask = make_mask(batch) & (torch.rand(batch, A, U) < 0.5)
    mask[..., 0] = True  # at least one allowed action per agent
    agents = TensorDict({"observation": torch.randn(batch, A, OBS), "action_mask": mask}, [batch, A])
    td = TensorDict({"agents": agents}, [batch])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = actor.policy(td)
    action = out["agents", "action"]
    assert action.shape == (batch, A) and action.dtype == torch.int64
    assert mask.gather(-1, action.unsqueeze(-1)).all()
    # and it is the best allowed action by the mean over quantiles
    mean = out["agents", "action_quantiles"].mean(-1).masked_fill(~mask, -torch.inf)
    torch.testing.assert_close(action, mean.argmax(-1))
    # the padded bias did act: unmasked agent 0 would pick a padded action
    unmasked_mean = actor.value_network(td.clone())["agents", "action_quantiles"].mean(-1)
    assert (unmasked_mean[:, 0].argmax(-1) >= ALLOWED).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_greedy_action_equals_the_full_heads_argmax(seed):
    """The default policy takes M(o_m, a) from the quantile-averaged head (U outputs); its action
    is the masked argmax of the full U x N head's quantile mean, on random weights, observations
    and masks (4096 x 5 decisions per seed), and it does not compute the quantiles."""
    torch.manual_seed(seed)
    actor = make_zdrl_actor(OBS, A, U, N, make_agents_action_spec(A, U))
    with torch.no_grad():  # weights of a trained scale: means spread over tens of units
        for param in actor.value_network.parameters():
            param.normal_(0.0, 0.5)
    batch = 4096
    mask = make_mask(batch) & (torch.rand(batch, A, U) < 0.5)
    mask[torch.arange(batch), :, torch.randint(ALLOWED, (batch,))] = True  # >= 1 allowed per agent
    agents = TensorDict({"observation": 3 * torch.randn(batch, A, OBS), "action_mask": mask}, [batch, A])
    td = TensorDict({"agents": agents}, [batch])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        out = actor.policy(td.clone())
        full = actor.value_network(td.clone())["agents", "action_quantiles"]
    assert ("agents", "action_quantiles") not in out.keys(True)
    expected = full.mean(-1).masked_fill(~mask, -torch.inf).argmax(-1)
    assert torch.equal(out["agents", "action"], expected)
    assert mask.gather(-1, expected.unsqueeze(-1)).all()
    torch.testing.assert_close(out["agents", "chosen_action_value"].squeeze(-1),
                               full.mean(-1).gather(-1, expected.unsqueeze(-1)).squeeze(-1))


def test_exploration_draws_only_allowed_actions_one_coin_per_agent():
    torch.manual_seed(0)
    scenarios = 2000
    spec = make_agents_action_spec(A, U, batch_shape=(scenarios,))
    assert spec["agents"].shape == (scenarios, A)
    actor = make_zdrl_actor(OBS, A, U, N, spec, eps_init=1.0, eps_end=1.0)
    mask = make_mask(scenarios) & (torch.rand(scenarios, A, U) < 0.3)
    mask[..., 0] = True

    def observe() -> TensorDict:
        agents = TensorDict(
            {"observation": torch.randn(scenarios, A, OBS), "action_mask": mask}, [scenarios, A]
        )
        return TensorDict({"agents": agents}, [scenarios])

    with set_exploration_type(ExplorationType.RANDOM):
        draws = torch.stack([actor.exploration_policy(observe())["agents", "action"] for _ in range(3)])
    assert mask.expand(3, -1, -1, -1).gather(-1, draws.unsqueeze(-1)).all()  # 30,000 draws, none masked
    assert (draws[:, :, 1:] < ALLOWED).all()
    assert set(draws[:, :, 0].unique().tolist()) > {0}  # agent 0 explores its wider set

    # eps = 0.5: agents explore independently, so most scenarios mix explored and greedy agents
    explore = actor.exploration_policy[-1]
    explore.eps.fill_(0.5)
    td = observe()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        greedy = actor.policy(td.clone())["agents", "action"]
    with set_exploration_type(ExplorationType.RANDOM):
        explored = actor.exploration_policy(td)["agents", "action"] != greedy
    mixed = explored.any(-1) & ~explored.all(-1)
    assert mixed.float().mean() > 0.8  # one coin per scenario would give about 0.2


# --- the loss -------------------------------------------------------------------------------


def expected_loss(pred_agents, target_agents, reward, not_terminated, taus, gamma=0.9):
    """Eq. 18 with the sum mixer from per-agent quantiles ``(B, A, N)``."""
    target = reward + gamma * not_terminated * target_agents.sum(-2)
    return quantile_huber_loss(pred_agents.sum(-2), target, taus, 1.0)


@pytest.mark.parametrize("fast_head", [True, False])
@pytest.mark.parametrize("double_q", [False, True])
def test_target_argmax_ignores_masked_actions(fast_head, double_q):
    torch.manual_seed(0)
    loss, _ = make_loss(n_actions=6, fast_head=fast_head, double_q=double_q)
    batch = 8
    td = make_batch(batch, n_actions=6)
    next_mask = torch.zeros(batch, A, 6, dtype=torch.bool)
    next_mask[..., 1:4] = True  # actions 1, 2, 3 allowed
    td["next", "agents", "action_mask"] = next_mask
    quantiles = torch.randn(A, 6, N)
    quantiles[:, 0] += 100.0  # masked, biggest
    quantiles[:, 5] += 50.0  # masked
    quantiles[:, 2] += 10.0  # the best allowed
    set_constant_quantiles(loss.local_value_network_params, quantiles)
    set_constant_quantiles(loss.target_local_value_network_params, quantiles)

    agent = torch.arange(A)
    pred = quantiles[agent, td["agents", "action"]]  # (B, A, N)
    allowed_best = quantiles[:, 2].expand(batch, A, N)
    not_terminated = (~td["next", "terminated"]).float()
    expected = expected_loss(pred, allowed_best, td["next", "reward"], not_terminated, loss.taus)
    torch.testing.assert_close(loss(td)["loss"], expected)
    masked_best = quantiles[:, 0].expand(batch, A, N)
    wrong = expected_loss(pred, masked_best, td["next", "reward"], not_terminated, loss.taus)
    assert not torch.isclose(expected, wrong)


@pytest.mark.parametrize("fast_head", [True, False])
def test_double_q_switch_picks_next_action_with_online_network(fast_head):
    torch.manual_seed(1)
    batch, n_actions = 16, 4
    online = torch.randn(A, n_actions, N)
    target = torch.randn(A, n_actions, N)
    online[:, 1] += 20.0  # online argmax: action 1
    target[:, 3] += 20.0  # target argmax: action 3
    td = make_batch(batch, n_actions=n_actions)
    td["next", "agents", "action_mask"] = torch.ones(batch, A, n_actions, dtype=torch.bool)
    agent = torch.arange(A)
    pred = online[agent, td["agents", "action"]]
    not_terminated = (~td["next", "terminated"]).float()
    for double_q, next_action in ((False, 3), (True, 1)):
        loss, _ = make_loss(n_actions=n_actions, fast_head=fast_head, double_q=double_q)
        set_constant_quantiles(loss.local_value_network_params, online)
        set_constant_quantiles(loss.target_local_value_network_params, target)
        # the next action's quantiles always come from the target network
        next_quantiles = target[:, next_action].expand(batch, A, N)
        expected = expected_loss(pred, next_quantiles, td["next", "reward"], not_terminated, loss.taus)
        torch.testing.assert_close(loss(td)["loss"], expected)


@pytest.mark.parametrize("mean_mixer", ["sum", "qmix"])
@pytest.mark.parametrize("double_q", [False, True])
def test_fast_head_equals_full_head(mean_mixer, double_q):
    torch.manual_seed(0)
    fast, _ = make_loss(mean_mixer=mean_mixer, double_q=double_q, fast_head=True)
    full, _ = make_loss(mean_mixer=mean_mixer, double_q=double_q, fast_head=False)
    full.load_state_dict(fast.state_dict())
    with torch.no_grad():  # distinct target params, so both parameter sets are exercised
        full.target_local_value_network_params.apply_(lambda p: p.add_(0.01 * torch.randn_like(p)))
        fast.target_local_value_network_params.update_(full.target_local_value_network_params)
    td = make_batch(64)
    fast_loss, full_loss = fast(td.clone())["loss"], full(td.clone())["loss"]
    torch.testing.assert_close(fast_loss, full_loss)
    fast_loss.backward()
    full_loss.backward()
    for (key, p_fast), p_full in zip(
        fast.named_parameters(), full.parameters(), strict=True
    ):
        torch.testing.assert_close(p_fast.grad, p_full.grad, atol=1e-5, rtol=1e-4, msg=key)


def test_loss_output_td_error_and_no_side_effects():
    torch.manual_seed(0)
    loss, _ = make_loss()
    td = make_batch(32)
    keys_before = set(td.keys(True, True))
    out = loss(td)
    assert set(out.keys()) == {"loss"} and out["loss"].shape == ()
    assert td["td_error"].shape == (32, 1) and not td["td_error"].requires_grad
    assert set(td.keys(True, True)) == keys_before | {"td_error"}  # nothing else written
    assert ("agents", "observation") in loss.in_keys
    assert ("next", "agents", "action_mask") in loss.in_keys


def test_loss_accepts_any_batch_shape_and_the_policy_as_network():
    torch.manual_seed(0)
    loss, actor = make_loss(action_quantiles=True)  # a policy that writes the quantiles
    td = make_batch(32)
    flat = loss(td)["loss"]
    torch.testing.assert_close(loss(td.reshape(4, 8))["loss"], flat)  # (T, E) batches
    # the greedy policy (value network + QValueModule, same parameters) gives the same loss
    policy_loss = ZDRLLoss(actor.policy, make_zd_mixer_module(A, N), gamma=0.9)
    with torch.no_grad():
        policy_loss.target_local_value_network_params.update_(policy_loss.local_value_network_params)
        loss.target_local_value_network_params.update_(loss.local_value_network_params)
    torch.testing.assert_close(policy_loss(td)["loss"], loss(td)["loss"])


def test_set_keys_renames_inputs():
    torch.manual_seed(0)
    loss, _ = make_loss()
    td = make_batch(16)
    reference = loss(td.clone())["loss"]
    td["next", "team_reward"] = td["next"].pop("reward")
    loss.set_keys(reward="team_reward")
    torch.testing.assert_close(loss(td)["loss"], reference)
    assert ("next", "team_reward") in loss.in_keys


def test_terminated_stops_bootstrapping_but_truncation_does_not():
    torch.manual_seed(0)
    loss, _ = make_loss(n_actions=3)
    quantiles = torch.randn(A, 3, N)
    set_constant_quantiles(loss.local_value_network_params, quantiles)
    set_constant_quantiles(loss.target_local_value_network_params, quantiles)
    td = make_batch(4, n_actions=3, terminated=torch.tensor([[True], [False], [False], [True]]))
    td["next", "done"] = torch.ones(4, 1, dtype=torch.bool)  # all done, two only truncated
    agent = torch.arange(A)
    pred = quantiles[agent, td["agents", "action"]]
    best = quantiles.mean(-1).argmax(-1)  # all 3 actions allowed
    next_quantiles = quantiles[agent, best].expand(4, A, N)
    not_terminated = torch.tensor([[0.0], [1.0], [1.0], [0.0]])
    expected = expected_loss(pred, next_quantiles, td["next", "reward"], not_terminated, loss.taus)
    torch.testing.assert_close(loss(td)["loss"], expected)


@pytest.mark.parametrize("fast_head", [True, False])
def test_gradient_reaches_every_agents_network(fast_head):
    torch.manual_seed(0)
    loss, _ = make_loss(fast_head=fast_head)
    loss(make_batch(128))["loss"].backward()
    params = loss.local_value_network_params
    for key, param in params.items(True, True):
        assert param.grad is not None, key
        per_agent = param.grad.reshape(A, -1).abs().sum(-1)
        assert (per_agent > 0).all(), (key, per_agent)
    for param in loss.target_local_value_network_params.values(True, True):
        assert param.grad is None and not param.requires_grad


def test_target_network_moves_only_at_hard_update():
    torch.manual_seed(0)
    loss, _ = make_loss(mean_mixer="qmix")
    interval = 3
    updater = HardUpdate(loss, value_network_update_interval=interval)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-2)
    initial = loss.target_local_value_network_params.clone()
    initial_mixer = loss.target_mixer_network_params.clone()
    assert_same(initial, loss.local_value_network_params.data)

    def train_step() -> None:
        optim.zero_grad()
        loss(make_batch(64))["loss"].backward()
        optim.step()

    # TorchRL's HardUpdate copies on the step() call after `interval` calls, i.e. call interval+1
    for _ in range(interval):
        train_step()
        updater.step()
        assert_same(loss.target_local_value_network_params, initial)
        assert_same(loss.target_mixer_network_params, initial_mixer)
    for key, value in loss.local_value_network_params.items(True, True):
        assert not torch.equal(value.data, initial.get(key)), key  # the optimiser did move them
    train_step()
    updater.step()
    assert_same(loss.target_local_value_network_params, loss.local_value_network_params.data)
    assert_same(loss.target_mixer_network_params, loss.mixer_network_params.data)


def test_soft_update_moves_target_towards_online():
    torch.manual_seed(0)
    loss, _ = make_loss()
    updater = SoftUpdate(loss, tau=0.25)
    with torch.no_grad():
        loss.local_value_network_params.apply_(lambda p: p.add_(1.0))
    before = loss.target_local_value_network_params.clone()
    updater.step()
    for key, target in loss.target_local_value_network_params.items(True, True):
        source = loss.local_value_network_params.get(key).data
        torch.testing.assert_close(target, before.get(key) + 0.25 * (source - before.get(key)))


# --- learning sanity ------------------------------------------------------------------------


def train_one_step_bandit(tau_grid: str, n_steps: int = 400, batch: int = 256):
    """Team reward R = r(a_1) + r(a_2) + noise, r = [0, 1, 2], noise ~ N(0, 0.5^2), episodes of
    one step, uniformly random behaviour (agent 1 may not take action 2). Returns the greedy
    joint action and the agents' learned quantiles ``(A, U, N)`` (observations carry nothing).
    """
    n_agents, n_actions = 2, 3
    per_action_reward = torch.tensor([0.0, 1.0, 2.0])
    actor = make_zdrl_actor(OBS, n_agents, n_actions, N, make_agents_action_spec(n_agents, n_actions),
                            action_quantiles=True)
    # a small eta makes the quantile Huber loss a quantile loss; with eta >> noise it would
    # converge to expectiles, which lie closer to the mean
    loss = ZDRLLoss(
        actor.value_network,
        make_zd_mixer_module(n_agents, N),
        gamma=0.9,
        tau_grid=tau_grid,
        huber_eta=0.05,
    )
    optim = torch.optim.Adam(loss.parameters(), lr=1e-2)
    # linear decay to 0 so the last iterates average out the sampling noise
    schedule = torch.optim.lr_scheduler.LambdaLR(optim, lambda step: 1 - step / n_steps)
    observation = torch.zeros(batch, n_agents, OBS)
    mask = torch.ones(batch, n_agents, n_actions, dtype=torch.bool)
    mask[:, 1, 2] = False
    done = torch.ones(batch, 1, dtype=torch.bool)
    for _ in range(n_steps):
        action = torch.randint(n_actions, (batch, n_agents))
        action[:, 1] = torch.randint(2, (batch,))  # behaviour respects the mask
        reward = per_action_reward[action].sum(-1, keepdim=True) + 0.5 * torch.randn(batch, 1)
        agents = TensorDict({"observation": observation, "action_mask": mask}, [batch, n_agents])
        td = TensorDict(
            {
                "agents": agents.clone().update({"action": action}),
                "next": TensorDict(
                    {"agents": agents, "reward": reward, "done": done, "terminated": done},
                    [batch],
                ),
            },
            [batch],
        )
        optim.zero_grad()
        loss(td)["loss"].backward()
        optim.step()
        schedule.step()

    probe_agents = TensorDict({"observation": observation[:1], "action_mask": mask[:1]}, [1, n_agents])
    probe = TensorDict({"agents": probe_agents}, [1])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        out = actor.policy(probe)
    return out["agents", "action"][0].tolist(), out["agents", "action_quantiles"][0]


def test_one_step_bandit_learns_the_team_reward_distribution():
    """Midpoint grid: E[Z_T(a)] -> E[R | a] for every joint action, the greedy joint action is
    (2, 1) (agent 1 may not take 2), and Z_T's quantiles are the noise's quantiles."""
    torch.manual_seed(0)
    greedy, quantiles = train_one_step_bandit("midpoint")
    assert greedy == [2, 1]
    for a0 in range(3):
        for a1 in range(2):
            z_total = quantiles[0, a0] + quantiles[1, a1]  # Z_T = sum_m Z_m
            assert z_total.mean().item() == pytest.approx(a0 + a1, abs=0.05)
    z_best = quantiles[0, 2] + quantiles[1, 1]
    noise_quantiles = 0.5 * torch.distributions.Normal(0.0, 1.0).icdf(quantile_fractions(N, "midpoint"))
    torch.testing.assert_close(z_best.sort().values - 3.0, noise_quantiles, atol=0.1, rtol=0.0)


def test_paper_grid_top_atom_biases_the_mean_upward():
    """Paper grid (tau_N = 1): the last atom only ever receives upward gradient, so the learned
    mean overestimates E[R] (docs/methods.md §1); the greedy action is still right here."""
    torch.manual_seed(0)
    greedy, quantiles = train_one_step_bandit("paper")
    assert greedy == [2, 1]
    for a0 in range(3):
        for a1 in range(2):
            z_total = quantiles[0, a0] + quantiles[1, a1]
            assert z_total.mean().item() > a0 + a1 + 0.1
            assert z_total.max().item() > a0 + a1 + 2 * 0.5  # above the noise's 97.7 % quantile
