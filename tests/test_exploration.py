"""MaskedEGreedyModule and masked_uniform_sample: the random branch is exactly uniform
over the allowed actions and never masked; everything else behaves as TorchRL's EGreedyModule."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Categorical, Composite, OneHot
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import EGreedyModule

from uavtrack_rl.modules import MaskedEGreedyModule, make_agents_action_spec, masked_uniform_sample

A, U, ALLOWED = 5, 100, 25  # the env's layout: agent 0 allows all 100, agents 1..4 the first 25


def env_mask(scenarios: int) -> torch.Tensor:
    """The env's constant mask, expanded over the scenarios (a stride-0 view, as the env hands it out)."""
    mask = torch.zeros(A, U, dtype=torch.bool)
    mask[0] = True
    mask[1:, :ALLOWED] = True
    return mask.expand(scenarios, A, U)


def random_mask(scenarios: int, p: float = 0.3, seed: int = 0) -> torch.Tensor:
    """Independent random masks per scenario and agent, each row with at least one allowed action;
    every 7th row allows a single action."""
    g = torch.Generator().manual_seed(seed)
    mask = torch.rand(scenarios, A, U, generator=g) < p
    mask[..., 0] |= ~mask.any(-1)
    single = torch.zeros(U, dtype=torch.bool)
    single[U - 3] = True
    mask.view(-1, U)[::7] = single
    return mask


def chi_square_p_value(counts: torch.Tensor) -> float:
    """P(chi^2_{k-1} >= X^2) for equal expected counts: the regularised upper gamma function."""
    expected = counts.sum() / counts.numel()
    statistic = ((counts - expected) ** 2 / expected).sum()
    dof = counts.numel() - 1
    return float(torch.special.gammaincc(torch.tensor(dof / 2, dtype=torch.float64), statistic.double() / 2))


def explorer(scenarios: int, eps: float = 1.0, **kwargs) -> MaskedEGreedyModule:
    spec = make_agents_action_spec(A, U, batch_shape=(scenarios,))
    return MaskedEGreedyModule(spec, eps_init=eps, eps_end=eps, action_key=("agents", "action"),
                               action_mask_key=("agents", "action_mask"), **kwargs)


def observe(mask: torch.Tensor) -> TensorDict:
    scenarios = mask.shape[0]
    agents = TensorDict({"action": torch.zeros(scenarios, A, dtype=torch.long), "action_mask": mask},
                        [scenarios, A])
    return TensorDict({"agents": agents}, [scenarios])


# --- the random branch ----------------------------------------------------------------------


@pytest.mark.parametrize("mask_kind", ["env", "random"])
def test_exploration_never_picks_a_masked_action(mask_kind):
    torch.manual_seed(0)
    scenarios = 2000
    mask = env_mask(scenarios) if mask_kind == "env" else random_mask(scenarios)
    explore = explorer(scenarios)
    draws = []
    with set_exploration_type(ExplorationType.RANDOM):
        for _ in range(10):  # 10 x 2000 x 5 = 10^5 draws
            draws.append(explore(observe(mask))["agents", "action"])
    draws = torch.stack(draws)
    assert draws.numel() == 10**5
    assert mask.expand(10, -1, -1, -1).gather(-1, draws.unsqueeze(-1)).all()
    if mask_kind == "random":  # rows with one allowed action always get it
        single = mask.sum(-1) == 1
        assert (draws[:, single] == mask[single].float().argmax(-1)).all()


@pytest.mark.parametrize("broadcast", [True, False])
def test_each_allowed_action_is_drawn_with_equal_probability(broadcast):
    """10^5 draws over a 25-of-100 row (passive UAV) and a 100-of-100 row (active UAV): a
    chi-square test of equal frequencies does not reject at the 1 % level (fixed seed)."""
    generator = torch.Generator().manual_seed(1)
    draws = 20_000
    mask = env_mask(draws)  # (draws, A, U) stride-0 view: 5 x 20,000 = 10^5 draws
    if not broadcast:
        mask = mask.clone()  # a full mask: the other code path
    sample = masked_uniform_sample(mask, generator=generator)
    passive = sample[:, 1:].reshape(-1)
    active = sample[:, 0]
    assert passive.max() < ALLOWED
    passive_counts = torch.bincount(passive, minlength=ALLOWED).double()
    active_counts = torch.bincount(active, minlength=U).double()
    assert (passive_counts > 0).all() and (active_counts > 0).all()
    assert chi_square_p_value(passive_counts) > 0.01
    assert chi_square_p_value(active_counts) > 0.01


