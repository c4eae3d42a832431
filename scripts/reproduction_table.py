"""REPRODUCTION.md's tables: every paper number beside the measured one, from the figure CSVs.

Reads the CSV files the figure command wrote (``docs/figures/`` by default) and prints one Markdown
row per paper number (docs/experiments.md lists them): the paper's value, the measured value with
its 95 % interval (the numbers are the CSVs', rounded; the mean over seeds with a Student-t interval
over the per-seed values, a gain with Fieller's interval paired by seed), and a verdict by a fixed
rule:

- ``reproduced``: the paper's number lies inside the measured interval (for a gain, one that
  excludes zero; an interval holding both is ``inconclusive``);
- ``direction only``: a gain whose interval lies on the paper's side of zero but misses its number;
- otherwise ``not reached at the BUDGET budget`` for runs at a budget below the paper's (the
  ``preset`` setting row of the CSVs), ``not reproduced`` at the paper's budget.

Table IV's absolute times and iteration counts are ``not comparable`` (another machine and a
budget three orders of magnitude smaller); their ratios to ZD-RL are given beside them (and written
to ``table4_ratios.csv``). A second table: where the learned methods stand between random, pursuit
and the planner (and the CRLB) at each error experiment's nominal value; a third: the qualitative
claims of Figs. 4 and 9.

Run: ``python scripts/reproduction_table.py [docs/figures]`` prints the tables;
``python scripts/reproduction_table.py --write REPRODUCTION.md`` rewrites the blocks between
``<!-- generated: NAME -->`` and ``<!-- end generated -->`` in that file (``main``, ``standing``,
``qualitative``, and from ``docs/figures/paper_budget/`` ``paper_budget``, ``scaling`` and
``fig09_runaway``).
"""

from __future__ import annotations

import csv
import json
import math
import re
import sys
from collections import defaultdict
from pathlib import Path

from uavtrack_rl.figures.stats import summarize

LABEL = {"vdn": "VDN", "qtran": "QTRAN", "idqn": "IDQN", "mappo": "MAPPO", "qmix": "QMIX", "zdrl": "ZD-RL"}


def rows_of(folder: Path, name: str) -> list[dict[str, str]]:
    path = folder / f"{name}.csv"
    if not path.exists():
        return []
    with path.open() as fh:
        return list(csv.DictReader(fh))


def budget_of(folder: Path) -> str:
    """The budget preset the runs behind the CSVs used (their ``preset`` setting row)."""
    for name in ("fig12_learning_curves", "fig05_speed"):
        for row in rows_of(folder, name):
            if row.get("kind") == "setting" and row["series"] == "preset":
                return row["values"]
    return "?"


def verdict(paper: float, low: float, high: float, *, gain: bool = True, budget: str = "paper") -> str:
    """The fixed rule of the module docstring."""
    inside, holds_zero = low <= paper <= high, gain and low <= 0 <= high
    if inside:
        return "inconclusive (the interval holds 0 too)" if holds_zero else "reproduced"
    if gain and not holds_zero and (low > 0) == (paper > 0):
        return "direction only"
    return "not reproduced" if budget == "paper" else f"not reached at the {budget} budget"


def interval(low: float, high: float, digits: int = 1) -> str:
    if math.isinf(low) or math.isinf(high):
        return "[unbounded]"
    return f"[{low:.{digits}f}, {high:.{digits}f}]"


def gain_row(item: str, paper: float, row: dict[str, str] | None, budget: str) -> str:
    if row is None:
        return f"| {item} | {paper:g} % | not run | - |"
    mean, low, high = (float(row[k]) for k in ("gain_pct", "ci_low", "ci_high"))
    return (f"| {item} | {paper:g} % | {mean:.1f} % {interval(low, high)} | "
            f"{verdict(paper, low, high, budget=budget)} |")


def find_gain(rows: list[dict[str, str]], over: str, x: float | None = None, metric: str | None = None):
    for row in rows:
        if row["over"] != over or (metric is not None and row.get("metric") != metric):
            continue
        if x is None or float(row["x"]) == x:
            return row
    return None


