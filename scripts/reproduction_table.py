"""REPRODUCTION.md's main table: every paper number of EXPERIMENTS.md beside the measured one.

Reads the CSV files the figure command wrote (``docs/figures/`` by default) and prints one Markdown
row per paper number: the paper's value, the measured value with its 95 % bootstrap interval over
seeds (the numbers are the CSVs', rounded), and a verdict by a fixed rule:

- ``reproduced``: the paper's number lies inside the measured interval (for a gain, one that
  excludes zero; an interval holding both is ``inconclusive``);
- ``direction only``: a gain whose interval lies on the paper's side of zero but misses its number;
- ``not reproduced``: the interval misses the paper's number and, for a gain, holds zero or lies
  on the other side.

Table IV's absolute times and iteration counts are ``not comparable`` (another machine and a
budget three orders of magnitude smaller); their ratios to ZD-RL are given beside them (and written
to ``table4_ratios.csv``, the one file this script writes).

Then a second table: where the learned methods stand between random, pursuit and the planner (and
the CRLB) at each error experiment's nominal value.

Run: ``python scripts/reproduction_table.py [docs/figures]``.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

LABEL = {"vdn": "VDN", "qtran": "QTRAN", "idqn": "IDQN", "mappo": "MAPPO", "qmix": "QMIX", "zdrl": "ZD-RL"}


def rows_of(folder: Path, name: str) -> list[dict[str, str]]:
    path = folder / f"{name}.csv"
    if not path.exists():
        return []
    with path.open() as fh:
        return list(csv.DictReader(fh))


def verdict(paper: float, low: float, high: float, *, gain: bool = True) -> str:
    """The fixed rule of the module docstring."""
    inside, holds_zero = low <= paper <= high, gain and low <= 0 <= high
    if inside:
        return "inconclusive (interval holds 0 too)" if holds_zero else "reproduced"
    if gain and not holds_zero and (low > 0) == (paper > 0):
        return "direction only"
    return "not reproduced"


def gain_row(item: str, paper: float, row: dict[str, str] | None) -> str:
    if row is None:
        return f"| {item} | {paper:g} % | not run | - |"
    mean, low, high = (float(row[k]) for k in ("gain_pct", "ci_low", "ci_high"))
    return f"| {item} | {paper:g} % | {mean:.1f} % [{low:.1f}, {high:.1f}] | {verdict(paper, low, high)} |"


def find_gain(rows: list[dict[str, str]], over: str, x: float | None = None, metric: str | None = None):
    for row in rows:
        if row["over"] != over or (metric is not None and row.get("metric") != metric):
            continue
        if x is None or float(row["x"]) == x:
            return row
    return None


def table(folder: Path) -> list[str]:
    out = ["| paper item | paper | measured (mean [95 % interval over seeds]) | verdict |", "|---|---|---|---|"]
    fig12 = rows_of(folder, "fig12_learning_curves_gains")
    for over, paper in (("vdn", 39.4), ("qtran", 54.6), ("idqn", 64.6), ("mappo", 72.9)):
        out.append(gain_row(f"Fig. 12: ZD-RL's sum-of-rewards gain over {LABEL[over]}", paper,
                            find_gain(fig12, over, metric="final sum of rewards")))
    conv = rows_of(folder, "table4_complexity_gains")
    for over, paper in (("vdn", 9.0), ("qtran", 12.7), ("idqn", 19.35), ("mappo", 30.8)):
        out.append(gain_row(f"Fig. 12: ZD-RL's fewer iterations to converge than {LABEL[over]}", paper,
                            find_gain(conv, over, metric="fewer iterations to converge")))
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
            out.append(gain_row(f"{item} {LABEL[over]}", paper, find_gain(gains, over, x)))
    fig6 = rows_of(folder, "fig06_distance")
    zd100 = next((r for r in fig6 if r["series"] == "zdrl" and r["kind"] == "method" and float(r["x"]) == 100.0), None)
    if zd100 is not None:
        mean, low, high = (float(zd100[k]) for k in ("mean", "ci_low", "ci_high"))
        out.append(f"| Fig. 6: ZD-RL's mean error at d = 100 m | 1.61 m | {mean:.2f} m [{low:.2f}, {high:.2f}] | "
                   f"{verdict(1.61, low, high, gain=False)} |")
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


def main(argv: list[str]) -> int:
    folder = Path(argv[1]) if len(argv) > 1 else Path(__file__).resolve().parents[1] / "docs" / "figures"
    print("\n".join(table(folder)))
    print()
    print("\n".join(standing(folder)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
