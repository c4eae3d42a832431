"""Masked epsilon-greedy exploration at the cost of an argmax (docs/methods.md §7, docs/performance.md).

TorchRL's :class:`~torchrl.modules.EGreedyModule` draws its random actions with the action spec's
``rand()``, which for a masked :class:`~torchrl.data.Categorical` spec is a ``torch.multinomial``
over the float mask: a multinomial per row, the dominant cost of a collection step with 4096
scenarios x 5 agents x 100 actions. :class:`MaskedEGreedyModule` keeps EGreedyModule's API and
behaviour (the same constructor, per-agent coins, ``eps`` buffers and their ``state_dict`` keys,
the same annealing trajectory bit for bit, ``ExplorationType`` handling) and replaces the random
branch by :func:`masked_uniform_sample`: the ``k``-th allowed action with ``k = floor(u n_allowed)``,
``u ~ U[0, 1)``, i.e. exactly uniform over each row's allowed actions, found with one ``nonzero``
over the mask's distinct rows instead of a multinomial per row.

Nothing here is specific to this project; it is written so that it could be offered to TorchRL.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Binary, Categorical, Composite, MultiCategorical, TensorSpec
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import EGreedyModule

__all__ = ["MaskedEGreedyModule", "distinct_rows", "masked_uniform_sample"]


def distinct_rows(mask: torch.Tensor) -> torch.Tensor:
    """``mask`` with every broadcast (stride-0) batch dim narrowed to size 1: the rows that differ.

    A constant mask expanded over the scenarios (``(A, U)`` -> ``(E, A, U)``) gives ``(1, A, U)``.
    """
    for dim in range(mask.ndim - 1):
        if mask.stride(dim) == 0 and mask.shape[dim] > 1:
            mask = mask.narrow(dim, 0, 1)
    return mask


def masked_uniform_sample(
    mask: torch.Tensor,
    batch_shape: torch.Size | tuple[int, ...] | None = None,
    *,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """One index per row drawn uniformly among the row's allowed (``True``) entries.

    With ``n`` the number of allowed entries of a row and ``u ~ U[0, 1)`` (float64), the draw is the
    ``k``-th allowed entry (in index order), ``k = floor(u n)``: every allowed entry has probability
    ``1 / n`` (up to the 2^-53 granularity of ``u``), a masked one probability 0. The allowed
    positions come from one ``nonzero`` over the mask's distinct rows (a mask broadcast over batch
    dims, e.g. a constant mask expanded over the scenarios, is read once), so the cost is that of
    the ``nonzero`` plus a gather per row, instead of a multinomial per row.

    Args:
        mask: bool ``(*M, U)``; ``True`` = allowed. Broadcastable to ``(*batch_shape, U)``.
        batch_shape: the shape of the draw; ``mask.shape[:-1]`` when ``None``.

    Keyword Args:
        generator: random source of ``u``; the global one when ``None``.

    Returns:
        int64 ``(*batch_shape,)`` indices into the last dim of ``mask``.

    Raises:
        ValueError: a row allows no entry (the draw would be undefined).

    Examples:
        >>> mask = torch.tensor([[True, False, True, False], [False, False, False, True]])
        >>> draws = masked_uniform_sample(mask, (1000, 2))
        >>> sorted(draws[:, 0].unique().tolist()), draws[:, 1].unique().tolist()
        ([0, 2], [3])
    """
    if mask.dtype != torch.bool:
        raise ValueError(f"masked_uniform_sample expects a bool mask, got {mask.dtype}.")
    batch_shape = torch.Size(mask.shape[:-1] if batch_shape is None else batch_shape)
    n_actions = mask.shape[-1]
    mask = distinct_rows(mask.expand(*batch_shape, n_actions))
    distinct_shape = mask.shape[:-1]
    n_rows = distinct_shape.numel()
    device = mask.device
    # flat positions of the allowed entries, ascending, so row r's lie in [r U, (r + 1) U)
    allowed = mask.reshape(-1).nonzero().squeeze(-1)
    bounds = torch.searchsorted(allowed, torch.arange(n_rows + 1, device=device) * n_actions)
    first, count = bounds[:-1], bounds[1:] - bounds[:-1]  # (rows,): where each row's list starts, its length
    if bool((count == 0).any()):
        raise ValueError("masked_uniform_sample: a row of the mask allows no entry.")
    row = torch.arange(n_rows, device=device).view(distinct_shape).expand(batch_shape)
    u = torch.rand(batch_shape, dtype=torch.float64, device=device, generator=generator)
    n_allowed = count[row]
    k = (u * n_allowed).long().clamp_max_(n_allowed - 1)  # floor(u n); the clamp guards rounding only
    return allowed[first[row] + k] - row * n_actions


class MaskedEGreedyModule(EGreedyModule):
    """:class:`~torchrl.modules.EGreedyModule` whose random actions cost a gather, not a multinomial.

    Same constructor, buffers (``eps_init``, ``eps_end``, ``eps``: a checkpoint of either module
    loads into the other), per-element coins over the action's parent tensordict (one per agent
    for a ``(E, A)`` group), linear annealing and ``ExplorationType`` handling (acts under
    ``RANDOM`` or no exploration type, passes the greedy action through under ``DETERMINISTIC``,
    ``MODE`` or ``MEAN``). For a :class:`~torchrl.data.Categorical` action spec the random action
    is drawn with :func:`masked_uniform_sample` (uniform over the allowed actions given by
    ``action_mask_key``, else by the spec's own mask, else over all ``n``); other specs (one-hot,
    multi-categorical, continuous) are sampled by EGreedyModule's own ``spec.rand()``.

    Unlike EGreedyModule, the spec's mask is never written to (the mask is read from the input).

    :meth:`step` follows EGreedyModule's trajectory exactly (``eps <- max(eps_end, eps - delta)``
    once per frame in ``eps``'s float32), as a scalar loop that stops once ``eps_end`` is reached
    instead of a loop of tensor ops per frame.

    Args:
        spec: the action spec (or a Composite holding ``action_key``).
        eps_init: initial epsilon.
        eps_end: final epsilon.
        annealing_num_steps: frames over which epsilon decays linearly to ``eps_end``.

    Keyword Args:
        action_key: where the greedy action is read and the explored action written.
        action_mask_key: bool mask ``(*B, U)`` of the allowed actions, ``True`` = allowed.
        device: device of the buffers.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Categorical
        >>> mask = torch.tensor([True, True, False, False]).expand(8, 4)
        >>> explore = MaskedEGreedyModule(Categorical(4, shape=(8,)), eps_init=1.0, eps_end=1.0,
        ...                               action_mask_key="action_mask")
        >>> td = TensorDict(action=torch.zeros(8, dtype=torch.long), action_mask=mask, batch_size=[8])
        >>> bool((explore(td)["action"] < 2).all())
        True
    """

    def __init__(
        self,
        spec: TensorSpec,
        eps_init: float = 1.0,
        eps_end: float = 0.1,
        annealing_num_steps: int = 1000,
        *,
        action_key: NestedKey | None = "action",
        action_mask_key: NestedKey | None = None,
        device: torch.device | None = None,
    ) -> None:
        super().__init__(spec, eps_init, eps_end, annealing_num_steps, action_key=action_key,
                         action_mask_key=action_mask_key, device=device)

    def step(self, frames: int = 1) -> None:
        """``frames`` steps of EGreedyModule's decay ``eps <- max(eps_end, eps - delta)``.

        ``delta = (eps_init - eps_end) / annealing_num_steps`` is computed with the same tensor
        expression as EGreedyModule; the recurrence runs on NumPy scalars of the same dtypes, so
        every intermediate value, and the result, equals EGreedyModule's bit for bit.
        """
        delta = (self.eps_init - self.eps_end) / self.annealing_num_steps
        work_dtype = torch.promote_types(torch.promote_types(self.eps.dtype, delta.dtype), self.eps_end.dtype)
        as_np = {torch.float16: np.float16, torch.float32: np.float32, torch.float64: np.float64}
        to_work, to_eps = as_np[work_dtype], as_np[self.eps.dtype]
        eps_end, delta_np = to_work(self.eps_end.item()), to_work(delta.item())
        eps = to_eps(self.eps.item())
        for _ in range(frames):
            new = to_eps(max(eps_end, to_work(eps) - delta_np))
            if new == eps:  # a fixed point (eps_end, or delta too small to move eps): no-op from here
                break
            eps = new
        self.eps.data.fill_(float(eps))

    def _categorical_spec(self) -> Categorical | None:
        spec = self.spec
        if isinstance(spec, Composite):
            spec = spec[self.action_key]
        if type(spec) is not Categorical or isinstance(spec, (Binary, MultiCategorical)):
            return None
        if getattr(spec, "_undefined_n", False):
            return None
        return spec

    def _action_parent(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, NestedKey]:
        """The tensordict holding the action (its batch shape is the coins' shape) and its key there."""
        if isinstance(self.action_key, tuple) and len(self.action_key) > 1:
            return tensordict.get(self.action_key[:-1]), self.action_key[-1]
        return tensordict, self.action_key

    def draw(self, tensordict: TensorDictBase, action_shape: torch.Size) -> tuple[torch.Tensor, torch.Tensor]:
        """The coins and the random actions of one step, drawn before (and independently of) the
        greedy action: ``explore`` bool (one coin per element of the action's parent tensordict, per
        agent, broadcast right to ``action_shape``; True = take the random action) and ``random``
        int64 ``action_shape``, uniform over the allowed actions. The coins are drawn first, then the
        random actions, from the global generator, as :meth:`forward` does.

        Only for a :class:`~torchrl.data.Categorical` action spec (:meth:`is_categorical`).
        """
        spec = self._categorical_spec()
        if spec is None:
            raise TypeError("MaskedEGreedyModule.draw needs a Categorical action spec.")
        parent, _ = self._action_parent(tensordict)
        device = self.eps.device
        coins = torch.rand(parent.shape, device=device) < self.eps
        explore = coins.view(*coins.shape, *([1] * (len(action_shape) - coins.ndim))).expand(action_shape)
        n = int(spec.space.n)
        if self.action_mask_key is not None:
            mask = tensordict.get(self.action_mask_key, None)
            if mask is None:
                raise KeyError(f"Action mask key {self.action_mask_key} not found in {tensordict}.")
        else:
            mask = spec.mask
        if mask is None:
            return explore, torch.randint(n, action_shape, device=device)
        if mask.shape[-1] != n:
            raise ValueError(f"The action mask's last dim ({mask.shape[-1]}) must equal the spec's n={n}.")
        return explore, masked_uniform_sample(mask, action_shape)

    def is_categorical(self) -> bool:
        """Whether the random actions come from :meth:`draw` (a Categorical spec) rather than ``spec.rand()``."""
        return self._categorical_spec() is not None

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return tensordict
        if not self.is_categorical():
            return super().forward(tensordict)
        action_tensordict, action_key = self._action_parent(tensordict)
        action = action_tensordict.get(action_key)
        if action.device != self.eps.device:
            raise RuntimeError(
                f"Expected action and e-greedy module to be on the same device, got {action.device=} "
                f"and e-greedy device={self.eps.device}."
            )
        explore, random = self.draw(tensordict, action.shape)
        action_tensordict.set(action_key, torch.where(explore, random.to(action.dtype), action))
        return tensordict
