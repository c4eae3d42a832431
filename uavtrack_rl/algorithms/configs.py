"""Each method's config schema (the ``algo`` node; ``conf/algo/NAME.yaml`` sets its values).

One dataclass per method, as BenchMARL pairs a method with its config: a key belongs to the methods
that read it, so a key the chosen method does not use is refused (``algo=vdn algo.n_quantiles=4``)
instead of being ignored. The classes build on each other by what the methods share:

- :class:`AlgoConfig`: every method, references included (the teacher keys: a recipe sets them for
  every method, and a method without a replay loss trains unchanged; the planner's ``passes``);
- :class:`LearnerConfig`: the trained methods (network size, learning rate, discount, clipping);
- :class:`OffPolicyConfig`: the replay learners of the off-policy loop (epsilon schedule, target
  network, n-step targets);
- one class per method adding its own keys.

:data:`METHOD_CONFIGS` is the one list of method names: the registry
(:mod:`uavtrack_rl.algorithms.registry`) pairs each class with its builder, and
:mod:`uavtrack_rl.config` validates the composed ``algo`` node against the chosen method's class.
This module imports nothing of the package, so the config module can use it without importing the
networks and losses. Every default is the paper's value (Table III) or a documented decision [D]
(docs/decisions.md).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar, Optional


@dataclass
class AlgoConfig:
    """The keys of every method."""

    off_policy: ClassVar[bool] = False  # trained by the off-policy loop (replay buffer)
    group: ClassVar[str] = "every method"  # who has the keys this class adds (error messages)

    name: str = "zdrl"  # the method (choose it with algo=NAME)
    # [D] extension (off-policy): none | planner | pursuit labels every collected state with its action, and a
    # large-margin loss (DQfD, Hester et al. 2018) on the per-UAV values pulls the greedy action toward it;
    # methods without a replay loss (mappo, ippo and the references) train unchanged (recipe=planner_hint
    # sets it for every method)
    teacher: str = "none"
    teacher_weight: float = 1.0  # lambda of the margin loss beside the method's own loss (algo.teacher != none)
    teacher_margin: float = 10.0  # l(a_E, a) for a != a_E, in (scaled) reward units
    passes: int = 2  # [D] planner (the reference and the teacher): coordinate-descent sweeps over the UAVs per slot


@dataclass
class LearnerConfig(AlgoConfig):
    """The keys of every trained method."""

    group: ClassVar[str] = "the trained methods"

    gamma: float = 0.9  # Table III
    lr: float = 5.0e-4  # Table III
    hidden_layers: int = 2  # Table III: 2 x 64
    hidden_units: int = 64
    grad_clip_norm: float = 10.0  # [D]
    reward_scale: float = 1.0  # rewards are multiplied by this for learning only (no optimum changes)


@dataclass
class OffPolicyConfig(LearnerConfig):
    """The keys of the replay learners (docs/methods.md §3)."""

    off_policy: ClassVar[bool] = True
    group: ClassVar[str] = "the off-policy methods"

    n_steps: int = 1  # [D] extension: n-step targets; 1 = the paper's one-step TD
    double_q: bool = False  # [D] target argmax with the target network (False) or online (True)
    target_update_episodes: int = 200  # Table III: hard update every 200 finished episodes
    soft_update_tau: Optional[float] = None  # set to use SoftUpdate(tau) every gradient step
    eps_start: float = 1.0  # [D] linear epsilon schedule
    eps_end: float = 0.05
    eps_fraction: float = 0.5  # of total frames


@dataclass
class ZDRLConfig(OffPolicyConfig):
    """ZD-RL (docs/methods.md §1): quantile networks, the ZD mixer, the quantile Huber loss."""

    name: str = "zdrl"
    n_quantiles: int = 8  # N (Fig. 9 sweeps it)
    tau_grid: str = "paper"  # [D] paper (i/N) | midpoint ((2i-1)/2N)
    huber_eta: float = 1.0  # [D]
    mean_mixer: str = "sum"  # sum (eq. 17) | qmix (DMIX extension)
    mixing_embed_dim: int = 32  # the qmix mean mixer's embedding


@dataclass
class VDNConfig(OffPolicyConfig):
    """VDN: TorchRL's ``VDNMixer`` and ``QMixerLoss``."""

    name: str = "vdn"
    td_loss: str = "smooth_l1"  # [D] regression loss: smooth_l1 (Huber, as DQN) | l2 | l1


