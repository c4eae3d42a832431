"""REPRODUCTION.md's estimator section: the BS's estimator against the per-slot CRLB.

Evaluates Fig. 12's ZD-RL policies (one per seed, trained under the paper's TSWLS) and the reference
policies (random, pursuit, planner) on the nominal scenario (s_curve, the runs' own evaluation
scenarios x 30 slots) with ``localization=tswls | ml | tracking`` through the evaluation command's code
(:func:`uavtrack_rl.evaluate.evaluate_run`), and writes ``localization.csv`` (per estimator and
policy: mean over seeds of the mean error, the median error and the mean per-slot CRLB, their
ratio, and for ZD-RL the per-seed values).

Run: ``python scripts/localization_table.py MULTIRUN_DIR_OF_FIG12 [--out docs/figures]``.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from uavtrack_rl.evaluate import evaluate_run

ESTIMATORS = ("tswls", "ml", "tracking")
FIELDS = ("estimator", "policy", "n", "error_m", "error_median_m", "crlb_m", "error_over_crlb", "values")


def zdrl_runs(multirun: Path) -> list[Path]:
    runs = []
    for results in sorted(multirun.glob("*/results.json")):
        record = json.loads(results.read_text())
        if record.get("algo") == "zdrl":
            runs.append(results.parent)
    return runs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("multirun", type=Path)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "figures")
    args = parser.parse_args()
    runs = zdrl_runs(args.multirun)
    if not runs:
        raise SystemExit(f"no ZD-RL run with results.json under {args.multirun}")
    rows = []
    for estimator in ESTIMATORS:
        records = [evaluate_run(run, [f"localization={estimator}"], references=(i == 0)) for i, run in enumerate(runs)]
        per_seed = [r["eval"] for r in records]
        mean = {k: sum(m[k] for m in per_seed) / len(per_seed) for k in ("error_m", "error_median_m", "crlb_m")}
        rows.append({"estimator": estimator, "policy": "zdrl", "n": len(per_seed), **mean,
                     "error_over_crlb": mean["error_m"] / mean["crlb_m"],
                     "values": ";".join(f"{m['error_m']:.4f}" for m in per_seed)})
        for name, metrics in records[0]["reference"].items():
            rows.append({"estimator": estimator, "policy": name, "n": 1,
                         **{k: metrics[k] for k in ("error_m", "error_median_m", "crlb_m")},
                         "error_over_crlb": metrics["error_m"] / metrics["crlb_m"], "values": ""})
        print(estimator, {r["policy"]: round(r["error_m"], 2) for r in rows if r["estimator"] == estimator})
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "localization.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    print(args.out / "localization.csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