def test_chi_square_detects_a_biased_draw():
    """The test above has power: a draw that favours one action by 10 % is rejected."""
    generator = torch.Generator().manual_seed(1)
    draws = torch.randint(ALLOWED, (80_000,), generator=generator)
    biased = torch.where(torch.rand(80_000, generator=generator) < 0.1 / ALLOWED, 0, draws)
    assert chi_square_p_value(torch.bincount(draws, minlength=ALLOWED).double()) > 0.01
    assert chi_square_p_value(torch.bincount(biased, minlength=ALLOWED).double()) < 1e-3


def test_masked_uniform_sample_broadcasts_and_refuses_an_empty_row():
    mask = torch.tensor([[True, False, True, False], [False, False, False, True]])
    draws = masked_uniform_sample(mask, (1000, 2), generator=torch.Generator().manual_seed(0))
    assert draws.shape == (1000, 2)
    assert set(draws[:, 0].tolist()) == {0, 2} and set(draws[:, 1].tolist()) == {3}
    with pytest.raises(ValueError, match="allows no entry"):
        masked_uniform_sample(torch.tensor([[True, False], [False, False]]))


# --- EGreedyModule's behaviour --------------------------------------------------------------


@pytest.mark.parametrize(
    "eps_init, eps_end, annealing_num_steps, steps",
    [(1.0, 0.05, 1000, [1] * 50 + [7, 300, 2560, 1, 5000]),  # the trainer steps by whole batches
     (1.0, 0.05, 51_200, [2560] * 25),  # the quick preset: 0.5 x 102,400 frames
     (0.7, 0.7, 10, [3, 3]),  # constant epsilon
     (1.0, 0.0, 3, [1, 1, 1, 1])],  # to exactly zero
)
def test_annealing_follows_egreedy_module_bit_for_bit(eps_init, eps_end, annealing_num_steps, steps):
    spec = Categorical(U, shape=(4,))
    ours = MaskedEGreedyModule(spec, eps_init, eps_end, annealing_num_steps)
    theirs = EGreedyModule(spec.clone(), eps_init, eps_end, annealing_num_steps)
    for frames in steps:
        ours.step(frames)
        theirs.step(frames)
        assert ours.eps.dtype == theirs.eps.dtype
        assert torch.equal(ours.eps, theirs.eps), (frames, ours.eps.item(), theirs.eps.item())
    assert ours.eps.item() == pytest.approx(max(eps_end, eps_init - (eps_init - eps_end) * sum(steps)
                                                / annealing_num_steps), abs=1e-5)


def test_state_dict_round_trips_and_matches_egreedy_module():
    spec = Categorical(U, shape=(4,))
    ours = MaskedEGreedyModule(spec, 1.0, 0.05, 1000)
    ours.step(333)
    state = ours.state_dict()
    theirs = EGreedyModule(spec.clone(), 1.0, 0.05, 1000)
    assert set(state) == set(theirs.state_dict()) == {"eps_init", "eps_end", "eps"}
    restored = MaskedEGreedyModule(spec.clone(), 1.0, 0.05, 1000)
    restored.load_state_dict(state)
    assert torch.equal(restored.eps, ours.eps)
    theirs.load_state_dict(state)  # a checkpoint of either module loads into the other
    for module in (ours, restored, theirs):
        module.step(100)
    assert torch.equal(restored.eps, ours.eps) and torch.equal(theirs.eps, ours.eps)
    # and through torch.save / torch.load, as the trainer's checkpoint
    import io

    buffer = io.BytesIO()
    torch.save({"exploration": ours.state_dict()}, buffer)
    buffer.seek(0)
    fresh = MaskedEGreedyModule(spec.clone(), 1.0, 0.05, 1000)
    fresh.load_state_dict(torch.load(buffer)["exploration"])
    assert torch.equal(fresh.eps, ours.eps) and fresh.eps.item() < 1.0


