"""QTRAN-base networks (Son et al. 2019; docs/methods.md §2): utilities, ``Q_jt(s, u)`` and ``V_jt(s)``.

QTRAN factorises a joint action value ``Q_jt(s, u)`` into per-agent utilities ``Q_m(o_m, u_m)``
whose sum, corrected by a state value ``V_jt(s)``, must equal ``Q_jt`` at the greedy joint action
and bound it from above elsewhere (see :class:`~uavtrack_rl.objectives.QTranLoss`). Three networks:

- the per-agent utilities: TorchRL's :class:`~torchrl.modules.MultiAgentMLP` with
  ``share_params=False`` (one set of weights per UAV, as for every value-based method here; run as
  :class:`~uavtrack_rl.modules.StackedMultiAgentMLP`, the same parameters and outputs), written
  to ``(group, "action_value")`` ``(*B, A, U)``; the greedy / epsilon-greedy policies act on them;
- :class:`JointActionValueNet`: ``Q_jt(s, u)`` on ``[state, one-hot(u_1), ..., one-hot(u_A)]``
  (the "COMA critic" input form, which needs no recurrent hidden state);
- ``V_jt(s)``: a TorchRL :class:`~torchrl.modules.MLP` on the state.

Shapes: ``B`` batch (any number of leading dims), ``A`` agents, ``U`` padded actions, ``S`` state size.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torch.nn import functional as F
from torchrl.data import Composite
from torchrl.modules import MLP

from uavtrack_rl.modules.agent_mlp import StackedMultiAgentMLP
from uavtrack_rl.modules.q_policies import make_q_policies

__all__ = ["JointActionValueNet", "QTranNetworks", "make_qtran_networks"]


class JointActionValueNet(nn.Module):
    """``Q_jt(s, u)``: an MLP on the state and the one-hot joint action, ``(*B, S), (*B, A) -> (*B, 1)``.

    The input is ``x = [s, one_hot(u_1), ..., one_hot(u_A)]`` of size ``S + A * U``; padded actions
    an agent never takes are inputs that stay 0. The first layer's product with the one-hot part is
    a sum of weight columns, ``W x = W_s s + sum_m W[:, S + m U + u_m]``, and is computed so (one
    gather of ``A`` columns per sample instead of an ``S + A * U``-wide input): the same numbers as
    ``self.mlp(x)`` up to float rounding.

    Args:
        state_dim: ``S``.
        n_agents: ``A``.
        n_actions: ``U`` (padded) actions per agent.

    Keyword Args:
        depth: number of hidden layers.
        num_cells: neurons per hidden layer.
        activation_class: hidden activation.
        device: where the parameters live.

    Examples:
        >>> net = JointActionValueNet(state_dim=30, n_agents=5, n_actions=100)
        >>> state, action = torch.randn(32, 30), torch.randint(100, (32, 5))
        >>> net(state, action).shape
        torch.Size([32, 1])
        >>> one_hot = F.one_hot(action, 100).float().flatten(-2)
        >>> torch.allclose(net(state, action), net.mlp(torch.cat([state, one_hot], -1)), atol=1e-5)
        True
    """

    def __init__(
        self,
        state_dim: int,
        n_agents: int,
        n_actions: int,
        *,
        depth: int = 2,
        num_cells: int | Sequence[int] = 64,
        activation_class: type[nn.Module] = nn.ReLU,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        self.state_dim, self.n_agents, self.n_actions = state_dim, n_agents, n_actions
        self.mlp = MLP(in_features=state_dim + n_agents * n_actions, out_features=1, depth=depth,
                       num_cells=num_cells, activation_class=activation_class, device=device)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``state`` ``(*B, S)``, ``action`` ``(*B, A)`` int64 -> ``Q_jt`` ``(*B, 1)``."""
        if action.shape[-1] != self.n_agents:
            raise ValueError(f"JointActionValueNet expected actions (*B, {self.n_agents}), got {tuple(action.shape)}.")
        first, *rest = self.mlp
        weight_state, weight_action = first.weight[:, : self.state_dim], first.weight[:, self.state_dim :]
        agent_offset = torch.arange(self.n_agents, device=action.device) * self.n_actions
        columns = (action + agent_offset).reshape(-1)  # column of one_hot(u_m) in x, per sample and agent
        action_part = weight_action.t().contiguous().index_select(0, columns)  # (B' A, H)
        hidden = F.linear(state, weight_state, first.bias) + action_part.view(*action.shape, -1).sum(-2)
        for layer in rest:
            hidden = layer(hidden)
        return hidden


