"""Typed configuration: dataclasses registered with Hydra's ConfigStore, and their validation.

The YAML files under ``conf/`` are merged into these dataclasses, so an unknown key or a value of
the wrong type stops composition naming the key. The ``algo`` node becomes the chosen method's own
class (:mod:`uavtrack_rl.algorithms.configs`): a key of another method is refused naming the key and
the method. Range checks that a type cannot express (a negative speed, ``l_min_m > l_max_m``, an
empty power list, an unknown trajectory) live in :func:`validate_env_config` and
:func:`validate_train_config` and raise :class:`ConfigError` naming the key, the value and what is
allowed, before anything is built; :func:`one_line_errors` turns any of these into one line on
stderr for the command line.

Every default is the paper's value or a documented decision (docs/decisions.md).
"""

from __future__ import annotations

import contextlib
import re
import sys
from dataclasses import asdict, dataclass, field, fields, make_dataclass
from typing import Any, List, Optional, get_type_hints

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from uavtrack_rl.algorithms.configs import METHOD_CONFIGS, AlgoConfig, key_owners, method_keys

TRAJECTORIES = ("line", "c_curve", "s_curve", "random")
NOISE_MODELS = ("range_sum", "bistatic", "fixed_snr")
INIT_MODES = ("ball", "distance")
YAW_MODES = ("relative", "absolute")
LOCALIZATIONS = ("tswls", "ml", "tracking")
SWEEP_MODES = ("retrain", "evaluate")
PLANNER_HINTS = ("none", "move")
TEACHERS = ("none", "planner", "pursuit")

#: Config keys a trained policy is tied to: changing one at evaluation time would hand the policy an
#: observation or action space (or a meaning of its entries) it was not trained on. Key -> why.
SPACE_KEYS = {
    "env.n_passive": "it sets the number of UAVs, i.e. the agents and the observation and action shapes",
    "env.kinematics.yaw_grid_deg": "it sets the number of actions per UAV",
    "env.kinematics.pitch_grid_deg": "it sets the number of actions per UAV",
    "env.sensing.power_levels_w": "it sets the active UAV's number of actions",
    "env.kinematics.yaw_mode": "it changes what every yaw action does",
    "env.obs.include_estimate": "it adds three entries to every observation",
    "env.obs.include_teammates": "it adds the teammates' positions to every observation",
    "env.obs.include_time": "it adds an entry to every observation",
    "env.obs.planner_hint": "it adds the BS's suggested move to every observation",
    "env.obs.planner_hint_passes": "it changes which move the BS suggests",
    "env.obs.position_scale": "it rescales the observations the networks were trained on",
    "env.obs.range_scale": "it rescales the observations the networks were trained on",
}


class ConfigError(ValueError):
    """A configuration value outside its allowed range; the message names key, value and range."""

    def __init__(self, key: str, value: Any, allowed: str):
        self.key, self.value, self.allowed = key, value, allowed
        super().__init__(f"invalid config value {key}={value!r}: {allowed}")


def _grid(lo: float = -15.0, hi: float = 15.0, n: int = 5) -> List[float]:
    return [lo + (hi - lo) * i / (n - 1) for i in range(n)]


@dataclass
class TrajectoryConfig:
    """Target trajectory (docs/model.md §3). Keys a shape does not use are ignored by it."""

    name: str = "s_curve"  # line | c_curve | s_curve | random
    speed_mps: Optional[float] = 10.0  # line: null = reach end_m at the last slot
    start_m: List[float] = field(default_factory=lambda: [500.0, 500.0, 100.0])
    end_m: List[float] = field(default_factory=lambda: [789.0, 500.0, 116.0])  # line only
    sweep_deg: float = 180.0  # c_curve / s_curve: total heading change (per arc for s_curve: half each)
    heading_deg: float = 0.0  # initial heading of the curves
    climb_mps: float = 0.0
    max_turn_deg: float = 15.0  # random: yaw change per slot
    max_pitch_deg: float = 15.0  # random: pitch per slot
    min_altitude_m: float = 10.0  # random: floor of the target's altitude
    start_jitter_m: float = 0.0  # uniform per-episode offset of the start in a cube of this half-size
    phase_jitter_deg: float = 0.0  # uniform per-episode offset of the initial heading


@dataclass
class KinematicsConfig:
    """Controlled UAVs' motion (docs/model.md §2, eq. 1)."""

    speed_mps: float = 10.0
    dt_s: float = 1.0
    yaw_mode: str = "relative"  # [D] relative = heading change per slot; absolute = paper literal
    yaw_grid_deg: List[float] = field(default_factory=_grid)  # [D] 5 values, step 7.5 deg
    pitch_grid_deg: List[float] = field(default_factory=_grid)  # [D] 5 values, step 7.5 deg
    z_min_m: float = 10.0  # [D] altitude floor


@dataclass
class InitConfig:
    """Episode start (docs/model.md §4)."""

    mode: str = "ball"  # ball (Fig. 4 default) | distance (Fig. 6)
    radius_m: float = 1000.0
    distance_m: float = 500.0
    min_planarity: float = 0.05  # [D] reject starts whose 5 UAVs have sqrt(l_min/l_max) of scatter below this
    max_tries: int = 200


