"""Ablation tables: the paper's literal setting, then learning fixes added, for ZD-RL and VDN.

Run: ``python benchmarks/ablation.py [--seeds 0 1 2] [--methods zdrl vdn] [--rows ...] [--jobs 2]``;
``--table hint --large-eval 8192 --agreement`` gives the planner-hint table (``env.obs.planner_hint``;
its last row is ``recipe=planner_hint``), each run also evaluated on 8,192 fresh scenarios by
``benchmarks/large_eval.py``. Every row starts from the paper's literal setting (``recipe=paper``)
unless it names a recipe. Every cell is one training run with the default budget (``preset=quick``)
on s_curve, written to ``outputs/ablation/<row>/<method>_s<seed>/`` (``results.json``, TensorBoard,
checkpoint); a run whose ``results.json`` exists is read, not repeated, so the command resumes.
Prints a Markdown table: mean over seeds (and min-max range) of the final greedy evaluation's mean
error, median error, mean CRLB and reward sum, then random, pursuit and planner on the same
evaluation scenarios.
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
    ("+updates", ["train.updates_per_batch=32"]),
]
# ``--table hint``: the BS's suggested move in the observation (env.obs.planner_hint=move), alone
# and with the teacher; each row stands alone; the last row is ``recipe=planner_hint``. Evaluate
# with ``--large-eval 8192 --agreement``.
HINT = ["env.obs.planner_hint=move"]
ROWS_HINT: list[tuple[str, list[str]]] = [
    ("paper", []),
    ("hint", HINT),
    ("hint+teacher", [*HINT, "algo.teacher=planner"]),
    ("hint+teacher_w10_u32", ["recipe=planner_hint", "train.updates_per_batch=32"]),
]
TABLES = {"cumulative": ROWS, "hint": ROWS_HINT}
METRICS = (("error_m", "mean error (m)"), ("error_median_m", "median (m)"), ("crlb_m", "CRLB (m)"),
           ("reward_sum", "reward sum"))
ROOT = Path("outputs/ablation")


def overrides_of(row: str, table: str = "cumulative") -> list[str]:
    if table != "cumulative":
        rows = dict(TABLES[table])
        if row not in rows:
            raise SystemExit(f"unknown row {row!r}; rows: {list(rows)}")
        return rows[row]
    out: list[str] = []
    for name, extra in ROWS:
        out += extra
        if name == row:
            return out
    raise SystemExit(f"unknown row {row!r}; rows: {[r for r, _ in ROWS]}")


def run_dir_of(row: str, method: str, seed: int, table: str) -> Path:
    return (ROOT if table == "cumulative" else ROOT / table) / row / f"{method}_s{seed}"


def run_one(row: str, method: str, seed: int, threads: int, table: str = "cumulative") -> dict:
    run_dir = run_dir_of(row, method, seed, table)
    done = run_dir / "results.json"
    if done.exists():
        return json.loads(done.read_text())
    from uavtrack_rl.envs import compose_config
    from uavtrack_rl.training import Trainer

    extra = overrides_of(row, table)
    if not any(o.startswith("recipe=") for o in extra):  # every row starts from the paper's literal setting
        extra = ["recipe=paper", *extra]
    cfg = compose_config([f"algo={method}", "env=s_curve", f"seed={seed}", f"train.threads={threads}",
                          "train.progress=false", *extra])
    return Trainer(cfg, run_dir).train()


def _cell(values: list[float]) -> str:
    return f"{mean(values):.1f} ({min(values):.1f}-{max(values):.1f})" if len(values) > 1 else f"{values[0]:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--methods", nargs="+", default=["zdrl", "vdn"])
    parser.add_argument("--table", choices=list(TABLES), default="cumulative",
                        help="cumulative: each row adds to the previous one; hint: the BS's suggested move")
    parser.add_argument("--rows", nargs="+", default=None, help="default: every row of --table")
    parser.add_argument("--large-eval", type=int, default=0, metavar="N",
                        help="then evaluate every run on N fresh scenarios (benchmarks/large_eval.py)")
    parser.add_argument("--agreement", action="store_true", help="with --large-eval: the planner agreement too")
    parser.add_argument("--jobs", type=int, default=1, help="parallel runs (joblib)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads per run (1 on a loaded machine)")
    args = parser.parse_args()
    if args.rows is None:
        args.rows = [r for r, _ in TABLES[args.table]]
    jobs = [(row, m, s) for row in args.rows for m in args.methods for s in args.seeds]
    threads, table = args.threads, args.table
    if args.jobs > 1:
        from joblib import Parallel, delayed

        results = Parallel(n_jobs=args.jobs)(delayed(run_one)(r, m, s, threads, table) for r, m, s in jobs)
    else:
        results = [run_one(r, m, s, threads, table) for r, m, s in jobs]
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
    print(f"({len(args.seeds)} seeds: mean (min-max); preset quick, s_curve, the preset's fixed evaluation scenarios)")
    if args.large_eval:
        import subprocess
        import sys

        dirs = [str(run_dir_of(r, m, s, table)) for r, m, s in jobs]
        subprocess.run([sys.executable, str(Path(__file__).with_name("large_eval.py")), *dirs,
                        "--episodes", str(args.large_eval), "--threads", str(max(threads, 1)),
                        *(["--agreement"] if args.agreement else [])], check=True)


if __name__ == "__main__":
    main()