def table(folder: Path) -> list[str]:
    budget = budget_of(folder)
    out = ["| paper item | paper | measured (mean [95 % interval]) | verdict |", "|---|---|---|---|"]
    fig12 = rows_of(folder, "fig12_learning_curves_gains")
    for over, paper in (("vdn", 39.4), ("qtran", 54.6), ("idqn", 64.6), ("mappo", 72.9)):
        out.append(gain_row(f"Fig. 12: ZD-RL's sum-of-rewards gain over {LABEL[over]}", paper,
                            find_gain(fig12, over, metric="final sum of rewards"), budget))
    conv = rows_of(folder, "table4_complexity_gains")
    for over, paper in (("vdn", 9.0), ("qtran", 12.7), ("idqn", 19.35), ("mappo", 30.8)):
        out.append(gain_row(f"Fig. 12: ZD-RL's fewer iterations to converge than {LABEL[over]}", paper,
                            find_gain(conv, over, metric="fewer iterations to converge"), budget))
    t4 = {r["method"]: r for r in rows_of(folder, "table4_complexity")}
    ratios: list[dict[str, float]] = []  # time per iteration / ZD-RL's: written to table4_ratios.csv
    zd = t4.get("zdrl")
    for method in ("zdrl", "vdn", "qtran", "idqn", "mappo"):
        r = t4.get(method)
        if r is None:
            continue
        for what, key, ci_key, paper, unit, scale, digits, tail in (
                ("time per iteration", "time_per_iteration_s", "time_per_iteration_ci",
                 f"{1e3 * float(r['paper_time_per_iteration_s']):.1f} ms", " ms", 1e3, 2, ""),
                ("iterations to converge", "iterations_to_converge", "iterations_ci",
                 f"{int(float(r['paper_iterations'])):,}", "", 1.0, 0, f" of {float(r['iterations_total']):.0f}"),
                ("total time to converge", "total_time_to_converge_s", "total_time_ci",
                 f"{float(r['paper_total_time_s']):.1f} s", " s", 1.0, 2, "")):
            low, high = (scale * float(v) for v in r[ci_key].split(";"))
            out.append(f"| Table IV: {LABEL[method]} {what} | {paper} | {scale * float(r[key]):.{digits}f}{unit} "
                       f"[{low:.{digits}f}, {high:.{digits}f}]{tail} | not comparable |")
        if zd is not None and method != "zdrl":
            paper_ratio = float(r["paper_time_per_iteration_s"]) / float(zd["paper_time_per_iteration_s"])
            ratio = float(r["time_per_iteration_s"]) / float(zd["time_per_iteration_s"])
            ratios.append({"method": method, "paper_ratio_to_zdrl": paper_ratio, "ratio_to_zdrl": ratio})
            out.append(f"| Table IV: {LABEL[method]} / ZD-RL time per iteration | {paper_ratio:.2f} | {ratio:.2f} "
                       f"(ratio of the means) | {'same side of 1' if (paper_ratio - 1) * (ratio - 1) > 0 else 'other side of 1'} |")
    if ratios:
        with (folder / "table4_ratios.csv").open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(ratios[0]))
            writer.writeheader()
            writer.writerows(ratios)
    for name, item, x, papers in (
            ("fig05_speed", "Fig. 5: at 22 m/s ZD-RL's error gain over", 22.0, (("vdn", 28.9), ("idqn", 39.6))),
            ("fig06_distance", "Fig. 6: at d = 1000 m ZD-RL's error gain over", 1000.0, (("vdn", 33.6), ("idqn", 46.7))),
            ("fig07_snr", "Fig. 7: at 0 dB ZD-RL's error gain over", 0.0, (("vdn", 24.3), ("idqn", 37.1))),
            ("fig11_flight_energy", "Fig. 11: at 10 m/s ZD-RL's error gain over", 10.0, (("vdn", 15.8), ("idqn", 34.7)))):
        gains = rows_of(folder, f"{name}_gains")
        for over, paper in papers:
            out.append(gain_row(f"{item} {LABEL[over]}", paper, find_gain(gains, over, x), budget))
    fig6 = rows_of(folder, "fig06_distance")
    zd100 = next((r for r in fig6 if r["series"] == "zdrl" and r["kind"] == "method" and float(r["x"]) == 100.0), None)
    if zd100 is not None:
        mean, low, high = (float(zd100[k]) for k in ("mean", "ci_low", "ci_high"))
        out.append(f"| Fig. 6: ZD-RL's mean error at d = 100 m | 1.61 m | {mean:.2f} m [{low:.2f}, {high:.2f}] | "
                   f"{verdict(1.61, low, high, gain=False, budget=budget)} |")
        theory = next((r for r in fig6 if r["kind"] == "theory"), None)
        if theory is not None:
            xs = [float(v) for v in theory["x"].split(";")] if ";" in theory["x"] else None
            ys = [float(v) for v in theory["values"].split(";")]
            y100 = ys[xs.index(100.0)] if xs else ys[0]
            out.append(f"| Fig. 6: Lemma 2's bound at d = 100 m | 1.18 m | {y100:.2f} m (the formula) | "
                       f"{'reproduced' if abs(y100 - 1.18) < 0.005 else 'not reproduced'} |")
    return out


