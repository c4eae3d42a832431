"""One small builder per method (docs/methods.md): policy, exploration, loss, target updater.

Library pieces used as they are: TorchRL's ``QValueModule``, ``VDNMixer``, ``QMixer``, ``QMixerLoss``,
``DQNLoss``, ``HardUpdate``/``SoftUpdate``; ``MultiAgentMLP`` and ``EGreedyModule`` with faster
drop-in evaluations (``StackedMultiAgentMLP``, ``MaskedEGreedyModule``; docs/performance.md). This project adds
the ZD-RL quantile networks, the ZD mixer and the ZD-RL loss, QTRAN's networks and
loss (``uavtrack_rl.modules`` / ``uavtrack_rl.objectives``) and the scripted reference policies (``uavtrack_rl.algorithms.scripted``).

:data:`ALGORITHMS` pairs each method's config class (:mod:`uavtrack_rl.algorithms.configs`, whose
``METHOD_CONFIGS`` holds the method names once) with its builder.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import EGreedyModule, MultiAgentMLP
from torchrl.modules.models.multiagent import QMixer, VDNMixer
from torchrl.objectives import DQNLoss, HardUpdate, LossModule, QMixerLoss, SoftUpdate
from torchrl.objectives.utils import TargetNetUpdater

from uavtrack_rl.algorithms.ppo import make_critic, make_masked_actor, make_ppo_loss
from uavtrack_rl.algorithms.scripted import PlannerPolicy, PursuitPolicy, RandomPolicy, estimate_planner
from uavtrack_rl.algorithms.teacher import TeacherLabels
from uavtrack_rl.algorithms.configs import (METHOD_CONFIGS, AlgoConfig, IDQNConfig, IPPOConfig, MAPPOConfig,
                                            PlannerConfig, PursuitConfig, QMIXConfig, QTRANConfig, RandomConfig,
                                            VDNConfig, ZDRLConfig)
from uavtrack_rl.envs import UAVTrackingEnv
from uavtrack_rl.modules import (StackedMultiAgentMLP, make_q_policies, make_q_value_policy, make_qtran_networks,
                                  make_zd_mixer_module, make_zdrl_actor)
from uavtrack_rl.objectives import QTranLoss, TeacherMarginLoss, ZDRLLoss

GROUP = "agents"
OBS = (GROUP, "observation")
MASK = (GROUP, "action_mask")
ACTION = (GROUP, "action")
ACTION_VALUE = (GROUP, "action_value")
CHOSEN_VALUE = (GROUP, "chosen_action_value")


@dataclass
class Algorithm:
    """What the trainer needs of a method; ``loss is None`` for the scripted references."""

    name: str
    policy: Callable[[TensorDictBase], TensorDictBase]  # greedy (evaluation)
    exploration_policy: Callable[[TensorDictBase], TensorDictBase] | None = None
    loss: LossModule | None = None
    target_updater: TargetNetUpdater | None = None
    exploration: EGreedyModule | None = None
    per_episode_target_update: bool = True  # HardUpdate counts finished episodes
    prepare_batch: Callable[[TensorDictBase], TensorDictBase] | None = None
    on_policy: bool = False  # trained by the on-policy loop (GAE + PPO epochs) instead of replay

    @property
    def trainable(self) -> bool:
        return self.loss is not None


def _agent_mlp(env: UAVTrackingEnv, cfg: AlgoConfig, n_outputs: int) -> MultiAgentMLP:
    """Per-UAV MLPs with separate weights (no parameter sharing, as in the paper).

    TorchRL's ``MultiAgentMLP`` evaluated as one batched matmul per layer instead of ``vmap``
    (:class:`~uavtrack_rl.modules.StackedMultiAgentMLP`: same parameters, same outputs).
    """
    return StackedMultiAgentMLP(n_agent_inputs=env.obs_dim, n_agent_outputs=n_outputs, n_agents=env.n_agents,
                                centralized=False, share_params=False, depth=cfg.hidden_layers,
                                num_cells=cfg.hidden_units, activation_class=nn.ReLU, device=env.device)


def _q_actor(env: UAVTrackingEnv, cfg: AlgoConfig, total_frames: int):
    """Masked per-agent Q network (+ QValueModule: what TorchRL's losses read), the greedy policy and the
    epsilon-greedy policy that act with it (:class:`~uavtrack_rl.modules.MaskedGreedyHead`: only the
    allowed actions' values), and the EGreedyModule."""
    mlp = _agent_mlp(env, cfg, env.n_actions)
    net = TensorDictModule(mlp, in_keys=[OBS], out_keys=[ACTION_VALUE])
    value_policy = make_q_value_policy(net, env.full_action_spec, group=GROUP, action_mask_key=MASK)
    policy, explore_policy = make_q_policies(
        net, env.full_action_spec, eps_init=float(cfg.eps_start), eps_end=float(cfg.eps_end),
        annealing_num_steps=max(1, int(cfg.eps_fraction * total_frames)), group=GROUP, action_mask_key=MASK,
        greedy_net=mlp, observation_key=OBS, device=env.device)
    return value_policy, policy, explore_policy, explore_policy[-1]


def _reference(env: UAVTrackingEnv, cfg: AlgoConfig, name: str):
    """``planner`` (estimate-based, ``algo.passes``) or ``pursuit``, as ``algo.teacher`` names it.
    The planner's move is read from the observation when ``env.obs.planner_hint`` already holds it."""
    return estimate_planner(env, cfg.passes) if name == "planner" else PursuitPolicy(env)


def _with_teacher(env: UAVTrackingEnv, cfg: AlgoConfig, algo: Algorithm) -> Algorithm:
    """``algo.teacher``: label every collected state with the reference's action and add the
    large-margin loss (:class:`~uavtrack_rl.objectives.TeacherMarginLoss`); targets stay the method's."""
    if cfg.teacher == "none" or algo.loss is None or algo.on_policy:
        return algo
    algo.exploration_policy = TeacherLabels(algo.exploration_policy, _reference(env, cfg, cfg.teacher))
    algo.loss = TeacherMarginLoss(algo.loss, cfg.teacher_weight, cfg.teacher_margin)
    return algo


def _updater(loss: LossModule, cfg: AlgoConfig) -> tuple[TargetNetUpdater, bool]:
    if cfg.soft_update_tau is not None:
        return SoftUpdate(loss, tau=cfg.soft_update_tau), False
    # TorchRL's HardUpdate copies on the (interval + 1)-th step() call: ask for one less so the copy
    # lands on every target_update_episodes-th finished episode.
    return HardUpdate(loss, value_network_update_interval=cfg.target_update_episodes - 1), True


def _require_no_double_q(cfg: AlgoConfig) -> None:
    if cfg.double_q:
        raise ValueError(f"invalid config value algo.double_q=True for algo.name={cfg.name!r}: TorchRL's "
                         "QMixerLoss takes the target argmax with the target network only; allowed: false")


def build_mixer_method(env: UAVTrackingEnv, cfg: AlgoConfig, total_frames: int) -> Algorithm:
    """VDN (``VDNMixer``) or QMIX (``QMixer`` on the concatenated observations) with ``QMixerLoss``."""
    _require_no_double_q(cfg)
    value_policy, policy, explore_policy, explore = _q_actor(env, cfg, total_frames)
    if cfg.name == "vdn":
        mixer = TensorDictModule(VDNMixer(n_agents=env.n_agents, device=env.device),
                                 in_keys=[CHOSEN_VALUE], out_keys=["chosen_action_value"])
    else:
        mixer = TensorDictModule(
            QMixer(state_shape=(env.n_agents * env.obs_dim,), mixing_embed_dim=cfg.mixing_embed_dim,
                   n_agents=env.n_agents, device=env.device),
            in_keys=[CHOSEN_VALUE, "state"], out_keys=["chosen_action_value"])
    loss = QMixerLoss(value_policy, mixer, loss_function=cfg.td_loss, delay_value=True,
                      action_space=env.full_action_spec[ACTION])
    loss.make_value_estimator(gamma=cfg.gamma)
    updater, per_episode = _updater(loss, cfg)
    return Algorithm(cfg.name, policy, explore_policy, loss, updater, explore, per_episode)


def _per_agent_done(batch: TensorDictBase) -> TensorDictBase:
    """Per-agent learners (IDQN, PPO's per-agent GAE) read ``("agents", "reward")``: give them
    per-agent done and terminated flags too, ``(..., A, 1)``."""
    a = batch.get(("next", GROUP, "reward")).shape[-2]
    for key in ("done", "terminated"):
        flag = batch.get(("next", key))
        batch.set(("next", GROUP, key), flag.unsqueeze(-2).expand(*flag.shape[:-1], a, 1))
    steps = batch.get("steps_to_next_obs", None)  # n-step transitions: TorchRL's TD0 takes its shape
    if steps is not None:  # from the reward it discounts, here the per-agent one
        batch.set("steps_to_next_obs", steps.unsqueeze(-2).expand(*steps.shape[:-1], a, 1))
    return batch


def build_idqn(env: UAVTrackingEnv, cfg: AlgoConfig, total_frames: int) -> Algorithm:
    """Independent DQN: TorchRL ``DQNLoss`` on the per-agent keys, no mixer."""
    value_policy, policy, explore_policy, explore = _q_actor(env, cfg, total_frames)
    loss = DQNLoss(value_policy, loss_function=cfg.td_loss, delay_value=True, double_dqn=cfg.double_q,
                   action_space=env.full_action_spec[ACTION])
    loss.set_keys(action_value=ACTION_VALUE, value=CHOSEN_VALUE, action=ACTION, reward=(GROUP, "reward"),
                  done=(GROUP, "done"), terminated=(GROUP, "terminated"))
    loss.make_value_estimator(gamma=cfg.gamma)
    updater, per_episode = _updater(loss, cfg)
    return Algorithm(cfg.name, policy, explore_policy, loss, updater, explore, per_episode,
                     _per_agent_done)


def build_zdrl(env: UAVTrackingEnv, cfg: AlgoConfig, total_frames: int) -> Algorithm:
    """ZD-RL: per-UAV quantile networks, the ZD mixer (eq. 17) and the quantile Huber loss (eq. 18)."""
    actor = make_zdrl_actor(env.obs_dim, env.n_agents, env.n_actions, cfg.n_quantiles, env.full_action_spec,
                            eps_init=float(cfg.eps_start), eps_end=float(cfg.eps_end),
                            annealing_num_steps=max(1, int(cfg.eps_fraction * total_frames)),
                            depth=cfg.hidden_layers, num_cells=cfg.hidden_units, device=env.device)
    mixer = make_zd_mixer_module(env.n_agents, cfg.n_quantiles, mean_mixer=cfg.mean_mixer,
                                 state_shape=(env.n_agents * env.obs_dim,),
                                 mixing_embed_dim=cfg.mixing_embed_dim, device=env.device)
    loss = ZDRLLoss(actor.value_network, mixer, gamma=cfg.gamma, n_quantiles=cfg.n_quantiles,
                    tau_grid=cfg.tau_grid, huber_eta=cfg.huber_eta, double_q=cfg.double_q)
    updater, per_episode = _updater(loss, cfg)
    return Algorithm(cfg.name, actor.policy, actor.exploration_policy, loss, updater,
                     actor.exploration_policy[-1], per_episode)


def build_ppo(env: UAVTrackingEnv, cfg: AlgoConfig, total_frames: int) -> Algorithm:
    """MAPPO (centralised critic) or IPPO (``algo.centralized_critic=false``): masked actor, GAE, ClipPPOLoss."""
    actor = make_masked_actor(env, cfg)
    loss = make_ppo_loss(actor, make_critic(env, cfg), cfg)
    # Greedy evaluation takes the masked distribution's mode (ExplorationType.DETERMINISTIC).
    return Algorithm(cfg.name, actor, actor, loss, prepare_batch=_per_agent_done, on_policy=True)


def build_qtran(env: UAVTrackingEnv, cfg: AlgoConfig, total_frames: int) -> Algorithm:
    """QTRAN-base: per-UAV utilities (they act), ``Q_jt(s, u)`` and ``V_jt(s)`` on the state, ``QTranLoss``."""
    nets = make_qtran_networks(env.obs_dim, env.observation_spec["state"].shape[-1], env.n_agents, env.n_actions,
                               env.full_action_spec, eps_init=float(cfg.eps_start), eps_end=float(cfg.eps_end),
                               annealing_num_steps=max(1, int(cfg.eps_fraction * total_frames)),
                               depth=cfg.hidden_layers, num_cells=cfg.hidden_units,
                               joint_num_cells=cfg.joint_hidden_units, group=GROUP, device=env.device)
    loss = QTranLoss(nets.utility_network, nets.joint_value_network, nets.state_value_network, gamma=cfg.gamma,
                     lambda_opt=cfg.lambda_opt, lambda_nopt=cfg.lambda_nopt, td_loss=cfg.td_loss,
                     double_q=cfg.double_q)
    updater, per_episode = _updater(loss, cfg)
    return Algorithm(cfg.name, nets.policy, nets.exploration_policy, loss, updater,
                     nets.exploration_policy[-1], per_episode)


def build_pursuit(env: UAVTrackingEnv, cfg: AlgoConfig, total_frames: int) -> Algorithm:
    return Algorithm("pursuit", PursuitPolicy(env))


def build_planner(env: UAVTrackingEnv, cfg: AlgoConfig, total_frames: int) -> Algorithm:
    """The one-step CRLB-greedy planner (docs/methods.md §5): ``algo.oracle``, ``algo.passes``."""
    return Algorithm("planner", PlannerPolicy(env, oracle=cfg.oracle, passes=cfg.passes))


def build_random(env: UAVTrackingEnv, cfg: AlgoConfig, total_frames: int) -> Algorithm:
    return Algorithm("random", RandomPolicy(env))


Builder = Callable[[UAVTrackingEnv, AlgoConfig, int], Algorithm]
#: Each method's config class (:mod:`uavtrack_rl.algorithms.configs`) -> its builder.
BUILDERS: dict[type[AlgoConfig], Builder] = {
    ZDRLConfig: build_zdrl,
    VDNConfig: build_mixer_method,
    QMIXConfig: build_mixer_method,
    IDQNConfig: build_idqn,
    MAPPOConfig: build_ppo,
    IPPOConfig: build_ppo,
    QTRANConfig: build_qtran,
    PursuitConfig: build_pursuit,
    RandomConfig: build_random,
    PlannerConfig: build_planner,
}


@dataclass(frozen=True)
class Method:
    """A registry entry: the method's builder, its config class and whether it learns off-policy."""

    build: Builder
    config: type[AlgoConfig]

    @property
    def off_policy(self) -> bool:
        return self.config.off_policy


#: The registry, name -> :class:`Method`; its names are those of ``METHOD_CONFIGS`` (``algo=NAME``).
ALGORITHMS: dict[str, Method] = {name: Method(BUILDERS[cls], cls) for name, cls in METHOD_CONFIGS.items()}
if set(BUILDERS) != set(METHOD_CONFIGS.values()):  # a config class without a method or the reverse
    raise ImportError(f"builders and config classes differ: {set(BUILDERS) ^ set(METHOD_CONFIGS.values())}")


def build_algorithm(env: UAVTrackingEnv, cfg: AlgoConfig, total_frames: int) -> Algorithm:
    """The registry entry for ``cfg.name`` built on ``env`` (its specs size the networks)."""
    if cfg.name not in ALGORITHMS:
        raise ValueError(f"invalid config value algo.name={cfg.name!r}: must be one of {sorted(ALGORITHMS)}")
    return _with_teacher(env, cfg, ALGORITHMS[cfg.name].build(env, cfg, total_frames))


__all__ = ["Algorithm", "ALGORITHMS", "BUILDERS", "Method", "build_algorithm"]