@dataclass
class NoiseConfig:
    """Ranging noise (docs/model.md §5)."""

    model: str = "range_sum"  # [D] range_sum | bistatic | fixed_snr
    k_ref: float = 1.547e-5  # [D] back-solved from Lemma 2 (1.18 m)
    p_ref_w: float = 1.0
    processing_gain: float = 1000.0  # [D] 1 ms coherent integration at 1 MHz
    fixed_snr_db: float = 0.0
    calib_distance_m: float = 100.0  # bistatic model equals range_sum at d0 = dm = this


@dataclass
class SensingConfig:
    """Active UAV's transmission (docs/model.md §2, §5; eqs. 4-6)."""

    power_levels_w: List[float] = field(default_factory=lambda: [0.125, 0.25, 0.5, 1.0])  # [D]
    noise_dbm: float = -95.0
    bandwidth_hz: float = 1.0e6
    payload_bits: float = 1000.0  # [D] D_A
    e_max_j: float = 1.0e5


@dataclass
class LinkConfig:
    """Passive-to-BS link (docs/model.md §7, eqs. 7-12); the environment's own constants are in ``channel``."""

    tx_power_w: float = 5.0
    payload_bits: float = 5.0
    deadline_s: float = 1.0
    carrier_hz: float = 2.0e9  # [D]


@dataclass
class EnergyConfig:
    """Flight energy (docs/model.md §8)."""

    include_blade_profile: bool = False
    flight_cap_j: Optional[float] = None  # Fig. 11: 500
    # Rotary-wing constants of Zeng, Xu, Zhang 2019 (docs/model.md §8).
    induced_power_w: float = 88.63
    hover_induced_velocity_mps: float = 4.03
    parasite_coeff: float = 9.243e-3  # 0.5 d0 rho s A
    weight_n: float = 20.0
    blade_profile_power_w: float = 79.86
    tip_speed_mps: float = 120.0


@dataclass
class ConstraintConfig:
    """Distance constraints ((13e)-(13f))."""

    l_min_m: float = 100.0
    l_max_m: float = 10000.0


REWARD_MODES = ("paper", "distance", "distance_improvement")


@dataclass
class RewardConfig:
    """Reward (docs/model.md §9): ``-tracking_cost - violation_penalty * violations - energy_weight * E_tx``.

    ``mode`` picks the tracking cost (m). ``paper`` (default): ``min(error, error_clip_m)``.
    Diagnostics whose optimum is known (close in on the target), never defaults: ``distance``: the
    UAVs' mean distance to the true target, ``mean_m ||u_m(t+1) - s(t+1)||``;
    ``distance_improvement``: its change over the slot, ``mean_m ||u_m(t+1) - s(t+1)|| -
    mean_m ||u_m(t) - s(t)||`` (so the reward is the one-slot decrease). The penalty and energy
    terms apply in every mode (``violation_penalty=0`` leaves the pure distance); the evaluation
    metrics stay the paper's, only ``reward_sum`` follows the mode.
    """

    mode: str = "paper"  # [D] paper | distance | distance_improvement (diagnostics)
    violation_penalty: float = 100.0  # [D] per violated distance constraint per slot
    error_clip_m: float = 1000.0  # [D]
    energy_weight: float = 0.0  # reward units per joule of transmit energy
    terminate_on_violation: bool = False  # [D]


@dataclass
class ObsConfig:
    """Observations (docs/model.md §10)."""

    include_estimate: bool = False  # extension: the BS's previous estimate relative to the UAV
    include_teammates: bool = False  # extension: the other UAVs' positions relative to the UAV (BS broadcast)
    include_time: bool = False  # extension: slot / V
    # [D] extension: the BS's suggested move (none | move: a one-hot over the UAV's U moves, the
    # CRLB-greedy planner's pick for the BS's last estimate, docs/methods.md §5; envs/planning.py)
    planner_hint: str = "none"
    planner_hint_passes: int = 2  # coordinate-descent sweeps of the suggestion (as algo.passes)
    position_scale: float = 1.0e-3  # 1/m
    range_scale: float = 1.0e-3  # 1/m


@dataclass
class LocalizationConfig:
    """The BS's estimator (docs/model.md §6; the ``localization`` config group). Keys an estimator does not
    use are ignored by it. The BS uses the UAVs' reported positions, the range sums and their
    variance model, and its own past estimates; never the true target."""

    name: str = "tswls"  # [D] tswls (the paper) | ml (robust per-slot ML, docs/model.md §6.5) | tracking (CV filter)
    refine_steps: int = 0  # tswls: Gauss-Newton steps after stage 2
    stage2: bool = True  # tswls
    ml_max_steps: int = 3  # ml, tracking: Levenberg-Marquardt steps per candidate
    ml_step_tol_m: float = 1.0e-3  # ml, tracking: convergence tolerance on the last step
    residual_gate_prob: float = 0.999  # ml, tracking: chi-square gate (M - 3 dof) on the weighted residual
    motion_scale_m: float = 20.0  # ml: length scale of the motion term of the candidate choice
    accel_psd_m2ps3: float = 5.0  # tracking: acceleration PSD q of the constant-velocity model
    initial_speed_std_mps: float = 10.0  # tracking: prior std of each velocity component of a new track
    max_position_std_m: float = 1000.0  # tracking: prior std of each position component of a new track


