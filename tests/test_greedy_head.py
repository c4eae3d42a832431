"""MaskedGreedyHead: the greedy action of a masked linear head from its allowed rows only.

Reference everywhere: TorchRL's QValueModule on the full head (masked values filled with finfo.min,
argmax), the path every value-based method acted with before.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import QValueModule

from uavtrack_rl.modules import (GreedyWhereNotExploring, MaskedGreedyHead, QuantileAgentNet, StackedMultiAgentMLP,
                                 make_agents_action_spec, make_q_policies, make_zdrl_actor)

A, U, OBS, ALLOWED = 5, 100, 6, 25


def env_mask(batch: int) -> torch.Tensor:
    """The env's constant mask: agent 0 (active) allows all U, the passives the first ALLOWED; a
    stride-0 view over the scenarios, as the env hands it out."""
    rows = torch.zeros(A, U, dtype=torch.bool)
    rows[0], rows[1:, :ALLOWED] = True, True
    return rows.expand(batch, A, U)


VALUE_RTOL, VALUE_ATOL = 1e-5, 1e-4  # the head's values against the full head's (another kernel)


def assert_same_greedy(action: torch.Tensor, expected: torch.Tensor, values: torch.Tensor,
                       mask: torch.Tensor | None, atol: float = VALUE_ATOL) -> None:
    """``action`` is the reference's greedy ``expected`` wherever that is decided beyond rounding.

    The two come from different kernels (the head's allowed rows against the full matmul, or a
    mean over quantiles in another order), whose values agree to ``VALUE_RTOL``/``VALUE_ATOL``, not
    to the last bit: where the best two allowed reference ``values`` are closer than that (``atol``:
    for values of order 1e-2, as a fresh network's, 1e-6 is still about 1,000 float32 ulps), which one
    wins depends on the CPU's summation order. There ``action`` may differ, but only to an allowed
    action whose reference value is within the tolerance of the maximum; such near-ties are rare
    (fewer than 1 % of the decisions), so the check keeps its bite.
    """
    if action.numel() == 0:
        return
    masked = values if mask is None else values.masked_fill(~mask, -torch.inf)
    top = masked.topk(2, dim=-1).values
    tol = atol + VALUE_RTOL * top[..., 0].abs()
    near_tie = (top[..., 0] - top[..., 1]) <= tol
    assert near_tie.float().mean() < 0.01
    chosen = masked.gather(-1, action.clamp_min(0).unsqueeze(-1)).squeeze(-1)
    differs = action != expected
    assert not (differs & ~near_tie).any(), f"{int((differs & ~near_tie).sum())} decided actions differ"
    assert ((top[..., 0] - chosen) <= tol)[differs].all(), "an action differs to one that is not maximal"


def reference(values: torch.Tensor, mask: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    """TorchRL's QValueModule (categorical): action and chosen value."""
    qvalue = QValueModule(action_space="categorical", action_mask_key="mask" if mask is not None else None)
    td = TensorDict({"action_value": values}, values.shape[:-1])
    if mask is not None:
        td["mask"] = mask
    out = qvalue(td)
    return out["action"], out["chosen_action_value"]


def trained_scale_mlp(seed: int) -> StackedMultiAgentMLP:
    torch.manual_seed(seed)
    mlp = StackedMultiAgentMLP(n_agent_inputs=OBS, n_agent_outputs=U, n_agents=A, centralized=False,
                               share_params=False, depth=2, num_cells=64)
    with torch.no_grad():
        for param in mlp.parameters():
            param.normal_(0.0, 0.5)
    return mlp


def masks(batch: int) -> dict[str, torch.Tensor | None]:
    """The env's constant mask (grouped path), a random per-scenario one and a constant one whose
    equal-count agents are not consecutive (agents 0 and 3 allow 40, the others 10), and none."""
    random = torch.rand(batch, A, U) < 0.3
    random[torch.arange(batch), :, torch.randint(U, (batch,))] = True
    scattered = torch.zeros(A, U, dtype=torch.bool)
    scattered[[0, 3], :40], scattered[[1, 2, 4], 50:60] = True, True
    return {"env": env_mask(batch), "random": random, "scattered": scattered.expand(batch, A, U), "none": None}


@pytest.mark.parametrize("kind", ["env", "random", "scattered", "none"])
@pytest.mark.parametrize("seed", [0, 1])
def test_action_and_value_equal_the_full_heads(kind, seed):
    mlp = trained_scale_mlp(seed)
    batch = 4096
    mask = masks(batch)[kind]
    obs = 3 * torch.randn(batch, A, OBS)
    with torch.no_grad():
        action, value = MaskedGreedyHead(mlp)(obs, mask)
        full = mlp(obs)
        expected_action, expected_value = reference(full, mask)
    assert action.shape == (batch, A) and action.dtype == torch.int64 and action.is_contiguous()
    assert value.shape == (batch, A, 1)
    assert_same_greedy(action, expected_action, full, mask)  # 20,480 decisions
    torch.testing.assert_close(value, expected_value, rtol=VALUE_RTOL, atol=VALUE_ATOL)
    if mask is not None:
        assert mask.gather(-1, action.unsqueeze(-1)).all()


def test_constant_mask_never_picks_a_masked_action_even_when_it_is_the_best():
    mlp = trained_scale_mlp(0)
    with torch.no_grad():
        mlp.params[mlp.head_key]["bias"][:, ALLOWED:] += 1e3  # padded actions would win unmasked
    obs = torch.randn(10_000, A, OBS)
    mask = env_mask(10_000)
    with torch.no_grad():
        action, _ = MaskedGreedyHead(mlp)(obs, mask)
    assert (action[:, 1:] < ALLOWED).all() and (action[:, 0] >= ALLOWED).all()  # 50,000 draws


def test_follows_the_networks_updates_and_batch_shapes():
    mlp = trained_scale_mlp(0)
    head = MaskedGreedyHead(mlp)
    obs = torch.randn(3, 4, A, OBS)
    mask = env_mask(12).view(3, 4, A, U)
    with torch.no_grad():
        before, _ = head(obs, mask)
        mlp.params[mlp.head_key]["bias"].copy_(torch.arange(U).float().expand(A, U))  # last allowed wins
        mlp.params[mlp.head_key]["weight"].zero_()
        after, value = head(obs, mask)
    assert before.shape == (3, 4, A)
    assert (after[..., 0] == U - 1).all() and (after[..., 1:] == ALLOWED - 1).all()
    assert (value[..., 1:, 0] == ALLOWED - 1).all()


def test_zdrl_head_is_the_quantile_mean():
    """On QuantileAgentNet the head is the quantile-averaged one: M(o_m, a)'s masked argmax."""
    torch.manual_seed(0)
    net = QuantileAgentNet(OBS, A, U, 8)
    with torch.no_grad():
        for param in net.parameters():
            param.normal_(0.0, 0.5)
    obs, mask = 3 * torch.randn(2048, A, OBS), env_mask(2048)
    with torch.no_grad():
        action, value = MaskedGreedyHead(net)(obs, mask)
        means = net(obs).mean(-1)
        expected_action, expected_value = reference(means, mask)
    assert_same_greedy(action, expected_action, means, mask)
    torch.testing.assert_close(value, expected_value, rtol=VALUE_RTOL, atol=VALUE_ATOL)


def test_policies_act_alike_and_refuse_an_empty_mask():
    """make_q_policies(greedy_net=...) and the QValueModule path choose the same actions; a mask row
    with no allowed action is refused."""
    mlp = trained_scale_mlp(1)
    net = TensorDictModule(mlp, in_keys=[("agents", "observation")], out_keys=[("agents", "action_value")])
    spec = make_agents_action_spec(A, U)
    full, _ = make_q_policies(net, spec)
    fast, explore = make_q_policies(net, spec, greedy_net=mlp)
    td = TensorDict({"agents": TensorDict({"observation": torch.randn(512, A, OBS), "action_mask": env_mask(512)},
                                          [512, A])}, [512])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        assert_same_greedy(fast(td.clone())["agents", "action"], full(td.clone())["agents", "action"],
                           mlp(td["agents", "observation"]), td["agents", "action_mask"])
        assert ("agents", "action_value") not in fast(td.clone()).keys(True)
    empty = torch.zeros(A, U, dtype=torch.bool)
    empty[:-1] = True
    with pytest.raises(ValueError, match="allows no action"):
        MaskedGreedyHead(mlp)(torch.randn(4, A, OBS), empty.expand(4, A, U))
    actor = make_zdrl_actor(OBS, A, U, 8, spec)
    assert isinstance(actor.policy[0].module, MaskedGreedyHead)


@pytest.mark.parametrize("kind", ["env", "random", "none"])
@pytest.mark.parametrize("share", [0.0, 0.3, 0.6, 0.9])
def test_rows_computes_the_asked_entries_as_the_full_call(kind, share):
    """``rows``: the asked (scenario, agent) entries equal the full call's (gathered path below
    ``subset_fraction``, full path above it), the others are -1 and 0; none asked: no network call."""
    mlp = trained_scale_mlp(2)
    batch = 2048
    mask = masks(batch)[kind]
    obs = 3 * torch.randn(batch, A, OBS)
    rows = torch.rand(batch, A) < share
    with torch.no_grad():
        full_action, full_value = MaskedGreedyHead(mlp)(obs, mask)
        action, value = MaskedGreedyHead(mlp)(obs, mask, rows=rows)
        values = mlp(obs)
    assert_same_greedy(action[rows], full_action[rows], values[rows], None if mask is None else mask[rows])
    torch.testing.assert_close(value[rows], full_value[rows], rtol=VALUE_RTOL, atol=VALUE_ATOL)
    assert (action[~rows] == -1).all() and (value[~rows] == 0).all()
    assert torch.equal(MaskedGreedyHead(mlp, return_value=False)(obs, mask, rows=rows), action)


def test_no_asked_entry_skips_the_network():
    class Untouchable(StackedMultiAgentMLP):
        def hidden(self, *args, **kwargs):
            raise AssertionError("the network ran")
    mlp = Untouchable(n_agent_inputs=OBS, n_agent_outputs=U, n_agents=A, centralized=False, share_params=False,
                      depth=2, num_cells=64)
    action, value = MaskedGreedyHead(mlp)(torch.randn(64, A, OBS), env_mask(64), rows=torch.zeros(64, A, dtype=torch.bool))
    assert (action == -1).all() and (value == 0).all()


@pytest.mark.parametrize("kind", ["env", "random"])
@pytest.mark.parametrize("eps", [0.0, 0.1, 0.5, 0.9, 1.0])
def test_greedy_where_not_exploring_takes_the_sequences_actions(kind, eps):
    """GreedyWhereNotExploring (coins first, the network on the greedy entries only) gives the same
    actions, draw for draw, as TorchRL's order: the greedy head on everything, then the
    MaskedEGreedyModule; under DETERMINISTIC it is greedy."""
    mlp = trained_scale_mlp(3)
    net = TensorDictModule(mlp, in_keys=[("agents", "observation")], out_keys=[("agents", "action_value")])
    spec = make_agents_action_spec(A, U)
    greedy, explore = make_q_policies(net, spec, eps_init=eps, eps_end=eps, greedy_net=mlp)
    assert isinstance(explore, GreedyWhereNotExploring) and explore[-1] is explore.module[-1]
    sequence = TensorDictSequential(greedy, explore[-1])
    batch = 4096
    td = TensorDict({"agents": TensorDict({"observation": 3 * torch.randn(batch, A, OBS),
                                           "action_mask": masks(batch)[kind]}, [batch, A])}, [batch])
    with torch.no_grad():
        for seed in range(3):
            torch.manual_seed(seed)
            expected = sequence(td.clone())["agents", "action"]
            torch.manual_seed(seed)
            got = explore(td.clone())
            # the same draws; a greedy entry may differ only at a near-tie of two kernels' values
            assert_same_greedy(got["agents", "action"], expected, mlp(td["agents", "observation"]),
                               td["agents", "action_mask"])
            assert ("agents", "chosen_action_value") not in got.keys(True)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            assert torch.equal(explore(td.clone())["agents", "action"], greedy(td.clone())["agents", "action"])
    assert td["agents", "action_mask"].gather(-1, expected.unsqueeze(-1)).all()


def test_zdrl_acting_head_follows_a_fused_adam_step_and_a_loss_load_state_dict():
    """The acting path reads the parameters the loss trains: after a fused-Adam step and after the
    trainer's resume path (``loss.load_state_dict``, which updates TorchRL's functional parameters in
    place without bumping their version counters) it acts as a fresh network with those weights.
    (A version-keyed cache of the quantile-averaged head was tried and failed exactly here.)"""
    from uavtrack_rl.algorithms import build_algorithm
    from uavtrack_rl.config import to_structured
    from uavtrack_rl.envs import compose_config, make_env

    cfg = to_structured(compose_config(["algo=zdrl", "num_envs=64"]))
    env = make_env(cfg, num_envs=64, seed=0)
    torch.manual_seed(0)
    algo = build_algorithm(env, cfg.algo, total_frames=1000)
    torch.manual_seed(1)
    other = build_algorithm(env, cfg.algo, total_frames=1000)
    td = env.reset()
    net = algo.policy[0].module.net

    def greedy(a):
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return a.policy(td.clone())["agents", "action"]

    def check(action, n):  # the masked argmax of the quantile means on the full U x N head
        with torch.no_grad():
            means = n(td["agents", "observation"]).mean(-1)
            assert_same_greedy(action, reference(means, td["agents", "action_mask"])[0], means,
                               td["agents", "action_mask"], atol=1e-6)

    check(greedy(algo), net)
    optim = torch.optim.Adam(algo.loss.parameters(), lr=0.5, fused=True)
    net.chosen_quantiles(td["agents", "observation"], greedy(algo)).square().mean().backward()
    optim.step()
    after_step = greedy(algo)
    check(after_step, net)
    algo.loss.load_state_dict(other.loss.state_dict())
    loaded = greedy(algo)
    assert torch.equal(loaded, greedy(other)) and not torch.equal(loaded, after_step)
