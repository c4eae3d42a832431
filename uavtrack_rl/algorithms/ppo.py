"""MAPPO and IPPO from TorchRL's multi-agent PPO pieces (docs/methods.md §2).

Assembled as TorchRL's ``sota-implementations/multiagent/mappo_ippo.py`` assembles them, with the
action mask honoured everywhere:

- actor: ``MultiAgentMLP(centralized=False, share_params=False)`` (separate weights per UAV) ->
  ``("agents", "logits")`` ``(E, A, U)``; ``ProbabilisticActor`` over TorchRL's
  ``MaskedCategorical`` reading ``("agents", "action_mask")``, so neither sampling, the mode used
  for greedy evaluation, the log-probabilities nor the entropy ever see a padded action;
- critic: ``MultiAgentMLP(centralized=True)`` (MAPPO: each agent's value sees every observation)
  or ``centralized=False`` (IPPO), one value per agent ``("agents", "state_value")`` ``(E, A, 1)``;
- ``ClipPPOLoss`` (clip, entropy bonus, normalised advantages) with TorchRL's ``GAE`` as its value
  estimator, its keys set to the ``agents`` group; per-agent done flags are added to each batch.
"""

from __future__ import annotations

from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MaskedCategorical, MultiAgentMLP, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from uavtrack_rl.algorithms.configs import MAPPOConfig

GROUP = "agents"
OBS, MASK, ACTION = (GROUP, "observation"), (GROUP, "action_mask"), (GROUP, "action")
LOGITS, LOG_PROB, VALUE = (GROUP, "logits"), (GROUP, "action_log_prob"), (GROUP, "state_value")


def make_masked_actor(env, cfg: MAPPOConfig) -> ProbabilisticActor:
    """Per-UAV logits -> ``MaskedCategorical`` (mask from the env) -> ``("agents", "action")``."""
    logits = MultiAgentMLP(n_agent_inputs=env.obs_dim, n_agent_outputs=env.n_actions, n_agents=env.n_agents,
                           centralized=False, share_params=False, depth=cfg.hidden_layers,
                           num_cells=cfg.hidden_units, activation_class=nn.Tanh, device=env.device)
    module = TensorDictModule(logits, in_keys=[OBS], out_keys=[LOGITS])
    return ProbabilisticActor(module, in_keys={"logits": LOGITS, "mask": MASK}, out_keys=[ACTION],
                              distribution_class=MaskedCategorical, return_log_prob=True,
                              log_prob_key=LOG_PROB, spec=env.full_action_spec[ACTION])


def make_critic(env, cfg: MAPPOConfig) -> ValueOperator:
    """One value per UAV; ``algo.centralized_critic`` = MAPPO (True) or IPPO (False)."""
    net = MultiAgentMLP(n_agent_inputs=env.obs_dim, n_agent_outputs=1, n_agents=env.n_agents,
                        centralized=cfg.centralized_critic, share_params=False, depth=cfg.hidden_layers,
                        num_cells=cfg.hidden_units, activation_class=nn.Tanh, device=env.device)
    return ValueOperator(net, in_keys=[OBS], out_keys=[VALUE])


def make_ppo_loss(actor: ProbabilisticActor, critic: ValueOperator, cfg: MAPPOConfig) -> ClipPPOLoss:
    """``ClipPPOLoss`` on the ``agents`` group with ``GAE(gamma, lambda)`` as its value estimator."""
    loss = ClipPPOLoss(actor, critic, clip_epsilon=cfg.clip_epsilon, entropy_bonus=cfg.entropy_coef > 0,
                       entropy_coeff=cfg.entropy_coef, critic_coeff=cfg.critic_coef,
                       loss_critic_type=cfg.td_loss, normalize_advantage=True,
                       normalize_advantage_exclude_dims=(-2,))  # per-agent advantage statistics
    loss.set_keys(reward=(GROUP, "reward"), action=ACTION, sample_log_prob=LOG_PROB, value=VALUE,
                  done=(GROUP, "done"), terminated=(GROUP, "terminated"),
                  advantage=(GROUP, "advantage"), value_target=(GROUP, "value_target"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=cfg.gamma, lmbda=cfg.gae_lambda)
    return loss


__all__ = ["make_masked_actor", "make_critic", "make_ppo_loss"]
