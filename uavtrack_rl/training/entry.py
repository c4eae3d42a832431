"""``train.py``'s entry point: one run, or the K seeds of a ``train.num_seeds`` run, new or resumed.

It picks between :mod:`uavtrack_rl.training.trainer` (one run) and :mod:`uavtrack_rl.training.seeds`
(K runs in one process), finds the checkpoints a run continues from, and writes an experiment's
``results.json``. It sits above both modules, which import nothing from it.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from uavtrack_rl.config import to_structured
from uavtrack_rl.training import sweep
from uavtrack_rl.training.seeds import SeedRuns, seed_config, seed_dirs
from uavtrack_rl.training.trainer import CHECKPOINT, Trainer, read_checkpoint


# Keys that may differ between a run's checkpoint and the config that finds it (auto_resume).
_RUNTIME_KEYS = ("resume", "auto_resume", "device")
_RUNTIME_TRAIN_KEYS = ("threads", "progress", "max_minutes")


def _flat_hparams(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested config -> ``{"a.b": scalar}`` as TensorBoard's hparams need (lists and None as text)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flat_hparams(value, name + "."))
        else:
            flat[name] = value if isinstance(value, (int, float, str, bool)) else str(value)
    return flat


def _config_difference(saved: dict[str, Any], current: dict[str, Any], prefix: str = "") -> str | None:
    """The first key whose value differs between two config trees (``a.b: old -> new``), or None."""
    for key in sorted(set(saved) | set(current)):
        path = f"{prefix}{key}"
        if path in _RUNTIME_KEYS or (prefix == "train." and key in _RUNTIME_TRAIN_KEYS):
            continue
        a, b = saved.get(key), current.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            diff = _config_difference(a, b, path + ".")
            if diff:
                return diff
        elif a != b:
            return f"{path}: {a!r} -> {b!r}"
    return None


def run(cfg: Any, run_dir: str | Path, choices: dict[str, str] | None = None) -> dict[str, Any]:
    """Entry point of ``train.py``: a new run in ``run_dir``, or ``cfg.resume`` continued in place
    with the configuration it was started with. With ``auto_resume`` (default) a ``run_dir`` that
    already holds a checkpoint of the same configuration continues from it (a requeued or restarted
    cluster job). After training, an experiment's scenarios are evaluated into ``results.json``
    (:func:`uavtrack_rl.training.sweep.experiment_results`); ``choices`` are Hydra's config-group
    choices, recorded there. With ``train.num_seeds = K > 1`` the K seeds train in one process into
    ``run_dir/seed<s>/`` (:class:`~uavtrack_rl.training.seeds.SeedRuns`) and the list of their
    results comes back; ``resume=<run_dir>`` continues all of them, ``resume=<run_dir>/seed<s>`` one
    alone."""
    if cfg.resume:
        run_dir = Path(cfg.resume)
        if not (run_dir / CHECKPOINT).exists() and any(run_dir.glob(f"seed*/{CHECKPOINT}")):
            cfg = _seeds_root_config(run_dir)  # a K-seed run's folder
        else:
            cfg = OmegaConf.create(read_checkpoint(run_dir)["config"])
        cfg.resume = str(run_dir)
    structured = to_structured(cfg)
    seeds = [(structured.seed, Path(run_dir))]
    if structured.train.num_seeds > 1:
        seeds = seed_dirs(run_dir, structured)
    states = [None] * len(seeds)
    for i, (seed, path) in enumerate(seeds):
        if (path / CHECKPOINT).exists() and (cfg.resume or cfg.get("auto_resume", True)):
            states[i] = read_checkpoint(path, key="resume" if cfg.resume else "hydra.run.dir")
            diff = _config_difference(states[i]["config"], asdict(seed_config(structured, seed)))
            if diff is not None and not cfg.resume:
                raise ValueError(f"invalid config value hydra.run.dir={str(run_dir)!r}: {path} holds a checkpoint "
                                 f"of another configuration ({diff}); use a new run directory, continue it with "
                                 f"resume={path}, or set auto_resume=false to start it over")
    if any(state is not None for state in states) and not all(state is not None for state in states):
        missing = [str(path) for (_, path), state in zip(seeds, states) if state is None]
        raise ValueError(f"invalid config value hydra.run.dir={str(run_dir)!r}: some seeds of this "
                         f"train.num_seeds={len(seeds)} run have a checkpoint and {missing} have none")
    multi = SeedRuns(cfg, run_dir, states if states[0] is not None else None) if len(seeds) > 1 else None
    trainers = multi.trainers if multi else [Trainer(cfg, run_dir, resume=states[0] or False)]
    points = [sweep.plan(tr.cfg) for tr in trainers]  # every evaluation point validated before training
    for tr in trainers:
        if tr.algo.trainable:
            tr.logger.log_hparams(_flat_hparams(asdict(tr.cfg)))
    all_results = multi.train() if multi else [trainers[0].train()]
    if structured.experiment.name is not None:
        for i, tr in enumerate(trainers):
            tr.extra_results = sweep.experiment_results(tr.cfg, tr.algo, points[i], choices)
            all_results[i] = tr.write_results()
    return all_results if multi else all_results[0]


def _seeds_root_config(run_dir: Path) -> Any:
    """The config of the K-seed run in ``run_dir`` (``resume=<its folder>``), from its seeds' checkpoints."""
    found = sorted(int(p.parent.name.removeprefix("seed")) for p in run_dir.glob(f"seed*/{CHECKPOINT}"))
    cfg = OmegaConf.create(read_checkpoint(run_dir / f"seed{found[0]}")["config"])
    if found != list(range(found[0], found[0] + len(found))):
        raise ValueError(f"invalid config value resume={str(run_dir)!r}: its seed folders {found} are not "
                         "consecutive seeds of one train.num_seeds run")
    cfg.train.num_seeds = len(found)
    return cfg


__all__ = ["run"]
