"""Per-agent quantile networks and the ZD-RL policies built on them (paper section III-A).

Agent ``m`` owns a network ``Z_{omega_m}(o_m, a, tau_i)`` that returns, for every action ``a`` of
its (padded) action set, the values of ``N`` quantiles of its return distribution at the fixed
fractions ``tau_1..tau_N`` (eq. 15). The paper feeds ``tau_i`` to the network as an input; with a
fixed grid a ``U x N`` output head is the equivalent, cheaper form (ALGORITHMS.md 1, **[D]**).

Shapes: ``B`` batch (any number of leading dims), ``A`` agents, ``U`` padded actions, ``N``
quantiles, ``obs_dim`` per-agent observation size.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Categorical, Composite
from torchrl.modules import EGreedyModule, MultiAgentMLP, QValueModule

__all__ = [
    "QuantileAgentNet",
    "MaskedQuantileMean",
    "ZDRLActor",
    "make_agents_action_spec",
    "make_zdrl_actor",
]


class QuantileAgentNet(nn.Module):
    """Per-agent quantile networks, one set of weights per agent, evaluated in one batched call.

    Wraps TorchRL's :class:`~torchrl.modules.MultiAgentMLP` (``centralized=False``,
    ``share_params=False``): agent ``m`` sees only its own observation ``o_m`` and owns its
    parameters ``omega_m`` (the paper's Algorithm 1 trains one DNN per UAV).

    Args:
        obs_dim: size of one agent's observation vector.
        n_agents: number of agents ``A``.
        n_actions: number of (padded) actions ``U`` per agent.
        n_quantiles: number of quantile fractions ``N``.

    Keyword Args:
        depth: number of hidden layers (paper Table III: 2).
        num_cells: neurons per hidden layer (paper Table III: 64).
        activation_class: hidden activation.
        device: where the parameters live.

    Shapes:
        ``observation`` ``(*B, A, obs_dim)`` -> quantile values ``(*B, A, U, N)``, with
        ``out[..., m, a, i] = Z_{omega_m}(o_m, a, tau_i)``.

    Examples:
        >>> net = QuantileAgentNet(obs_dim=6, n_agents=5, n_actions=100, n_quantiles=8)
        >>> net(torch.zeros(32, 5, 6)).shape
        torch.Size([32, 5, 100, 8])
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
        self.mlp = MultiAgentMLP(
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

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """``(*B, A, obs_dim)`` -> ``(*B, A, U, N)`` quantile values."""
        # the head is laid out action-major, so the reshape is a free view
        return self.mlp(observation).unflatten(-1, (self.n_actions, self.n_quantiles))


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
            :class:`~uavtrack_rl.objectives.ZDRLLoss`.
        policy: ``value_network`` + :class:`~torchrl.modules.QValueModule`: greedy over allowed
            actions, writes ``(group, "action")`` ``(*B, A)`` and ``(group, "chosen_action_value")``.
        exploration_policy: ``policy`` + :class:`~torchrl.modules.EGreedyModule` (its last
            module; call ``exploration_policy[-1].step(frames)`` to anneal epsilon). Random
            actions are drawn among the allowed ones, one coin per agent.
    """

    value_network: TensorDictSequential
    policy: TensorDictSequential
    exploration_policy: TensorDictSequential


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
    agent, not one per scenario (ALGORITHMS.md 5).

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
            :func:`make_agents_action_spec`.

    Keyword Args:
        eps_init, eps_end, annealing_num_steps: the linear epsilon schedule of
            :class:`~torchrl.modules.EGreedyModule` (one ``step`` per frame by default).
        depth, num_cells, activation_class: the per-agent MLP (paper Table III: 2 x 64).
        group: agent group name.
        observation_key: defaults to ``(group, "observation")``.
        action_mask_key: defaults to ``(group, "action_mask")`` (bool ``(*B, A, U)``, True =
            allowed). Masked in the mean, in the greedy argmax and in the random draws.
        device: parameter device.

    Returns:
        :class:`ZDRLActor` ``(value_network, policy, exploration_policy)``.

    Examples:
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

    value_network = TensorDictSequential(
        TensorDictModule(
            QuantileAgentNet(
                obs_dim,
                n_agents,
                n_actions,
                n_quantiles,
                depth=depth,
                num_cells=num_cells,
                activation_class=activation_class,
                device=device,
            ),
            in_keys=[observation_key],
            out_keys=[quantiles_key],
        ),
        TensorDictModule(
            MaskedQuantileMean(),
            in_keys=[quantiles_key, action_mask_key],
            out_keys=[action_value_key],
        ),
    )
    policy = TensorDictSequential(
        value_network,
        QValueModule(
            action_value_key=action_value_key,
            action_mask_key=action_mask_key,
            out_keys=[action_key, action_value_key, (group, "chosen_action_value")],
            spec=action_spec_composite,
            action_space="categorical",
        ),
    )
    exploration_policy = TensorDictSequential(
        policy,
        EGreedyModule(
            # a private copy: EGreedyModule writes the current mask into its spec
            spec=action_spec_composite.clone(),
            eps_init=eps_init,
            eps_end=eps_end,
            annealing_num_steps=annealing_num_steps,
            action_key=action_key,
            action_mask_key=action_mask_key,
            device=device,
        ),
    )
    return ZDRLActor(value_network, policy, exploration_policy)
