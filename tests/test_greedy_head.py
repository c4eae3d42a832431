"""MaskedGreedyHead (issue 10): the greedy action of a masked linear head from its allowed rows only.

Reference everywhere: TorchRL's QValueModule on the full head (masked values filled with finfo.min,
argmax), the path every value-based method acted with before.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import QValueModule

from uavtrack_rl.modules import (MaskedGreedyHead, QuantileAgentNet, StackedMultiAgentMLP, make_agents_action_spec,
                                 make_q_policies, make_zdrl_actor)

A, U, OBS, ALLOWED = 5, 100, 6, 25


def env_mask(batch: int) -> torch.Tensor:
    """The env's constant mask: agent 0 (active) allows all U, the passives the first ALLOWED; a
    stride-0 view over the scenarios, as the env hands it out."""
    rows = torch.zeros(A, U, dtype=torch.bool)
    rows[0], rows[1:, :ALLOWED] = True, True
    return rows.expand(batch, A, U)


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
        expected_action, expected_value = reference(mlp(obs), mask)
    assert action.shape == (batch, A) and action.dtype == torch.int64 and action.is_contiguous()
    assert value.shape == (batch, A, 1)
    assert torch.equal(action, expected_action)  # 20,480 decisions
    torch.testing.assert_close(value, expected_value, rtol=1e-5, atol=1e-4)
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
        expected_action, expected_value = reference(net(obs).mean(-1), mask)
    assert torch.equal(action, expected_action)
    torch.testing.assert_close(value, expected_value, rtol=1e-5, atol=1e-4)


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
        assert torch.equal(fast(td.clone())["agents", "action"], full(td.clone())["agents", "action"])
        assert ("agents", "action_value") not in fast(td.clone()).keys(True)
    empty = torch.zeros(A, U, dtype=torch.bool)
    empty[:-1] = True
    with pytest.raises(ValueError, match="allows no action"):
        MaskedGreedyHead(mlp)(torch.randn(4, A, OBS), empty.expand(4, A, U))
    actor = make_zdrl_actor(OBS, A, U, 8, spec)
    assert isinstance(actor.policy[0].module, MaskedGreedyHead)