class QTranNetworks(NamedTuple):
    """What :func:`make_qtran_networks` returns.

    Attributes:
        utility_network: writes the per-agent utilities ``(group, "action_value")`` ``(*B, A, U)``
            (unmasked) from ``(group, "observation")``; the loss's ``local_value_network``.
        joint_value_network: writes ``"joint_action_value"`` ``Q_jt(s, u)`` ``(*B, 1)`` from
            ``"state"`` and ``(group, "action")``.
        state_value_network: writes ``"state_value"`` ``V_jt(s)`` ``(*B, 1)`` from ``"state"``.
        policy: greedy over the allowed actions of each agent's own utility
            (:class:`~uavtrack_rl.modules.MaskedGreedyHead` on the utilities: writes
            ``(group, "action")`` and ``(group, "chosen_action_value")``).
        exploration_policy: a :class:`~uavtrack_rl.modules.GreedyWhereNotExploring` (the utilities'
            head where the coins say greedy; writes ``(group, "action")`` only) for stacked
            utilities, else ``policy`` + :class:`~uavtrack_rl.modules.MaskedEGreedyModule`; the
            MaskedEGreedyModule is its last module either way.
    """

    utility_network: TensorDictModule
    joint_value_network: TensorDictModule
    state_value_network: TensorDictModule
    policy: TensorDictSequential
    exploration_policy: TensorDictSequential


def make_qtran_networks(
    obs_dim: int,
    state_dim: int,
    n_agents: int,
    n_actions: int,
    action_spec_composite: Composite,
    *,
    eps_init: float = 1.0,
    eps_end: float = 0.05,
    annealing_num_steps: int = 1000,
    depth: int = 2,
    num_cells: int = 64,
    joint_num_cells: int = 64,
    activation_class: type[nn.Module] = nn.ReLU,
    group: str = "agents",
    state_key: NestedKey = "state",
    device: torch.device | str | None = None,
) -> QTranNetworks:
    """Builds QTRAN-base's three networks and the utilities' greedy / epsilon-greedy policies.

    Args:
        obs_dim: per-agent observation size.
        state_dim: global state size ``S``.
        n_agents: ``A``.
        n_actions: padded action count ``U``.
        action_spec_composite: a Composite holding ``(group, "action")`` whose group entry has shape
            ``(..., A)`` (the env's ``full_action_spec``).

    Keyword Args:
        eps_init, eps_end, annealing_num_steps: the linear epsilon schedule.
        depth: hidden layers of every network (paper Table III: 2).
        num_cells: width of the per-agent utility networks (Table III: 64).
        joint_num_cells: width of ``Q_jt`` and ``V_jt``.
        activation_class: hidden activation.
        group: agent group name.
        state_key: where the global state is read.
        device: parameter device.

    Examples:
        >>> from uavtrack_rl.modules import make_agents_action_spec
        >>> nets = make_qtran_networks(6, 30, 5, 100, make_agents_action_spec(5, 100))
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"state": torch.zeros(4, 30), "agents": TensorDict({
        ...     "observation": torch.zeros(4, 5, 6),
        ...     "action_mask": torch.ones(4, 5, 100, dtype=torch.bool)}, [4, 5])}, [4])
        >>> nets.joint_value_network(nets.policy(td))["joint_action_value"].shape
        torch.Size([4, 1])
    """
    observation_key, action_key = (group, "observation"), (group, "action")
    utilities = StackedMultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=n_actions, n_agents=n_agents,
                                     centralized=False, share_params=False, depth=depth, num_cells=num_cells,
                                     activation_class=activation_class, device=device)
    utility_network = TensorDictModule(utilities, in_keys=[observation_key], out_keys=[(group, "action_value")])
    joint_value_network = TensorDictModule(
        JointActionValueNet(state_dim, n_agents, n_actions, depth=depth, num_cells=joint_num_cells,
                            activation_class=activation_class, device=device),
        in_keys=[state_key, action_key], out_keys=["joint_action_value"])
    state_value_network = TensorDictModule(
        MLP(in_features=state_dim, out_features=1, depth=depth, num_cells=joint_num_cells,
            activation_class=activation_class, device=device),
        in_keys=[state_key], out_keys=["state_value"])
    policy, exploration_policy = make_q_policies(
        utility_network, action_spec_composite, eps_init=eps_init, eps_end=eps_end,
        annealing_num_steps=annealing_num_steps, group=group, action_mask_key=(group, "action_mask"),
        greedy_net=utilities if utilities.stacked else None, observation_key=observation_key, device=device)
    return QTranNetworks(utility_network, joint_value_network, state_value_network, policy, exploration_policy)