#: Error experiments and the swept value shown in the standing table (the nominal one).
NOMINAL = {"fig05_speed": 10.0, "fig06_distance": 500.0, "fig07_snr": 15.0, "fig08_duration": 30.0,
           "fig11_flight_energy": 10.0}
STANDING = ("zdrl", "vdn", "idqn", "random", "pursuit", "planner")


def standing(folder: Path) -> list[str]:
    """Per error experiment at its nominal value: every learned method's mean error (and ZD-RL's mean
    CRLB) beside the references', from the figure CSVs."""
    out = ["| experiment (value) | ZD-RL | VDN | IDQN | random | pursuit | planner | ZD-RL's mean CRLB |",
           "|---|---|---|---|---|---|---|---|"]
    for name, x in NOMINAL.items():
        rows = {r["series"]: r for r in rows_of(folder, name) if r["kind"] in ("method", "reference")
                and r["x"] and float(r["x"]) == x and not r["panel"]}
        if not rows:
            continue
        cells = [f"{float(rows[s]['mean']):.1f}" if s in rows else "-" for s in STANDING]
        crlb = f"{float(rows['zdrl']['crlb_m']):.1f}" if "zdrl" in rows else "-"
        out.append(f"| {name} ({x:g}) | " + " | ".join(cells) + f" | {crlb} |")
    return out


def _values(row: dict[str, str]) -> list[float]:
    return [float(v) for v in row["values"].split(";")]


def qualitative(folder: Path) -> list[str]:
    """Figs. 4 and 9's claims beside ZD-RL's mean error over seeds (each seed's mean over every
    evaluation scenario), from ``fig04_trajectories_summary.csv`` and ``fig09_quantiles.csv``."""
    budget = budget_of(folder)
    seen = "not reproduced" if budget == "paper" else f"not seen at the {budget} budget"
    out = ["| paper item | paper | measured (ZD-RL's mean error over seeds [95 % interval]) | verdict |",
           "|---|---|---|---|"]
    fig4 = {r["panel"]: r for r in rows_of(folder, "fig04_trajectories_summary")
            if r["kind"] == "method" and r["series"] == "zdrl"}
    if fig4:
        order = [t for t in ("line", "c_curve", "s_curve", "random") if t in fig4]
        cells = "; ".join(f"{t.replace('_', '-')} {float(fig4[t]['mean']):.1f} m "
                          f"{interval(float(fig4[t]['ci_low']), float(fig4[t]['ci_high']))}" for t in order)
        means = [float(fig4[t]["mean"]) for t in order]
        grows = all(a < b for a, b in zip(means, means[1:]))
        out.append("| Fig. 4: the true-vs-estimated gap grows with trajectory complexity | line < C-curve < S-curve "
                   f"< random | {cells} | {'reproduced' if grows else seen} |")
    fig9 = [r for r in rows_of(folder, "fig09_quantiles") if r["kind"] == "method"
            and r["series"] == "zdrl, tau_grid=paper"]
    for panel in dict.fromkeys(r["panel"] for r in fig9):
        pts = sorted((r for r in fig9 if r["panel"] == panel), key=lambda r: float(r["x"]))
        cells = ", ".join(f"{float(r['mean']):.1f}" for r in pts)
        ns = ", ".join(f"{float(r['x']):g}" for r in pts)
        first, last = pts[0], pts[-1]
        falls = float(last["ci_high"]) < float(first["ci_low"])
        out.append(f"| Fig. 9 ({panel.replace('_', '-')}, paper's grid): error falls as N grows | falls with N | "
                   f"N = {ns}: {cells} m (N = {float(first['x']):g}: "
                   f"{interval(float(first['ci_low']), float(first['ci_high']))}, N = {float(last['x']):g}: "
                   f"{interval(float(last['ci_low']), float(last['ci_high']))}) | {'reproduced' if falls else seen} |")
    return out


