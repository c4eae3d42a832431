"""Method registry: one builder per algorithm, and the scripted reference policies."""

from uavtrack_rl.algorithms.registry import ALGORITHMS, Algorithm, build_algorithm
from uavtrack_rl.algorithms.scripted import (
    PlannerPolicy,
    PursuitPolicy,
    RandomPolicy,
    SuggestedMovePolicy,
    estimate_planner,
)

__all__ = ["ALGORITHMS", "Algorithm", "build_algorithm", "PlannerPolicy", "PursuitPolicy", "RandomPolicy",
           "SuggestedMovePolicy", "estimate_planner"]
