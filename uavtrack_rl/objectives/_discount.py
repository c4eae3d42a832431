"""The bootstrap discount of one-step and n-step transitions, shared by the project's losses."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey


def bootstrap_discount(gamma: torch.Tensor, tensordict: TensorDictBase, steps_key: NestedKey,
                       reward: torch.Tensor) -> torch.Tensor:
    """``gamma``, or ``gamma ** k`` per sample where ``tensordict`` holds ``steps_key`` (``k``, the
    slots to the ``"next"`` observation of an n-step transition: TorchRL's ``MultiStepTransform``
    and value estimators use the same key and rule). Shaped as ``reward``."""
    steps = tensordict.get(steps_key, None)
    if steps is None:
        return gamma
    return gamma ** steps.reshape(reward.shape).to(reward.dtype)
