"""TorchRL's ``QValueModule`` with a faster categorical argmax (docs/performance.md).

On CPU, ``torch.argmax(x, dim=-1)`` over a ``(4096, 5, 100)`` float tensor costs about twice
``x.max(dim=-1).indices`` (5.1 ms against 2.8 ms, one thread, torch 2.13), which returns the same
indices: the first maximal entry of each row, NaN counted as maximal (the test compares them,
ties, NaN and infinities included).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import QValueModule

from uavtrack_rl.modules.exploration import MaskedEGreedyModule, distinct_rows

__all__ = ["FastQValueModule", "GreedyWhereNotExploring", "MaskedGreedyHead"]


class FastQValueModule(QValueModule):
    """:class:`~torchrl.modules.QValueModule` whose ``"categorical"`` action is ``max(-1).indices``.

    Same constructor, keys and outputs as ``QValueModule`` (masked values filled with
    ``finfo.min``, the greedy action, its value); only the argmax kernel differs.
    """

    @staticmethod
    def _categorical(value: torch.Tensor) -> torch.Tensor:
        """``argmax`` over the last dim (first maximum), ``(*B, U)`` -> ``(*B,)`` int64."""
        return value.max(dim=-1).indices


class MaskedGreedyHead(nn.Module):
    """Greedy allowed action of per-agent linear heads, computing only the allowed outputs (docs/performance.md).

    ``net`` is a per-agent network whose last layer is linear: ``net.hidden(observation)`` gives the
    last hidden layer agent-major ``(A, B', H)`` and the batch shape ``*B``, ``net.linear_head()``
    that layer's weight ``(A, U, H)`` and bias ``(A, U)``, read at call time (the module holds no
    parameters of its own; it follows the network's updates). The output is what
    :class:`~torchrl.modules.QValueModule` gives for the action and its value: the first maximum over
    the allowed actions of ``hidden @ weight^T + bias`` and that value.

    When the mask is the same in every scenario (stride-0 batch dims, as the env's constant mask:
    the passive UAVs allow the first ``n_yaw * n_pitch`` of ``U`` actions), agents with the same
    number of allowed actions form one group and each group's head is evaluated on its allowed
    rows only (the env's 5 UAVs: 100 + 4 x 25 outputs instead of 5 x 100), so neither the masked
    fill nor the argmax touches a disallowed value. Any other mask takes the full head, masked in
    place. Both give the same action up to float32 ties (a dot product over the same ``H`` terms).

    Shapes: ``observation`` ``(*B, A, obs_dim)``, ``action_mask`` bool ``(*B, A, U)`` (True =
    allowed; all allowed when ``None``) -> ``action`` ``(*B, A)`` int64, ``chosen_action_value``
    ``(*B, A, 1)``.
    """

    # above this share of the scenarios (for the busiest agent) the full call is cheaper than the gathers
    subset_fraction = 0.75

    def __init__(self, net: nn.Module, *, return_value: bool = True) -> None:
        super().__init__()
        self.net = net
        self.return_value = return_value
        self._groups_of: tuple[torch.Tensor, list] | None = None

    def _groups(self, rows: torch.Tensor) -> list[tuple[torch.Tensor, slice | None, torch.Tensor | None]]:
        """Per group of agents with equally many allowed actions: the agent indices ``(g,)``, the same
        as a slice when they are consecutive (``None`` otherwise), and the allowed columns ``(g, c)``
        ascending (``None``: every action allowed). Cached for a repeated mask."""
        if self._groups_of is not None and torch.equal(self._groups_of[0], rows):
            return self._groups_of[1]
        counts = rows.sum(-1)
        if bool((counts == 0).any()):
            raise ValueError("MaskedGreedyHead: an agent's action mask allows no action.")
        groups = []
        for count in counts.unique().tolist():
            agents = (counts == count).nonzero().squeeze(-1)
            first, last = int(agents[0]), int(agents[-1])
            span = slice(first, last + 1) if last - first + 1 == len(agents) else None
            columns = None if count == rows.shape[-1] else rows[agents].nonzero()[:, 1].view(len(agents), count)
            groups.append((agents, span, columns))
        self._groups_of = (rows.clone(), groups)
        return groups

    def forward(
        self, observation: torch.Tensor, action_mask: torch.Tensor | None = None, rows: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor] | torch.Tensor:
        """The action and its value (the action alone when built with ``return_value=False``).

        ``rows`` (bool ``(*B, A)``, optional): the (scenario, agent) entries whose action is needed;
        the others get action ``-1`` and value 0. When they are at most ``subset_fraction`` of the
        scenarios for every agent, only those observations go through the network (each agent's
        rows gathered, padded to the largest agent's count); the computed entries equal the full
        call's."""
        batch_shape, n_agents = observation.shape[:-2], observation.shape[-2]
        if rows is None:
            action, value = self._agent_major(observation, action_mask)
        else:
            greedy = rows.reshape(-1, n_agents).t()  # (A, B'), a view
            counts = greedy.sum(1)
            n_needed = int(counts.max())
            if n_needed <= self.subset_fraction * greedy.shape[1]:
                action, value = self._on_rows(observation, action_mask, greedy, counts, n_needed)
            else:
                action, value = self._agent_major(observation, action_mask)
                action = action.masked_fill(~greedy, -1)
                value = value.masked_fill(~greedy, 0.0) if self.return_value else None
        action = action.t().contiguous().view(*batch_shape, n_agents)
        if not self.return_value:
            return action
        return action, value.t().contiguous().view(*batch_shape, n_agents, 1)

    def _on_rows(self, observation, action_mask, greedy, counts, n_needed):
        """Agent-major ``(A, B')`` action and value (None without ``return_value``) of the ``greedy``
        ``(A, B')`` entries only (the others -1 and 0), each agent's entries gathered into
        ``n_needed`` rows (see :meth:`forward`)."""
        n_agents, n_rows = greedy.shape
        action = torch.full((n_agents, n_rows + 1), -1, dtype=torch.int64, device=greedy.device)
        # column n_rows: where the padding lands; the value only when it is returned
        value = observation.new_zeros(n_agents, n_rows + 1) if self.return_value else None
        if n_needed == 0:  # every entry explores: no network call
            return action[:, :n_rows], None if value is None else value[:, :n_rows]
        agent, row = greedy.nonzero().unbind(1)  # each agent's rows ascending
        position = torch.arange(agent.shape[0], device=agent.device) - (counts.cumsum(0) - counts)[agent]
        index = torch.full((n_agents, n_needed), n_rows, dtype=torch.int64, device=row.device)
        index[agent, position] = row  # (A, n_needed): agent m's rows, padded with n_rows
        source = index.clamp_max(n_rows - 1)  # the padding reads a real row, its result is dropped
        def agent_major(x):  # (*B, A, F) -> (A, B', F), a view
            return x.reshape(n_rows, n_agents, x.shape[-1]).transpose(0, 1)
        def rows_of(x):  # (A, B', F) -> the gathered (n_needed, A, F), a view of contiguous (A, n_needed, F)
            return x.gather(1, source.unsqueeze(-1).expand(-1, -1, x.shape[-1])).transpose(0, 1)
        sub_mask = None
        if action_mask is not None:
            distinct = distinct_rows(action_mask)
            if distinct.shape[:-2].numel() == 1:  # constant over the scenarios: no gather
                sub_mask = distinct.reshape(1, *distinct.shape[-2:]).expand(n_needed, n_agents, action_mask.shape[-1])
            else:
                sub_mask = rows_of(agent_major(action_mask.expand(*observation.shape[:-1], action_mask.shape[-1])))
        sub_action, sub_value = self._agent_major(rows_of(agent_major(observation)), sub_mask)
        action.scatter_(1, index, sub_action)
        if value is None:
            return action[:, :n_rows], None
        return action[:, :n_rows], value.scatter_(1, index, sub_value)[:, :n_rows]

    def _agent_major(
        self, observation: torch.Tensor, action_mask: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The greedy allowed action and its value, agent-major ``(A, B')``."""
        hidden, _ = self.net.hidden(observation)  # (A, B', H)
        weight, bias = self.net.linear_head()  # (A, U, H), (A, U)
        n_agents, n_actions = weight.shape[:2]
        if action_mask is not None:  # the rows that differ: a mask broadcast over scenarios is one (A, U)
            distinct = distinct_rows(action_mask)
            distinct = distinct.expand(*distinct.shape[:-2], n_agents, n_actions)  # an agent dim broadcast too
        if action_mask is None or distinct.shape[:-2].numel() != 1:
            out = torch.baddbmm(bias.unsqueeze(1), hidden, weight.transpose(1, 2))  # (A, B', U)
            if action_mask is not None:
                mask = action_mask.reshape(-1, n_agents, n_actions).transpose(0, 1)
                out.masked_fill_(~mask, torch.finfo(out.dtype).min)
            value, action = out.max(-1)
            return action, value
        value = hidden.new_empty(hidden.shape[:2])
        action = torch.empty(hidden.shape[:2], dtype=torch.int64, device=hidden.device)
        for agents, span, columns in self._groups(distinct.reshape(n_agents, n_actions)):
            index = span if span is not None else agents  # a slice (no copy) for consecutive agents
            h, w, b = hidden[index], weight[index], bias[index]
            if columns is not None:
                w, b = w.gather(1, columns.unsqueeze(-1).expand(-1, -1, w.shape[-1])), b.gather(1, columns)
            v, i = torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2)).max(-1)  # (g, B')
            value[agents], action[agents] = v, (i if columns is None else columns.gather(1, i))
        return action, value


class GreedyWhereNotExploring(TensorDictSequential):
    """Epsilon-greedy over :class:`MaskedGreedyHead` that evaluates the network only where it is needed.

    ``GreedyWhereNotExploring(head, explore)``: ``head`` a ``TensorDictModule`` of a
    ``MaskedGreedyHead(net, return_value=False)`` (in_keys: observation, action mask; out_keys: the
    action) and ``explore`` a :class:`~uavtrack_rl.modules.MaskedEGreedyModule` on that action. Under
    ``ExplorationType.RANDOM`` (or none) it draws the step's coins and random actions first
    (:meth:`MaskedEGreedyModule.draw`) and runs the head on the (scenario, agent) entries whose coin
    says greedy only: at epsilon 0.5 half the network's rows, at epsilon 1 none. The actions equal
    those of running ``head`` then ``explore`` in sequence (the head draws no random numbers, so the
    same draws happen in the same order). Otherwise (a deterministic exploration type, a spec
    ``explore`` samples with ``spec.rand()``, extra arguments) it is that sequence.
    ``self[-1]`` is ``explore`` (its ``step``, ``eps`` and ``state_dict``), as for a plain sequence.
    """

    def __init__(self, head: TensorDictModule, explore: MaskedEGreedyModule) -> None:
        if not isinstance(getattr(head, "module", None), MaskedGreedyHead) or head.module.return_value:
            raise TypeError("GreedyWhereNotExploring needs a TensorDictModule of MaskedGreedyHead(return_value=False).")
        if not isinstance(explore, MaskedEGreedyModule):
            raise TypeError("GreedyWhereNotExploring needs a MaskedEGreedyModule.")
        super().__init__(head, explore)

    def forward(self, tensordict: TensorDictBase, tensordict_out: TensorDictBase | None = None, **kwargs):
        head, explore = self.module[0], self.module[-1]
        if (tensordict_out is not None or kwargs or not explore.is_categorical()
                or exploration_type() not in (ExplorationType.RANDOM, None)):
            return super().forward(tensordict, tensordict_out, **kwargs)
        observation_key, mask_key = head.in_keys
        observation = tensordict.get(observation_key)
        coins, random = explore.draw(tensordict, observation.shape[:-1])
        action = head.module(observation, tensordict.get(mask_key), rows=~coins)
        tensordict.set(head.out_keys[0], torch.where(coins, random, action))
        return tensordict