@dataclass
class EnvConfig:
    """Everything the environment needs apart from the channel environment."""

    n_passive: int = 4
    episode_slots: int = 30  # V
    bs_position_m: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # [D]
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    kinematics: KinematicsConfig = field(default_factory=KinematicsConfig)
    init: InitConfig = field(default_factory=InitConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    energy: EnergyConfig = field(default_factory=EnergyConfig)
    constraints: ConstraintConfig = field(default_factory=ConstraintConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    obs: ObsConfig = field(default_factory=ObsConfig)
    localization: LocalizationConfig = field(default_factory=LocalizationConfig)
    # [D] torch intra-op threads inside reset/step (0 = whatever torch is set to). The env's
    # (E, A) tensors are too small to gain from threads, and on a busy 2-core machine each
    # OpenMP region of its unary ops (sqrt, exp, cos, ...) stalls for milliseconds (docs/performance.md).
    step_threads: int = 1


@dataclass
class ChannelConfig:
    """Air-to-ground channel environment (docs/model.md §7, Fig. 10). Default [D]: paper X, Y + urban excess."""

    name: str = "paper"
    los_x: float = 11.9
    los_y: float = 0.13
    eta_los_db: float = 1.0
    eta_nlos_db: float = 20.0
    mu_los: float = 2.0
    mu_nlos: float = 2.4
    shadow_var_los_db2: float = 8.41
    shadow_var_nlos_db2: float = 33.78


TAU_GRIDS = ("paper", "midpoint")
MEAN_MIXERS = ("sum", "qmix")
TD_LOSSES = ("smooth_l1", "l2", "l1")


def _algo_node_class() -> type:
    """The ``algo`` node Hydra composes: every key of every method (:data:`METHOD_CONFIGS`), each
    ``Optional`` with default ``None`` (= the chosen method's own default), ``name`` as it is.
    Every overridable key exists at composition, so a key of another method is refused by
    :func:`to_structured` with the method named instead of by Hydra; the YAML types still hold."""
    specs: dict[str, Any] = {}
    for cls in METHOD_CONFIGS.values():
        hints = get_type_hints(cls)
        for f in fields(cls):
            if f.name != "name" and f.name not in specs:
                specs[f.name] = (f.name, Optional[hints[f.name]], field(default=None))
    return make_dataclass("AlgoNode", [("name", str, field(default=AlgoConfig.name)), *specs.values()])


AlgoNode = _algo_node_class()


@dataclass
class TrainConfig:
    """The shared off-policy protocol (docs/methods.md §3); presets set the budget."""

    total_frames: int = 200_000  # joint transitions collected (one per scenario per slot)
    frames_per_batch: int = 2048  # collected between update rounds
    updates_per_batch: int = 4  # gradient updates ("iterations") per collected batch
    batch_size: int = 512  # Table III, joint transitions
    buffer_size: int = 2000  # Table III, joint transitions
    init_random_frames: int = 0
    eval_every_batches: int = 10
    eval_episodes: int = 64  # fixed evaluation scenarios
    eval_seed: int = 12345
    checkpoint_every_batches: int = 10
    save_buffer: bool = False
    threads: int = 0  # torch CPU threads, 0 = torch default
    progress: bool = True
    max_minutes: Optional[float] = None  # stop (cleanly, with results) after this wall time
    num_seeds: int = 1  # seeds seed .. seed+num_seeds-1 trained in one process, one folder each


@dataclass
class ExperimentConfig:
    """One of the paper's experiments (docs/experiments.md; ``conf/experiment/``): what the x-axis sweeps,
    whether a trained policy may be evaluated across it (``sweep_mode=evaluate``), and the statistics
    its figure uses. ``name: null`` is a single run, not an experiment."""

    name: Optional[str] = None
    swept_key: Optional[str] = None  # dotted env/channel key of the x-axis, e.g. env.trajectory.speed_mps
    values: List[Any] = field(default_factory=list)  # the x-axis values
    nominal: Optional[Any] = None  # the value trained on under sweep_mode=evaluate
    evaluable: bool = False  # [D] the swept key leaves the observation and action spaces unchanged
    ci_level: float = 0.95  # bootstrap interval over seeds
    bootstrap_resamples: int = 2000
    bootstrap_seed: int = 0
    converge_tolerance: float = 0.05  # [D] converged: the smoothed eval reward stays within this fraction of the final
    converge_window_evals: int = 3  # [D] trailing moving average over this many evaluations
    episode_index: int = 0  # the evaluation scenario whose episode a run stores (Fig. 4 draws it)


@dataclass
class RootConfig:
    """The composed root of ``conf/config.yaml``."""

    seed: int = 0
    device: str = "cpu"
    num_envs: int = 256  # scenarios stepping together in the training collector
    resume: Optional[str] = None  # a run directory to continue from its last checkpoint
    auto_resume: bool = True  # a run whose directory already holds a checkpoint continues from it (requeued jobs)
    sweep_mode: str = "retrain"  # [D] retrain | evaluate (docs/experiments.md sweep protocol); presets set it
    env: EnvConfig = field(default_factory=EnvConfig)
    channel: ChannelConfig = field(default_factory=ChannelConfig)
    algo: AlgoConfig = field(default_factory=lambda: METHOD_CONFIGS[AlgoConfig.name]())  # the chosen method's class
    train: TrainConfig = field(default_factory=TrainConfig)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)


@dataclass
class ComposedRootConfig(RootConfig):
    """The schema Hydra composes ``conf/config.yaml`` into (``base_config``): :class:`RootConfig`
    with the ``algo`` node holding every method's keys (:data:`AlgoNode`); :func:`to_structured`
    turns it into a :class:`RootConfig` with the chosen method's own class."""

    algo: Any = field(default_factory=AlgoNode)


def _sweep_values(sweep_mode: str, values: Any, nominal: Any) -> str:
    """Hydra sweeper string of an experiment's swept key (``${uavtrack_sweep:...}`` in
    ``conf/experiment/*.yaml``): every value under ``retrain``, the nominal one under ``evaluate``
    (the policy trained there is then evaluated at every value after training)."""
    if sweep_mode not in SWEEP_MODES:
        raise ConfigError("sweep_mode", sweep_mode, f"must be one of {list(SWEEP_MODES)}")
    values = list(values)
    if not values:
        raise ConfigError("experiment.values", values, "must hold at least one value to sweep")
    if sweep_mode == "evaluate":
        if nominal is None:
            raise ConfigError("experiment.nominal", nominal, "must be set for sweep_mode=evaluate")
        return str(nominal)
    return ",".join(str(v) for v in values)


def register_configs() -> None:
    """Register the schema so ``conf/config.yaml`` (``defaults: [base_config, ...]``) is validated."""
    cs = ConfigStore.instance()
    cs.store(name="base_config", node=ComposedRootConfig)
    if not OmegaConf.has_resolver("uavtrack_sweep"):
        OmegaConf.register_new_resolver("uavtrack_sweep", _sweep_values)


register_configs()


def _check(cond: bool, key: str, value: Any, allowed: str) -> None:
    if not cond:
        raise ConfigError(key, value, allowed)


def validate_env_config(env: EnvConfig, channel: ChannelConfig, prefix: str = "env") -> None:
    """Range checks of the constraints of docs/model.md §9; raises :class:`ConfigError` on the first bad value."""
    p = prefix
    _check(env.n_passive >= 4, f"{p}.n_passive", env.n_passive, "must be >= 4 (3D TSWLS needs 4 receivers)")
    _check(env.episode_slots >= 1, f"{p}.episode_slots", env.episode_slots, "must be >= 1")
    _check(len(env.bs_position_m) == 3, f"{p}.bs_position_m", env.bs_position_m, "must be [x, y, z] in m")
    t = env.trajectory
    _check(t.name in TRAJECTORIES, f"{p}.trajectory.name", t.name, f"must be one of {list(TRAJECTORIES)}")
    _check(t.speed_mps is None or t.speed_mps > 0, f"{p}.trajectory.speed_mps", t.speed_mps, "must be > 0 (or null for line)")
    _check(t.speed_mps is not None or t.name == "line", f"{p}.trajectory.speed_mps", t.speed_mps,
           "null is allowed only for the line trajectory")
    _check(len(t.start_m) == 3, f"{p}.trajectory.start_m", t.start_m, "must be [x, y, z] in m")
    _check(len(t.end_m) == 3, f"{p}.trajectory.end_m", t.end_m, "must be [x, y, z] in m")
    _check(t.start_jitter_m >= 0, f"{p}.trajectory.start_jitter_m", t.start_jitter_m, "must be >= 0")
    k = env.kinematics
    _check(k.speed_mps > 0, f"{p}.kinematics.speed_mps", k.speed_mps, "must be > 0 m/s")
    _check(k.dt_s > 0, f"{p}.kinematics.dt_s", k.dt_s, "must be > 0 s")
    _check(k.yaw_mode in YAW_MODES, f"{p}.kinematics.yaw_mode", k.yaw_mode, f"must be one of {list(YAW_MODES)}")
    for key, grid in (("yaw_grid_deg", k.yaw_grid_deg), ("pitch_grid_deg", k.pitch_grid_deg)):
        _check(len(grid) >= 1, f"{p}.kinematics.{key}", list(grid), "must hold at least one angle")
    _check(all(-90.0 < a < 90.0 for a in k.pitch_grid_deg), f"{p}.kinematics.pitch_grid_deg",
           list(k.pitch_grid_deg), "pitch angles must lie in (-90, 90) deg")
    _check(k.z_min_m >= 0, f"{p}.kinematics.z_min_m", k.z_min_m, "must be >= 0 m")
    i = env.init
    _check(i.mode in INIT_MODES, f"{p}.init.mode", i.mode, f"must be one of {list(INIT_MODES)}")
    _check(i.radius_m > env.constraints.l_min_m, f"{p}.init.radius_m", i.radius_m,
           f"must exceed env.constraints.l_min_m={env.constraints.l_min_m}")
    _check(i.distance_m > 0, f"{p}.init.distance_m", i.distance_m, "must be > 0 m")
    _check(0 <= i.min_planarity < 1, f"{p}.init.min_planarity", i.min_planarity, "must lie in [0, 1)")
    _check(i.max_tries >= 1, f"{p}.init.max_tries", i.max_tries, "must be >= 1")
    n = env.noise
    _check(n.model in NOISE_MODELS, f"{p}.noise.model", n.model, f"must be one of {list(NOISE_MODELS)}")
    for key in ("k_ref", "p_ref_w", "processing_gain", "calib_distance_m"):
        _check(getattr(n, key) > 0, f"{p}.noise.{key}", getattr(n, key), "must be > 0")
    s = env.sensing
    _check(len(s.power_levels_w) >= 1, f"{p}.sensing.power_levels_w", list(s.power_levels_w),
           "must hold at least one power level")
    _check(all(w > 0 for w in s.power_levels_w), f"{p}.sensing.power_levels_w", list(s.power_levels_w),
           "every power level must be > 0 W")
    for key in ("bandwidth_hz", "payload_bits", "e_max_j"):
        _check(getattr(s, key) > 0, f"{p}.sensing.{key}", getattr(s, key), "must be > 0")
    for key in ("tx_power_w", "payload_bits", "deadline_s", "carrier_hz"):
        _check(getattr(env.link, key) > 0, f"{p}.link.{key}", getattr(env.link, key), "must be > 0")
    for key in ("induced_power_w", "hover_induced_velocity_mps", "parasite_coeff", "blade_profile_power_w",
                "tip_speed_mps"):
        _check(getattr(env.energy, key) > 0, f"{p}.energy.{key}", getattr(env.energy, key), "must be > 0")
    _check(env.energy.weight_n >= 0, f"{p}.energy.weight_n", env.energy.weight_n, "must be >= 0 N")
    cap = env.energy.flight_cap_j
    _check(cap is None or cap > 0, f"{p}.energy.flight_cap_j", cap, "must be > 0 J or null")
    c = env.constraints
    _check(c.l_min_m >= 0, f"{p}.constraints.l_min_m", c.l_min_m, "must be >= 0 m")
    _check(c.l_max_m > c.l_min_m, f"{p}.constraints.l_min_m", c.l_min_m,
           f"must be < env.constraints.l_max_m={c.l_max_m}")
    r = env.reward
    _check(r.mode in REWARD_MODES, f"{p}.reward.mode", r.mode, f"must be one of {list(REWARD_MODES)}")
    _check(r.violation_penalty >= 0, f"{p}.reward.violation_penalty", r.violation_penalty, "must be >= 0")
    _check(r.error_clip_m > 0, f"{p}.reward.error_clip_m", r.error_clip_m, "must be > 0 m")
    _check(r.energy_weight >= 0, f"{p}.reward.energy_weight", r.energy_weight, "must be >= 0")
    o = env.obs
    _check(o.position_scale > 0, f"{p}.obs.position_scale", o.position_scale, "must be > 0")
    _check(o.range_scale > 0, f"{p}.obs.range_scale", o.range_scale, "must be > 0")
    _check(o.planner_hint in PLANNER_HINTS, f"{p}.obs.planner_hint", o.planner_hint,
           f"must be one of {list(PLANNER_HINTS)}")
    _check(o.planner_hint_passes >= 1, f"{p}.obs.planner_hint_passes", o.planner_hint_passes,
           "must be >= 1 (coordinate-descent sweeps of the suggestion)")
    loc = env.localization
    _check(loc.name in LOCALIZATIONS, f"{p}.localization.name", loc.name,
           f"must be one of {list(LOCALIZATIONS)} (choose with localization=NAME)")
    _check(loc.refine_steps >= 0, f"{p}.localization.refine_steps", loc.refine_steps, "must be >= 0")
    _check(loc.ml_max_steps >= 1, f"{p}.localization.ml_max_steps", loc.ml_max_steps, "must be >= 1")
    _check(0.0 < loc.residual_gate_prob < 1.0, f"{p}.localization.residual_gate_prob",
           loc.residual_gate_prob, "must lie in (0, 1)")
    for key in ("ml_step_tol_m", "motion_scale_m", "accel_psd_m2ps3", "initial_speed_std_mps",
                "max_position_std_m"):
        _check(getattr(loc, key) > 0, f"{p}.localization.{key}", getattr(loc, key), "must be > 0")
    _check(env.step_threads >= 0, f"{p}.step_threads", env.step_threads,
           "must be >= 0 (0 = torch's current intra-op thread count)")
    ch = channel
    _check(ch.los_x > 0 and ch.los_y > 0, "channel.los_x/los_y", (ch.los_x, ch.los_y), "must both be > 0")
    _check(ch.shadow_var_los_db2 >= 0 and ch.shadow_var_nlos_db2 >= 0, "channel.shadow_var_*_db2",
           (ch.shadow_var_los_db2, ch.shadow_var_nlos_db2), "variances must be >= 0 dB^2")


def validate_train_config(cfg: "RootConfig") -> None:
    """Range checks of the algo and train nodes; raises :class:`ConfigError`."""
    a, t = cfg.algo, cfg.train
    _check(a.name in METHOD_CONFIGS, "algo.name", a.name, f"must be one of {list(METHOD_CONFIGS)}")
    _check(isinstance(a, METHOD_CONFIGS[a.name]), "algo.name", a.name,
           f"is not the method of its config class {type(a).__name__} (choose the method with algo=NAME)")
    own = set(method_keys(a.name))

    def check(key: str, cond: Any, allowed: str, value: Any = None, shown: str | None = None) -> None:
        """``cond(a)`` for a method that has ``key`` (a key it lacks was refused when composed)."""
        if key in own:
            _check(cond(a), f"algo.{shown or key}", getattr(a, key) if value is None else value(a), allowed)

    check("gamma", lambda a: 0 <= a.gamma < 1, "must lie in [0, 1)")
    check("n_steps", lambda a: a.n_steps >= 1, "must be >= 1 (1 = one-step targets)")
    check("lr", lambda a: a.lr > 0, "must be > 0")
    check("hidden_layers", lambda a: a.hidden_layers >= 1 and a.hidden_units >= 1, "must both be >= 1",
          lambda a: (a.hidden_layers, a.hidden_units), "hidden_layers/hidden_units")
    check("n_quantiles", lambda a: a.n_quantiles >= 1, "must be >= 1")
    check("teacher", lambda a: a.teacher in TEACHERS, f"must be one of {list(TEACHERS)}")
    check("teacher_weight", lambda a: a.teacher_weight >= 0, "must be >= 0")
    check("teacher_margin", lambda a: a.teacher_margin >= 0, "must be >= 0")
    check("tau_grid", lambda a: a.tau_grid in TAU_GRIDS, f"must be one of {list(TAU_GRIDS)}")
    check("huber_eta", lambda a: a.huber_eta > 0, "must be > 0")
    check("mean_mixer", lambda a: a.mean_mixer in MEAN_MIXERS, f"must be one of {list(MEAN_MIXERS)}")
    check("mixing_embed_dim", lambda a: a.mixing_embed_dim >= 1, "must be >= 1")
    check("lambda_opt", lambda a: a.lambda_opt >= 0, "must be >= 0")
    check("lambda_nopt", lambda a: a.lambda_nopt >= 0, "must be >= 0")
    check("joint_hidden_units", lambda a: a.joint_hidden_units >= 1, "must be >= 1")
    check("td_loss", lambda a: a.td_loss in TD_LOSSES, f"must be one of {list(TD_LOSSES)}")
    check("target_update_episodes", lambda a: a.target_update_episodes >= 1, "must be >= 1")
    check("soft_update_tau", lambda a: a.soft_update_tau is None or 0 < a.soft_update_tau <= 1,
          "must lie in (0, 1] or be null")
    check("grad_clip_norm", lambda a: a.grad_clip_norm > 0, "must be > 0")
    check("eps_start", lambda a: 0 <= a.eps_end <= a.eps_start <= 1, "must satisfy 0 <= eps_end <= eps_start <= 1",
          lambda a: (a.eps_start, a.eps_end), "eps_start/eps_end")
    check("eps_fraction", lambda a: 0 < a.eps_fraction <= 1, "must lie in (0, 1]")
    check("reward_scale", lambda a: a.reward_scale > 0, "must be > 0 (a scale keeps the optimal policy)")
    check("ppo_epochs", lambda a: a.ppo_epochs >= 1, "must be >= 1")
    check("num_minibatches", lambda a: 1 <= a.num_minibatches <= t.frames_per_batch,
          f"must lie in [1, train.frames_per_batch={t.frames_per_batch}]")
    check("clip_epsilon", lambda a: 0 < a.clip_epsilon < 1, "must lie in (0, 1)")
    check("entropy_coef", lambda a: a.entropy_coef >= 0, "must be >= 0")
    check("critic_coef", lambda a: a.critic_coef > 0, "must be > 0")
    check("gae_lambda", lambda a: 0 <= a.gae_lambda <= 1, "must lie in [0, 1]")
    check("passes", lambda a: a.passes >= 1, "must be >= 1 (coordinate-descent sweeps of the planner)")
    _check(cfg.num_envs >= 1, "num_envs", cfg.num_envs, "must be >= 1")
    _check(t.num_seeds >= 1, "train.num_seeds", t.num_seeds, "must be >= 1")
    _check(t.frames_per_batch >= cfg.num_envs and t.frames_per_batch % cfg.num_envs == 0,
           "train.frames_per_batch", t.frames_per_batch, f"must be a positive multiple of num_envs={cfg.num_envs}")
    _check(t.total_frames >= t.frames_per_batch, "train.total_frames", t.total_frames,
           f"must be >= train.frames_per_batch={t.frames_per_batch}")
    _check(t.updates_per_batch >= 0, "train.updates_per_batch", t.updates_per_batch, "must be >= 0")
    _check(t.batch_size >= 1, "train.batch_size", t.batch_size, "must be >= 1")
    _check(t.buffer_size >= t.batch_size, "train.buffer_size", t.buffer_size,
           f"must be >= train.batch_size={t.batch_size}")
    _check(t.eval_every_batches >= 1, "train.eval_every_batches", t.eval_every_batches, "must be >= 1")
    _check(t.eval_episodes >= 1, "train.eval_episodes", t.eval_episodes, "must be >= 1")
    _check(t.checkpoint_every_batches >= 1, "train.checkpoint_every_batches", t.checkpoint_every_batches,
           "must be >= 1")
    _check(t.threads >= 0, "train.threads", t.threads, "must be >= 0")
    _check(cfg.device == "cpu" or cfg.device.startswith("cuda"), "device", cfg.device, "must be cpu or cuda[:i]")
    validate_experiment_config(cfg)


def validate_experiment_config(cfg: "RootConfig") -> None:
    """Range checks of ``sweep_mode`` and the ``experiment`` node; raises :class:`ConfigError`."""
    x = cfg.experiment
    _check(cfg.sweep_mode in SWEEP_MODES, "sweep_mode", cfg.sweep_mode, f"must be one of {list(SWEEP_MODES)}")
    _check(0 < x.ci_level < 1, "experiment.ci_level", x.ci_level, "must lie in (0, 1)")
    _check(x.bootstrap_resamples >= 1, "experiment.bootstrap_resamples", x.bootstrap_resamples, "must be >= 1")
    _check(0 < x.converge_tolerance < 1, "experiment.converge_tolerance", x.converge_tolerance, "must lie in (0, 1)")
    _check(x.converge_window_evals >= 1, "experiment.converge_window_evals", x.converge_window_evals, "must be >= 1")
    _check(0 <= x.episode_index < cfg.train.eval_episodes, "experiment.episode_index", x.episode_index,
           f"must lie in [0, train.eval_episodes={cfg.train.eval_episodes})")
    if x.swept_key is not None:
        _check(x.swept_key.split(".")[0] in ("env", "channel"), "experiment.swept_key", x.swept_key,
               "must be a key of the scenario (env.* or channel.*)")
        _check(len(x.values) >= 1, "experiment.values", list(x.values), "must hold at least one value")
        if x.evaluable:
            _check(x.swept_key not in SPACE_KEYS, "experiment.evaluable", x.evaluable,
                   f"must be false: {x.swept_key} {SPACE_KEYS.get(x.swept_key)}")
    if cfg.sweep_mode == "evaluate" and x.name is not None:
        _check(x.evaluable and x.swept_key is not None, "sweep_mode", cfg.sweep_mode,
               f"experiment {x.name} sweeps what a policy is trained on (its networks, trajectory or learning "
               "curves), so only retrain is allowed")
        _check(x.nominal is not None, "experiment.nominal", x.nominal, "must be set for sweep_mode=evaluate")


def _check_known_keys(node: Any, schema: Any, prefix: str) -> None:
    """Raise :class:`ConfigError` for a key of ``node`` that ``schema`` (a structured node) lacks."""
    if not isinstance(node, DictConfig) or not isinstance(schema, DictConfig):
        return
    for key in node.keys():
        path = f"{prefix}.{key}" if prefix else str(key)
        if key not in schema:
            raise ConfigError(path, node[key], f"unknown key; allowed keys here: {sorted(schema.keys())}")
        _check_known_keys(node[key], schema[key], path)


def _algo_values(node: Any, prefix: str) -> tuple[type, dict[str, Any]]:
    """The chosen method's class and the keys ``node`` (an ``algo`` node) sets: ``None`` is the
    method's own default (the composed node holds every method's keys, unset ones ``None``). A key
    the method's class lacks raises :class:`ConfigError` naming the key and the method."""
    values = dict(node) if isinstance(node, dict) else OmegaConf.to_container(node, resolve=True)
    name = values.get("name", AlgoConfig.name)
    if name not in METHOD_CONFIGS:
        raise ConfigError(f"{prefix}.name", name, f"must be one of {list(METHOD_CONFIGS)} (choose with algo=NAME)")
    keys = method_keys(name)
    values = {key: value for key, value in values.items() if value is not None}
    for key, value in values.items():
        if key not in keys:
            owners = key_owners(key)
            raise ConfigError(f"{prefix}.{key}", value, f"not a key of algo={name}"
                              + (f" (a key of {owners})" if owners else "") + f"; algo={name} has {keys}")
    return METHOD_CONFIGS[name], values


def to_structured(cfg: Any, schema: type = RootConfig, prefix: str = "") -> Any:
    """Merge ``cfg`` (DictConfig, dict or dataclass) into ``schema`` and return the dataclass object.

    Unknown keys (also ones forced in with Hydra's ``+``) raise :class:`ConfigError` naming the key;
    wrong types raise OmegaConf's errors, which name the key too. The ``algo`` node becomes the
    chosen method's own class (:data:`~uavtrack_rl.algorithms.configs.METHOD_CONFIGS`): a key of
    another method is refused naming the key and the method.
    """
    if isinstance(cfg, schema) and (schema is not RootConfig or type(cfg.algo) is METHOD_CONFIGS.get(cfg.algo.name)):
        return cfg
    if schema is AlgoConfig or (isinstance(schema, type) and issubclass(schema, AlgoConfig)):
        cls, values = _algo_values(cfg if not isinstance(cfg, AlgoConfig) else asdict(cfg), prefix or "algo")
        return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(cls), values))
    if isinstance(cfg, RootConfig):
        cfg = asdict(cfg)
    node = cfg if isinstance(cfg, DictConfig) else OmegaConf.create(cfg)
    base = OmegaConf.structured(schema)
    algo = None
    if schema is RootConfig:
        cls, values = _algo_values(node.get("algo", {}), f"{prefix}.algo" if prefix else "algo")
        algo = OmegaConf.merge(OmegaConf.structured(cls), values)  # types checked as everywhere
        node = OmegaConf.masked_copy(node, [key for key in node.keys() if key != "algo"])
    _check_known_keys(node, base, prefix)
    merged = OmegaConf.merge(base, node)
    if algo is not None:
        merged.algo = algo
    return OmegaConf.to_object(merged)


