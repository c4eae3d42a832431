"""Scenarios of a trained policy: evaluation away from the training scenario (docs/experiments.md).

One code path serves the evaluation command (``python -m uavtrack_rl.evaluate RUN_DIR key=value``)
and the experiments' ``sweep_mode``:

- ``retrain``: every job trains at its own swept value; after training the final greedy policy is
  evaluated once more on its own scenario, so every run stores the same per-scenario record;
- ``evaluate``: a job trains once at ``experiment.nominal``; after training its final greedy policy
  (and the reference policies) are evaluated at every value of ``experiment.values``.

A *point* is a list of override strings (``["env.trajectory.speed_mps=22"]``) applied to the trained
run's configuration. An override may change the scenario (``env.*``, ``channel.*``, the ``env=``,
``channel=`` and ``localization=`` groups) and the evaluation set (``train.eval_episodes``,
``train.eval_seed``); one that changes the observation or action space
(:data:`uavtrack_rl.config.SPACE_KEYS`, or any key that changes the env's shapes) or describes the
training is refused, naming the key and why.

Each evaluated scenario becomes one record of ``results.json``'s ``scenarios`` list::

    {"overrides": [...], "x": 22.0, "eval": {metrics}, "reference": {"random": {...}, ...},
     "episode": {"target_m": (V, 3), "estimate_m": (V, 3), "uav_m": (V, A, 3), "error_m": (V,), ...}}
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from typing import Any, Callable, Sequence

import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase

from uavtrack_rl import CONF_DIR
from uavtrack_rl.algorithms import Algorithm, build_algorithm
from uavtrack_rl.algorithms.configs import method_config
from uavtrack_rl.config import (
    SPACE_KEYS,
    ConfigError,
    RootConfig,
    to_structured,
    validate_env_config,
    validate_train_config,
)
from uavtrack_rl.envs import UAVTrackingEnv, make_env
from uavtrack_rl.training.evaluation import evaluate
from uavtrack_rl.training.references import REFERENCE_NAMES, shared_reference

#: Config groups an override may switch, and the node their YAML is merged onto (the run's own).
SCENARIO_GROUPS = {"env": "env", "channel": "channel", "localization": "env.localization"}
#: Non-scenario keys an override may set: they describe the evaluation, not the policy.
EVALUATION_KEYS = ("train.eval_episodes", "train.eval_seed", "train.threads", "device")

Policy = Callable[[TensorDictBase], TensorDictBase]


def _parse(overrides: Sequence[str], what: str) -> list[tuple[str, Any]]:
    """``key=value`` strings -> (key, Python value), with Hydra's own override grammar."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    parser = OverridesParser.create()
    parsed = []
    for text in overrides:
        try:
            (ov,) = parser.parse_overrides([text])
        except HydraException as err:
            raise ConfigError(what, text, f"must be key=value in Hydra's override syntax ({err})") from err
        if ov.is_sweep_override() or ov.is_delete() or ov.is_add() or ov.is_force_add():
            raise ConfigError(what, text, "must be a plain key=value (no sweep, no +/~ prefix)")
        parsed.append((ov.key_or_group, ov.value()))
    return parsed


def _refusal(key: str) -> str | None:
    """Why ``key`` may not change at evaluation time, or None if it may."""
    if key in SPACE_KEYS:
        return f"the policy was trained with the run's value: {SPACE_KEYS[key]}"
    root = key.split(".")[0]
    if root in ("env", "channel") or key in SCENARIO_GROUPS or key in EVALUATION_KEYS:
        return None
    return ("it describes the training or the networks, not the scenario; allowed: env.*, channel.*, "
            f"{', '.join(g + '=NAME' for g in SCENARIO_GROUPS)}, {', '.join(EVALUATION_KEYS)}")


def scenario_config(base: RootConfig | dict[str, Any], overrides: Sequence[str], what: str = "override"
                    ) -> RootConfig:
    """The trained run's config ``base`` with ``overrides`` applied, validated.

    ``env=NAME`` / ``channel=NAME`` / ``localization=NAME`` merge ``conf/<group>/NAME.yaml`` onto the
    run's own node (so the run's other settings, e.g. a fixed-distance start, stay). Raises
    :class:`ConfigError` naming the key for a refused key, an unknown key or an out-of-range value.
    """
    tree = OmegaConf.create(asdict(base) if isinstance(base, RootConfig) else base)
    for key, value in _parse(overrides, what):
        why = _refusal(key)
        if why is not None:
            raise ConfigError(key, value, f"cannot change when evaluating a trained policy: {why}")
        if key in SCENARIO_GROUPS:
            path = CONF_DIR / key / f"{value}.yaml"
            if not path.exists():
                options = sorted(p.stem for p in (CONF_DIR / key).glob("*.yaml"))
                raise ConfigError(key, value, f"must be one of {options}")
            node = SCENARIO_GROUPS[key]
            OmegaConf.update(tree, node, OmegaConf.merge(OmegaConf.select(tree, node), OmegaConf.load(path)),
                             merge=False)
        else:
            if OmegaConf.select(tree, key, default="__missing__") == "__missing__":
                raise ConfigError(key, value, "unknown key")
            OmegaConf.update(tree, key, value, merge=False)
    cfg = to_structured(tree)
    validate_env_config(cfg.env, cfg.channel)
    validate_train_config(cfg)
    return cfg


