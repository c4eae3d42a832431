"""Losses: ZD-RL (ALGORITHMS.md 1) and QTRAN-base (ALGORITHMS.md 2)."""

from uavtrack_rl.objectives.qtran import QTranLoss
from uavtrack_rl.objectives.zdrl import TAU_GRIDS, ZDRLLoss, quantile_fractions, quantile_huber_loss

__all__ = ["TAU_GRIDS", "QTranLoss", "ZDRLLoss", "quantile_fractions", "quantile_huber_loss"]