def test_one_coin_per_agent_at_rate_eps():
    torch.manual_seed(0)
    scenarios = 4000
    explore = explorer(scenarios, eps=0.3)
    mask = env_mask(scenarios).clone()
    mask[..., 0] = False  # the greedy action 0 is masked: an explored agent always differs from it
    mask[:, 0, 0] = False
    with set_exploration_type(ExplorationType.RANDOM):
        explored = explore(observe(mask))["agents", "action"] != 0
    # 20,000 coins at p = 0.3: sd = 0.0032, so 4 sd is 0.013
    assert explored.float().mean().item() == pytest.approx(0.3, abs=0.013)
    # independent across agents: P(agents 1 and 2 both explore) = 0.09 (sd 0.0045)
    assert (explored[:, 1] & explored[:, 2]).float().mean().item() == pytest.approx(0.09, abs=0.018)


@pytest.mark.parametrize("mode", [ExplorationType.DETERMINISTIC, ExplorationType.MODE, ExplorationType.MEAN])
def test_greedy_under_deterministic_exploration_types(mode):
    explore = explorer(64)
    td = observe(env_mask(64))
    td["agents", "action"] = torch.full((64, A), 3)
    with set_exploration_type(mode):
        assert (explore(td)["agents", "action"] == 3).all()
    with set_exploration_type(ExplorationType.RANDOM):
        assert (explore(td)["agents", "action"] != 3).any()


def test_the_spec_mask_is_used_without_a_mask_key_and_never_written():
    mask = torch.zeros(8, U, dtype=torch.bool)
    mask[:, 10:12] = True
    spec = Categorical(U, shape=(8,), mask=mask)
    explore = MaskedEGreedyModule(spec, 1.0, 1.0)
    td = TensorDict(action=torch.zeros(8, dtype=torch.long), batch_size=[8])
    with set_exploration_type(ExplorationType.RANDOM):
        draws = torch.stack([explore(td.clone())["action"] for _ in range(200)])
    assert set(draws.unique().tolist()) == {10, 11}
    assert torch.equal(explore.spec["action"].mask, mask)
    # no mask at all: uniform over all n
    free = MaskedEGreedyModule(Categorical(U, shape=(8,)), 1.0, 1.0)
    with set_exploration_type(ExplorationType.RANDOM):
        draws = torch.stack([free(td.clone())["action"] for _ in range(200)])
    assert draws.min() >= 0 and draws.max() < U and draws.unique().numel() > 90


def test_other_specs_fall_back_to_egreedy_module():
    spec = Composite(action=OneHot(4, shape=(16, 4)), shape=(16,))
    explore = MaskedEGreedyModule(spec, 1.0, 1.0)
    td = TensorDict(action=torch.nn.functional.one_hot(torch.zeros(16, dtype=torch.long), 4), batch_size=[16])
    with set_exploration_type(ExplorationType.RANDOM):
        action = explore(td)["action"]
    assert (action.sum(-1) == 1).all() and action[:, 1:].any()


# --- the greedy half -------------------------------------------------------------------------


def test_fast_q_value_module_equals_q_value_module():
    """max(-1).indices is torch.argmax: the first maximal allowed action, ties, -inf, NaN included."""
    from torchrl.modules import QValueModule

    from uavtrack_rl.modules import FastQValueModule

    torch.manual_seed(0)
    scenarios = 4096
    values = torch.randn(scenarios, A, U)
    values[::3] = values[::3].round()  # many ties
    values[1::7, :, 5] = float("nan")
    values[2::11] = -float("inf")
    mask = random_mask(scenarios)
    spec = make_agents_action_spec(A, U, batch_shape=(scenarios,))
    keys = dict(action_value_key=("agents", "action_value"), action_mask_key=("agents", "action_mask"),
                out_keys=[("agents", "action"), ("agents", "action_value"), ("agents", "chosen_action_value")],
                spec=spec, action_space="categorical")
    outs = []
    for cls in (QValueModule, FastQValueModule):
        td = observe(mask)
        td["agents", "action_value"] = values.clone()
        outs.append(cls(**keys)(td))
    for key in keys["out_keys"]:
        assert torch.equal(outs[1][key], outs[0][key]) or torch.allclose(outs[1][key], outs[0][key], equal_nan=True)
    assert torch.equal(outs[1]["agents", "action"], outs[0]["agents", "action"])