def check_same_spaces(trained: RootConfig, scenario: RootConfig, overrides: Sequence[str]) -> None:
    """Refuse a scenario whose env has other agents, observation size or actions than the trained one."""
    a, b = make_env(trained, num_envs=1), make_env(scenario, num_envs=1)
    for name in ("n_agents", "obs_dim", "n_actions"):
        if getattr(a, name) != getattr(b, name):
            raise ConfigError(" ".join(overrides), f"{name} {getattr(a, name)} -> {getattr(b, name)}",
                              "an evaluation override may not change the observation or action space")


def episode_record(rollout: TensorDictBase, position_scale: float, index: int) -> dict[str, Any]:
    """One evaluation episode of ``rollout`` ``(E, V)`` as lists: true and estimated target path
    ``(V, 3)``, UAV paths ``(V, A, 3)`` (m), per-slot error and CRLB ``(V,)`` (m)."""
    nxt = rollout.get("next")[index]

    def lst(t: torch.Tensor) -> list:
        return t.detach().double().cpu().tolist()

    return {
        "index": index,
        "target_m": lst(nxt.get("target_position")),
        "estimate_m": lst(nxt.get("estimate")),
        "uav_m": lst(nxt.get(("agents", "observation"))[..., :3] / position_scale),
        "error_m": lst(nxt.get("error_m").squeeze(-1)),
        "crlb_m": lst(nxt.get("crlb_m").squeeze(-1)),
    }


def evaluate_scenario(policy_for: Callable[[UAVTrackingEnv], Policy], cfg: RootConfig,
                      references: Sequence[str] | None = None, episode_index: int | None = None
                      ) -> dict[str, Any]:
    """Greedy metrics of ``policy_for(env)`` and of the reference policies on ``cfg``'s evaluation set.

    The env holds ``cfg.train.eval_episodes`` scenarios seeded with ``cfg.train.eval_seed`` (the
    trainer's own evaluation set), and each reference runs under ``torch.manual_seed(eval_seed)`` as
    the trainer runs them, so with the run's own config this reproduces its final evaluation.
    """
    t = cfg.train
    env = make_env(cfg, num_envs=t.eval_episodes, seed=t.eval_seed)
    metrics, rollout = evaluate(policy_for(env), env, t.eval_seed)
    record: dict[str, Any] = {"eval": metrics, "reference": {}}
    for name in REFERENCE_NAMES if references is None else references:
        def run(name: str = name) -> dict[str, float]:
            return evaluate(build_algorithm(env, method_config(name), t.total_frames).policy, env, t.eval_seed)[0]
        record["reference"][name] = shared_reference(cfg, name, run)  # seeded as the trainer's; once per multirun
    if episode_index is not None:
        record["episode"] = episode_record(rollout, cfg.env.obs.position_scale, episode_index)
    return record


def experiment_points(cfg: RootConfig) -> list[list[str]]:
    """The override lists a run evaluates after training (see the module docstring)."""
    x = cfg.experiment
    if x.swept_key is None or cfg.sweep_mode == "retrain":
        return [[]]
    return [[f"{x.swept_key}={json.dumps(v)}"] for v in x.values]


def plan(cfg: RootConfig) -> list[tuple[list[str], RootConfig]]:
    """Every point's validated config, built before training so a bad value stops nothing half-way."""
    points = []
    for overrides in experiment_points(cfg):
        scenario = scenario_config(cfg, overrides, what="experiment.values")
        if overrides:
            check_same_spaces(cfg, scenario, overrides)
        points.append((overrides, scenario))
    return points


def experiment_results(cfg: RootConfig, algo: Algorithm, points: list[tuple[list[str], RootConfig]],
                       choices: dict[str, str] | None = None) -> dict[str, Any]:
    """After training an experiment's run (``experiment.name`` set): ``algo``'s final greedy policy
    (a scripted one built again on each scenario's env, as it is shaped by its env) evaluated at
    ``points`` (:func:`plan`). Returns what the run's ``results.json`` adds: ``experiment``,
    ``choices``, ``config``, ``scenarios`` and ``scenarios_time_s`` (the trainer writes it)."""
    t0 = time.perf_counter()
    if algo.trainable:
        def policy_for(env):
            return algo.policy
    else:
        def policy_for(env):
            return build_algorithm(env, cfg.algo, cfg.train.total_frames).policy
    scenarios = []
    for overrides, scenario in points:
        record = evaluate_scenario(policy_for, scenario, episode_index=cfg.experiment.episode_index)
        scenarios.append({"overrides": overrides, "x": _swept_value(scenario), **record})
    return {
        "experiment": {**asdict(cfg.experiment), "sweep_mode": cfg.sweep_mode, "preset": (choices or {}).get("preset")},
        "choices": dict(choices or {}),
        "config": asdict(cfg),
        "scenarios": scenarios,
        "scenarios_time_s": time.perf_counter() - t0,
    }


def _swept_value(cfg: RootConfig) -> Any:
    key = cfg.experiment.swept_key
    return None if key is None else OmegaConf.select(OmegaConf.structured(cfg), key)


__all__ = ["scenario_config", "check_same_spaces", "evaluate_scenario", "experiment_points", "plan",
           "experiment_results", "episode_record", "REFERENCE_NAMES"]
