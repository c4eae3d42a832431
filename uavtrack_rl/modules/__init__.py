"""Learning modules: per-agent quantile networks and the ZD mixer (ALGORITHMS.md 1)."""

from uavtrack_rl.modules.quantile import (
    MaskedQuantileMean,
    QuantileAgentNet,
    ZDRLActor,
    make_agents_action_spec,
    make_q_policies,
    make_zdrl_actor,
)
from uavtrack_rl.modules.zd_mixer import MEAN_MIXERS, ZDMixer, make_zd_mixer_module

__all__ = [
    "MEAN_MIXERS",
    "MaskedQuantileMean",
    "QuantileAgentNet",
    "ZDMixer",
    "ZDRLActor",
    "make_agents_action_spec",
    "make_q_policies",
    "make_zd_mixer_module",
    "make_zdrl_actor",
]
