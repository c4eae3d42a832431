"""Losses: ZD-RL (ALGORITHMS.md 1)."""

from uavtrack_rl.objectives.zdrl import TAU_GRIDS, ZDRLLoss, quantile_fractions, quantile_huber_loss

__all__ = ["TAU_GRIDS", "ZDRLLoss", "quantile_fractions", "quantile_huber_loss"]
