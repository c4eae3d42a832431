"""Reading a multirun folder: the jobs Hydra was asked for, the ``results.json`` each one wrote.

A multirun folder is what ``python train.py -m +experiment=NAME`` writes: ``multirun.yaml`` (the
sweep: ``hydra.sweeper.params`` plus the command line) and one sub-folder per job with ``.hydra/``
and, once the job has finished, ``results.json`` (a ``train.num_seeds=K`` job: ``seed<s>/results.json``
for each of its K seeds, read as K runs). :func:`load_multirun` checks that every job asked
for has finished, that all runs belong to one experiment, budget and sweep mode, and raises
:class:`MultirunError` with a one-line message saying what is missing or mixed otherwise.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from omegaconf import OmegaConf

import uavtrack_rl.config  # noqa: F401  (registers the uavtrack_sweep resolver multirun.yaml uses)

RESULTS = "results.json"
MULTIRUN_YAML = "multirun.yaml"


class MultirunError(RuntimeError):
    """A multirun folder that cannot be drawn: missing, partial or mixed (one-line message)."""


@dataclass
class Run:
    """One finished job: its folder, job number and ``results.json``."""

    path: Path
    job: int | None
    results: dict[str, Any]

    @property
    def algo(self) -> str:
        return self.results["algo"]

    @property
    def seed(self) -> int:
        return int(self.results["seed"])

    @property
    def config(self) -> dict[str, Any]:
        return self.results["config"]

    @property
    def experiment(self) -> dict[str, Any]:
        return self.results["experiment"]


def expected_jobs(multirun_dir: Path) -> list[list[str]] | None:
    """The override list of every job the sweep in ``multirun.yaml`` launches, in job-number order
    (Hydra's basic sweeper rule: the command line replaces a config param of the same key)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    path = multirun_dir / MULTIRUN_YAML
    if not path.exists():
        return None
    cfg = OmegaConf.load(path)
    params = OmegaConf.to_container(cfg.hydra.sweeper.params, resolve=True) or {}
    task = list(cfg.hydra.overrides.task)
    overrides = OverridesParser.create().parse_overrides([f"{k}={v}" for k, v in params.items()] + task)
    return BasicSweeper.split_arguments(overrides, None)[0]


def multirun_experiment(multirun_dir: Path) -> str | None:
    """The ``experiment.name`` a multirun folder was launched with (from ``multirun.yaml``)."""
    path = multirun_dir / MULTIRUN_YAML
    if not path.exists():
        return None
    return OmegaConf.select(OmegaConf.load(path), "experiment.name")


def _job_number(job_dir: Path) -> int | None:
    hydra_yaml = job_dir / ".hydra" / "hydra.yaml"
    if hydra_yaml.exists():
        num = OmegaConf.select(OmegaConf.load(hydra_yaml), "hydra.job.num")
        if num is not None:
            return int(num)
    return int(job_dir.name) if job_dir.name.isdigit() else None


def _describe(overrides: Sequence[str]) -> str:
    shown = [o for o in overrides if not o.startswith(("+experiment=", "preset=", "hydra"))]
    return " ".join(shown)


def load_multirun(multirun_dir: str | Path, experiments: Sequence[str]) -> list[Run]:
    """The finished runs of ``multirun_dir``, checked (see the module docstring).

    ``experiments`` are the experiment names whose runs the caller can draw (Table IV also reads
    Fig. 12's runs). Raises :class:`MultirunError` with a one-line message.
    """
    root = Path(multirun_dir)
    want = " or ".join(experiments)
    if not root.is_dir():
        raise MultirunError(f"{want}: {root} is not a folder")
    job_dirs = sorted(p for p in root.iterdir() if p.is_dir() and ((p / ".hydra").is_dir() or (p / RESULTS).exists()))
    expected = expected_jobs(root)
    if not job_dirs and expected is None:
        raise MultirunError(f"{want}: {root} holds no runs (no job folders with {RESULTS} and no {MULTIRUN_YAML})")
    runs, unfinished = [], []
    for job_dir in job_dirs:
        number = _job_number(job_dir)
        seeds = sorted(job_dir.glob(f"seed*/{RESULTS}"))  # a train.num_seeds job: one run per seed folder
        if not (job_dir / RESULTS).exists() and not seeds:
            unfinished.append(number if number is not None else job_dir.name)
            continue
        for path in seeds or [job_dir / RESULTS]:
            runs.append(Run(path.parent, number, json.loads(path.read_text())))
    if expected is not None:
        found = {r.job for r in runs}
        missing = [i for i in range(len(expected)) if i not in found]
        if missing:
            shown = ", ".join(f"#{i} ({_describe(expected[i])})" for i in missing[:3])
            more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
            raise MultirunError(f"{want}: {len(missing)} of {len(expected)} jobs under {root} have no {RESULTS} "
                                f"(not finished or not started): {shown}{more}")
    elif unfinished:
        raise MultirunError(f"{want}: jobs {unfinished} under {root} have no {RESULTS} (not finished)")
    if not runs:
        raise MultirunError(f"{want}: {root} holds no finished run")
    bare = [r.path.name for r in runs if "experiment" not in r.results or "scenarios" not in r.results]
    if bare:
        raise MultirunError(f"{want}: runs {bare} under {root} have no experiment record in {RESULTS} "
                            "(made by `python train.py` without +experiment=, or by an older version)")
    for key in ("name", "preset", "sweep_mode"):
        seen = sorted({str(r.experiment.get(key)) for r in runs})
        if len(seen) > 1:
            raise MultirunError(f"{want}: {root} mixes runs of different experiment.{key} values {seen}; "
                                "draw one multirun at a time")
    name = runs[0].experiment["name"]
    if name not in experiments:
        raise MultirunError(f"{want}: {root} holds {name} runs")
    x = runs[0].experiment
    if x.get("sweep_mode") == "evaluate" and x.get("swept_key"):
        for r in runs:
            got = [s["x"] for s in r.results["scenarios"]]
            if got != list(x["values"]):
                raise MultirunError(f"{want}: run {r.path} evaluated {x['swept_key']} at {got}, "
                                    f"not at experiment.values={x['values']}")
    return sorted(runs, key=lambda r: (r.job if r.job is not None else -1, str(r.path)))


def find_multiruns(root: str | Path) -> dict[str, list[Path]]:
    """Every multirun folder under ``root`` (one holding ``multirun.yaml``), by experiment name,
    oldest first."""
    found: dict[str, list[Path]] = {}
    for path in sorted(Path(root).rglob(MULTIRUN_YAML), key=lambda p: p.stat().st_mtime):
        name = multirun_experiment(path.parent)
        if name:
            found.setdefault(name, []).append(path.parent)
    return found


__all__ = ["Run", "MultirunError", "load_multirun", "expected_jobs", "find_multiruns", "multirun_experiment"]
