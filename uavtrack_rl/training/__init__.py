"""Trainer loop, evaluation, checkpoints and logging."""

from uavtrack_rl.training.evaluation import evaluate, trajectory_figure
from uavtrack_rl.training.entry import run
from uavtrack_rl.training.trainer import CHECKPOINT, RESULTS, Trainer

__all__ = ["Trainer", "run", "evaluate", "trajectory_figure", "CHECKPOINT", "RESULTS"]
