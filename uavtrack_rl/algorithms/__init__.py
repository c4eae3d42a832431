"""Method registry: one builder and one config schema per algorithm, and the scripted reference policies.

The config schemas (:mod:`uavtrack_rl.algorithms.configs`) import nothing of the package, so
:mod:`uavtrack_rl.config` uses them without importing the registry; the names below are loaded
from their modules on first use.
"""

from importlib import import_module

_EXPORTS = {
    "ALGORITHMS": "registry", "Algorithm": "registry", "Method": "registry", "build_algorithm": "registry",
    "PlannerPolicy": "scripted", "PursuitPolicy": "scripted", "RandomPolicy": "scripted",
    "SuggestedMovePolicy": "scripted", "estimate_planner": "scripted", "FixedMovePolicy": "scripted",
    "METHOD_CONFIGS": "configs", "AlgoConfig": "configs", "method_config": "configs",
}


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f"{__name__}.{_EXPORTS[name]}"), name)


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])


__all__ = sorted(_EXPORTS)
