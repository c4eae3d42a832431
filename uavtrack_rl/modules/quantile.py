"""Per-agent quantile networks and the ZD-RL policies built on them (paper section III-A).

Agent ``m`` owns a network ``Z_{omega_m}(o_m, a, tau_i)`` that returns, for every action ``a`` of
its (padded) action set, the values of ``N`` quantiles of its return distribution at the fixed
fractions ``tau_1..tau_N`` (eq. 15). The paper feeds ``tau_i`` to the network as an input; with a
fixed grid a ``U x N`` output head is the equivalent, cheaper form (docs/methods.md §1, **[D]**).

Shapes: ``B`` batch (any number of leading dims), ``A`` agents, ``U`` padded actions, ``N``
quantiles, ``obs_dim`` per-agent observation size.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite

from uavtrack_rl.modules.agent_mlp import StackedMultiAgentMLP
from uavtrack_rl.modules.q_policies import make_q_policies

__all__ = [
    "QuantileAgentNet",
    "MaskedQuantileMean",
    "ZDRLActor",
    "make_zdrl_actor",
]


class _GatheredHead(torch.autograd.Function):
    """``out[m, b] = W[m, a_mb] @ h[m, b] + c[m, a_mb]``: the head evaluated at one action per row.

    Gathers the ``N`` weight rows of each sample's action before the matmul (``1 / U`` of the
    full head's work) and, in backward, scatters the outer products ``g h^T`` back with one
    ``index_add_`` (autograd's own backward of an advanced-index gather is a much slower
    ``index_put_``).

    Shapes: ``hidden`` ``(A, B', H)``, ``weight`` ``(A, U, N, H)``, ``bias`` ``(A, U, N)``,
    ``action`` ``(A, B')`` int64 -> ``(A, B', N)``.
    """

    @staticmethod
    def forward(ctx, hidden, weight, bias, action):
        n_agents, n_actions, n_quantiles, n_hidden = weight.shape
        n_rows = hidden.shape[0] * hidden.shape[1]
        agent_offset = torch.arange(n_agents, device=action.device).unsqueeze(-1) * n_actions
        rows = (action + agent_offset).reshape(-1)  # flat (agent, action) row per sample
        chosen_weight = weight.reshape(n_agents * n_actions, n_quantiles * n_hidden)
        chosen_weight = chosen_weight.index_select(0, rows).view(n_rows, n_quantiles, n_hidden)
        chosen_bias = bias.reshape(n_agents * n_actions, n_quantiles).index_select(0, rows)
        hidden_rows = hidden.reshape(n_rows, 1, n_hidden)
        # row-vector form h^T W^T: much faster on CPU than the (N x H) @ (H x 1) bmm
        out = torch.baddbmm(chosen_bias.unsqueeze(1), hidden_rows, chosen_weight.transpose(1, 2))
        ctx.save_for_backward(hidden_rows, chosen_weight, rows)
        ctx.shapes = (hidden.shape, weight.shape, bias.shape)
        return out.view(*hidden.shape[:2], n_quantiles)

    @staticmethod
    def backward(ctx, grad_out):
        hidden_rows, chosen_weight, rows = ctx.saved_tensors
        hidden_shape, weight_shape, bias_shape = ctx.shapes
        n_rows, n_quantiles, n_hidden = chosen_weight.shape
        n_weight_rows = weight_shape[0] * weight_shape[1]
        grad_rows = grad_out.contiguous().view(n_rows, 1, n_quantiles)  # no stride-0 views in bmm
        grad_hidden = grad_weight = grad_bias = None
        if ctx.needs_input_grad[0]:
            grad_hidden = torch.bmm(grad_rows, chosen_weight).view(hidden_shape)
        if ctx.needs_input_grad[1]:
            outer = grad_rows.view(n_rows, n_quantiles, 1) * hidden_rows  # g h^T, (B'', N, H)
            grad_weight = chosen_weight.new_zeros(n_weight_rows, n_quantiles * n_hidden)
            grad_weight.index_add_(0, rows, outer.view(n_rows, -1))
            grad_weight = grad_weight.view(weight_shape)
        if ctx.needs_input_grad[2]:
            grad_bias = grad_out.new_zeros(n_weight_rows, n_quantiles)
            grad_bias.index_add_(0, rows, grad_rows.view(n_rows, n_quantiles))
            grad_bias = grad_bias.view(bias_shape)
        return grad_hidden, grad_weight, grad_bias, None


class QuantileAgentNet(nn.Module):
    """Per-agent quantile networks, one set of weights per agent, evaluated in one batched call.

    Holds a TorchRL :class:`~torchrl.modules.MultiAgentMLP` (as
    :class:`~uavtrack_rl.modules.StackedMultiAgentMLP`; ``centralized=False``,
    ``share_params=False``): agent ``m`` sees only its own observation ``o_m`` and owns its
    parameters ``omega_m`` (the paper's Algorithm 1 trains one DNN per UAV). The stacked
    per-agent parameters are evaluated with one batched matmul per layer, which also gives two
    cheaper heads the loss uses (the full head is ``U * N`` wide):

    - :meth:`chosen_quantiles`: the ``N`` outputs of one action per agent (gathered *before* the
      last matmul);
    - :meth:`action_means`: ``M(o_m, a) = 1/N sum_i Z(o_m, a, tau_i)`` for all ``a``; the last
      layer is linear, so this is the last layer with its weights averaged over the quantiles.

    Args:
        obs_dim: size of one agent's observation vector.
        n_agents: number of agents ``A``.
        n_actions: number of (padded) actions ``U`` per agent.
        n_quantiles: number of quantile fractions ``N``.

    Keyword Args:
        depth: number of hidden layers (paper Table III: 2).
        num_cells: neurons per hidden layer (paper Table III: 64).
        activation_class: hidden activation (parameter-free).
        device: where the parameters live.

    Shapes:
        ``observation`` ``(*B, A, obs_dim)`` -> quantile values ``(*B, A, U, N)``, with
        ``out[..., m, a, i] = Z_{omega_m}(o_m, a, tau_i)``.

    Examples:
        >>> net = QuantileAgentNet(obs_dim=6, n_agents=5, n_actions=100, n_quantiles=8)
        >>> obs = torch.zeros(32, 5, 6)
        >>> net(obs).shape
        torch.Size([32, 5, 100, 8])
        >>> net.chosen_quantiles(obs, torch.zeros(32, 5, dtype=torch.long)).shape
        torch.Size([32, 5, 8])
    """

    def __init__(
        self,
        obs_dim: int,
        n_agents: int,
        n_actions: int,
        n_quantiles: int,
        *,
        depth: int = 2,
        num_cells: int | Sequence[int] = 64,
        activation_class: type[nn.Module] = nn.ReLU,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        self.obs_dim = obs_dim
        self.n_agents = n_agents
        self.n_actions = n_actions
        self.n_quantiles = n_quantiles
        self.mlp = StackedMultiAgentMLP(
            n_agent_inputs=obs_dim,
            n_agent_outputs=n_actions * n_quantiles,
            n_agents=n_agents,
            centralized=False,
            share_params=False,
            depth=depth,
            num_cells=num_cells,
            activation_class=activation_class,
            device=device,
        )
        if not self.mlp.stacked:
            raise TypeError("QuantileAgentNet supports Linear layers + parameter-free activations only.")
        self._head_key = self.mlp.head_key

    def _head(self, params: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """Head weight ``(A, U, N, H)`` and bias ``(A, U, N)`` (views of the last layer's)."""
        layer = params[self._head_key]
        blocks = (self.n_actions, self.n_quantiles)
        return layer["weight"].unflatten(1, blocks), layer["bias"].unflatten(1, blocks)

    def hidden(
        self, observation: torch.Tensor, params: TensorDictBase | None = None
    ) -> tuple[torch.Tensor, torch.Size]:
        """Last hidden layer, agent-major ``(A, B', H)`` with ``B' = prod(*B)``, and ``*B``."""
        return self.mlp.hidden(observation, params)

    def linear_head(self, params: TensorDictBase | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The quantile-averaged head of ``M(o_m, a)``: weight ``(A, U, H)``, bias ``(A, U)``.

        Formed on every call (about 40 us at U x N = 800): a cache keyed on the parameters' version
        counters was tried and dropped, since fused Adam and a loss module's ``load_state_dict``
        (TorchRL's functional parameters) update them in place without bumping the counters.
        """
        weight, bias = self._head(self.mlp.params if params is None else params)
        return weight.mean(-2), bias.mean(-1)

    def _to_batch_major(self, x: torch.Tensor, batch_shape: torch.Size) -> torch.Tensor:
        """``(A, B', *F)`` -> ``(*B, A, *F)``."""
        return self.mlp.to_batch_major(x, batch_shape)

    def _to_agent_major(self, x: torch.Tensor, n_trailing: int) -> torch.Tensor:
        """``(*B, A, *F)`` (``len(F) = n_trailing``) -> ``(A, B', *F)``."""
        trailing = x.shape[x.ndim - n_trailing :]
        return x.reshape(-1, self.n_agents, *trailing).transpose(0, 1)

    def forward(
        self, observation: torch.Tensor, params: TensorDictBase | None = None
    ) -> torch.Tensor:
        """``(*B, A, obs_dim)`` -> ``(*B, A, U, N)`` quantile values.

        ``params``: the stacked per-agent MLP parameters (``self.mlp.params``'s layout, e.g. a
        target copy); the module's own when ``None``. The same holds for the methods below.
        """
        params = self.mlp.params if params is None else params
        hidden, batch_shape = self.hidden(observation, params)
        weight, bias = self._head(params)
        out = torch.baddbmm(bias.flatten(1).unsqueeze(1), hidden, weight.flatten(1, 2).transpose(1, 2))
        return self._to_batch_major(out, batch_shape).unflatten(
            -1, (self.n_actions, self.n_quantiles)
        )

    def chosen_quantiles(
        self,
        observation: torch.Tensor,
        action: torch.Tensor,
        params: TensorDictBase | None = None,
        with_means: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """``Z_m(o_m, a_m, tau_i)`` of the given actions ``(*B, A)``: ``(*B, A, obs_dim)`` -> ``(*B, A, N)``.

        Equals gathering ``self(observation)`` at ``action``, at ``1 / U`` of the head's cost.
        ``with_means``: also every action's quantile mean ``(*B, A, U)`` (:meth:`action_means`) from
        the same body pass, e.g. for a loss term on all actions beside the TD term on the taken one.
        """
        params = self.mlp.params if params is None else params
        hidden, batch_shape = self.hidden(observation, params)
        weight, bias = self._head(params)
        quantiles = self._to_batch_major(
            _GatheredHead.apply(hidden, weight, bias, self._to_agent_major(action, 0)), batch_shape)
        if not with_means:
            return quantiles
        return quantiles, self._to_batch_major(self._means(hidden, weight, bias), batch_shape)

    def action_means(
        self, observation: torch.Tensor, params: TensorDictBase | None = None
    ) -> torch.Tensor:
        """``M(o_m, a)`` for every action: ``(*B, A, obs_dim)`` -> ``(*B, A, U)`` (unmasked).

        The head is linear, so the mean over quantiles is the head with its weights averaged
        over the quantiles: ``U`` outputs instead of ``U * N``.
        """
        params = self.mlp.params if params is None else params
        hidden, batch_shape = self.hidden(observation, params)
        return self._to_batch_major(self._means(hidden, *self._head(params)), batch_shape)

    @staticmethod
    def _means(hidden: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        """``(A, B', H)`` and the head (:meth:`_head`) -> ``M`` ``(A, B', U)``."""
        return torch.baddbmm(bias.mean(-1).unsqueeze(1), hidden, weight.mean(-2).transpose(1, 2))

    def greedy_quantiles(
        self,
        observation: torch.Tensor,
        action_mask: torch.Tensor | None = None,
        params: TensorDictBase | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Greedy allowed action ``argmax_a M(o_m, a)`` and its quantiles, from one body pass.

        Args:
            observation: ``(*B, A, obs_dim)``.
            action_mask: bool ``(*B, A, U)``, True = allowed; all allowed when ``None``.
            params: as in :meth:`forward`.

        Returns:
            ``action`` ``(*B, A)`` int64 and its quantiles ``(*B, A, N)``.
        """
        params = self.mlp.params if params is None else params
        hidden, batch_shape = self.hidden(observation, params)
        weight, bias = self._head(params)  # formed once: the means and the gather share it
        means = self._means(hidden, weight, bias)  # (A, B', U)
        if action_mask is not None:
            mask = self._to_agent_major(action_mask, 1)
            means = torch.where(mask, means, torch.finfo(means.dtype).min)
        action = means.max(-1).indices  # (A, B'): argmax (first maximum), faster on CPU
        quantiles = _GatheredHead.apply(hidden, weight, bias, action)
        return (
            self._to_batch_major(action, batch_shape),
            self._to_batch_major(quantiles, batch_shape),
        )


class MaskedQuantileMean(nn.Module):
    """Expected value of each action, ``M(o_m, a) = 1/N sum_i Z(o_m, a, tau_i)`` (after eq. 17).

    Disallowed actions get ``torch.finfo(dtype).min``, the same finite fill
    :class:`~torchrl.modules.QValueModule` uses, so an argmax never selects them.

    Shapes:
        ``action_quantiles`` ``(*B, A, U, N)``, ``action_mask`` ``(*B, A, U)`` bool (``True`` =
        allowed; optional) -> ``(*B, A, U)``.
    """

    def forward(
        self, action_quantiles: torch.Tensor, action_mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        action_value = action_quantiles.mean(-1)
        if action_mask is None:
            return action_value
        return action_value.masked_fill(~action_mask, torch.finfo(action_value.dtype).min)


class ZDRLActor(NamedTuple):
    """What :func:`make_zdrl_actor` returns.

    Attributes:
        value_network: writes ``(group, "action_quantiles")`` ``(*B, A, U, N)`` and the masked
            mean ``(group, "action_value")`` ``(*B, A, U)``; give it to
            :class:`~uavtrack_rl.objectives.ZDRLLoss`, or call it for the quantiles (analysis).
        policy: greedy over allowed actions by ``M(o_m, a)``; writes ``(group, "action")``
            ``(*B, A)`` and ``(group, "chosen_action_value")`` ``(*B, A, 1)``. By default
            :class:`~uavtrack_rl.modules.MaskedGreedyHead` on the quantile-averaged head
            (:meth:`QuantileAgentNet.linear_head`, only the allowed of its ``U`` outputs, as the
            loss's target argmax); with ``action_quantiles=True`` ``value_network`` (the full
            ``U x N`` head) + TorchRL's :class:`~torchrl.modules.QValueModule`, which also writes
            ``(group, "action_quantiles")`` and the masked means ``(group, "action_value")``.
        exploration_policy: by default a :class:`~uavtrack_rl.modules.GreedyWhereNotExploring`
            (the coins first, the head where they say greedy; writes ``(group, "action")`` only),
            with ``action_quantiles=True`` ``policy`` + the exploration module; either way
            :class:`~uavtrack_rl.modules.MaskedEGreedyModule` is its last module (call
            ``exploration_policy[-1].step(frames)`` to anneal epsilon). Random actions are drawn
            uniformly among the allowed ones, one coin per agent.
    """

    value_network: TensorDictSequential
    policy: TensorDictSequential
    exploration_policy: TensorDictSequential


def make_zdrl_actor(
    obs_dim: int,
    n_agents: int,
    n_actions: int,
    n_quantiles: int,
    action_spec_composite: Composite,
    *,
    eps_init: float = 1.0,
    eps_end: float = 0.05,
    annealing_num_steps: int = 1000,
    depth: int = 2,
    num_cells: int | Sequence[int] = 64,
    activation_class: type[nn.Module] = nn.ReLU,
    group: str = "agents",
    observation_key: NestedKey | None = None,
    action_mask_key: NestedKey | None = None,
    action_quantiles: bool = False,
    device: torch.device | str | None = None,
) -> ZDRLActor:
    """Builds the ZD-RL value network, its greedy policy and its epsilon-greedy policy.

    Args:
        obs_dim: per-agent observation size.
        n_agents: number of agents ``A``.
        n_actions: padded action count ``U``.
        n_quantiles: number of quantiles ``N``.
        action_spec_composite: a Composite holding ``(group, "action")`` (Categorical over ``U``),
            whose group entry has shape ``(..., A)``; e.g. the env's ``full_action_spec`` or
            :func:`~uavtrack_rl.modules.make_agents_action_spec`.

    Keyword Args:
        eps_init, eps_end, annealing_num_steps: the linear epsilon schedule of
            :class:`~torchrl.modules.EGreedyModule` (one ``step`` per frame by default).
        depth, num_cells, activation_class: the per-agent MLP (paper Table III: 2 x 64).
        group: agent group name.
        observation_key: defaults to ``(group, "observation")``.
        action_mask_key: defaults to ``(group, "action_mask")`` (bool ``(*B, A, U)``, True =
            allowed). Masked in the mean, in the greedy argmax and in the random draws.
        action_quantiles: ``False`` (default): the policies take ``M(o_m, a)`` from the
            quantile-averaged head (:meth:`QuantileAgentNet.action_means`, ``U`` outputs per
            agent); ``True``: from the full ``U x N`` head, and they also write
            ``(group, "action_quantiles")`` (for analysis). The same mean up to float32 rounding
            (the sums over quantiles and hidden units run in another order; about 1e-6 of the
            means' magnitude), so the same greedy action except where two allowed actions'
            means tie to that precision.
        device: parameter device.

    Returns:
        :class:`ZDRLActor` ``(value_network, policy, exploration_policy)``.

    Examples:
        >>> from uavtrack_rl.modules import make_agents_action_spec
        >>> spec = make_agents_action_spec(n_agents=5, n_actions=100)
        >>> actor = make_zdrl_actor(6, 5, 100, 8, spec)
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"agents": TensorDict({
        ...     "observation": torch.zeros(4, 5, 6),
        ...     "action_mask": torch.ones(4, 5, 100, dtype=torch.bool)}, [4, 5])}, [4])
        >>> actor.exploration_policy(td)["agents", "action"].shape
        torch.Size([4, 5])
    """
    if observation_key is None:
        observation_key = (group, "observation")
    if action_mask_key is None:
        action_mask_key = (group, "action_mask")
    quantiles_key = (group, "action_quantiles")
    action_value_key = (group, "action_value")
    action_key = (group, "action")
    if action_key not in action_spec_composite.keys(True, True):
        raise KeyError(
            f"action_spec_composite must hold {action_key!r}; it has "
            f"{list(action_spec_composite.keys(True, True))}."
        )

    net = QuantileAgentNet(
        obs_dim,
        n_agents,
        n_actions,
        n_quantiles,
        depth=depth,
        num_cells=num_cells,
        activation_class=activation_class,
        device=device,
    )
    value_network = TensorDictSequential(
        TensorDictModule(net, in_keys=[observation_key], out_keys=[quantiles_key]),
        TensorDictModule(
            MaskedQuantileMean(),
            in_keys=[quantiles_key, action_mask_key],
            out_keys=[action_value_key],
        ),
    )
    policy, exploration_policy = make_q_policies(
        value_network, action_spec_composite, eps_init=eps_init, eps_end=eps_end,
        annealing_num_steps=annealing_num_steps, group=group, action_mask_key=action_mask_key,
        greedy_net=None if action_quantiles else net, observation_key=observation_key, device=device)
    return ZDRLActor(value_network, policy, exploration_policy)
