"""Losses: ZD-RL (docs/methods.md §1), QTRAN-base (docs/methods.md §2) and a teacher's large-margin term (docs/methods.md §6)."""

from uavtrack_rl.objectives._terms import total_loss
from uavtrack_rl.objectives.qtran import QTranLoss
from uavtrack_rl.objectives.teacher import TeacherMarginLoss, large_margin_loss, online_action_values
from uavtrack_rl.objectives.zdrl import TAU_GRIDS, ZDRLLoss, quantile_fractions, quantile_huber_loss

__all__ = ["TAU_GRIDS", "QTranLoss", "TeacherMarginLoss", "ZDRLLoss", "large_margin_loss", "online_action_values",
           "quantile_fractions", "quantile_huber_loss", "total_loss"]