#: The paper's Fig. 12 margins of ZD-RL in final sum of rewards (docs/experiments.md).
FIG12_GAINS = (("vdn", 39.4), ("qtran", 54.6), ("idqn", 64.6), ("mappo", 72.9))
PAPER_BUDGET = "200,064 iterations"  # the fig12 panel of the paper-budget runs, and the smaller one:
EQUAL_BUDGET = "32,000 iterations"
LABEL_ALL = {**LABEL, "zdrl_midpoint": "ZD-RL (midpoint grid)"}
ORDER = ("zdrl", "vdn", "zdrl_midpoint", "qmix", "qtran", "idqn", "mappo")


def _cell(row: dict[str, str], key: str, low: str, high: str, digits: int, unit: str = "") -> str:
    """``mean [low, high]``, or ``mean (n = 1)`` where no interval exists."""
    mean = f"{float(row[key]):.{digits}f}{unit}"
    if row.get(low) in (None, "") or row.get(high) in (None, ""):
        return f"{mean} (n = 1)"
    return f"{mean} {interval(float(row[low]), float(row[high]), digits)}"


def _gain_cell(row: dict[str, str] | None, seeds: str = "") -> tuple[str, tuple[float, float] | None]:
    """A gain row as ``mean [interval] (seeds)`` and its interval (None where there is none)."""
    if row is None:
        return "-", None
    mean = f"{float(row['gain_pct']):.1f} %"
    if row["ci_low"] in ("", None):
        return f"{mean} (no interval{', ' + seeds if seeds else ''})", None
    low, high = float(row["ci_low"]), float(row["ci_high"])
    return f"{mean} {interval(low, high)}{f' ({seeds})' if seeds else ''}", (low, high)


def paper_budget(folder: Path) -> list[str]:
    """The paper's Fig. 12 margins and Table IV's times with a column per budget: the quick runs
    (``docs/figures/``), 32,000 and 200,064 iterations (``docs/figures/paper_budget/``:
    ``fig12_learning_curves_gains.csv`` per budget panel, ``runs.csv``), the verdict by the report's
    rule at the largest budget with an interval (at 200,064 iterations a miss is *not reproduced*)."""
    pb = folder / "paper_budget"
    gains, curves = rows_of(pb, "fig12_learning_curves_gains"), rows_of(pb, "fig12_learning_curves")
    quick = rows_of(folder, "fig12_learning_curves_gains")
    budgets = ((EQUAL_BUDGET, "32,000-iteration"), (PAPER_BUDGET, "paper"))
    out = ["| paper item | paper | quick budget | 32,000 iterations | 200,064 iterations | verdict |",
           "|---|---|---|---|---|---|"]
    # the gain on the 8,192 scenarios, over the seeds whose final policies were evaluated there for their rewards
    large = {(int(r["iterations"]), r["series"].split("/")[1]): r for r in rows_of(pb, "scaling")
             if r["kind"] == "reward_gain"}
    for over, paper in FIG12_GAINS:
        cells, judged = [], None
        for panel, budget in budgets:
            finals = {r["series"]: r["n"] for r in curves if r["panel"] == panel and r["kind"] == "method"}
            big = large.get((int(panel.split()[0].replace(",", "")), over))
            if big is not None:
                cell, ci = _gain_cell({"gain_pct": big["error_m"], "ci_low": big["ci_low"], "ci_high": big["ci_high"]},
                                      f"n = {big['n']} pairs (seeds {big['seeds'].replace(';', ', ')}), 8,192 scenarios")
            else:
                row = next((r for r in gains if r["panel"] == panel and r["over"] == over), None)
                cell, ci = _gain_cell(row, f"n = {finals.get('zdrl', '?')} / {finals.get(over, '?')}, 256 scenarios")
            cells.append(cell)
            if ci is not None:
                judged = f"at {panel.split()[0]}: {verdict(paper, *ci, budget=budget)}"
        quick_cell, _ = _gain_cell(find_gain(quick, over, metric="final sum of rewards"))
        unjudged = "not run yet" if cells == ["-", "-"] else "not judged (one seed on a side)"
        out.append(f"| Fig. 12: ZD-RL's sum-of-rewards gain over {LABEL[over]} | {paper:g} % | {quick_cell} | "
                   f"{' | '.join(cells)} | {judged or unjudged} |")
    t4 = {r["method"]: r for r in rows_of(folder, "table4_complexity")}
    times: dict[tuple[int, str], list[float]] = defaultdict(list)  # (budget, method): per finished seed
    for r in rows_of(pb, "runs"):
        if r["status"] == "finished":
            times[int(r["budget"]), r["name"]].append(float(r["time_per_iteration_s"]))

    def time_cell(values: list[float], how: str) -> str:
        if not values:
            return "-"
        t = summarize(values, 0.95, lower=0.0)
        ci = f" {interval(1e3 * t['ci_low'], 1e3 * t['ci_high'], 2)}" if t["n"] > 1 else ""
        return f"{1e3 * t['mean']:.2f} ms{ci} (n = {t['n']}, {how})"

    for method in ORDER:
        how = "single runs" if method in ("zdrl", "vdn", "zdrl_midpoint") else "seeds in one process"
        has_paper = bool(t4.get(method, {}).get("paper_time_per_iteration_s"))
        paper = f"{1e3 * float(t4[method]['paper_time_per_iteration_s']):.1f} ms" if has_paper else "-"
        quick_cell = f"{1e3 * float(t4[method]['time_per_iteration_s']):.2f} ms" if method in t4 else "-"
        cells = [time_cell(times.get((b, method), []), how) for b in (32000, 200064)]
        if cells != ["-", "-"]:
            out.append(f"| Table IV: {LABEL_ALL[method]} time per iteration | {paper} | {quick_cell} | "
                       f"{' | '.join(cells)} | not comparable |")
        if method in ("zdrl", "zdrl_midpoint") or not has_paper or "zdrl" not in t4:
            continue
        paper_ratio = float(t4[method]["paper_time_per_iteration_s"]) / float(t4["zdrl"]["paper_time_per_iteration_s"])
        ratios = []
        for b in (32000, 200064):
            mine, zd = times.get((b, method), []), times.get((b, "zdrl"), [])
            ratios.append(sum(mine) / len(mine) / (sum(zd) / len(zd)) if mine and zd else None)
        if ratios == [None, None]:
            continue
        last = next(r for r in reversed(ratios) if r is not None)
        side = "same side of 1" if (paper_ratio - 1) * (last - 1) > 0 else "other side of 1"
        quick_ratio = float(t4[method]["time_per_iteration_s"]) / float(t4["zdrl"]["time_per_iteration_s"])
        out.append(f"| Table IV: {LABEL_ALL[method]} / ZD-RL time per iteration | {paper_ratio:.2f} | {quick_ratio:.2f} | "
                   + " | ".join("-" if r is None else f"{r:.2f} (ratio of the means)" for r in ratios) + f" | {side} |")
    return out


