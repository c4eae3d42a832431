"""The paper-budget runs (``scripts/reproduce_paper_budget.sh``) as small committed CSVs.

Reads every ``ROOT/NAME/seedK`` run (``results.json`` when it has finished, else the evaluation
history of its ``checkpoint.pt``) and writes into ``OUT``:

- ``runs.csv``: one row per run: name, seed, status (``finished`` / ``running``), iterations,
  frames, the last evaluation's mean / median error, CRLB and reward sum (256 scenarios), the
  references' mean errors on the same scenarios, wall time and seconds per iteration;
- ``curves.csv``: every evaluation of every run (iterations, frames, mean / median error, reward sum);
- ``NAME_seedK_long_run.csv``: a ZD-RL run's loss, gradient norm and quantile atoms every 5,000
  iterations (``benchmarks/zdrl_long_run.py``), copied as it is;
- ``fig12_learning_curves.csv`` / ``.png`` / ``.pdf``: Fig. 12 drawn from these runs by the figure
  command's own code (the quick figure's CSV schema; series ``zdrl`` is the paper's fraction grid,
  ``zdrl_midpoint`` the midpoint one), every series cut to its shortest run.

    python scripts/paper_budget_summary.py [--root runs/paper_budget] [--out docs/figures/paper_budget]
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path

import torch

from uavtrack_rl.figures.paper import fig12_learning_curves
from uavtrack_rl.figures.runs import Run

RUN_FIELDS = ["name", "seed", "status", "iterations", "frames", "error_m", "error_median_m", "crlb_m", "reward_sum",
              "random_error_m", "pursuit_error_m", "planner_error_m", "wall_time_s", "time_per_iteration_s"]
CURVE_FIELDS = ["name", "seed", "eval_index", "iterations", "frames", "error_m", "error_median_m", "reward_sum"]


def run_state(path: Path) -> dict | None:
    """``results.json`` of a finished run, else what its checkpoint holds; None without either."""
    if (path / "results.json").exists() and (path / "DONE").exists():
        results = json.loads((path / "results.json").read_text())
        return {"status": "finished", "history": results["history"], "reference": results["reference"],
                "wall_time_s": results["wall_time_s"], "time_per_iteration_s": results["time_per_iteration_s"]}
    if (path / "checkpoint.pt").exists():
        state = torch.load(path / "checkpoint.pt", weights_only=True)
        it = state["counters"]["iterations"]
        return {"status": "running", "history": state["history"], "reference": state["reference"],
                "wall_time_s": state["timers"]["wall_s"],
                "time_per_iteration_s": state["timers"]["update_s"] / it if it else None}
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="runs/paper_budget")
    parser.add_argument("--out", default="docs/figures/paper_budget")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs, curves, figure_runs = [], [], []
    for path in sorted(Path(args.root).glob("*/seed*")):
        state = run_state(path)
        if state is None or not state["history"]:
            continue
        name, seed = path.parent.name, int(path.name.removeprefix("seed"))
        last = state["history"][-1]
        ref = state["reference"]
        runs.append({"name": name, "seed": seed, "status": state["status"], "iterations": last["iterations"],
                     "frames": last["frames"], **{k: last[k] for k in ("error_m", "error_median_m", "crlb_m",
                                                                        "reward_sum")},
                     **{f"{r}_error_m": ref[r]["error_m"] for r in ("random", "pursuit", "planner") if r in ref},
                     "wall_time_s": state["wall_time_s"], "time_per_iteration_s": state["time_per_iteration_s"]})
        curves += [{"name": name, "seed": seed, "eval_index": k, **{f: e[f] for f in CURVE_FIELDS[3:]}}
                   for k, e in enumerate(state["history"])]
        figure_runs.append(Run(path, None, {"algo": name, "seed": seed, "history": state["history"],
                                            "reference": state["reference"],
                                            "experiment": {"preset": "paper", "ci_level": 0.95}}))
        if (path / "long_run.csv").exists():
            shutil.copyfile(path / "long_run.csv", out / f"{name}_seed{seed}_long_run.csv")
    for file, fields, rows in (("runs.csv", RUN_FIELDS, runs), ("curves.csv", CURVE_FIELDS, curves)):
        with open(out / file, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)
    if figure_runs:
        fig12_learning_curves(figure_runs, out)
    for row in runs:
        print(f"{row['name']:14s} seed {row['seed']} {row['status']:8s} {row['iterations']:>7} it  "
              f"{row['error_m']:6.2f} m (median {row['error_median_m']:.2f})  pursuit {row.get('pursuit_error_m', 0):.2f}")


if __name__ == "__main__":
    main()
