"""Learning modules: per-agent quantile networks, the ZD mixer (docs/methods.md §1), QTRAN's networks (2),
the generic greedy / epsilon-greedy Q policies and masked epsilon-greedy exploration."""

from uavtrack_rl.modules.agent_mlp import StackedMultiAgentMLP
from uavtrack_rl.modules.exploration import MaskedEGreedyModule, masked_uniform_sample
from uavtrack_rl.modules.greedy import FastQValueModule, GreedyWhereNotExploring, MaskedGreedyHead
from uavtrack_rl.modules.q_policies import make_agents_action_spec, make_q_policies, make_q_value_policy
from uavtrack_rl.modules.quantile import MaskedQuantileMean, QuantileAgentNet, ZDRLActor, make_zdrl_actor
from uavtrack_rl.modules.qtran import JointActionValueNet, QTranNetworks, make_qtran_networks
from uavtrack_rl.modules.zd_mixer import MEAN_MIXERS, ZDMixer, make_zd_mixer_module

__all__ = [
    "FastQValueModule",
    "GreedyWhereNotExploring",
    "JointActionValueNet",
    "MEAN_MIXERS",
    "MaskedEGreedyModule",
    "MaskedGreedyHead",
    "MaskedQuantileMean",
    "QTranNetworks",
    "QuantileAgentNet",
    "StackedMultiAgentMLP",
    "ZDMixer",
    "ZDRLActor",
    "make_agents_action_spec",
    "make_q_policies",
    "make_q_value_policy",
    "make_qtran_networks",
    "make_zd_mixer_module",
    "make_zdrl_actor",
    "masked_uniform_sample",
]