@dataclass
class QMIXConfig(VDNConfig):
    """QMIX: TorchRL's ``QMixer`` on the concatenated observations and ``QMixerLoss``."""

    name: str = "qmix"
    mixing_embed_dim: int = 32


@dataclass
class IDQNConfig(OffPolicyConfig):
    """Independent DQN: TorchRL's ``DQNLoss`` on the per-agent keys."""

    name: str = "idqn"
    td_loss: str = "smooth_l1"  # [D] smooth_l1 | l2 | l1


@dataclass
class QTRANConfig(OffPolicyConfig):
    """QTRAN-base (Son et al. 2019)."""

    name: str = "qtran"
    td_loss: str = "smooth_l1"  # [D] L_td's regression loss: smooth_l1 | l2 | l1
    lambda_opt: float = 1.0  # weight of L_opt (Son et al. 2019)
    lambda_nopt: float = 0.1  # weight of L_nopt (Son et al. 2019)
    joint_hidden_units: int = 64  # [D] width of Q_jt(s, u) and V_jt(s) (hidden_layers deep; PyMARL: 64)


@dataclass
class MAPPOConfig(LearnerConfig):
    """MAPPO (docs/methods.md §2): the on-policy loop's own settings."""

    name: str = "mappo"
    centralized_critic: bool = True  # false = IPPO
    td_loss: str = "smooth_l1"  # the critic's regression loss
    ppo_epochs: int = 4  # passes over each collected batch
    num_minibatches: int = 4  # PPO gradient steps per epoch (each on frames_per_batch / this transitions)
    clip_epsilon: float = 0.2
    entropy_coef: float = 0.01
    critic_coef: float = 1.0
    gae_lambda: float = 0.95


@dataclass
class IPPOConfig(MAPPOConfig):
    """IPPO: MAPPO with a decentralised critic."""

    name: str = "ippo"
    centralized_critic: bool = False


@dataclass
class PlannerConfig(AlgoConfig):
    """The one-step CRLB-greedy planner (docs/methods.md §5), a scripted reference."""

    name: str = "planner"
    oracle: bool = False  # predict the true next target position (analysis only), not the estimate


@dataclass
class PursuitConfig(AlgoConfig):
    """Scripted pursuit of the BS's estimate, a reference."""

    name: str = "pursuit"


@dataclass
class RandomConfig(AlgoConfig):
    """Uniform over each UAV's allowed actions, a reference."""

    name: str = "random"


#: Every method: its name (``algo=NAME``, ``algo.name``) -> its config class.
METHOD_CONFIGS: dict[str, type[AlgoConfig]] = {
    cls.name: cls for cls in (ZDRLConfig, VDNConfig, QMIXConfig, IDQNConfig, QTRANConfig, MAPPOConfig,
                              IPPOConfig, PursuitConfig, RandomConfig, PlannerConfig)
}


def method_config(name: str, **values) -> AlgoConfig:
    """The config of method ``name`` with its defaults and ``values``."""
    return METHOD_CONFIGS[name](name=name, **values)


def key_owners(key: str) -> str:
    """Who has ``key``: the shared class that adds it (``the off-policy methods (zdrl, vdn, ...)``)
    or the methods that add it themselves (``algo=qmix, algo=zdrl``); ``''`` for no method."""
    names = [name for name, cls in METHOD_CONFIGS.items() if key in {f.name for f in fields(cls)}]
    if not names:
        return ""
    for base in (AlgoConfig, LearnerConfig, OffPolicyConfig):
        if key in base.__dataclass_fields__ and "group" in vars(base):
            members = [name for name, cls in METHOD_CONFIGS.items() if issubclass(cls, base)]
            if members == names:
                return f"{base.group} ({', '.join(names)})"
    return ", ".join(f"algo={name}" for name in names)


def method_keys(name: str) -> list[str]:
    """The keys of ``algo=name``, in the class's order."""
    return [f.name for f in fields(METHOD_CONFIGS[name])]


__all__ = ["AlgoConfig", "LearnerConfig", "OffPolicyConfig", "ZDRLConfig", "VDNConfig", "QMIXConfig", "IDQNConfig",
           "QTRANConfig", "MAPPOConfig", "IPPOConfig", "PlannerConfig", "PursuitConfig", "RandomConfig",
           "METHOD_CONFIGS", "key_owners", "method_config", "method_keys"]
