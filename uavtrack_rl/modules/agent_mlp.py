"""TorchRL's ``MultiAgentMLP`` evaluated without ``vmap``: one batched matmul per layer.

``MultiAgentMLP(centralized=False, share_params=False)`` keeps one parameter set per agent, stacked
along a leading agent dim (``params["0"]["weight"]`` is ``(A, out, in)``), and evaluates it with
``torch.vmap`` over a functional call. For this project's small per-agent MLPs (6 -> 64 -> 64 -> U)
vmap's per-call overhead costs about as much as the arithmetic at 256 scenarios. The same stacked
parameters evaluated with one ``torch.baddbmm`` per linear layer give the same output (bit for bit
on this project's CPU build; the test compares them) at half the time there.

Shapes: ``B`` batch (any number of leading dims), ``A`` agents, ``B' = prod(B)``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.modules import MultiAgentMLP

__all__ = ["StackedMultiAgentMLP"]


class StackedMultiAgentMLP(MultiAgentMLP):
    """:class:`~torchrl.modules.MultiAgentMLP` whose decentralised, unshared form runs as batched matmuls.

    Same constructor, parameters and ``state_dict`` as ``MultiAgentMLP``. With
    ``centralized=False``, ``share_params=False``, ``agent_dim=-2`` and a network of ``Linear``
    layers and parameter-free activations, :meth:`forward` evaluates layer ``l`` for all agents as
    ``h_{l+1} = act(b_l + h_l W_l^T)`` with one ``baddbmm`` over the agent-major ``(A, B', .)``
    activations; any other configuration falls back to ``MultiAgentMLP.forward`` (``vmap``).

    Every method takes optional ``params`` laid out as ``self.params`` (e.g. a target network's
    copy); ``None`` means the module's own.

    Examples:
        >>> mlp = StackedMultiAgentMLP(n_agent_inputs=6, n_agent_outputs=100, n_agents=5,
        ...                            centralized=False, share_params=False, depth=2, num_cells=64)
        >>> obs = torch.randn(32, 5, 6)
        >>> torch.allclose(mlp(obs), MultiAgentMLP.forward(mlp, obs))
        True
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        # layer plan of the per-agent MLP: ("linear", params key) or ("act", module); None = vmap only
        plan: list[tuple[str, str | nn.Module]] | None = []
        for index, layer in enumerate(self._empty_net):
            if isinstance(layer, nn.Linear):
                plan.append(("linear", str(index)))
            elif next(layer.parameters(), None) is None and next(layer.buffers(), None) is None:
                plan.append(("act", layer))
            else:
                plan = None
                break
        if plan is not None and (self.centralized or self.share_params or plan[-1][0] != "linear"
                                 or self.agent_dim not in (-2, None)):
            plan = None
        self._plan = plan

    @property
    def stacked(self) -> bool:
        """Whether :meth:`forward` runs as batched matmuls (else ``MultiAgentMLP``'s vmap)."""
        return self._plan is not None

    @property
    def head_key(self) -> str:
        """Key of the last ``Linear`` layer in ``self.params``."""
        if self._plan is None:
            raise TypeError("StackedMultiAgentMLP: only Linear + activation networks have a stacked head.")
        return self._plan[-1][1]

    def hidden(
        self, observation: torch.Tensor, params: TensorDictBase | None = None
    ) -> tuple[torch.Tensor, torch.Size]:
        """Last hidden layer, agent-major ``(A, B', H)``, and the batch shape ``*B``.

        ``observation`` ``(*B, A, n_agent_inputs)``.
        """
        if self._plan is None:
            raise TypeError("StackedMultiAgentMLP.hidden needs a decentralised, unshared Linear MLP.")
        params = self.params if params is None else params
        if observation.shape[-2:] != (self.n_agents, self.n_agent_inputs):
            raise ValueError(
                f"StackedMultiAgentMLP expected observations ending with ({self.n_agents}, "
                f"{self.n_agent_inputs}), got {tuple(observation.shape)}."
            )
        batch_shape = observation.shape[:-2]
        x = observation.reshape(-1, self.n_agents, self.n_agent_inputs).transpose(0, 1)
        for kind, item in self._plan[:-1]:
            if kind == "linear":
                layer = params[item]
                x = torch.baddbmm(layer["bias"].unsqueeze(1), x, layer["weight"].transpose(1, 2))
            elif isinstance(item, nn.ReLU):  # in place on the fresh baddbmm output: the same values, no copy
                x = x.relu_()
            else:
                x = item(x)
        return x, batch_shape

    def linear_head(self, params: TensorDictBase | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The last layer's weight ``(A, n_agent_outputs, H)`` and bias ``(A, n_agent_outputs)``."""
        head = (self.params if params is None else params)[self.head_key]
        return head["weight"], head["bias"]

    def to_batch_major(self, x: torch.Tensor, batch_shape: torch.Size) -> torch.Tensor:
        """``(A, B', *F)`` -> ``(*B, A, *F)``."""
        return x.transpose(0, 1).reshape(*batch_shape, self.n_agents, *x.shape[2:])

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        """``(*B, A, n_agent_inputs)`` -> ``(*B, A, n_agent_outputs)``."""
        if self._plan is None or len(inputs) != 1:
            return super().forward(*inputs)
        return self.evaluate(inputs[0])

    def evaluate(self, observation: torch.Tensor, params: TensorDictBase | None = None) -> torch.Tensor:
        """:meth:`forward` with explicit ``params``."""
        params = self.params if params is None else params
        hidden, batch_shape = self.hidden(observation, params)
        head = params[self.head_key]
        out = torch.baddbmm(head["bias"].unsqueeze(1), hidden, head["weight"].transpose(1, 2))
        return self.to_batch_major(out, batch_shape)
