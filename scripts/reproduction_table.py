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
``qualitative``).
"""

from __future__ import annotations

import csv
import math
import re
import sys
from pathlib import Path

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


BLOCKS = {"main": table, "standing": standing, "qualitative": qualitative}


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
