"""One function per paper figure (EXPERIMENTS.md), each reading the runs of one multirun folder.

Every function takes the checked runs (:func:`uavtrack_rl.figures.runs.load_multirun`) and an
output folder, writes ``NAME.png``, ``NAME.pdf`` and ``NAME.csv`` (the numbers behind every drawn
point; ``NAME_gains.csv`` and, for Table IV, ``NAME.md`` beside them) and returns the paths.

Aggregation: one value per seed (the seed's mean over its evaluation scenarios and slots), then
mean, median and a bootstrap interval over seeds (:mod:`uavtrack_rl.figures.stats`; level, resamples
and seed from the runs' ``experiment`` node). Error figures draw every learned method with its
interval, the reference policies (``random``, ``pursuit``, ``planner`` where the runs have it) and
the mean CRLB of each learned method's flown geometry (dotted, same colour), with the median error
in a second panel (the error is heavy-tailed).
"""

from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from uavtrack_rl.figures.runs import Run
from uavtrack_rl.figures.stats import convergence_index, percent_gain, summarize

#: Display name, colour and marker of each learned method.
METHOD_STYLE = {
    "zdrl": ("ZD-RL", "tab:red", "o"),
    "vdn": ("VDN (VD-RL)", "tab:blue", "s"),
    "qmix": ("QMIX", "tab:purple", "^"),
    "qtran": ("QTRAN", "tab:brown", "v"),
    "idqn": ("IDQN (independent)", "tab:green", "D"),
    "mappo": ("MAPPO", "tab:orange", "P"),
    "ippo": ("IPPO", "tab:olive", "X"),
}
#: Display name, colour and line style of each reference policy.
REFERENCE_STYLE = {
    "random": ("random", "0.6", "--"),
    "pursuit": ("pursuit", "0.3", "-."),
    "planner": ("planner (CRLB-greedy)", "k", (0, (5, 1, 1, 1))),
}
OURS = "zdrl"
#: The paper's Table IV (time per iteration in s, iterations to converge, total time in s).
PAPER_TABLE4 = {
    "zdrl": (0.0090, 180_800, 1627.2), "vdn": (0.0083, 216_200, 1794.5), "qtran": (0.0079, 218_200, 1723.8),
    "idqn": (0.0081, 224_200, 1816.0), "mappo": (0.0147, 301_800, 4436.4),
}
CSV_FIELDS = ("panel", "series", "kind", "x", "n", "mean", "median", "ci_low", "ci_high", "error_median_m",
              "crlb_m", "seeds", "values")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _stats_args(runs: Sequence[Run]) -> dict[str, Any]:
    x = runs[0].experiment
    return {"level": x["ci_level"], "resamples": x["bootstrap_resamples"], "seed": x["bootstrap_seed"]}


def _method_label(name: str) -> str:
    return METHOD_STYLE.get(name, (name, None, None))[0]


TAU_LABELS = {"paper": "tau_i = i/N (paper)", "midpoint": "tau_i = (2i-1)/2N (midpoint)"}


def _series_label(series: str) -> str:
    """``zdrl`` -> ``ZD-RL``; ``zdrl, tau_grid=midpoint`` -> ``ZD-RL, tau_i = (2i-1)/2N (midpoint)``."""
    method, _, variant = series.partition(", tau_grid=")
    label = _method_label(method)
    return f"{label}, {TAU_LABELS.get(variant, variant)}" if variant else label


def _method_order(names: Iterable[str]) -> list[str]:
    order = list(METHOD_STYLE)
    return sorted(set(names), key=lambda n: (order.index(n) if n in order else len(order), n))


def _write_csv(path: Path, fields: Sequence[str], rows: Iterable[dict[str, Any]]) -> Path:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(fields))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _fmt(row.get(k)) for k in fields})
    return path


def _fmt(value: Any) -> Any:
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return ";".join(str(_fmt(v)) for v in value)
    return "" if value is None else value


def _save(fig, out: Path, name: str) -> list[Path]:
    paths = [out / f"{name}.png", out / f"{name}.pdf"]
    fig.savefig(paths[0], dpi=160, bbox_inches="tight")
    fig.savefig(paths[1], bbox_inches="tight")
    _plt().close(fig)
    return paths


