"""The scalar a loss module's output is trained on, shared by the trainer, the teacher term and the benchmarks."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase


def total_loss(out: TensorDictBase) -> torch.Tensor:
    """``out["loss"]`` when the loss writes one (ZD-RL, QTRAN, TorchRL's ``QMixerLoss`` / ``DQNLoss``),
    else the sum of its ``loss_*`` terms (TorchRL's ``ClipPPOLoss``)."""
    if "loss" in out.keys():
        return out["loss"]
    return sum(value for key, value in out.items() if key.startswith("loss_"))