def scaling(folder: Path) -> list[str]:
    """Every method's final policies on the 8,192 scenarios per budget (``scaling.csv``): mean error
    over seeds, median, CRLB, ratio to pursuit, ZD-RL / the method paired by seed, and what that
    ratio's interval says; then the references on the same scenarios."""
    rows = rows_of(folder / "paper_budget", "scaling")
    ratio = {(r["iterations"], r["series"].split("/")[1]): r for r in rows if r["kind"] == "ratio"}
    out = ["| iterations | method | mean error (m) [95 %] | seeds | median, CRLB (m) | / pursuit [95 %] "
           "| ZD-RL / method [95 %, paired] | ZD-RL against it |", "|---|---|---|---|---|---|---|---|"]
    methods = sorted((r for r in rows if r["kind"] == "method"),
                     key=lambda r: (int(r["iterations"]), ORDER.index(r["series"]) if r["series"] in ORDER else 99))
    for r in methods:
        z = ratio.get((r["iterations"], r["series"]))
        if z is None:
            versus, said = "-", "-"
        else:
            low, high = float(z["ci_low"]), float(z["ci_high"])
            versus = f"{float(z['error_m']):.3f} {interval(low, high, 3)}"
            said = "better" if high < 1 else "worse" if low > 1 else "inconclusive (holds 1)"
        out.append(f"| {int(r['iterations']):,} | {LABEL_ALL.get(r['series'], r['series'])} | "
                   f"{_cell(r, 'error_m', 'ci_low', 'ci_high', 2)} | {r['seeds'].replace(';', ', ')} | "
                   f"{float(r['error_median_m']):.2f}, {float(r['crlb_m']):.2f} | "
                   f"{_cell(r, 'over_pursuit', 'over_pursuit_ci_low', 'over_pursuit_ci_high', 3)} | {versus} | {said} |")
    for r in (r for r in rows if r["kind"] == "reference"):
        out.append(f"| (reference) | {r['series']} | {_cell(r, 'error_m', 'ci_low', 'ci_high', 2)} | - | "
                   f"{float(r['error_median_m']):.2f}, {float(r['crlb_m']):.2f} | "
                   f"{_cell(r, 'over_pursuit', 'over_pursuit_ci_low', 'over_pursuit_ci_high', 3)} | - | - |")
    return out


