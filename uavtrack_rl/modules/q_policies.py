"""Generic greedy and epsilon-greedy policies over per-agent action values (any value-based method).

ZD-RL (its quantile means), VDN, QMIX, IDQN and QTRAN (their per-agent ``Q_m``) act with these:
TorchRL's ``QValueModule`` (as :class:`~uavtrack_rl.modules.FastQValueModule`) or the masked greedy
head (:class:`~uavtrack_rl.modules.MaskedGreedyHead`) for the greedy action, and
:class:`~uavtrack_rl.modules.MaskedEGreedyModule` for exploration, over a Composite action spec
with the agent group.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Categorical, Composite

from uavtrack_rl.modules.exploration import MaskedEGreedyModule
from uavtrack_rl.modules.greedy import FastQValueModule, GreedyWhereNotExploring, MaskedGreedyHead

__all__ = ["make_agents_action_spec", "make_q_policies", "make_q_value_policy"]


def make_agents_action_spec(
    n_agents: int,
    n_actions: int,
    *,
    batch_shape: Sequence[int] = (),
    group: str = "agents",
    device: torch.device | str | None = None,
) -> Composite:
    """A Composite action spec with the agent group, as QValueModule and EGreedyModule need it.

    The group Composite has shape ``(*batch_shape, A)`` so that exploration draws one coin per
    agent, not one per scenario (docs/methods.md §7).

    Args:
        n_agents: number of agents ``A``.
        n_actions: number of (padded) actions ``U``.
        batch_shape: leading env batch, e.g. ``(E,)`` for E scenarios; ``()`` for none.
        group: name of the agent group.
        device: spec device.

    Returns:
        ``Composite({group: Composite({"action": Categorical(U, shape=(*batch_shape, A))},
        shape=(*batch_shape, A))}, shape=batch_shape)``.
    """
    batch_shape = torch.Size(batch_shape)
    group_shape = torch.Size((*batch_shape, n_agents))
    action = Categorical(n_actions, shape=group_shape, dtype=torch.int64, device=device)
    return Composite(
        {group: Composite({"action": action}, shape=group_shape, device=device)},
        shape=batch_shape,
        device=device,
    )


def make_q_value_policy(
    value_network: TensorDictModuleBase,
    action_spec_composite: Composite,
    *,
    group: str = "agents",
    action_mask_key: NestedKey | None = None,
) -> TensorDictSequential:
    """``value_network`` + TorchRL's :class:`~torchrl.modules.QValueModule` (as
    :class:`~uavtrack_rl.modules.FastQValueModule`): the masked values of every action, the greedy
    action and its value, i.e. what TorchRL's value losses (``QMixerLoss``, ``DQNLoss``) read."""
    if action_mask_key is None:
        action_mask_key = (group, "action_mask")
    action_value_key = (group, "action_value")
    return TensorDictSequential(
        value_network,
        FastQValueModule(
            action_value_key=action_value_key,
            action_mask_key=action_mask_key,
            out_keys=[(group, "action"), action_value_key, (group, "chosen_action_value")],
            spec=action_spec_composite,
            action_space="categorical",
        ),
    )


def make_q_policies(
    value_network: TensorDictModuleBase,
    action_spec_composite: Composite,
    *,
    eps_init: float = 1.0,
    eps_end: float = 0.05,
    annealing_num_steps: int = 1000,
    group: str = "agents",
    action_mask_key: NestedKey | None = None,
    greedy_net: nn.Module | None = None,
    observation_key: NestedKey | None = None,
    device: torch.device | str | None = None,
) -> tuple[TensorDictSequential, TensorDictSequential]:
    """Greedy and epsilon-greedy policies over a value network writing ``(group, "action_value")``.

    The greedy policy is ``value_network`` + TorchRL's :class:`~torchrl.modules.QValueModule` (as
    :class:`~uavtrack_rl.modules.FastQValueModule`: argmax over allowed actions, writes
    ``(group, "action")`` and ``(group, "chosen_action_value")``);
    the exploration policy appends :class:`~uavtrack_rl.modules.MaskedEGreedyModule`
    (EGreedyModule's API and schedule; random draws uniform among the allowed actions, one coin
    per agent; call ``exploration_policy[-1].step(frames)`` to anneal).
    Shared by ZD-RL and the library baselines (VDN, QMIX, IDQN, QTRAN).

    ``greedy_net`` (a network with ``hidden`` and ``linear_head``, e.g. the
    :class:`~uavtrack_rl.modules.StackedMultiAgentMLP` inside ``value_network``): both policies act
    with :class:`~uavtrack_rl.modules.MaskedGreedyHead` on it instead (the same greedy action and
    value, only the allowed outputs computed; no ``(group, "action_value")`` written), reading
    ``observation_key`` (default ``(group, "observation")``); the exploration policy is then a
    :class:`~uavtrack_rl.modules.GreedyWhereNotExploring` (the same actions; the coins drawn first and
    the network run on the entries that act greedily only; it writes the action alone). A loss that needs the values of every
    action keeps ``value_network`` (or :func:`make_q_value_policy`).
    """
    if action_mask_key is None:
        action_mask_key = (group, "action_mask")
    action_key = (group, "action")
    explore = MaskedEGreedyModule(
        spec=action_spec_composite.clone(),
        eps_init=eps_init,
        eps_end=eps_end,
        annealing_num_steps=annealing_num_steps,
        action_key=action_key,
        action_mask_key=action_mask_key,
        device=device,
    )
    if greedy_net is None:
        policy = make_q_value_policy(value_network, action_spec_composite, group=group,
                                     action_mask_key=action_mask_key)
        return policy, TensorDictSequential(policy, explore)
    observation_key = (group, "observation") if observation_key is None else observation_key
    in_keys = [observation_key, action_mask_key]
    policy = TensorDictSequential(TensorDictModule(
        MaskedGreedyHead(greedy_net), in_keys=in_keys, out_keys=[action_key, (group, "chosen_action_value")]))
    exploration_policy = GreedyWhereNotExploring(
        TensorDictModule(MaskedGreedyHead(greedy_net, return_value=False), in_keys=in_keys, out_keys=[action_key]),
        explore)
    return policy, exploration_policy
