"""TorchRL's ``QValueModule`` with a faster categorical argmax (issue 10).

On CPU, ``torch.argmax(x, dim=-1)`` over a ``(4096, 5, 100)`` float tensor costs about twice
``x.max(dim=-1).indices`` (5.1 ms against 2.8 ms, one thread, torch 2.13), which returns the same
indices: the first maximal entry of each row, NaN counted as maximal (the test compares them,
ties, NaN and infinities included).
"""

from __future__ import annotations

import torch
from torch import nn
from torchrl.modules import QValueModule

from uavtrack_rl.modules.exploration import distinct_rows

__all__ = ["FastQValueModule", "MaskedGreedyHead"]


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
    """Greedy allowed action of per-agent linear heads, computing only the allowed outputs (issue 10).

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

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net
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
        self, observation: torch.Tensor, action_mask: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        hidden, batch_shape = self.net.hidden(observation)  # (A, B', H)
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
        else:
            value = hidden.new_empty(hidden.shape[:2])
            action = torch.empty(hidden.shape[:2], dtype=torch.int64, device=hidden.device)
            for agents, span, columns in self._groups(distinct.reshape(n_agents, n_actions)):
                index = span if span is not None else agents  # a slice (no copy) for consecutive agents
                h, w, b = hidden[index], weight[index], bias[index]
                if columns is not None:
                    w, b = w.gather(1, columns.unsqueeze(-1).expand(-1, -1, w.shape[-1])), b.gather(1, columns)
                v, i = torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2)).max(-1)  # (g, B')
                value[agents], action[agents] = v, (i if columns is None else columns.gather(1, i))
        action = action.transpose(0, 1).contiguous().view(*batch_shape, n_agents)
        return action, value.transpose(0, 1).contiguous().view(*batch_shape, n_agents, 1)
