"""Evaluate a trained run on another scenario: ``python -m uavtrack_rl.evaluate RUN_DIR [key=value ...]``.

Loads ``RUN_DIR/checkpoint.pt`` with ``torch.load(weights_only=True)`` (a checkpoint that needs
arbitrary unpickling is refused, so runs made by others are safe to read), rebuilds the method from
the configuration stored in the checkpoint, and evaluates its greedy policy and the reference
policies on the scenario the overrides describe, on the run's own evaluation set
(``train.eval_episodes`` scenarios seeded with ``train.eval_seed``). Without overrides this
reproduces the run's final evaluation.

Examples::

    python -m uavtrack_rl.evaluate outputs/2026-12-15/17-00-00 env.trajectory.speed_mps=22
    python -m uavtrack_rl.evaluate RUN env.init.mode=distance env.init.distance_m=300 --out d300.json
    python -m uavtrack_rl.evaluate RUN channel=dense_urban env=c_curve
    python -m uavtrack_rl.evaluate RUN --policy onnx   # the models of python -m uavtrack_rl.export RUN

An override may change the scenario (``env.*``, ``channel.*``, ``env=NAME``, ``channel=NAME``,
``localization=NAME``) and the evaluation set (``train.eval_episodes``, ``train.eval_seed``); one
that changes the observation or action space, or describes the training, is refused with the key
and the reason.
The same code evaluates the points of ``sweep_mode=evaluate`` (:mod:`uavtrack_rl.training.sweep`).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any, Sequence

from uavtrack_rl.config import config_error_line, to_structured

RUN_DIR_KEY = "RUN_DIR"  # how errors name the run directory argument


def load_policy_factory(run_dir: str | Path) -> tuple[Any, Any]:
    """The run's config (:class:`~uavtrack_rl.config.RootConfig`) and a ``policy_for(env)`` that
    returns its trained greedy policy (scripted runs: the script built on ``env``)."""
    from uavtrack_rl.algorithms import build_algorithm
    from uavtrack_rl.envs import make_env
    from uavtrack_rl.training.trainer import read_checkpoint

    state = read_checkpoint(run_dir, key=RUN_DIR_KEY)
    if "config" not in state:
        raise ValueError(f"invalid value {RUN_DIR_KEY}={str(run_dir)!r}: its checkpoint holds no config")
    cfg = to_structured(state["config"])
    if "loss" not in state:  # random / pursuit runs train nothing
        return cfg, lambda env: build_algorithm(env, cfg.algo, cfg.train.total_frames).policy
    env = make_env(cfg, num_envs=cfg.num_envs, seed=cfg.seed)
    algo = build_algorithm(env, cfg.algo, cfg.train.total_frames)
    algo.loss.load_state_dict(state["loss"])
    return cfg, lambda env: algo.policy


def evaluate_run(run_dir: str | Path, overrides: Sequence[str] = (), references: bool = True,
                 episode_index: int | None = None, policy: str = "torch",
                 models_dir: str | Path | None = None) -> dict[str, Any]:
    """The scenario record (``eval``, ``reference``, optional ``episode``) of ``run_dir``'s policy on
    its configuration with ``overrides`` applied (see the module docstring). ``policy="onnx"`` flies
    the run's exported models (``models_dir``, default ``RUN_DIR/export``; :mod:`uavtrack_rl.export`)."""
    from uavtrack_rl.training.sweep import check_same_spaces, evaluate_scenario, scenario_config

    if policy == "onnx":
        from uavtrack_rl.export import onnx_policy_factory

        trained, policy_for = onnx_policy_factory(run_dir, models_dir)
    else:
        trained, policy_for = load_policy_factory(run_dir)
    scenario = scenario_config(trained, overrides)
    if overrides:
        check_same_spaces(trained, scenario, overrides)
    if scenario.train.threads:
        import torch

        torch.set_num_threads(scenario.train.threads)
    record = evaluate_scenario(policy_for, scenario, references=None if references else [],
                               episode_index=episode_index)
    return {"run_dir": str(run_dir), "algo": trained.algo.name, "seed": trained.seed,
            "overrides": list(overrides), **record}


def format_table(record: dict[str, Any]) -> str:
    """The metrics of a record as a plain-text table (one row per policy)."""
    cols = (("error_m", "mean err (m)"), ("error_median_m", "median (m)"), ("error_rmse_m", "RMSE (m)"),
            ("crlb_m", "CRLB (m)"), ("reward_sum", "reward sum"), ("violation_rate", "violations"),
            ("failure_rate", "failures"))
    rows = [(record["algo"], record["eval"])] + list(record["reference"].items())
    lines = [f"{'policy':10s}" + "".join(f"{title:>14s}" for _, title in cols)]
    for name, metrics in rows:
        lines.append(f"{name:10s}" + "".join(f"{metrics[key]:14.3f}" for key, _ in cols))
    return "\n".join(lines)


def default_output(run_dir: str | Path, overrides: Sequence[str]) -> Path:
    """``RUN_DIR/evaluations/<overrides>.json`` (``nominal.json`` without overrides)."""
    slug = ",".join(overrides) if overrides else "nominal"
    slug = re.sub(r"[^A-Za-z0-9._=,+-]", "_", slug)[:200]
    return Path(run_dir) / "evaluations" / f"{slug}.json"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m uavtrack_rl.evaluate",
        description="Evaluate a trained run's greedy policy (and the references) on another scenario.")
    parser.add_argument("run_dir", metavar=RUN_DIR_KEY, help="a run directory holding checkpoint.pt")
    parser.add_argument("overrides", nargs="*", help="key=value scenario overrides (Hydra syntax)")
    parser.add_argument("--out", type=Path, default=None, help="JSON file to write "
                        "(default RUN_DIR/evaluations/<overrides>.json)")
    parser.add_argument("--no-references", action="store_true", help="evaluate the trained policy only")
    parser.add_argument("--episode", type=int, default=None, metavar="INDEX",
                        help="also store evaluation scenario INDEX's trajectories")
    parser.add_argument("--policy", choices=("torch", "onnx"), default="torch",
                        help="fly the torch policy or the run's exported ONNX models (python -m uavtrack_rl.export)")
    parser.add_argument("--models", type=Path, default=None, metavar="DIR",
                        help="the exported models of --policy onnx (default RUN_DIR/export)")
    args = parser.parse_args(argv)
    try:
        record = evaluate_run(args.run_dir, args.overrides, references=not args.no_references,
                              episode_index=args.episode, policy=args.policy, models_dir=args.models)
    except Exception as err:  # a bad key or value: one line naming it, exit status 2
        line = config_error_line(err, args.overrides)
        if line is None and not isinstance(err, (ValueError, FileNotFoundError)):
            raise
        print(f"error: {line or ' '.join(str(err).split())}", file=sys.stderr)
        return 2
    out = args.out or default_output(args.run_dir, args.overrides)
    if args.policy != "torch":
        record["policy"] = args.policy
        out = args.out or out.with_suffix(f".{args.policy}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2, default=float))
    scenario = " ".join(args.overrides) or "the run's own"
    flown = "" if args.policy == "torch" else f" ({args.policy} models)"
    print(f"{record['algo']} (seed {record['seed']}) from {args.run_dir}{flown}, scenario: {scenario}")
    print(format_table(record))
    print(f"written: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
