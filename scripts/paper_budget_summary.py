"""The paper-budget runs (``scripts/reproduce_paper_budget.sh``) as small committed CSVs.

Reads every ``ROOT/NAME/seedK`` run (``results.json`` when it has finished, else the evaluation
history of its ``checkpoint.pt``): ZD-RL (both grids) and VDN at the full 200,064 iterations, the
other four methods at 32,000 (``--others``); and the budget scaling study's 32,000-iteration ZD-RL
and VDN runs (``SCALING/it32000/ALGO_sK``), their comparison at an equal budget. Keeps each run's
evaluations as ``OUT/NAME_seedK_results.json`` (``OUT/ALGO_it32000_seedK_results.json`` for the
scaling runs; status, history, references, timings: what the files below are drawn from), takes the
runs that the machine no longer holds from those files, and writes into ``OUT``:

- ``runs.csv``: one row per run: name, budget, seed, status (``finished`` / ``running``),
  iterations, frames, the last evaluation's mean / median error, CRLB and reward sum (256
  scenarios), the references' mean errors on the same scenarios, wall time and seconds per iteration;
- ``curves.csv``: every evaluation of every run (iterations, frames, mean / median error, reward sum);
- ``NAME_seedK_long_run.csv``: a ZD-RL run's loss, gradient norm and quantile atoms every 5,000
  iterations (``benchmarks/zdrl_long_run.py``), copied as it is;
- ``fig12_learning_curves.csv`` / ``.png`` / ``.pdf``: Fig. 12 drawn from the finished runs by the
  figure command's own code (the quick figure's CSV schema, one panel per budget: ``32,000
  iterations`` with all six methods, ``200,064 iterations``; series ``zdrl`` is the paper's fraction
  grid, ``zdrl_midpoint`` the midpoint one), each method against its own gradient steps, every
  series cut to its shortest run, and ZD-RL's gains per panel;
- ``scaling.csv`` / ``scaling.png`` / ``.pdf``: from ``OUT/scaling_ITERATIONS.json``
  (``scripts/budget_scaling.sh``: every final policy on 8,192 scenarios) per budget and method the
  mean over seeds of the mean error, its median over slots and mean CRLB, the ratio to pursuit
  (Student-t intervals over seeds) and ZD-RL / every other method paired by seed (Fieller), with
  random, pursuit, the planner and the best fixed move on the same scenarios; where the JSON holds
  the policies' sums of rewards, also ZD-RL's percent gain in it over every other method (Fig. 12's
  measure on the 8,192 scenarios, kind ``reward_gain`` in the ``error_m`` column, Fieller paired).

    python scripts/paper_budget_summary.py [--root runs/paper_budget] [--scaling runs/scaling]
                                           [--out docs/figures/paper_budget]
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
from collections import defaultdict
from pathlib import Path

import torch

from uavtrack_rl.figures.paper import METHOD_STYLE, REFERENCE_STYLE, _plt, _save, _write_csv, fig12_learning_curves
from uavtrack_rl.figures.runs import Run
from uavtrack_rl.figures.stats import INTERVAL_METHOD, ratio_interval, seed_gain, summarize

RUN_FIELDS = ["name", "budget", "seed", "status", "iterations", "frames", "error_m", "error_median_m", "crlb_m", "reward_sum",
              "random_error_m", "pursuit_error_m", "planner_error_m", "wall_time_s", "time_per_iteration_s"]
CURVE_FIELDS = ["name", "budget", "seed", "eval_index", "iterations", "frames", "error_m", "error_median_m", "reward_sum"]
SCALING_FIELDS = ["iterations", "series", "kind", "n", "error_m", "ci_low", "ci_high", "error_median_m", "crlb_m",
                  "over_pursuit", "over_pursuit_ci_low", "over_pursuit_ci_high", "seeds"]
LEVEL = 0.95
FULL, EQUAL = 200064, 32000  # the paper's budget; the budget at which all six methods are compared
FULL_SERIES = ("zdrl", "vdn", "zdrl_midpoint")  # reproduce_paper_budget.sh's full-length runs
SERIES = "|".join(sorted(METHOD_STYLE, key=len, reverse=True))  # longest first: zdrl_midpoint before zdrl


def scaling(out: Path) -> list[dict]:
    """``scaling.csv`` and its figure from ``out/scaling_*.json``; returns the rows."""
    files = sorted(out.glob("scaling_*.json"), key=lambda p: int(p.stem.split("_")[1]))
    rows, refs = [], {}
    for path in files:
        iterations, policies = int(path.stem.split("_")[1]), json.loads(path.read_text())["policies"]
        seeds = defaultdict(dict)
        for name, v in policies.items():
            match = re.search(rf"({SERIES})(?:_s|/seed)(\d+)/?$", name)  # scaling and main runs
            if match:
                seeds[match.group(1)][int(match.group(2))] = v
            else:
                refs.setdefault(name, v)
        for method, by_seed in seeds.items():
            vals = [by_seed[k] for k in sorted(by_seed)]
            err = summarize([v["error_m"] for v in vals], LEVEL, lower=0.0)
            ratio = summarize([v["over_pursuit"] for v in vals], LEVEL, lower=0.0)
            rows.append({"iterations": iterations, "series": method, "kind": "method", "n": err["n"],
                         "error_m": err["mean"], "ci_low": err["ci_low"], "ci_high": err["ci_high"],
                         "error_median_m": sum(v["error_median_m"] for v in vals) / len(vals),
                         "crlb_m": sum(v["crlb_m"] for v in vals) / len(vals), "over_pursuit": ratio["mean"],
                         "over_pursuit_ci_low": ratio["ci_low"], "over_pursuit_ci_high": ratio["ci_high"],
                         "seeds": ";".join(map(str, sorted(by_seed)))})
        for other in (m for m in seeds if m not in ("zdrl", "zdrl_midpoint") and "zdrl" in seeds):
            common = sorted(seeds["zdrl"].keys() & seeds[other].keys())
            if len(common) < 2:
                continue
            zd, them = ([seeds[m][k]["error_m"] for k in common] for m in ("zdrl", other))
            low, high = ratio_interval(zd, them, LEVEL, paired=True)
            rows.append({"iterations": iterations, "series": f"zdrl/{other}", "kind": "ratio", "n": len(common),
                         "error_m": sum(zd) / sum(them), "ci_low": low, "ci_high": high,
                         "seeds": ";".join(map(str, common))})
            # Fig. 12's measure, over the seeds whose final policies both have their rewards here
            rewarded = [k for k in common if all("reward_sum" in seeds[m][k] for m in ("zdrl", other))]
            if len(rewarded) >= 2:
                gain = seed_gain(*({k: seeds[m][k]["reward_sum"] for k in rewarded} for m in ("zdrl", other)),
                                 lower_is_better=False, level=LEVEL)
                rows.append({"iterations": iterations, "series": f"zdrl/{other}", "kind": "reward_gain",
                             "n": len(rewarded), "error_m": gain["gain_pct"], "ci_low": gain["ci_low"],
                             "ci_high": gain["ci_high"], "seeds": ";".join(map(str, rewarded))})
    rows += [{"iterations": "", "series": name, "kind": "reference", "n": 1, "error_m": v["error_m"],
              "ci_low": v["ci"][0], "ci_high": v["ci"][1], "error_median_m": v.get("error_median_m"),
              "crlb_m": v.get("crlb_m"), "over_pursuit": v["over_pursuit"],
              "over_pursuit_ci_low": v["over_pursuit_ci"][0], "over_pursuit_ci_high": v["over_pursuit_ci"][1]}
             for name, v in refs.items()]
    if rows:
        _write_csv(out / "scaling.csv", SCALING_FIELDS, rows)
        draw_scaling(rows, out)
    return rows


def draw_scaling(rows: list[dict], out: Path) -> None:
    fig, ax = _plt().subplots(figsize=(7.5, 4.2))
    for k, method in enumerate(("zdrl", "vdn", "zdrl_midpoint", "qmix", "qtran", "idqn", "mappo")):
        pts = sorted((r for r in rows if r["series"] == method), key=lambda r: r["iterations"])
        if not pts:
            continue
        label, colour, marker = METHOD_STYLE.get(method, (method, f"C{k}", "o"))
        x = [r["iterations"] * 1.05 ** (k - 1) for r in pts]  # dodged on the log axis
        y = [r["error_m"] for r in pts]
        err = [[r["error_m"] - r["ci_low"] for r in pts], [r["ci_high"] - r["error_m"] for r in pts]]
        ax.errorbar(x, y, yerr=err, color=colour, marker=marker, capsize=3, lw=1.8,
                    label=f"{label} (seeds per point: {', '.join(str(r['n']) for r in pts)})")
    for r in (r for r in rows if r["kind"] == "reference"):
        name = r["series"].split(" ")[0]
        style = REFERENCE_STYLE.get(name, (r["series"], "0.4", (0, (1, 1))))
        ax.axhline(r["error_m"], color=style[1], ls=style[2], lw=1.2, label=f"{r['series']}: {r['error_m']:.1f} m")
    ax.set_xscale("log")
    budgets = [320, 3200, 32000, 200064]  # scripts/budget_scaling.sh and the paper budget
    ax.set_xlim(200, 320000)
    ax.set_xticks(budgets, [f"{b:,}" for b in budgets])
    ax.minorticks_off()
    ax.set_xlabel("gradient steps (iterations), paper's data regime")
    ax.set_ylabel("mean positioning error (m), 8,192 scenarios")
    ax.set_title("ZD-RL and VDN against the training budget, the other methods at 32,000 (s_curve, recipe=paper)",
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.text(0.01, -0.02, f"Bars: 95 % interval, {INTERVAL_METHOD}. Lines: one policy on the same scenarios.",
             fontsize=7.5, color="0.2")
    _save(fig, out, "scaling")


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


def kept_name(name: str, budget: int) -> str:
    """The stem under which a run's evaluations are kept: ``NAME_seedK`` for the paper-budget
    queue's runs, ``ALGO_itB_seedK`` for the scaling study's (whose names repeat ZD-RL's and VDN's)."""
    return name if budget == budget_of(name) else f"{name}_it{budget}"


def budget_of(name: str) -> int:
    return FULL if name in FULL_SERIES else EQUAL


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="runs/paper_budget")
    parser.add_argument("--scaling", default="runs/scaling")
    parser.add_argument("--out", default="docs/figures/paper_budget")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    states = {}
    for path in sorted(out.glob("*_seed*_results.json")):  # kept from earlier machines
        name, budget, seed = re.fullmatch(r"(.+?)(?:_it(\d+))?_seed(\d+)_results", path.stem).groups()
        states[int(budget) if budget else budget_of(name), name, int(seed)] = (path, json.loads(path.read_text()))
    found = [(path.parent.name, budget_of(path.parent.name), int(path.name.removeprefix("seed")), path)
             for path in sorted(Path(args.root).glob("*/seed*")) if path.is_dir()]
    found += [(path.name.rsplit("_s", 1)[0], EQUAL, int(path.name.rsplit("_s", 1)[1]), path)
              for path in sorted(Path(args.scaling, f"it{EQUAL}").glob("*_s*")) if path.is_dir()]
    for name, budget, seed, path in found:
        state = run_state(path)
        if state is not None and state["history"]:
            states[budget, name, seed] = (path, state)
            stem = f"{kept_name(name, budget)}_seed{seed}"
            (out / f"{stem}_results.json").write_text(json.dumps(state, default=float))
            if (path / "long_run.csv").exists():
                shutil.copyfile(path / "long_run.csv", out / f"{stem}_long_run.csv")
    runs, curves, figure_runs = [], [], []
    for (budget, name, seed), (path, state) in sorted(states.items()):
        last = state["history"][-1]
        ref = state["reference"]
        runs.append({"name": name, "budget": budget, "seed": seed, "status": state["status"],
                     "iterations": last["iterations"], "frames": last["frames"],
                     **{k: last[k] for k in ("error_m", "error_median_m", "crlb_m", "reward_sum")},
                     **{f"{r}_error_m": ref[r]["error_m"] for r in ("random", "pursuit", "planner") if r in ref},
                     "wall_time_s": state["wall_time_s"], "time_per_iteration_s": state["time_per_iteration_s"]})
        curves += [{"name": name, "budget": budget, "seed": seed, "eval_index": k,
                    **{f: e[f] for f in CURVE_FIELDS[4:]}} for k, e in enumerate(state["history"])]
        if state["status"] != "finished":  # Fig. 12 and its gains compare final policies only
            continue
        figure_runs.append(Run(path, None, {"algo": name, "seed": seed, "budget": budget, "history": state["history"],
                                            "reference": state["reference"],
                                            "experiment": {"preset": "paper", "ci_level": 0.95}}))
    for file, fields, rows in (("runs.csv", RUN_FIELDS, runs), ("curves.csv", CURVE_FIELDS, curves)):
        _write_csv(out / file, fields, rows)
    if figure_runs:
        fig12_learning_curves(figure_runs, out, panel_of=lambda run: f"{run.results['budget']:,} iterations",
                              x="iterations")
    for row in scaling(out):
        print(f"scaling {row['iterations']!s:>6} {row['series']:24s} {row['error_m']:7.3f} "
              f"[{row['ci_low']:.3f}, {row['ci_high']:.3f}]")
    for row in runs:
        print(f"{row['name']:14s} {row['budget']:>6} seed {row['seed']} {row['status']:8s} {row['iterations']:>7} it  "
              f"{row['error_m']:6.2f} m (median {row['error_median_m']:.2f})  pursuit {row.get('pursuit_error_m', 0):.2f}")


if __name__ == "__main__":
    main()