RUNAWAY = 1e4  # an atom beyond it has left the returns' scale (they are about -400 to -2,500)
FROZEN = 4  # lines (5,000 steps apart) of one evaluation error to the digit: a greedy policy that no longer changes


def fig09_runaway(folder: Path) -> list[str]:
    """Fig. 9 in the 7,680-frame batch regime (``scripts/fig09_runaway.sh``): per N and fraction grid
    the final policy's mean error on the 8,192 scenarios (bootstrap interval over scenarios), its
    ratio to pursuit (paired), the last loss, the largest atom over the run, the first logged
    iteration with an atom beyond ``RUNAWAY``, and where the greedy policy froze: the first line of
    the run's last stretch of identical evaluation errors, where that stretch is at least
    ``FROZEN`` lines long."""
    pb = folder / "paper_budget"
    path = pb / "fig09_runaway.json"
    policies = json.loads(path.read_text())["policies"] if path.exists() else {}
    out = ["| N | grid | mean error (m) [95 %] | median, CRLB (m) | / pursuit [95 %] | last loss "
           "| largest atom | atoms beyond 1e4 from | evaluations frozen from |", "|---|---|---|---|---|---|---|---|---|"]
    runs = (re.fullmatch(r"fig09_n(\d+)_(\w+)_long_run", f.stem).groups() for f in pb.glob("fig09_n*_long_run.csv"))
    for n, grid in sorted(runs, key=lambda r: (r[1] != "paper", int(r[0]))):  # a run's CSV lands before its eval
        p = next((v for k, v in policies.items() if k.endswith(f"/n{n}_{grid}/seed1")), None)
        lines = rows_of(pb, f"fig09_n{n}_{grid}_long_run")
        cells = ["-", "-", "-"] if p is None else [
            f"{p['error_m']:.2f} {interval(*p['ci'], 2)}", f"{p['error_median_m']:.2f}, {p['crlb_m']:.2f}",
            f"{p['over_pursuit']:.3f} {interval(*p['over_pursuit_ci'], 3)}"]
        size = [max(abs(float(r[k])) for k in ("atom1_min", "atom1_max", "top_atom_min", "top_atom_max"))
                for r in lines]  # the largest atom on each line
        top = max(size, default=math.nan)
        away = next((int(r["iterations"]) for r, z in zip(lines, size) if z > RUNAWAY), None)
        last = f"{float(lines[-1]['loss']):,.0f} ({int(lines[-1]['iterations']):,} it)" if lines else "-"
        stretch = 0
        while stretch < len(lines) and lines[-1 - stretch]["eval_error_m"] == lines[-1]["eval_error_m"]:
            stretch += 1
        frozen = f"{int(lines[-stretch]['iterations']):,}" if stretch >= FROZEN else "-"
        out.append(f"| {n} | {grid} | {' | '.join(cells)} | {last} | {top:,.0f} | "
                   f"{'-' if away is None else f'{away:,}'} | {frozen} |")
    for name in ("random", "pursuit", "planner"):
        if name in policies:
            p = policies[name]
            out.append(f"| (reference) | {name} | {p['error_m']:.2f} {interval(*p['ci'], 2)} | "
                       f"{p['error_median_m']:.2f}, {p['crlb_m']:.2f} | {p['over_pursuit']:.3f} | - | - | - | - |")
    return out


BLOCKS = {"main": table, "standing": standing, "qualitative": qualitative, "paper_budget": paper_budget,
          "scaling": scaling, "fig09_runaway": fig09_runaway}


def write(report: Path, folder: Path) -> None:
    """Rewrite every ``<!-- generated: NAME -->`` ... ``<!-- end generated -->`` block of ``report``."""
    text = report.read_text()
    for name, make in BLOCKS.items():
        pattern = re.compile(rf"(<!-- generated: {name} -->\n).*?(<!-- end generated -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"{report}: no '<!-- generated: {name} -->' block")
        body = "\n".join(make(folder))
        text = pattern.sub(lambda m: m.group(1) + body + "\n" + m.group(2), text)
    report.write_text(text)


def main(argv: list[str]) -> int:
    args = argv[1:]
    report = None
    if args[:1] == ["--write"]:
        report, args = Path(args[1]), args[2:]
    folder = Path(args[0]) if args else Path(__file__).resolve().parents[1] / "docs" / "figures"
    if report is not None:
        write(report, folder)
        return 0
    for name, make in BLOCKS.items():
        print("\n".join(make(folder)))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