def _chosen(group: str, overrides: list[str], default: str) -> str:
    """The option of config group ``group`` the overrides choose (``algo=vdn``), else ``default``."""
    chosen = default
    for item in overrides:
        name, sep, value = item.lstrip("+~").partition("=")
        if sep and name == group:
            chosen = value
    return chosen


def _unknown_key_line(key: str, value: str, overrides: list[str]) -> str:
    """``invalid config value KEY=VALUE: not a key of ...`` with the keys its node does have."""
    parent, _, leaf = key.rpartition(".")
    if parent == "algo":
        name = _chosen("algo", overrides, AlgoConfig.name)
        if name in METHOD_CONFIGS:
            owners = key_owners(leaf)
            return str(ConfigError(key, value, f"not a key of algo={name}" + (f" (a key of {owners})" if owners
                                   else " nor of any method") + f"; algo={name} has {method_keys(name)}"))
    node = OmegaConf.select(OmegaConf.structured(RootConfig), parent) if parent else OmegaConf.structured(RootConfig)
    if isinstance(node, DictConfig):
        return str(ConfigError(key, value, f"not a key of {parent or 'the root'}; it has {list(node.keys())}"))
    return str(ConfigError(key, value, "not a config key"))


def _hydra_error_line(err: BaseException, overrides: list[str]) -> str:
    """One line for an error of Hydra's composition: the override's key and value (where the error
    names one) and what is allowed, e.g. ``invalid config value algo.lrr=0.1: not a key of algo=zdrl; ...``."""
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError

    cause = err.__cause__ if err.__cause__ is not None else err
    text = str(err).split("Config search path")[0]  # Hydra's search path says nothing about the value
    reason = " ".join(str(cause).split("\n")[0].split())
    key = getattr(cause, "full_key", None)
    found = re.search(r"Could not (?:override|find|load|append to) '([^']+)'", text)
    if key is None and found:  # "Could not override 'algo.lrr'." / "Could not find 'algo/foo'"
        key = found.group(1)
    message = " ".join(line.strip() for line in text.split("\n") if line.strip())
    if key and "/" in key and "Available options in" in message:  # algo=foo: an unknown option of a group
        group, _, value = key.rpartition("/")
        options = message.split("Available options in", 1)[1].split(":", 1)[1].split()
        return str(ConfigError(group.replace("/", "."), value, f"must be one of {options}"))
    if key:
        for item in reversed(overrides):  # the last one of a key is the one that counts
            name, sep, value = item.lstrip("+~").partition("=")
            if sep and name in (key, key.replace("/", ".")):
                if isinstance(cause, (ConfigKeyError, ConfigAttributeError)) and "not in" in reason:
                    return _unknown_key_line(name, value, overrides)
                return f"invalid config value {name}={value}: {reason if reason != message else message}"
    return message if reason in message else f"{message}: {reason}"


def config_error_line(err: BaseException, overrides: list[str]) -> Optional[str]:
    """The one line (key, value, what is allowed) for a configuration error: a :class:`ConfigError`,
    the package's other ``invalid config value`` / ``invalid value`` errors and Hydra's composition
    and override errors; ``None`` for any other exception."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    if isinstance(err, ConfigError):
        return str(err)
    if isinstance(err, (HydraException, OmegaConfBaseException)):
        return _hydra_error_line(err, overrides)
    if isinstance(err, (ValueError, FileNotFoundError)) and str(err).startswith(("invalid config value",
                                                                                 "invalid value")):
        return " ".join(str(err).split())
    return None


@contextlib.contextmanager
def one_line_errors(overrides: list[str]):
    """Report a bad configuration as a command line user wants it: ``error: <one line>`` on stderr
    (:func:`config_error_line`), no traceback, exit status 2; anything else propagates with its
    traceback."""
    try:
        yield
    except Exception as err:
        line = config_error_line(err, overrides)
        if line is None:
            raise
        _exit_with(line)


def _exit_with(line: str) -> None:
    print(f"error: {line}", file=sys.stderr)
    raise SystemExit(2)