# ------------------------------------------------------------------------------------- error figures
def error_points(runs: Sequence[Run], x_of: Callable[[Run, dict], Any], panel_of: Callable[[Run], str],
                 series_of: Callable[[Run], str]) -> dict[tuple[str, str, str], dict[Any, dict[int, dict]]]:
    """``{(panel, series, kind): {x: {seed: metrics}}}`` from every run's scenario records; ``kind``
    is ``method`` for the learned policy and ``reference`` for a reference policy (whose numbers do
    not depend on the learned method: one per seed is kept)."""
    points: dict[tuple[str, str, str], dict[Any, dict[int, dict]]] = defaultdict(lambda: defaultdict(dict))
    for run in runs:
        panel = panel_of(run)
        for record in run.results["scenarios"]:
            x = x_of(run, record)
            points[(panel, series_of(run), "method")][x][run.seed] = record["eval"]
            for ref, metrics in record["reference"].items():
                points[(panel, ref, "reference")][x].setdefault(run.seed, metrics)
    return points


def error_rows(points: dict, stats: dict[str, Any]) -> list[dict[str, Any]]:
    """One CSV row per (panel, series, x): statistics over seeds of the per-seed mean error."""
    rows = []
    for (panel, series, kind), by_x in points.items():
        for x in sorted(by_x, key=_sort_key):
            seeds = sorted(by_x[x])
            errors = [by_x[x][s]["error_m"] for s in seeds]
            rows.append({"panel": panel, "series": series, "kind": kind, "x": x, **summarize(errors, **stats),
                         "error_median_m": float(np.mean([by_x[x][s]["error_median_m"] for s in seeds])),
                         "crlb_m": float(np.mean([by_x[x][s]["crlb_m"] for s in seeds])),
                         "seeds": seeds, "values": errors})
    return rows


def _sort_key(x: Any) -> tuple:
    return (0, float(x), "") if isinstance(x, (int, float)) else (1, 0.0, str(x))


def gain_rows(points: dict, stats: dict[str, Any]) -> list[dict[str, Any]]:
    """ZD-RL's percent gain in mean error over every other learned method, per (panel, x)."""
    rows = []
    for (panel, series, kind), by_x in points.items():
        if kind != "method" or series != OURS:
            continue
        for (panel2, other, kind2), other_x in points.items():
            if panel2 != panel or kind2 != "method" or other == OURS:
                continue
            for x in sorted(set(by_x) & set(other_x), key=_sort_key):
                ours = [m["error_m"] for m in by_x[x].values()]
                theirs = [m["error_m"] for m in other_x[x].values()]
                rows.append({"panel": panel, "x": x, "over": other,
                             **percent_gain(ours, theirs, lower_is_better=True, **stats)})
    return rows


