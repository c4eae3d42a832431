"""The ZD mixer: agents' chosen quantiles -> global Z function (paper eq. 17).

Mean-shape decomposition (DFAC, Sun et al. 2021): each agent's quantiles ``Z_m`` split into their
mean ``M_m = 1/N sum_i Z_m(tau_i)`` and their shape ``Z_m - M_m``; the global quantiles are

    Z_T(tau_i) = mix(M_1, ..., M_A) + sum_m (Z_m(tau_i) - M_m)            (eq. 17)

with ``mix = sum`` in the paper (then ``Z_T = sum_m Z_m``, DFAC's DDN) and, as an extension,
``mix = QMIX`` on the global state (DFAC's DMIX).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.modules.models.multiagent import Mixer, QMixer

__all__ = ["ZDMixer", "make_zd_mixer_module", "MEAN_MIXERS"]

MEAN_MIXERS = ("sum", "qmix")


class ZDMixer(Mixer):
    """Mixes per-agent chosen-action quantiles ``(*B, A, N)`` into global quantiles ``(*B, N)``.

    A TorchRL :class:`~torchrl.modules.models.multiagent.Mixer` whose values carry a quantile
    dimension instead of the base class's trailing singleton, so it overrides :meth:`forward`
    (same calling convention: ``mixer(chosen_action_quantiles)`` or
    ``mixer(chosen_action_quantiles, state)``) and wraps in a
    :class:`~tensordict.nn.TensorDictModule` the same way (see :func:`make_zd_mixer_module`).

    Args:
        n_agents: number of agents ``A``.
        n_quantiles: number of quantiles ``N``.

    Keyword Args:
        mean_mixer: ``"sum"`` (paper eq. 17: ``sum_m M_m``) or ``"qmix"`` (TorchRL's
            :class:`~torchrl.modules.models.multiagent.QMixer` on the global state mixes the means;
            the shapes are still summed).
        state_shape: global state shape (without batch dims); required for ``"qmix"``.
        mixing_embed_dim: QMIX hypernetwork embedding size.
        device: parameter device.

    Shapes:
        ``chosen_action_quantiles`` ``(*B, A, N)``, ``state`` ``(*B, *state_shape)`` ->
        ``(*B, N)``.

    Examples:
        >>> mixer = ZDMixer(n_agents=5, n_quantiles=8)
        >>> z = torch.randn(32, 5, 8)
        >>> torch.allclose(mixer(z), z.sum(-2), atol=1e-6)
        True
    """

    def __init__(
        self,
        n_agents: int,
        n_quantiles: int,
        *,
        mean_mixer: str = "sum",
        state_shape: Sequence[int] | torch.Size | None = None,
        mixing_embed_dim: int = 32,
        device: torch.device | str | None = None,
    ) -> None:
        if mean_mixer not in MEAN_MIXERS:
            raise ValueError(
                f"mean_mixer={mean_mixer!r} is not supported; allowed: {MEAN_MIXERS}."
            )
        needs_state = mean_mixer == "qmix"
        if needs_state and state_shape is None:
            raise ValueError("mean_mixer='qmix' needs state_shape (the global state's shape).")
        state_shape = torch.Size(state_shape if state_shape is not None else ())
        super().__init__(
            n_agents=n_agents, needs_state=needs_state, state_shape=state_shape, device=device
        )
        self.n_quantiles = n_quantiles
        self.mean_mixer = mean_mixer
        self.qmixer = (
            QMixer(
                state_shape=state_shape,
                mixing_embed_dim=mixing_embed_dim,
                n_agents=n_agents,
                device=device,
            )
            if needs_state
            else None
        )

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        """``(chosen_action_quantiles[, state])`` -> global quantiles ``(*B, N)``."""
        if self.needs_state:
            if len(inputs) != 2:
                raise ValueError(
                    f"ZDMixer(mean_mixer='qmix') takes (chosen_action_quantiles, state), "
                    f"got {len(inputs)} inputs."
                )
            chosen_action_quantiles, state = inputs
            if state.shape[len(state.shape) - len(self.state_shape) :] != self.state_shape:
                raise ValueError(
                    f"ZDMixer expected a state ending with shape {tuple(self.state_shape)}, "
                    f"got {tuple(state.shape)}."
                )
        else:
            if len(inputs) != 1:
                raise ValueError(
                    f"ZDMixer(mean_mixer='sum') takes (chosen_action_quantiles,), "
                    f"got {len(inputs)} inputs."
                )
            (chosen_action_quantiles,) = inputs
            state = None
        if chosen_action_quantiles.shape[-2:] != (self.n_agents, self.n_quantiles):
            raise ValueError(
                f"ZDMixer expected chosen_action_quantiles ending with "
                f"(n_agents, n_quantiles)={(self.n_agents, self.n_quantiles)}, "
                f"got {tuple(chosen_action_quantiles.shape)}."
            )
        return self.mix(chosen_action_quantiles, state)

    def mix(self, chosen_action_quantiles: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
        """Eq. 17: ``Z_T = mix_m(M_m) + sum_m (Z_m - M_m)``; ``(*B, A, N)`` -> ``(*B, N)``."""
        agent_mean = chosen_action_quantiles.mean(-1, keepdim=True)  # M_m, (*B, A, 1)
        shape_sum = (chosen_action_quantiles - agent_mean).sum(-2)  # sum_m (Z_m - M_m), (*B, N)
        if self.qmixer is None:
            mean_total = agent_mean.sum(-2)  # sum_m M_m, (*B, 1)
        else:
            # QMixer.mix views its inputs, so they must be contiguous (docs/methods.md §7)
            mean_total = self.qmixer(agent_mean.contiguous(), state.contiguous())  # (*B, 1)
        return mean_total + shape_sum


def make_zd_mixer_module(
    n_agents: int,
    n_quantiles: int,
    *,
    mean_mixer: str = "sum",
    state_shape: Sequence[int] | torch.Size | None = None,
    mixing_embed_dim: int = 32,
    chosen_action_quantiles_key: NestedKey = ("agents", "chosen_action_quantiles"),
    state_key: NestedKey = "state",
    global_quantiles_key: NestedKey = "chosen_action_quantiles",
    device: torch.device | str | None = None,
) -> TensorDictModule:
    """:class:`ZDMixer` wrapped with the keys :class:`~uavtrack_rl.objectives.ZDRLLoss` reads.

    Reads ``chosen_action_quantiles_key`` ``(*B, A, N)`` (and ``state_key`` for ``"qmix"``),
    writes ``global_quantiles_key`` ``(*B, N)``.
    """
    mixer = ZDMixer(
        n_agents,
        n_quantiles,
        mean_mixer=mean_mixer,
        state_shape=state_shape,
        mixing_embed_dim=mixing_embed_dim,
        device=device,
    )
    in_keys = [chosen_action_quantiles_key] + ([state_key] if mixer.needs_state else [])
    return TensorDictModule(mixer, in_keys=in_keys, out_keys=[global_quantiles_key])
