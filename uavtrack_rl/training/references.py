"""The reference policies' evaluations, shared by the runs of one Hydra multirun.

Random, pursuit and the planner are evaluated by every run on its evaluation scenarios, and by an
experiment's run at every swept value (``sweep_mode=evaluate``). They do not depend on the trained
method or its seed, so in a multirun every run after the first would repeat the same rollouts: on
2,048 scenarios the three take about ten times one learned policy's evaluation (the planner most).
:func:`shared_reference` keeps each result in ``SWEEP_DIR/.references/`` keyed by everything it
depends on (the env, channel and device config, the evaluation seed and size, the reference's name,
torch's thread count) and returns a stored one instead of evaluating again. A single run
(``python train.py ...`` without ``-m``) stores nothing and always evaluates.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable

import torch

REFERENCE_NAMES = ("random", "pursuit", "planner")


def multirun_directory() -> Path | None:
    """``SWEEP_DIR/.references`` inside a Hydra multirun's job, else None."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        hydra_cfg = HydraConfig.get()
    except (ImportError, ValueError):  # not inside a Hydra job
        return None
    if hydra_cfg.mode != RunMode.MULTIRUN:
        return None
    return Path(hydra_cfg.runtime.output_dir).parent / ".references"


def reference_key(cfg: Any, name: str) -> str:
    """What a reference's evaluation depends on, hashed: the scenario's config and the evaluation set."""
    what = {"env": asdict(cfg.env), "channel": asdict(cfg.channel), "device": str(cfg.device),
            "eval_seed": cfg.train.eval_seed, "eval_episodes": cfg.train.eval_episodes, "name": name,
            "threads": torch.get_num_threads()}
    return hashlib.sha256(json.dumps(what, sort_keys=True, default=str).encode()).hexdigest()[:20]


def _seeded(cfg: Any, compute: Callable[[], dict[str, float]]) -> dict[str, float]:
    """``compute()`` with torch's generator seeded by ``train.eval_seed`` and restored after: the
    same random actions in every run, whatever the method, which is what makes a stored one valid."""
    with torch.random.fork_rng():
        torch.manual_seed(cfg.train.eval_seed)
        return compute()


def shared_reference(cfg: Any, name: str, compute: Callable[[], dict[str, float]],
                     directory: Path | None = None) -> dict[str, float]:
    """``compute()``'s metrics (:func:`_seeded`), or the ones an earlier run of the same multirun
    stored for the same key; ``directory`` defaults to :func:`multirun_directory` (None: always
    ``compute()``)."""
    directory = multirun_directory() if directory is None else directory
    path = None if directory is None else directory / f"{name}-{reference_key(cfg, name)}.json"
    if path is not None and path.exists():
        return json.loads(path.read_text())
    metrics = _seeded(cfg, compute)
    if path is None:
        return metrics
    directory.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")  # two jobs may store the same key at once: same content
    tmp.write_text(json.dumps(metrics))
    os.replace(tmp, path)
    return metrics


__all__ = ["REFERENCE_NAMES", "multirun_directory", "reference_key", "shared_reference"]
