"""The paper's experiments as multiruns: names, the smoke-sized sweep, and a runner.

``python -m uavtrack_rl.train -m +experiment=NAME preset=...`` (``python train.py -m ...`` in a
checkout) runs one experiment; :func:`run_experiment` is that command from Python, and :func:`smoke_results` runs every experiment at the smallest size that
still draws its figure (the tests and ``notebooks/reproduce_paper.ipynb`` use it).
"""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Sequence

import uavtrack_rl
from uavtrack_rl import CONF_DIR

#: The directory holding the package (a checkout's root, or site-packages): the training command's
#: working directory, so ``python -m uavtrack_rl.train`` imports this copy of the package.
PACKAGE_PARENT = Path(uavtrack_rl.__file__).resolve().parent.parent
#: Every experiment of ``conf/experiment/`` (docs/experiments.md), in the paper's order.
EXPERIMENTS = tuple(sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml")))


#: Fig. 12's six learned methods, as a Hydra sweep value.
FIG12_METHODS = "zdrl,vdn,qmix,qtran,idqn,mappo"


def smoke_overrides(name: str) -> list[str]:
    """The smallest sweep of ``name`` that still draws its whole figure: one seed (two for Fig. 5,
    whose interval the tests check), two swept values, fewer methods (all of Fig. 12's)."""
    two_values = {"fig05_speed": "[10.0,22.0]", "fig06_distance": "[100.0,500.0]", "fig07_snr": "[0.0,30.0]",
                  "fig08_duration": "[10,30]", "fig11_flight_energy": "[5.0,10.0]"}
    if name == "fig05_speed":
        return ["algo=zdrl,vdn", "seed=0,1", f"experiment.values={two_values[name]}"]
    if name in two_values:
        return ["algo=zdrl", "seed=0", f"experiment.values={two_values[name]}"]
    return {
        "fig04_trajectories": ["env=line,random", "algo=zdrl,vdn", "seed=0"],
        "fig09_quantiles": ["env=s_curve", "algo.n_quantiles=2,4", "algo.tau_grid=paper", "seed=0"],
        "fig10_channel": ["channel=suburban,dense_urban", "algo=zdrl", "seed=0"],
        "fig12_learning_curves": [f"algo={FIG12_METHODS}", "seed=0"],
        "table4_complexity": ["algo=zdrl,mappo", "seed=0"],
    }[name]


def run_experiment(name: str, sweep_dir: str | Path, overrides: Sequence[str] = (), preset: str = "smoke",
                   timeout_s: float | None = None) -> subprocess.CompletedProcess:
    """``python -m uavtrack_rl.train -m +experiment=NAME preset=PRESET OVERRIDES hydra.sweep.dir=SWEEP_DIR``."""
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}: must be one of {list(EXPERIMENTS)}")
    args = [sys.executable, "-m", "uavtrack_rl.train", "-m", f"+experiment={name}", f"preset={preset}", *overrides,
            f"hydra.sweep.dir={Path(sweep_dir).resolve()}"]
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout_s, cwd=PACKAGE_PARENT)


def smoke_results(root: str | Path, names: Sequence[str] | None = None, workers: int = 2,
                  extra: dict[str, list[str]] | None = None) -> dict[str, Path]:
    """Run every experiment (or ``names``) under ``preset=smoke`` at :func:`smoke_overrides` size into
    ``root/NAME``, ``workers`` multiruns at a time; returns ``{name: multirun folder}``. Raises
    ``RuntimeError`` with the tail of the log of a multirun that failed."""
    root = Path(root)
    names = list(names or EXPERIMENTS)

    def one(name: str) -> Path:
        out = root / name
        proc = run_experiment(name, out, smoke_overrides(name) + list((extra or {}).get(name, [])))
        if proc.returncode != 0:
            raise RuntimeError(f"{name} failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
        return out

    with ThreadPoolExecutor(max_workers=workers) as pool:
        return dict(zip(names, pool.map(one, names)))


__all__ = ["EXPERIMENTS", "run_experiment", "smoke_overrides", "smoke_results", "FIG12_METHODS"]