def draw_error_figure(rows: list[dict[str, Any]], x_label: str, title: str, theory: list[dict] | None = None,
                      log_x: bool = False):
    """Mean error (with interval) and median error against x, one row of two panels per ``panel``."""
    plt = _plt()
    panels = list(dict.fromkeys(r["panel"] for r in rows))
    fig, axes = plt.subplots(len(panels), 2, figsize=(10, 3.8 * len(panels)), squeeze=False)
    for row_axes, panel in zip(axes, panels):
        ax_mean, ax_median = row_axes
        mine = [r for r in rows if r["panel"] == panel]
        methods = _method_order(r["series"] for r in mine if r["kind"] == "method" and r["series"] in METHOD_STYLE)
        others = [s for s in dict.fromkeys(r["series"] for r in mine if r["kind"] == "method") if s not in methods]
        for k, series in enumerate(methods + others):
            pts = [r for r in mine if r["series"] == series and r["kind"] == "method"]
            xs = [r["x"] for r in pts]
            _, colour, marker = METHOD_STYLE.get(series, (series, f"C{k}", "os^vD"[k % 5]))
            label = _series_label(series)
            mean = np.array([r["mean"] for r in pts])
            err = np.array([[r["mean"] - r["ci_low"] for r in pts], [r["ci_high"] - r["mean"] for r in pts]])
            ax_mean.errorbar(xs, mean, yerr=err, color=colour, marker=marker, ms=4, lw=1.6, capsize=3, label=label)
            ax_mean.plot(xs, [r["crlb_m"] for r in pts], ":", color=colour, lw=1.2)
            ax_median.plot(xs, [r["error_median_m"] for r in pts], color=colour, marker=marker, ms=4, lw=1.6,
                           label=label)
        for ref, (label, colour, style) in REFERENCE_STYLE.items():
            pts = [r for r in mine if r["series"] == ref and r["kind"] == "reference"]
            if pts:
                xs = [r["x"] for r in pts]
                ax_mean.plot(xs, [r["mean"] for r in pts], linestyle=style, color=colour, lw=1.3, label=label)
                ax_median.plot(xs, [r["error_median_m"] for r in pts], linestyle=style, color=colour, lw=1.3,
                               label=label)
        ax_mean.plot([], [], ":", color="0.2", lw=1.2, label="mean CRLB of the flown geometry")
        for line in theory or []:
            if line["panel"] == panel:
                ax_mean.plot(line["x"], line["y"], "k--", lw=1.4, label=line["label"])
        ax_mean.set_ylabel("mean positioning error (m)")
        ax_median.set_ylabel("median positioning error (m)")
        for ax in row_axes:
            ax.set_xlabel(x_label)
            ax.grid(alpha=0.3)
            if log_x:
                ax.set_xscale("log")
            values = [v for line in ax.get_lines() for v in np.asarray(line.get_ydata(), dtype=float) if v > 0]
            if values and max(values) / max(min(values), 1e-9) > 30:
                ax.set_yscale("log")
        suffix = f" ({panel})" if panel else ""
        ax_mean.set_title(f"{title}{suffix}: mean over slots, 95 % interval over seeds", fontsize=9)
        ax_median.set_title(f"{title}{suffix}: median over slots", fontsize=9)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.tight_layout(rect=(0, 0.1 / len(panels), 1, 1))
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 5), fontsize=8, frameon=False)
    return fig


def _error_experiment(name: str, runs: Sequence[Run], out: Path, x_label: str, title: str,
                      x_of: Callable[[Run, dict], Any] | None = None, panel_of: Callable[[Run], str] | None = None,
                      series_of: Callable[[Run], str] | None = None,
                      theory: Callable[[list[dict]], list[dict]] | None = None) -> list[Path]:
    stats = _stats_args(runs)
    points = error_points(runs, x_of or (lambda run, rec: rec["x"]), panel_of or (lambda run: ""),
                          series_of or (lambda run: run.algo))
    rows = error_rows(points, stats)
    lines = theory(rows) if theory else None
    paths = [_write_csv(out / f"{name}.csv", CSV_FIELDS, rows + [_theory_row(t) for t in lines or []])]
    gains = gain_rows(points, stats)
    if gains:
        paths.append(_write_csv(out / f"{name}_gains.csv", ("panel", "x", "over", "gain_pct", "ci_low", "ci_high"),
                                gains))
    return paths + _save(draw_error_figure(rows, x_label, title, lines), out, name)


def _theory_row(line: dict) -> dict:
    return {"panel": line["panel"], "series": line["label"], "kind": "theory", "x": line["x"], "values": line["y"]}


