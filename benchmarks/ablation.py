"""Issue 8's ablation table: the paper's literal setting, then each learning fix added, for ZD-RL and VDN.

Run: ``python benchmarks/ablation.py [--seeds 0 1 2] [--methods zdrl vdn] [--rows ...] [--jobs 2]``.
Every cell is one training run with the default budget (``preset=quick``) on s_curve, written to
``outputs/ablation/<row>/<method>_s<seed>/`` (``results.json``, TensorBoard, checkpoint); a run
whose ``results.json`` exists is read, not repeated, so the command resumes. Prints a Markdown
table: mean over seeds (and min-max range) of the final greedy evaluation's mean error, median
error, mean CRLB and reward sum, then random, pursuit and planner on the same evaluation scenarios.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from statistics import mean

# Each row adds its overrides to the previous row's (the paper's literal setting first).
ROWS: list[tuple[str, list[str]]] = [
    ("paper", []),
    ("+obs", ["env.obs.include_estimate=true", "env.obs.include_teammates=true"]),
    ("+reward_scale", ["algo.reward_scale=0.01"]),
    ("+shaping", ["algo.shaping=log_crlb", "algo.shaping_scale=300"]),
    ("+updates", ["train.updates_per_batch=32"]),
]
METRICS = (("error_m", "mean error (m)"), ("error_median_m", "median (m)"), ("crlb_m", "CRLB (m)"),
           ("reward_sum", "reward sum"))
ROOT = Path("outputs/ablation")


def overrides_of(row: str) -> list[str]:
    out: list[str] = []
    for name, extra in ROWS:
        out += extra
        if name == row:
            return out
    raise SystemExit(f"unknown row {row!r}; rows: {[r for r, _ in ROWS]}")


def run_one(row: str, method: str, seed: int, threads: int) -> dict:
    run_dir = ROOT / row / f"{method}_s{seed}"
    done = run_dir / "results.json"
    if done.exists():
        return json.loads(done.read_text())
    from uavtrack_rl.envs import compose_config
    from uavtrack_rl.training import Trainer

    cfg = compose_config([f"algo={method}", "env=s_curve", f"seed={seed}", f"train.threads={threads}",
                          "train.progress=false", *overrides_of(row)])
    return Trainer(cfg, run_dir).train()


def _cell(values: list[float]) -> str:
    return f"{mean(values):.1f} ({min(values):.1f}-{max(values):.1f})" if len(values) > 1 else f"{values[0]:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--methods", nargs="+", default=["zdrl", "vdn"])
    parser.add_argument("--rows", nargs="+", default=[r for r, _ in ROWS])
    parser.add_argument("--jobs", type=int, default=1, help="parallel runs (joblib)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads per run (1 on a loaded machine)")
    args = parser.parse_args()
    jobs = [(row, m, s) for row in args.rows for m in args.methods for s in args.seeds]
    threads = args.threads
    if args.jobs > 1:
        from joblib import Parallel, delayed

        results = Parallel(n_jobs=args.jobs)(delayed(run_one)(r, m, s, threads) for r, m, s in jobs)
    else:
        results = [run_one(r, m, s, threads) for r, m, s in jobs]
    by_cell = {}
    for (row, method, _), res in zip(jobs, results):
        by_cell.setdefault((row, method), []).append(res)
    header = "| configuration | method | " + " | ".join(label for _, label in METRICS) + " |"
    print(header)
    print("|" + "---|" * (2 + len(METRICS)))
    for row in args.rows:
        for method in args.methods:
            runs = by_cell[(row, method)]
            cells = [_cell([r["eval"][k] for r in runs]) for k, _ in METRICS]
            print(f"| {row} | {method} | " + " | ".join(cells) + " |")
    refs = results[0]["reference"]
    for name in ("random", "pursuit", "planner"):
        if name in refs:
            print(f"| reference | {name} | " + " | ".join(f"{refs[name][k]:.1f}" for k, _ in METRICS) + " |")
    print(f"({len(args.seeds)} seeds: mean (min-max); preset quick, s_curve, 128 fixed evaluation scenarios)")


if __name__ == "__main__":
    main()