def fig05_speed(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 5: mean error vs target speed (S-curve)."""
    return _error_experiment("fig05_speed", runs, out, "target speed (m/s)", "Fig. 5, S-curve")


def fig06_distance(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 6: mean error vs start distance d, with Lemma 2's ``1.5 (d + d) sqrt(k)`` (SPEC 6.3) at
    the top power level's ``k = k_ref p_ref / p_max``."""
    from uavtrack_rl.localization import lemma2_bound

    env = runs[0].config["env"]
    k = env["noise"]["k_ref"] * env["noise"]["p_ref_w"] / max(env["sensing"]["power_levels_w"])

    def theory(rows):
        lines = []
        for panel in dict.fromkeys(r["panel"] for r in rows):
            xs = sorted({r["x"] for r in rows if r["panel"] == panel})
            lines.append({"panel": panel, "label": "Lemma 2: 1.5 (d + d) sqrt(k)", "x": xs,
                          "y": [lemma2_bound(d, d, k) for d in xs]})
        return lines

    return _error_experiment("fig06_distance", runs, out, "distance of every UAV to the target at the start, d (m)",
                             "Fig. 6, S-curve", theory=theory)


def fig07_snr(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 7: mean error vs sensing SNR (fixed-SNR noise, d = 900 m)."""
    return _error_experiment("fig07_snr", runs, out, "sensing SNR (dB)", "Fig. 7, S-curve, d = 900 m")


def fig08_duration(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 8: error averaged over the episode vs its length V."""
    return _error_experiment("fig08_duration", runs, out, "episode length V (slots)", "Fig. 8, S-curve")


def fig11_flight_energy(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 11: mean error vs the UAVs' speed under the flight-energy cap."""
    cap = runs[0].config["env"]["energy"]["flight_cap_j"]
    return _error_experiment("fig11_flight_energy", runs, out, "controlled-UAV speed (m/s)",
                             f"Fig. 11, C-curve, flight energy <= {cap:g} J per slot")


def fig09_quantiles(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 9: ZD-RL's mean error vs the number of quantiles N, one panel per trajectory, one line per
    quantile-fraction grid (``paper`` i/N, ``midpoint`` (2i-1)/2N)."""
    return _error_experiment(
        "fig09_quantiles", runs, out, "number of quantiles N", "Fig. 9",
        x_of=lambda run, rec: run.config["algo"]["n_quantiles"], panel_of=lambda run: run.results["trajectory"],
        series_of=lambda run: f"{run.algo}, tau_grid={run.config['algo']['tau_grid']}")


# ----------------------------------------------------------------------------------- Fig. 4 (3D)
def fig04_trajectories(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 4 (a-l): true vs estimated 3D target trajectory, one evaluation episode per panel
    (rows: trajectories, columns: methods), from the lowest seed of each (trajectory, method)."""
    plt = _plt()
    name = "fig04_trajectories"
    stats = _stats_args(runs)
    order = ["line", "c_curve", "s_curve", "random"]
    trajectories = sorted({r.results["trajectory"] for r in runs},
                          key=lambda t: (order.index(t) if t in order else 9, t))
    methods = _method_order(r.algo for r in runs)
    fig = plt.figure(figsize=(3.6 * len(methods), 3.3 * len(trajectories)))
    rows, summary = [], []
    for i, traj in enumerate(trajectories):
        for j, method in enumerate(methods):
            mine = sorted((r for r in runs if r.results["trajectory"] == traj and r.algo == method),
                          key=lambda r: r.seed)
            if not mine:
                continue
            ep = mine[0].results["scenarios"][0]["episode"]
            true, est = np.asarray(ep["target_m"]), np.asarray(ep["estimate_m"])
            gap = float(np.mean(ep["error_m"]))
            for slot in range(true.shape[0]):
                rows.append({"trajectory": traj, "method": method, "seed": mine[0].seed, "scenario": ep["index"],
                             "slot": slot + 1, "true_x_m": true[slot, 0], "true_y_m": true[slot, 1],
                             "true_z_m": true[slot, 2], "estimate_x_m": est[slot, 0], "estimate_y_m": est[slot, 1],
                             "estimate_z_m": est[slot, 2], "error_m": ep["error_m"][slot],
                             "crlb_m": ep["crlb_m"][slot]})
            errors = [r.results["scenarios"][0]["eval"]["error_m"] for r in mine]
            summary.append({"panel": traj, "series": method, "kind": "method", "x": "",
                            **summarize(errors, **stats), "seeds": [r.seed for r in mine], "values": errors,
                            "error_median_m": float(np.mean([r.results["scenarios"][0]["eval"]["error_median_m"]
                                                             for r in mine])),
                            "crlb_m": float(np.mean([r.results["scenarios"][0]["eval"]["crlb_m"] for r in mine]))})
            ax = fig.add_subplot(len(trajectories), len(methods), i * len(methods) + j + 1, projection="3d")
            ax.plot(*true.T, "k-", lw=2, label="true")
            ax.plot(*est.T, "r.--", ms=3, lw=1, label="estimated (TSWLS)")
            ax.set_title(f"({chr(97 + i * len(methods) + j)}) {traj}, {_method_label(method)}\n"
                         f"mean gap {gap:.1f} m (seed {mine[0].seed})", fontsize=8)
            ax.set_xlabel("x (m)", fontsize=7)
            ax.set_ylabel("y (m)", fontsize=7)
            ax.set_zlabel("z (m)", fontsize=7)
            ax.tick_params(labelsize=6)
            if i == 0 and j == 0:
                ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fields = ("trajectory", "method", "seed", "scenario", "slot", "true_x_m", "true_y_m", "true_z_m",
              "estimate_x_m", "estimate_y_m", "estimate_z_m", "error_m", "crlb_m")
    paths = [_write_csv(out / f"{name}.csv", fields, rows),
             _write_csv(out / f"{name}_summary.csv", CSV_FIELDS, summary)]
    return paths + _save(fig, out, name)


# ------------------------------------------------------------------------------- learning curves
def curve_rows(runs: Sequence[Run], panel_of: Callable[[Run], str], stats: dict[str, Any]) -> list[dict]:
    """One row per (panel, method, evaluation): the sum of rewards over seeds at that evaluation
    (histories are aligned by evaluation index and cut to the shortest)."""
    groups: dict[tuple[str, str], list[Run]] = defaultdict(list)
    for run in runs:
        groups[(panel_of(run), run.algo)].append(run)
    rows = []
    for (panel, method), mine in groups.items():
        mine = sorted(mine, key=lambda r: r.seed)
        length = min(len(r.results["history"]) for r in mine)
        for k in range(length):
            entries = [r.results["history"][k] for r in mine]
            rewards = [e["reward_sum"] for e in entries]
            rows.append({"panel": panel, "series": method, "kind": "method", "eval_index": k,
                         "iterations": float(np.mean([e["iterations"] for e in entries])),
                         "frames": float(np.mean([e["frames"] for e in entries])),
                         **summarize(rewards, **stats), "seeds": [r.seed for r in mine], "values": rewards})
        for ref in REFERENCE_STYLE:
            values = {r.seed: r.results["reference"][ref]["reward_sum"] for r in mine if ref in r.results["reference"]}
            if values and not any(row["panel"] == panel and row["series"] == ref for row in rows):
                rows.append({"panel": panel, "series": ref, "kind": "reference", "eval_index": "",
                             "iterations": "", "frames": "", **summarize(list(values.values()), **stats),
                             "seeds": sorted(values), "values": [values[s] for s in sorted(values)]})
    return rows


CURVE_FIELDS = ("panel", "series", "kind", "eval_index", "iterations", "frames", "n", "mean", "median", "ci_low",
                "ci_high", "seeds", "values")


def draw_curves(rows: list[dict], title: str):
    """Sum of rewards per evaluation episode against gradient iterations, mean with the interval as a band."""
    plt = _plt()
    panels = list(dict.fromkeys(r["panel"] for r in rows))
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 3.9), squeeze=False)
    for ax, panel in zip(axes[0], panels):
        mine = [r for r in rows if r["panel"] == panel]
        for k, method in enumerate(_method_order(r["series"] for r in mine if r["kind"] == "method")):
            pts = [r for r in mine if r["series"] == method and r["kind"] == "method"]
            label, colour, _ = METHOD_STYLE.get(method, (method, f"C{k}", "o"))
            it = [r["iterations"] for r in pts]
            ax.plot(it, [r["mean"] for r in pts], color=colour, lw=1.6, label=label)
            ax.fill_between(it, [r["ci_low"] for r in pts], [r["ci_high"] for r in pts], color=colour, alpha=0.2,
                            lw=0)
        for ref, (label, colour, style) in REFERENCE_STYLE.items():
            pts = [r for r in mine if r["series"] == ref]
            if pts:
                ax.axhline(pts[0]["mean"], color=colour, linestyle=style, lw=1.2, label=label)
        ax.set_xlabel("iterations (gradient steps)")
        ax.set_ylabel("sum of rewards per episode")
        ax.set_title(f"{title}{' (' + panel + ')' if panel else ''}: mean, 95 % interval over seeds", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig


def _final_reward_gains(runs: Sequence[Run], panel_of: Callable[[Run], str], stats: dict) -> list[dict]:
    finals: dict[tuple[str, str], list[float]] = defaultdict(list)
    for run in runs:
        finals[(panel_of(run), run.algo)].append(run.results["history"][-1]["reward_sum"])
    rows = []
    for (panel, method), theirs in finals.items():
        ours = finals.get((panel, OURS))
        if method != OURS and ours:
            rows.append({"panel": panel, "over": method, "metric": "final sum of rewards",
                         **percent_gain(ours, theirs, lower_is_better=False, **stats)})
    return rows


def _curve_experiment(name: str, runs: Sequence[Run], out: Path, title: str, panel_of: Callable[[Run], str]
                      ) -> list[Path]:
    stats = _stats_args(runs)
    rows = curve_rows(runs, panel_of, stats)
    paths = [_write_csv(out / f"{name}.csv", CURVE_FIELDS, rows)]
    gains = _final_reward_gains(runs, panel_of, stats)
    if gains:
        paths.append(_write_csv(out / f"{name}_gains.csv", ("panel", "over", "metric", "gain_pct", "ci_low",
                                                             "ci_high"), gains))
    return paths + _save(draw_curves(rows, title), out, name)


def fig10_channel(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 10 (a-c): sum of rewards vs iterations, one panel per channel environment."""
    order = ["suburban", "urban", "dense_urban", "paper"]
    def rank(run: Run) -> int:
        name = run.config["channel"]["name"]
        return order.index(name) if name in order else len(order)

    runs = sorted(runs, key=rank)
    return _curve_experiment("fig10_channel", runs, out, "Fig. 10", lambda run: run.config["channel"]["name"])


def fig12_learning_curves(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 12: sum of rewards vs iterations of every method on the S-curve."""
    return _curve_experiment("fig12_learning_curves", runs, out, "Fig. 12, S-curve", lambda run: "")


# ------------------------------------------------------------------------------------- Table IV
TABLE4_FIELDS = ("method", "n", "time_per_iteration_s", "time_per_iteration_ci", "iterations_to_converge",
                 "iterations_ci", "total_time_to_converge_s", "total_time_ci", "iterations_total", "seeds",
                 "time_per_iteration_values", "iterations_values", "paper_time_per_iteration_s",
                 "paper_iterations", "paper_total_time_s")


def table4_complexity(runs: Sequence[Run], out: Path) -> list[Path]:
    """Table IV: time per iteration (the loop's update time / gradient steps), iterations to converge
    under the stated rule (:func:`~uavtrack_rl.figures.stats.convergence_index` with
    ``experiment.converge_tolerance`` and ``converge_window_evals``) and their product, the total time
    to converge; per method, over seeds. Writes ``table4_complexity.md`` beside the CSV and a bar chart."""
    plt = _plt()
    name = "table4_complexity"
    stats = _stats_args(runs)
    x = runs[0].experiment
    by_method: dict[str, list[Run]] = defaultdict(list)
    for run in runs:
        by_method[run.algo].append(run)
    rows = []
    for method in _method_order(by_method):
        mine = sorted(by_method[method], key=lambda r: r.seed)
        tpi, iters = [], []
        for run in mine:
            hist = run.results["history"]
            k = convergence_index([h["reward_sum"] for h in hist], x["converge_tolerance"], x["converge_window_evals"])
            tpi.append(run.results["time_per_iteration_s"])
            iters.append(hist[k]["iterations"])
        total = [a * b for a, b in zip(tpi, iters)]
        s_t, s_i, s_tot = summarize(tpi, **stats), summarize(iters, **stats), summarize(total, **stats)
        paper = PAPER_TABLE4.get(method, (None, None, None))
        rows.append({"method": method, "n": len(mine), "time_per_iteration_s": s_t["mean"],
                     "time_per_iteration_ci": [s_t["ci_low"], s_t["ci_high"]],
                     "iterations_to_converge": s_i["mean"], "iterations_ci": [s_i["ci_low"], s_i["ci_high"]],
                     "total_time_to_converge_s": s_tot["mean"], "total_time_ci": [s_tot["ci_low"], s_tot["ci_high"]],
                     "iterations_total": float(np.mean([r.results["iterations"] for r in mine])),
                     "seeds": [r.seed for r in mine], "time_per_iteration_values": tpi, "iterations_values": iters,
                     "paper_time_per_iteration_s": paper[0], "paper_iterations": paper[1],
                     "paper_total_time_s": paper[2]})
    paths = [_write_csv(out / f"{name}.csv", TABLE4_FIELDS, rows)]
    ours = next((r for r in rows if r["method"] == OURS), None)
    if ours is not None:  # Fig. 12's "fewer iterations to converge", from the per-seed counts
        gains = [{"over": r["method"], "metric": "fewer iterations to converge",
                  **percent_gain(ours["iterations_values"], r["iterations_values"], lower_is_better=True, **stats)}
                 for r in rows if r["method"] != OURS]
        paths.append(_write_csv(out / f"{name}_gains.csv", ("over", "metric", "gain_pct", "ci_low", "ci_high"),
                                gains))
    md = [f"Table IV ({runs[0].experiment.get('preset')} budget, {len(runs)} runs; converged: the first evaluation "
          f"after which the {x['converge_window_evals']}-evaluation moving average of the evaluation sum of rewards "
          f"stays within {100 * x['converge_tolerance']:g} % of its final value; mean [95 % bootstrap interval] "
          "over seeds)", "",
          "| method | seeds | time per iteration (ms) | iterations to converge | total time to converge (s) | "
          "paper: ms / iterations / s |", "|---|---|---|---|---|---|"]
    for r in rows:
        p = ("-" if r["paper_time_per_iteration_s"] is None else
             f"{1e3 * r['paper_time_per_iteration_s']:.1f} / {r['paper_iterations']:,} / {r['paper_total_time_s']:.1f}")
        md.append(f"| {_method_label(r['method'])} | {r['n']} | {1e3 * r['time_per_iteration_s']:.2f} "
                  f"[{1e3 * r['time_per_iteration_ci'][0]:.2f}, {1e3 * r['time_per_iteration_ci'][1]:.2f}] | "
                  f"{r['iterations_to_converge']:,.0f} [{r['iterations_ci'][0]:,.0f}, {r['iterations_ci'][1]:,.0f}]"
                  f" of {r['iterations_total']:,.0f} | {r['total_time_to_converge_s']:.2f} "
                  f"[{r['total_time_ci'][0]:.2f}, {r['total_time_ci'][1]:.2f}] | {p} |")
    (out / f"{name}.md").write_text("\n".join(md) + "\n")
    paths.append(out / f"{name}.md")
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    labels = [_method_label(r["method"]) for r in rows]
    colours = [METHOD_STYLE.get(r["method"], ("", "C0", ""))[1] for r in rows]
    for ax, key, ci, scale, ylabel in (
            (axes[0], "time_per_iteration_s", "time_per_iteration_ci", 1e3, "time per iteration (ms)"),
            (axes[1], "iterations_to_converge", "iterations_ci", 1.0, "iterations to converge"),
            (axes[2], "total_time_to_converge_s", "total_time_ci", 1.0, "total time to converge (s)")):
        means = np.array([scale * r[key] for r in rows])
        err = np.array([[means[i] - scale * r[ci][0] for i, r in enumerate(rows)],
                        [scale * r[ci][1] - means[i] for i, r in enumerate(rows)]])
        ax.bar(labels, means, yerr=err, color=colours, capsize=3)
        ax.set_ylabel(ylabel)
        ax.tick_params(axis="x", labelrotation=30, labelsize=7)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("Table IV: complexity (mean, 95 % interval over seeds)", fontsize=9)
    fig.tight_layout()
    return paths + _save(fig, out, name)


#: Every figure, by experiment name, with the experiments whose runs it can read.
FIGURES: dict[str, tuple[Callable[[Sequence[Run], Path], list[Path]], tuple[str, ...]]] = {
    "fig04_trajectories": (fig04_trajectories, ("fig04_trajectories",)),
    "fig05_speed": (fig05_speed, ("fig05_speed",)),
    "fig06_distance": (fig06_distance, ("fig06_distance",)),
    "fig07_snr": (fig07_snr, ("fig07_snr",)),
    "fig08_duration": (fig08_duration, ("fig08_duration",)),
    "fig09_quantiles": (fig09_quantiles, ("fig09_quantiles",)),
    "fig10_channel": (fig10_channel, ("fig10_channel",)),
    "fig11_flight_energy": (fig11_flight_energy, ("fig11_flight_energy",)),
    "fig12_learning_curves": (fig12_learning_curves, ("fig12_learning_curves", "table4_complexity")),
    "table4_complexity": (table4_complexity, ("table4_complexity", "fig12_learning_curves")),
}

__all__ = ["FIGURES", "METHOD_STYLE", "REFERENCE_STYLE", "error_points", "error_rows", "curve_rows"] + list(FIGURES)
