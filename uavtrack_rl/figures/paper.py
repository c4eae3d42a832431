"""One function per paper figure (docs/experiments.md), from a multirun folder or from the figure's CSV.

Every figure is drawn from *rows*: one per drawn point, holding the per-seed values behind it
(``seeds``, ``values`` and, for the error figures, ``median_values`` and ``crlb_values``). From a
multirun folder (:func:`uavtrack_rl.figures.runs.load_multirun`) the rows are read off the runs'
``results.json``; from a CSV this module wrote (``NAME.csv``) they are read back, so a figure, its
statistics and its gains can be redrawn from the committed CSVs alone
(``python -m uavtrack_rl.figures NAME --from-csv docs/figures/NAME.csv``). Either way the function
writes ``NAME.png``, ``NAME.pdf`` and ``NAME.csv`` (the numbers behind every drawn point;
``NAME_gains.csv`` and, for Table IV, ``NAME.md`` beside them).

Statistics (:mod:`uavtrack_rl.figures.stats`): the mean over seeds with a Student-t interval over the
per-seed values, gains with Fieller's interval paired by seed. Rows of kind ``setting`` record what a
caption needs (the budget preset, the interval level and method, figure constants).
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from uavtrack_rl.figures.runs import MultirunError, Run
from uavtrack_rl.figures.stats import (
    INTERVAL_METHOD, convergence_index, interval_note, seed_gain, summarize, t_interval)

#: Display name, colour and marker of each learned method.
METHOD_STYLE = {
    "zdrl": ("ZD-RL", "tab:red", "o"),
    "vdn": ("VDN (VD-RL)", "tab:blue", "s"),
    "qmix": ("QMIX", "tab:purple", "^"),
    "qtran": ("QTRAN", "tab:brown", "v"),
    "idqn": ("IDQN (independent)", "tab:green", "D"),
    "mappo": ("MAPPO", "tab:orange", "P"),
    "ippo": ("IPPO", "tab:olive", "X"),
    "zdrl_midpoint": ("ZD-RL, midpoint grid", "tab:pink", "h"),  # the paper-budget runs' variant
}
#: Short names (axis tick labels).
SHORT_NAME = {"zdrl": "ZD-RL", "vdn": "VDN", "qmix": "QMIX", "qtran": "QTRAN", "idqn": "IDQN", "mappo": "MAPPO",
              "ippo": "IPPO", "zdrl_midpoint": "ZD-RL (midpoint)"}
#: Display name, colour and line style of each reference policy.
REFERENCE_STYLE = {
    "random": ("random", "0.55", "--"),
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
              "median_ci_low", "median_ci_high", "crlb_m", "seeds", "values", "median_values", "crlb_values")
GAIN_FIELDS = ("panel", "x", "over", "gain_pct", "ci_low", "ci_high", "n_pairs", "interval")
CURVE_FIELDS = ("panel", "series", "kind", "eval_index", "iterations", "frames", "n", "mean", "median", "ci_low",
                "ci_high", "seeds", "values", "outage_values")
CURVE_GAIN_FIELDS = ("panel", "over", "metric", "gain_pct", "ci_low", "ci_high", "n_pairs", "interval")
TABLE4_FIELDS = ("method", "n", "time_per_iteration_s", "time_per_iteration_ci", "iterations_to_converge",
                 "iterations_ci", "total_time_to_converge_s", "total_time_ci", "iterations_total", "seeds",
                 "time_per_iteration_values", "iterations_values", "paper_time_per_iteration_s",
                 "paper_iterations", "paper_total_time_s", "preset", "converge_tolerance", "converge_window_evals",
                 "interval")
TABLE4_GAIN_FIELDS = ("over", "metric", "gain_pct", "ci_low", "ci_high", "n_pairs", "interval")
TRAJECTORY_FIELDS = ("trajectory", "method", "seed", "scenario", "slot", "true_x_m", "true_y_m", "true_z_m",
                     "estimate_x_m", "estimate_y_m", "estimate_z_m", "error_m", "crlb_m")
DEFAULT_LEVEL = 0.95


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _method_label(name: str) -> str:
    return METHOD_STYLE.get(name, (name, None, None))[0]


TAU_LABELS = {"paper": r"$\tau_i = i/N$ (paper)", "midpoint": r"$\tau_i = (2i-1)/2N$ (midpoint)"}


def _series_label(series: str) -> str:
    """``zdrl`` -> ``ZD-RL``; ``zdrl, tau_grid=midpoint`` -> ``ZD-RL, tau_i = (2i-1)/2N (midpoint)``."""
    method, _, variant = series.partition(", tau_grid=")
    label = _method_label(method)
    return f"{label}, {TAU_LABELS.get(variant, variant)}" if variant else label


def _method_order(names: Iterable[str]) -> list[str]:
    order = list(METHOD_STYLE)
    return sorted(set(names), key=lambda n: (order.index(n) if n in order else len(order), n))


# ------------------------------------------------------------------------------------------ CSV I/O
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
        return "" if math.isnan(value) else repr(value)
    if isinstance(value, (list, tuple)):
        return ";".join(str(_fmt(v)) for v in value)
    return "" if value is None else value


def _read_csv(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        raise MultirunError(f"{path} is not a file")
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _number(text: str) -> Any:
    """``"10"`` -> 10, ``"10.0"`` -> 10.0, ``""`` -> ``""``, other text unchanged."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _floats(text: str | None) -> list[float] | None:
    return [float(v) for v in text.split(";")] if text else None


def _ints(text: str | None) -> list[int]:
    return [int(v) for v in text.split(";")] if text else []


def _settings_rows(settings: dict[str, Any]) -> list[dict[str, Any]]:
    return [{"panel": "", "series": key, "kind": "setting", "values": value} for key, value in settings.items()]


def _settings_of(rows: list[dict[str, str]]) -> dict[str, str]:
    return {r["series"]: r["values"] for r in rows if r.get("kind") == "setting"}


def _level(settings: dict[str, Any]) -> float:
    return float(settings.get("ci_level", DEFAULT_LEVEL))


def _current(settings: dict[str, Any]) -> dict[str, Any]:
    """``settings`` with the interval method this module computes (a redraw recomputes them)."""
    return {**settings, "ci_level": _level(settings), "interval": INTERVAL_METHOD}


def _run_settings(runs: Sequence[Run], **extra: Any) -> dict[str, Any]:
    x = runs[0].experiment
    return {"preset": x.get("preset"), "ci_level": x["ci_level"], "interval": INTERVAL_METHOD, **extra}


def _save(fig, out: Path, name: str) -> list[Path]:
    paths = [out / f"{name}.png", out / f"{name}.pdf"]
    fig.savefig(paths[0], dpi=160, bbox_inches="tight")
    fig.savefig(paths[1], bbox_inches="tight")
    _plt().close(fig)
    return paths


def _caption(fig, lines: Sequence[str], y: float = 0.0) -> None:
    fig.text(0.01, y, "\n".join(lines), ha="left", va="top", fontsize=7.5, color="0.2", wrap=True)


def _sort_key(x: Any) -> tuple:
    return (0, float(x), "") if isinstance(x, (int, float)) else (1, 0.0, str(x))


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


def raw_error_rows(points: dict) -> list[dict[str, Any]]:
    """One row per (panel, series, x) with the per-seed mean, median and CRLB (no statistics yet)."""
    rows = []
    for (panel, series, kind), by_x in points.items():
        for x in sorted(by_x, key=_sort_key):
            seeds = sorted(by_x[x])
            rows.append({"panel": panel, "series": series, "kind": kind, "x": x, "seeds": seeds,
                         "values": [by_x[x][s]["error_m"] for s in seeds],
                         "median_values": [by_x[x][s]["error_median_m"] for s in seeds],
                         "crlb_values": [by_x[x][s]["crlb_m"] for s in seeds]})
    return rows


def error_rows(raw: list[dict[str, Any]], level: float) -> list[dict[str, Any]]:
    """The statistics over seeds of every raw row: the mean error with its t interval (clipped at
    0, where every error lies), the mean of the per-seed medians with its t interval where the
    per-seed medians are known, the mean CRLB."""
    rows = []
    for r in raw:
        row = dict(r, **summarize(r["values"], level, lower=0.0))
        if r.get("median_values"):
            low, high = t_interval(r["median_values"], level)
            row.update(error_median_m=float(np.mean(r["median_values"])),
                       median_ci_low=max(low, 0.0) if not math.isnan(low) else low,
                       median_ci_high=max(high, 0.0) if not math.isnan(high) else high)
        else:
            row.update(median_ci_low=math.nan, median_ci_high=math.nan)
        if r.get("crlb_values"):
            row["crlb_m"] = float(np.mean(r["crlb_values"]))
        rows.append(row)
    return rows


def error_gains(rows: list[dict[str, Any]], level: float) -> list[dict[str, Any]]:
    """ZD-RL's percent gain in mean error over every other learned method, per (panel, x)."""
    method_rows = [r for r in rows if r["kind"] == "method"]
    ours = {(r["panel"], r["x"]): r for r in method_rows if r["series"] == OURS}
    out = []
    for other in dict.fromkeys((r["panel"], r["series"]) for r in method_rows if r["series"] != OURS):
        mine = sorted((r for r in method_rows if (r["panel"], r["series"]) == other), key=lambda r: _sort_key(r["x"]))
        for r in mine:
            z = ours.get((r["panel"], r["x"]))
            if z is None:
                continue
            gain = seed_gain(dict(zip(z["seeds"], z["values"])), dict(zip(r["seeds"], r["values"])),
                             lower_is_better=True, level=level)
            out.append({"panel": r["panel"], "x": r["x"], "over": r["series"], **gain})
    return out


def read_error_csv(path: Path) -> tuple[list[dict], list[dict], dict[str, str]]:
    """``(raw rows, theory lines, settings)`` of an error figure's CSV."""
    raw, theory = [], []
    table = _read_csv(path)
    for r in table:
        if r["kind"] in ("method", "reference"):
            raw.append({"panel": r["panel"], "series": r["series"], "kind": r["kind"], "x": _number(r["x"]),
                        "seeds": _ints(r["seeds"]), "values": _floats(r["values"]),
                        "median_values": _floats(r.get("median_values")),
                        "crlb_values": _floats(r.get("crlb_values")),
                        "error_median_m": float(r["error_median_m"]), "crlb_m": float(r["crlb_m"])})
        elif r["kind"] == "theory":
            theory.append({"panel": r["panel"], "label": r["series"], "x": _floats(r["x"]),
                           "y": _floats(r["values"])})
    return raw, theory, _settings_of(table)


def _theory_row(line: dict) -> dict:
    return {"panel": line["panel"], "series": line["label"], "kind": "theory", "x": line["x"], "values": line["y"]}


def _dodge(xs: Sequence[float], k: int, m: int, log_x: bool) -> np.ndarray:
    """``xs`` moved sideways for the k-th of m series (a tenth of the smallest gap between x values
    apart), so that intervals at the same x do not hide each other."""
    arr = np.asarray(xs, dtype=float)
    uniq = np.unique(arr)
    shift = k - (m - 1) / 2.0
    if log_x:
        gap = float(np.min(np.diff(np.log10(uniq)))) if uniq.size > 1 else 0.1
        return arr * 10 ** (0.1 * gap * shift)
    gap = float(np.min(np.diff(uniq))) if uniq.size > 1 else 1.0
    return arr + 0.1 * gap * shift


def _y_range(core: Sequence[float], extra: Sequence[float], log: bool) -> tuple[float, float]:
    """Limits covering ``core`` and ``extra`` (positive values), padded by 6 %."""
    values = [v for v in list(core) + list(extra) if np.isfinite(v) and (v > 0 or not log)]
    lo, hi = min(values), max(values)
    if log:
        pad = 0.06 * (math.log10(hi) - math.log10(lo) or 1.0)
        return 10 ** (math.log10(lo) - pad), 10 ** (math.log10(hi) + pad)
    pad = 0.06 * ((hi - lo) or abs(hi) or 1.0)
    return lo - pad, hi + pad


def _label_log_axis(axis, lo: float, hi: float) -> None:
    """Plain-number tick labels on a log axis (1, 2, 5 per decade where it spans under three decades,
    so that every panel has at least three labelled ticks)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    subs = (1.0, 2.0, 5.0) if math.log10(hi / lo) < 3.0 else (1.0,)
    axis.set_major_locator(LogLocator(subs=subs))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _draw_error_axis(ax, mine: list[dict], which: str, log_x: bool, theory: list[dict]) -> dict[str, Any]:
    """One panel: the learned methods dodged with their interval, the references as lines, the mean
    CRLB of each method's geometry (dotted, mean panel only). The y-range covers the learned
    methods' points and the reference, CRLB and theory lines; random, where it lies far above them,
    is written at the top edge instead of drawn, and an interval running past an edge ends there in
    an arrowhead (its ends are in the CSV). Returns the legend handles drawn."""
    key, low_key, high_key = (("mean", "ci_low", "ci_high") if which == "mean" else
                              ("error_median_m", "median_ci_low", "median_ci_high"))
    handles: dict[str, Any] = {}
    methods = _method_order(r["series"] for r in mine if r["kind"] == "method" and r["series"] in METHOD_STYLE)
    methods += [s for s in dict.fromkeys(r["series"] for r in mine if r["kind"] == "method") if s not in methods]
    core, lines, bars = [], [], []
    for k, series in enumerate(methods):
        pts = sorted((r for r in mine if r["series"] == series and r["kind"] == "method"),
                     key=lambda r: _sort_key(r["x"]))
        xs = np.asarray([r["x"] for r in pts], dtype=float)
        _, colour, marker = METHOD_STYLE.get(series.partition(",")[0], (series, f"C{k}", "os^vD"[k % 5]))
        if series not in METHOD_STYLE and k > 0:  # a variant of a method (Fig. 9's fraction grids)
            colour, marker = f"C{k + 3}", "sDvP"[(k - 1) % 4]
        y = np.array([r[key] for r in pts])
        lows = np.array([r[low_key] for r in pts], dtype=float)
        highs = np.array([r[high_key] for r in pts], dtype=float)
        bars.append((_dodge(xs, k, len(methods), log_x), y, lows, highs, colour, marker))
        handles[_series_label(series)] = (colour, marker)
        core += list(y)
        if which == "mean":
            crlb = [r["crlb_m"] for r in pts]
            (line,) = ax.plot(xs, crlb, ":", color=colour, lw=1.3)
            handles[f"{_series_label(series)}: mean CRLB of its flown geometry"] = line
            lines += crlb
    refs = []
    for ref, (label, colour, style) in REFERENCE_STYLE.items():
        pts = sorted((r for r in mine if r["series"] == ref and r["kind"] == "reference"),
                     key=lambda r: _sort_key(r["x"]))
        if pts:
            refs.append((ref, label, colour, style, [r["x"] for r in pts], [r[key] for r in pts]))
            if ref != "random":
                lines += [r[key] for r in pts]
    for line in theory:
        lines += list(line["y"])
    log = max(core) / max(min(core), 1e-9) > 4.0
    lo, hi = _y_range(core, lines, log)
    span = (math.log10(hi) - math.log10(lo)) if log else hi - lo
    off_scale = []
    for ref, label, colour, style, xs, ys in refs:
        above = (math.log10(min(ys)) - math.log10(hi)) if log else (min(ys) - hi)
        if ref == "random" and above > 0.3 * span:
            spread = f"{min(ys):.1f}-{max(ys):.1f}" if f"{min(ys):.1f}" != f"{max(ys):.1f}" else f"{ys[0]:.1f}"
            off_scale.append(f"{label} {spread} m")
            continue
        (h,) = ax.plot(xs, ys, linestyle=style, color=colour, lw=1.3)
        handles[label] = h
        lo, hi = min(lo, min(ys)), max(hi, max(ys))
    for line in theory:
        (h,) = ax.plot(line["x"], line["y"], "k--", lw=1.4)
        handles[line["label"]] = h
    lo, hi = _y_range([lo, hi], [], log) if off_scale or lo < min(core + lines) else (lo, hi)
    if log:
        ax.set_yscale("log")
        _label_log_axis(ax.yaxis, lo, hi)
    ax.set_ylim(lo, hi)
    for xd, y, lows, highs, colour, marker in bars:
        low_c, high_c = np.clip(np.where(np.isnan(lows), y, lows), lo, hi), np.clip(np.where(np.isnan(highs), y, highs), lo, hi)
        ax.errorbar(xd, y, yerr=np.vstack([y - low_c, high_c - y]), color=colour, marker=marker, ms=4.5, lw=1.5,
                    capsize=3, elinewidth=1.1)
        for edge, cut, sym in ((lo, lows < lo, "v"), (hi, highs > hi, "^")):
            if np.any(cut):
                ax.plot(xd[cut], np.full(int(cut.sum()), edge), sym, color=colour, ms=6, clip_on=False)
    if log_x:
        ax.set_xscale("log")
    if off_scale:
        handles["_above"] = "above the panel: " + "; ".join(off_scale)
    ax.grid(alpha=0.3, which="both" if log else "major")
    return handles


def draw_error_figure(rows: list[dict[str, Any]], x_label: str, title: str, theory: list[dict] | None = None,
                      log_x: bool = False, level: float = DEFAULT_LEVEL):
    """Mean error (with interval) and median error against x, one row of two panels per ``panel``;
    one legend to the right, the interval rule below."""
    plt = _plt()
    panels = list(dict.fromkeys(r["panel"] for r in rows))
    fig, axes = plt.subplots(len(panels), 2, figsize=(11, 3.9 * len(panels)), squeeze=False)
    handles: dict[str, Any] = {}
    medians_known = all(np.isfinite(r["median_ci_low"]) or r["n"] < 2 for r in rows if r["kind"] == "method")
    for row_axes, panel in zip(axes, panels):
        mine = [r for r in rows if r["panel"] == panel]
        lines = [t for t in theory or [] if t["panel"] == panel]
        above = []
        for ax, which, th in ((row_axes[0], "mean", lines), (row_axes[1], "median", [])):
            drawn = _draw_error_axis(ax, mine, which, log_x, th)
            above.append(drawn.pop("_above", None))
            handles.update(drawn)
        suffix = f"{panel.replace('_', '-')}: " if panel else ""
        titles = [f"{suffix}mean over slots",
                  f"{suffix}median over slots" + ("" if medians_known else " (no interval: see below)")]
        for ax, text, extra in zip(row_axes, titles, above):
            ax.set_title(text + (f"\n{extra}" if extra else ""), fontsize=9)
        row_axes[0].set_ylabel("mean positioning error (m)")
        row_axes[1].set_ylabel("median positioning error (m)")
        for ax in row_axes:
            ax.set_xlabel(x_label)
    from matplotlib.lines import Line2D

    fig.suptitle(title, fontsize=10)
    proxies = [Line2D([], [], color=h[0], marker=h[1], ms=4.5, lw=1.5) if isinstance(h, tuple) else h
               for h in handles.values()]
    fig.tight_layout(rect=(0, 0, 0.74, 1))
    fig.legend(proxies, list(handles), loc="center left", bbox_to_anchor=(0.745, 0.5), fontsize=7.5,
               frameon=False)
    ns = sorted({r["n"] for r in rows if r["kind"] == "method"})
    notes = [f"Learned methods: mean over seeds, offset on x for legibility; bars: {interval_note(level, ns)}; "
             "a bar running past the panel's edge ends there in an arrowhead (its ends are in the CSV).",
             "References are deterministic on the fixed evaluation scenarios (the same number for every seed): "
             "no interval."]
    if medians_known:
        notes.append("Median panel: the mean over seeds of each seed's median error, with the same interval over "
                     "the per-seed medians.")
    else:
        notes.append("Median panel: the mean over seeds of each seed's median error. No interval: these runs recorded "
                     "only that mean, not each seed's median (a new run of the experiment records them, and the panel "
                     "then draws their interval).")
    _caption(fig, notes, y=0.0)
    return fig


#: Axis label, title and x scale of every error figure (the title may use the figure's settings).
ERROR_SPECS: dict[str, dict[str, Any]] = {
    "fig05_speed": {"x_label": "target speed (m/s)", "title": "Fig. 5, S-curve"},
    "fig06_distance": {"x_label": "distance of every UAV to the target at the start, d (m)",
                       "title": "Fig. 6, S-curve"},
    "fig07_snr": {"x_label": "sensing SNR (dB)", "title": "Fig. 7, S-curve, d = 900 m"},
    "fig08_duration": {"x_label": "episode length V (slots)", "title": "Fig. 8, S-curve"},
    "fig09_quantiles": {"x_label": "number of quantiles N",
                        "title": "Fig. 9, ZD-RL: number of quantiles N and the quantile-fraction grid"},
    "fig11_flight_energy": {"x_label": "controlled-UAV speed (m/s)",
                            "title": "Fig. 11, C-curve, flight energy <= {flight_cap_j:g} J per slot"},
}


def _error_output(name: str, raw: list[dict], theory: list[dict], settings: dict[str, Any], out: Path
                  ) -> list[Path]:
    settings = _current(settings)
    level = _level(settings)
    rows = error_rows(raw, level)
    paths = [_write_csv(out / f"{name}.csv", CSV_FIELDS,
                        rows + [_theory_row(t) for t in theory] + _settings_rows(settings))]
    gains = error_gains(rows, level)
    if gains:
        paths.append(_write_csv(out / f"{name}_gains.csv", GAIN_FIELDS, gains))
    spec = ERROR_SPECS[name]
    numbers = {k: float(v) for k, v in settings.items() if k not in ("preset", "interval")}
    if "{flight_cap_j" in spec["title"] and "flight_cap_j" not in numbers:
        raise MultirunError(f"{name}: the CSV has no flight_cap_j setting row (kind=setting) for the title")
    title = spec["title"].format(**numbers)
    return paths + _save(draw_error_figure(rows, spec["x_label"], title, theory, level=level), out, name)


def _error_experiment(name: str, runs: Sequence[Run], out: Path, x_of: Callable[[Run, dict], Any] | None = None,
                      panel_of: Callable[[Run], str] | None = None, series_of: Callable[[Run], str] | None = None,
                      theory: Callable[[list[dict]], list[dict]] | None = None, **settings: Any) -> list[Path]:
    points = error_points(runs, x_of or (lambda run, rec: rec["x"]), panel_of or (lambda run: ""),
                          series_of or (lambda run: run.algo))
    raw = raw_error_rows(points)
    return _error_output(name, raw, theory(raw) if theory else [], _run_settings(runs, **settings), out)


def fig05_speed(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 5: mean error vs target speed (S-curve)."""
    return _error_experiment("fig05_speed", runs, out)


def fig06_distance(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 6: mean error vs start distance d, with Lemma 2's ``1.5 (d + d) sqrt(k)``
    (docs/model.md §6.3) at the top power level's ``k = k_ref p_ref / p_max``."""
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

    return _error_experiment("fig06_distance", runs, out, theory=theory)


def fig07_snr(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 7: mean error vs sensing SNR (fixed-SNR noise, d = 900 m)."""
    return _error_experiment("fig07_snr", runs, out)


def fig08_duration(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 8: error averaged over the episode vs its length V."""
    return _error_experiment("fig08_duration", runs, out)


def fig11_flight_energy(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 11: mean error vs the UAVs' speed under the flight-energy cap."""
    return _error_experiment("fig11_flight_energy", runs, out,
                             flight_cap_j=float(runs[0].config["env"]["energy"]["flight_cap_j"]))


def fig09_quantiles(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 9: ZD-RL's mean error vs the number of quantiles N, one panel per trajectory, one line per
    quantile-fraction grid (``paper`` i/N, ``midpoint`` (2i-1)/2N)."""
    return _error_experiment(
        "fig09_quantiles", runs, out, x_of=lambda run, rec: run.config["algo"]["n_quantiles"],
        panel_of=lambda run: run.results["trajectory"],
        series_of=lambda run: f"{run.algo}, tau_grid={run.config['algo']['tau_grid']}")


# ----------------------------------------------------------------------------------- Fig. 4 (3D)
TRAJECTORY_ORDER = ["line", "c_curve", "s_curve", "random"]


def _fig04_view(true: np.ndarray, errors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 3D view box of one trajectory: its true path padded by ``max(10 m, the 75th percentile
    of the per-slot errors)``, every axis at least a quarter of the longest one (the scale stays the
    same on all three axes)."""
    margin = max(10.0, float(np.percentile(errors, 75)))
    lo, hi = true.min(axis=0) - margin, true.max(axis=0) + margin
    centre, extent = (lo + hi) / 2.0, hi - lo
    extent = np.maximum(extent, 0.25 * extent.max())
    return centre - extent / 2.0, centre + extent / 2.0


def draw_fig04(slots: list[dict[str, Any]], summary: list[dict[str, Any]], level: float):
    """Per trajectory (rows): one equal-aspect 3D panel per method (true path, TSWLS estimates; the
    view is clipped to the path, the estimates outside it counted in the panel's title) and one panel
    of every method's error per slot (log scale: nothing is clipped there)."""
    plt = _plt()
    from matplotlib.ticker import LogLocator, MaxNLocator, NullFormatter, ScalarFormatter

    legend = ([], [])
    trajectories = sorted({r["trajectory"] for r in slots},
                          key=lambda t: (TRAJECTORY_ORDER.index(t) if t in TRAJECTORY_ORDER else 9, t))
    methods = _method_order(r["method"] for r in slots)
    ncol = len(methods) + 1
    fig = plt.figure(figsize=(3.9 * ncol + 1.0, 3.5 * len(trajectories)))
    for i, traj in enumerate(trajectories):
        episodes = {}
        for method in methods:
            mine = sorted((r for r in slots if r["trajectory"] == traj and r["method"] == method),
                          key=lambda r: r["slot"])
            if mine:
                episodes[method] = mine
        all_errors = np.array([r["error_m"] for m in episodes.values() for r in m])
        true_any = np.array([[r["true_x_m"], r["true_y_m"], r["true_z_m"]] for r in next(iter(episodes.values()))])
        lo, hi = _fig04_view(true_any, all_errors)
        for j, method in enumerate(methods):
            if method not in episodes:
                continue
            ep = episodes[method]
            true = np.array([[r["true_x_m"], r["true_y_m"], r["true_z_m"]] for r in ep])
            est = np.array([[r["estimate_x_m"], r["estimate_y_m"], r["estimate_z_m"]] for r in ep])
            err = np.array([r["error_m"] for r in ep])
            inside = np.all((est >= lo) & (est <= hi), axis=1)
            shown = np.where(inside[:, None], est, np.nan)  # a gap in the dashed line where one is outside
            ax = fig.add_subplot(len(trajectories), ncol, i * ncol + j + 1, projection="3d")
            ax.plot(*true.T, "k-", lw=2, label="true")
            ax.plot(*shown.T, "r.--", ms=3.5, lw=0.8, label="estimated (TSWLS)")
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_zlim(lo[2], hi[2])
            ax.set_box_aspect(tuple(hi - lo), zoom=1.15)  # equal scale on x, y and z
            outside = int((~inside).sum())
            clip = (f"\n{outside} of {len(ep)} estimates outside the view (up to {err[~inside].max():.0f} m off)"
                    if outside else "")
            ax.set_title(f"({chr(97 + i * len(methods) + j)}) {traj.replace('_', '-')}, {_method_label(method)}\n"
                         f"this episode's mean error {err.mean():.1f} m (seed {ep[0]['seed']}){clip}", fontsize=7.5)
            for setter, axis in ((ax.set_xlabel, "x"), (ax.set_ylabel, "y"), (ax.set_zlabel, "z")):
                setter(f"{axis} (m)", fontsize=7, labelpad=-3)
            for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
                axis.set_major_locator(MaxNLocator(3))
            ax.tick_params(labelsize=6, pad=-1)
            if i == 0 and j == 0:
                ax.legend(fontsize=7, loc="upper left")
        ax = fig.add_subplot(len(trajectories), ncol, i * ncol + ncol)
        for k, (method, ep) in enumerate(episodes.items()):
            _, colour, marker = METHOD_STYLE.get(method, (method, f"C{k}", "o"))
            s = [r["slot"] for r in ep]
            ax.plot(s, [r["error_m"] for r in ep], color=colour, marker=marker, ms=3, lw=1.1,
                    label=f"{_method_label(method)}: error")
            ax.plot(s, [r["crlb_m"] for r in ep], ":", color=colour, lw=1.3,
                    label=f"{_method_label(method)}: CRLB of its geometry")
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(ScalarFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("slot", fontsize=8)
        ax.set_ylabel("positioning error (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3, which="both")
        ax.set_title(f"({chr(97 + len(trajectories) * len(methods) + i)}) {traj.replace('_', '-')}: "
                     "error per slot of the episodes at left", fontsize=7.5)
        stats = "\n".join(f"{SHORT_NAME.get(r['series'], r['series'])} {r['mean']:.1f}" +
                           ("" if math.isnan(r["ci_low"]) else f" [{r['ci_low']:.1f}, {r['ci_high']:.1f}]") + " m"
                           for r in summary if r["panel"] == traj)
        ax.text(1.03, 0.5, f"every scenario,\nmean over seeds:\n{stats}", transform=ax.transAxes, fontsize=6.5,
                va="center", ha="left", color="0.2")
        if i == 0:
            legend = ax.get_legend_handles_labels()
    fig.tight_layout(rect=(0, 0.035, 1, 1))
    fig.legend(*legend, loc="lower center", ncol=3, fontsize=7.5, frameon=False, bbox_to_anchor=(0.5, 0.0))
    ns = sorted({r["n"] for r in summary})
    _caption(fig, ["3D panels: one evaluation episode (the scenario and seed in each title); x, y and z drawn to "
                   "the same scale; the view is the true path plus a margin, estimates outside it are not drawn "
                   "(counted in the title).",
                   f"Right column: the same episodes' error per slot (log scale, nothing clipped) and the CRLB of "
                   f"each geometry; beside it, every evaluation scenario's mean error, mean over seeds "
                   f"[{interval_note(level, ns)}]."], y=0.0)
    return fig


def _fig04_output(name: str, slots: list[dict], raw_summary: list[dict], settings: dict, out: Path) -> list[Path]:
    settings = _current(settings)
    level = _level(settings)
    summary = error_rows(raw_summary, level)
    paths = [_write_csv(out / f"{name}.csv", TRAJECTORY_FIELDS, slots),
             _write_csv(out / f"{name}_summary.csv", CSV_FIELDS, summary + _settings_rows(settings))]
    return paths + _save(draw_fig04(slots, summary, level), out, name)


def fig04_trajectories(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 4 (a-l): true vs estimated 3D target trajectory, one evaluation episode per panel
    (rows: trajectories, columns: methods), from the lowest seed of each (trajectory, method), and
    each trajectory's error per slot."""
    trajectories = sorted({r.results["trajectory"] for r in runs},
                          key=lambda t: (TRAJECTORY_ORDER.index(t) if t in TRAJECTORY_ORDER else 9, t))
    slots, summary = [], []
    for traj in trajectories:
        for method in _method_order(r.algo for r in runs):
            mine = sorted((r for r in runs if r.results["trajectory"] == traj and r.algo == method),
                          key=lambda r: r.seed)
            if not mine:
                continue
            ep = mine[0].results["scenarios"][0]["episode"]
            true, est = np.asarray(ep["target_m"]), np.asarray(ep["estimate_m"])
            for slot in range(true.shape[0]):
                slots.append({"trajectory": traj, "method": method, "seed": mine[0].seed, "scenario": ep["index"],
                              "slot": slot + 1, "true_x_m": true[slot, 0], "true_y_m": true[slot, 1],
                              "true_z_m": true[slot, 2], "estimate_x_m": est[slot, 0], "estimate_y_m": est[slot, 1],
                              "estimate_z_m": est[slot, 2], "error_m": ep["error_m"][slot],
                              "crlb_m": ep["crlb_m"][slot]})
            evals = [r.results["scenarios"][0]["eval"] for r in mine]
            summary.append({"panel": traj, "series": method, "kind": "method", "x": "", "seeds": [r.seed for r in mine],
                            "values": [e["error_m"] for e in evals], "median_values": [e["error_median_m"] for e in evals],
                            "crlb_values": [e["crlb_m"] for e in evals]})
    return _fig04_output("fig04_trajectories", slots, summary, _run_settings(runs), out)


def _redraw_fig04(path: Path, out: Path) -> list[Path]:
    slots = [{k: _number(v) for k, v in r.items()} for r in _read_csv(path)]
    summary_path = path.with_name(path.stem + "_summary.csv")
    raw, _, settings = read_error_csv(summary_path)
    return _fig04_output("fig04_trajectories", slots, raw, settings, out)


# ------------------------------------------------------------------------------- learning curves
def raw_curve_rows(runs: Sequence[Run], panel_of: Callable[[Run], str]) -> list[dict]:
    """One row per (panel, method, evaluation) with the per-seed sum of rewards at that evaluation
    (histories are aligned by evaluation index and cut to the shortest), and one per reference."""
    groups: dict[tuple[str, str], list[Run]] = defaultdict(list)
    for run in runs:
        groups[(panel_of(run), run.algo)].append(run)
    rows = []
    for (panel, method), mine in groups.items():
        mine = sorted(mine, key=lambda r: r.seed)
        length = min(len(r.results["history"]) for r in mine)
        for k in range(length):
            entries = [r.results["history"][k] for r in mine]
            rows.append({"panel": panel, "series": method, "kind": "method", "eval_index": k,
                         "iterations": float(np.mean([e["iterations"] for e in entries])),
                         "frames": float(np.mean([e["frames"] for e in entries])),
                         "seeds": [r.seed for r in mine], "values": [e["reward_sum"] for e in entries],
                         "outage_values": [e["outage_rate"] for e in entries] if all("outage_rate" in e for e in entries)
                         else None})
        for ref in REFERENCE_STYLE:
            values = {r.seed: r.results["reference"][ref]["reward_sum"] for r in mine if ref in r.results["reference"]}
            if values and not any(row["panel"] == panel and row["series"] == ref for row in rows):
                rows.append({"panel": panel, "series": ref, "kind": "reference", "eval_index": "",
                             "iterations": "", "frames": "", "seeds": sorted(values),
                             "values": [values[s] for s in sorted(values)]})
    return rows


def curve_rows(raw: list[dict], level: float) -> list[dict]:
    """The statistics over seeds of every raw curve row (mean, t interval)."""
    return [dict(r, **summarize(r["values"], level)) for r in raw]


def read_curve_csv(path: Path) -> tuple[list[dict], dict[str, str]]:
    table = _read_csv(path)
    raw = []
    for r in table:
        if r["kind"] in ("method", "reference"):
            raw.append({"panel": r["panel"], "series": r["series"], "kind": r["kind"],
                        "eval_index": _number(r["eval_index"]), "iterations": _number(r["iterations"]),
                        "frames": _number(r["frames"]), "seeds": _ints(r["seeds"]), "values": _floats(r["values"]),
                        "outage_values": _floats(r.get("outage_values"))})
    return raw, _settings_of(table)


def curve_gains(rows: list[dict], level: float) -> list[dict]:
    """ZD-RL's percent gain in the final sum of rewards (the last common evaluation) over every other
    method, per panel, paired by seed."""
    finals: dict[tuple[str, str], dict] = {}
    for r in rows:
        if r["kind"] == "method":
            key = (r["panel"], r["series"])
            if key not in finals or r["eval_index"] > finals[key]["eval_index"]:
                finals[key] = r
    out = []
    for (panel, method), r in finals.items():
        ours = finals.get((panel, OURS))
        if method != OURS and ours is not None:
            out.append({"panel": panel, "over": method, "metric": "final sum of rewards",
                        **seed_gain(dict(zip(ours["seeds"], ours["values"])), dict(zip(r["seeds"], r["values"])),
                                    lower_is_better=False, level=level)})
    return out


def _identical_panels(rows: list[dict]) -> bool:
    """Whether every panel holds the same series with the same per-seed values at every point."""
    panels = list(dict.fromkeys(r["panel"] for r in rows))
    if len(panels) < 2:
        return False
    key = lambda r: (r["series"], r["kind"], str(r["eval_index"]))  # noqa: E731
    first = {key(r): r["values"] for r in rows if r["panel"] == panels[0]}
    for panel in panels[1:]:
        other = {key(r): r["values"] for r in rows if r["panel"] == panel}
        if other.keys() != first.keys() or any(other[k] != first[k] for k in first):
            return False
    return True


def _steps_per_frame(pts: list[dict]) -> float:
    last = max(pts, key=lambda r: r["frames"])
    return last["iterations"] / last["frames"] if last["frames"] else 0.0


def _draw_curve_axis(ax, mine: list[dict], seeds_lines: bool, bands: bool = True, x: str = "frames") -> dict[str, Any]:
    handles: dict[str, Any] = {}
    for k, method in enumerate(_method_order(r["series"] for r in mine if r["kind"] == "method")):
        pts = sorted((r for r in mine if r["series"] == method and r["kind"] == "method"),
                     key=lambda r: r["eval_index"])
        label, colour, _ = METHOD_STYLE.get(method, (method, f"C{k}", "o"))
        frames = [r[x] for r in pts]
        (h,) = ax.plot(frames, [r["mean"] for r in pts], color=colour, lw=2.0)
        if bands:
            ax.fill_between(frames, [r["ci_low"] for r in pts], [r["ci_high"] for r in pts], color=colour, alpha=0.12,
                            lw=0)
        handles[f"{label} (mean of {pts[0]['n']} seeds)"] = h
        if seeds_lines:
            per_seed = np.array([r["values"] for r in pts])
            ax.plot(frames, per_seed, color=colour, lw=0.6, alpha=0.45)
    for ref, (label, colour, style) in REFERENCE_STYLE.items():
        pts = [r for r in mine if r["series"] == ref]
        if pts:
            handles[label] = ax.axhline(pts[0]["mean"], color=colour, linestyle=style, lw=1.2)
    ax.grid(alpha=0.3)
    return handles


def _frames_axes(ax, rows: list[dict], label_steps: bool = True) -> None:
    """Frames on the bottom axis (common to every method); the value methods' gradient steps on
    the top one, saying how many steps the methods with another steps-per-frame ratio made."""
    ax.set_xlabel("frames (thousands of joint transitions collected)")
    ax.xaxis.set_major_formatter(lambda v, _: f"{v / 1e3:g}")
    by_method: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        if r["kind"] == "method":
            by_method[r["series"]].append(r)
    ratios = {m: _steps_per_frame(p) for m, p in by_method.items()}
    base_method = OURS if OURS in ratios else next(iter(ratios))
    base = ratios[base_method]
    if not base or not label_steps:
        return
    others = {m: r / base for m, r in ratios.items() if not math.isclose(r, base, rel_tol=1e-6)}
    same = [SHORT_NAME.get(m, m) for m in _method_order(m for m in ratios if m not in others)]
    label = f"gradient steps of {', '.join(same)}"
    if others:
        label += "; " + ", ".join(f"{SHORT_NAME.get(m, m)}: {f:g}x as many" +
                                  (" PPO minibatch steps" if m in ("mappo", "ippo") else "")
                                  for m, f in others.items())
    top = ax.secondary_xaxis("top", functions=(lambda f: f * base, lambda s: s / base))
    top.set_xlabel(label, fontsize=8)
    top.tick_params(labelsize=7)


def draw_curves(rows: list[dict], title: str, level: float = DEFAULT_LEVEL, outage_max: float | None = None,
                x: str = "frames"):
    """Sum of rewards per evaluation episode against frames (the value methods' gradient steps on
    the top axis), or with ``x="iterations"`` against each method's own gradient steps (runs whose
    frames per step differ by orders of magnitude: the paper budget's off-policy runs and MAPPO): the
    mean over seeds with its t interval as a band; one small panel per method with its seeds as thin
    lines. Panels identical at every point (Fig. 10's channels under the paper's constants) are drawn
    once, saying so."""
    plt = _plt()
    panels = list(dict.fromkeys(r["panel"] for r in rows))
    merged = _identical_panels(rows)
    notes = []
    all_names = " = ".join(p.replace("_", " ") for p in panels)
    outage = [v for r in rows for v in (r.get("outage_values") or [])]
    outage_text = ""
    if outage or outage_max is not None:
        low, high = (min(outage), max(outage)) if outage else (0.0, outage_max)
        outage_text = (f"outage rate {high:.3g} in every evaluation" if low == high else
                       f"outage rate {low:.3g} to {high:.3g}")
        notes.append(f"Outage rate: the fraction of reports that missed the BS's deadline, over every evaluation of "
                     f"every seed and channel: {outage_text.removeprefix('outage rate ')}.")
    if merged:
        n_points = sum(len(r["values"]) for r in rows if r["panel"] == panels[0] and r["kind"] == "method")
        names = " = ".join(p.replace("_", " ") for p in panels)
        notes.append(f"{names}: the {len(panels)} channels' runs are identical at every point ({n_points} per-seed "
                     f"values each, to the last digit), so one panel is drawn: the channel changed no estimate and no "
                     "reward.")
        rows = [r for r in rows if r["panel"] == panels[0]]
        panels = [panels[0]]
    methods = _method_order(r["series"] for r in rows if r["kind"] == "method")
    small = len(panels) == 1 and len(methods) > 2
    if small:
        fig = plt.figure(figsize=(12, 7.4))
        grid = fig.add_gridspec(2, len(methods), height_ratios=(2.2, 1.0))
        main_axes = [fig.add_subplot(grid[0, :])]
    else:
        fig, axes = plt.subplots(1, len(panels), figsize=(6.2 * len(panels) + 2.5, 4.2), squeeze=False)
        main_axes = list(axes[0])
    handles: dict[str, Any] = {}
    for ax, panel in zip(main_axes, panels):
        mine = [r for r in rows if r["panel"] == panel]
        handles.update(_draw_curve_axis(ax, mine, seeds_lines=not small, bands=not small, x=x))
        if x == "frames":
            _frames_axes(ax, mine)
        else:
            ax.set_xlabel("gradient steps (iterations; MAPPO: PPO minibatch steps)")
            ax.xaxis.set_major_formatter(lambda v, _: f"{v / 1e3:g}k")
        ax.set_ylabel("sum of rewards per episode")
        where = "" if not panel else f" ({panel.replace('_', ' ')})"
        if merged:
            where = f"\n{all_names}: identical at every point" + (f"; {outage_text}" if outage_text else "")
        ax.set_title(f"{title}{where}", fontsize=9)
    if small:
        spans = [v for r in rows if r["kind"] == "method" for v in (*r["values"], r["ci_low"], r["ci_high"])
                 if np.isfinite(v)]
        low, high = min(spans), max(spans)
        for k, method in enumerate(methods):
            ax = fig.add_subplot(grid[1, k], sharey=fig.axes[1] if k else None)
            pts = sorted((r for r in rows if r["series"] == method and r["kind"] == "method"),
                         key=lambda r: r["eval_index"])
            label, colour, _ = METHOD_STYLE.get(method, (method, f"C{k}", "o"))
            frames = np.array([r[x] for r in pts])
            ax.fill_between(frames / 1e3, [r["ci_low"] for r in pts], [r["ci_high"] for r in pts], color=colour,
                            alpha=0.18, lw=0)
            ax.plot(frames / 1e3, np.array([r["values"] for r in pts]), color=colour, lw=0.7, alpha=0.8)
            ax.plot(frames / 1e3, [r["mean"] for r in pts], color="k", lw=1.2)
            for ref, (_, rcolour, style) in REFERENCE_STYLE.items():
                ref_rows = [r for r in rows if r["series"] == ref]
                if ref_rows:
                    ax.axhline(ref_rows[0]["mean"], color=rcolour, linestyle=style, lw=0.9)
            ax.set_ylim(low - 0.05 * (high - low), high + 0.05 * (high - low))
            ax.set_title(f"{SHORT_NAME.get(method, method)}: {pts[0]['n']} seeds", fontsize=8)
            ax.set_xlabel(f"{x} (1e3)", fontsize=7)
            ax.tick_params(labelsize=6.5)
            ax.grid(alpha=0.3)
            if k:
                ax.tick_params(labelleft=False)
        handles[f"small panels: one seed (thin), their mean (black), {100 * level:g} % interval (band)"] = plt.Line2D(
            [], [], color="0.4", lw=0.7)
    else:
        handles["one seed"] = plt.Line2D([], [], color="0.4", lw=0.6, alpha=0.6)
    fig.tight_layout(rect=(0, 0, 0.78, 1))
    fig.legend(list(handles.values()), list(handles), loc="upper left", bbox_to_anchor=(0.785, 0.97),
               fontsize=7.5, frameon=False)
    ns = sorted({r["n"] for r in rows if r["kind"] == "method"})
    where = "the small panels' band" if small else "band"
    axes_note = ("Frames are common to every method; the top axis counts gradient steps." if x == "frames" else
                 "Each method against its own gradient steps.")
    notes = [f"Mean over seeds; {where}: {interval_note(level, ns)}. {axes_note}"] + notes
    notes.append("Reference policies (lines): deterministic on the fixed evaluation scenarios, one number each.")
    _caption(fig, notes, y=0.0)
    return fig


CURVE_SPECS = {"fig10_channel": "Fig. 10, S-curve, ZD-RL and VDN", "fig12_learning_curves": "Fig. 12, S-curve"}


def _curve_output(name: str, raw: list[dict], settings: dict[str, Any], out: Path, x: str = "frames") -> list[Path]:
    settings = _current(settings)
    level = _level(settings)
    rows = curve_rows(raw, level)
    paths = [_write_csv(out / f"{name}.csv", CURVE_FIELDS, rows + _settings_rows(settings))]
    gains = curve_gains(rows, level)
    if gains:
        paths.append(_write_csv(out / f"{name}_gains.csv", CURVE_GAIN_FIELDS, gains))
    outage_max = float(settings["outage_rate_max"]) if settings.get("outage_rate_max") not in (None, "") else None
    return paths + _save(draw_curves(rows, CURVE_SPECS[name], level, outage_max, x=x), out, name)


CHANNEL_ORDER = ["suburban", "urban", "dense_urban", "paper"]


def fig10_channel(runs: Sequence[Run], out: Path) -> list[Path]:
    """Fig. 10 (a-c): sum of rewards vs iterations, one panel per channel environment (one, saying
    so, where they are identical)."""
    def rank(run: Run) -> int:
        name = run.config["channel"]["name"]
        return CHANNEL_ORDER.index(name) if name in CHANNEL_ORDER else len(CHANNEL_ORDER)

    runs = sorted(runs, key=rank)
    raw = raw_curve_rows(runs, lambda run: run.config["channel"]["name"])
    return _curve_output("fig10_channel", raw, _run_settings(runs), out)


def fig12_learning_curves(runs: Sequence[Run], out: Path, panel_of: Callable[[Run], str] = lambda run: "",
                          x: str = "frames") -> list[Path]:
    """Fig. 12: sum of rewards vs iterations of every method on the S-curve (one panel per
    ``panel_of`` value: the paper budget's full-length and equal-budget runs)."""
    return _curve_output("fig12_learning_curves", raw_curve_rows(runs, panel_of), _run_settings(runs), out, x=x)


# ------------------------------------------------------------------------------------- Table IV
def table4_rows(raw: list[dict], level: float) -> list[dict]:
    """Per method: time per iteration, iterations to converge (its interval clipped to [0, the
    budget]) and their per-seed product, the total time to converge; mean and t interval over seeds."""
    rows = []
    for r in raw:
        tpi, iters = r["time_per_iteration_values"], r["iterations_values"]
        total = [a * b for a, b in zip(tpi, iters)]
        s_t = summarize(tpi, level, lower=0.0)
        s_i = summarize(iters, level, lower=0.0, upper=r["iterations_total"])
        s_tot = summarize(total, level, lower=0.0)
        paper = PAPER_TABLE4.get(r["method"], (None, None, None))
        rows.append({**r, "n": len(tpi), "time_per_iteration_s": s_t["mean"],
                     "time_per_iteration_ci": [s_t["ci_low"], s_t["ci_high"]],
                     "iterations_to_converge": s_i["mean"], "iterations_ci": [s_i["ci_low"], s_i["ci_high"]],
                     "total_time_to_converge_s": s_tot["mean"], "total_time_ci": [s_tot["ci_low"], s_tot["ci_high"]],
                     "paper_time_per_iteration_s": paper[0], "paper_iterations": paper[1],
                     "paper_total_time_s": paper[2], "interval": INTERVAL_METHOD})
    return rows


def read_table4_csv(path: Path) -> list[dict]:
    raw = []
    for r in _read_csv(path):
        raw.append({"method": r["method"], "seeds": _ints(r["seeds"]),
                    "time_per_iteration_values": _floats(r["time_per_iteration_values"]),
                    "iterations_values": [_number(v) for v in r["iterations_values"].split(";")],
                    "iterations_total": float(r["iterations_total"]), "preset": r.get("preset", ""),
                    "converge_tolerance": float(r["converge_tolerance"]),
                    "converge_window_evals": int(r["converge_window_evals"])})
    return raw


def draw_table4(rows: list[dict], level: float):
    """Three panels (time per iteration, iterations to converge with each method's budget drawn,
    total time to converge): measured bars with their interval; the paper's values as black
    diamonds on the time axis (the same unit) and written over the bars on the other two (a
    thousand times the quick budget's scale)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.3))
    names = [SHORT_NAME.get(r["method"], r["method"]) for r in rows]
    colours = [METHOD_STYLE.get(r["method"], ("", "C0", ""))[1] for r in rows]
    pos = np.arange(len(rows))
    for ax, key, ci, scale, ylabel, paper_key, paper_fmt in (
            (axes[0], "time_per_iteration_s", "time_per_iteration_ci", 1e3, "time per iteration (ms)",
             "paper_time_per_iteration_s", None),
            (axes[1], "iterations_to_converge", "iterations_ci", 1.0, "iterations to converge",
             "paper_iterations", "{:,.0f}"),
            (axes[2], "total_time_to_converge_s", "total_time_ci", 1.0, "total time to converge (s)",
             "paper_total_time_s", "{:,.1f} s")):
        means = np.array([scale * r[key] for r in rows])
        err = np.array([[means[i] - scale * r[ci][0] for i, r in enumerate(rows)],
                        [scale * r[ci][1] - means[i] for i, r in enumerate(rows)]])
        err = np.nan_to_num(err, nan=0.0)  # one seed: no interval, no bar
        ax.bar(pos, means, yerr=err, color=colours, capsize=4, width=0.62, alpha=0.9,
               error_kw={"elinewidth": 1.2})
        top = float(np.max(means + err[1])) or 1.0
        if key == "iterations_to_converge":
            for i, r in enumerate(rows):
                ax.hlines(r["iterations_total"], i - 0.42, i + 0.42, colors="k", linestyles="--", lw=1.3)
            top = max(top, max(r["iterations_total"] for r in rows))
        if paper_fmt is None:
            paper = [(i, 1e3 * r[paper_key]) for i, r in enumerate(rows) if r.get(paper_key) is not None]
            if paper:
                ax.plot([p[0] for p in paper], [p[1] for p in paper], "kD", ms=6)
                top = max(top, max(p[1] for p in paper))
        ax.set_ylim(0, 1.22 * top)
        if paper_fmt is not None:
            for i, r in enumerate(rows):
                text = "paper:\n" + paper_fmt.format(r[paper_key]) if r.get(paper_key) is not None else "paper:\n-"
                ax.text(i, 1.2 * top, text, ha="center", va="top", fontsize=6.5, color="0.25")
        ax.set_xticks(pos, names, fontsize=8)
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", alpha=0.3)
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    legend = {"measured: mean over seeds (bar colour: method), interval": Patch(color="0.6"),
              "paper's time per iteration (its machine)": Line2D([], [], color="k", marker="D", ls="", ms=6),
              "budget of the run (gradient steps; MAPPO: PPO minibatch steps)": Line2D([], [], color="k", ls="--"),
              "paper: its value, written above the bars (another scale)": Patch(color="none")}
    preset = rows[0].get("preset") or "?"
    fig.suptitle(f"Table IV: complexity at the {preset} budget (mean over seeds, {100 * level:g} % interval)",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.legend(list(legend.values()), list(legend), loc="lower center", ncol=4, fontsize=7.5, frameon=False,
               bbox_to_anchor=(0.5, 0.0))
    r0 = rows[0]
    ns = sorted({r["n"] for r in rows})
    _caption(fig, [f"Converged: the first evaluation after which the {r0['converge_window_evals']}-evaluation moving "
                   f"average of the evaluation sum of rewards stays within {100 * r0['converge_tolerance']:g} % of its "
                   "final value; iterations are gradient steps (MAPPO: PPO minibatch steps).",
                   f"Bars: {interval_note(level, ns)}; the iterations interval is clipped to [0, budget]. The paper's "
                   "numbers come from its own machine and budget: not comparable in absolute terms."], y=0.0)
    return fig


def _table4_output(name: str, raw: list[dict], level: float, out: Path) -> list[Path]:
    rows = table4_rows(raw, level)
    paths = [_write_csv(out / f"{name}.csv", TABLE4_FIELDS, rows)]
    ours = next((r for r in rows if r["method"] == OURS), None)
    if ours is not None:  # Fig. 12's "fewer iterations to converge", from the per-seed counts
        gains = [{"over": r["method"], "metric": "fewer iterations to converge",
                  **seed_gain(dict(zip(ours["seeds"], ours["iterations_values"])),
                              dict(zip(r["seeds"], r["iterations_values"])), lower_is_better=True, level=level)}
                 for r in rows if r["method"] != OURS]
        paths.append(_write_csv(out / f"{name}_gains.csv", TABLE4_GAIN_FIELDS, gains))
    r0 = rows[0]
    md = [f"Table IV ({r0['preset']} budget, {sum(r['n'] for r in rows)} runs; converged: the first evaluation after "
          f"which the {r0['converge_window_evals']}-evaluation moving average of the evaluation sum of rewards stays "
          f"within {100 * r0['converge_tolerance']:g} % of its final value; mean [{100 * level:g} % Student-t interval "
          "over seeds; iterations clipped to the budget])", "",
          "| method | seeds | time per iteration (ms) | iterations to converge | total time to converge (s) | "
          "paper: ms / iterations / s |", "|---|---|---|---|---|---|"]
    def ci(pair, scale: float, fmt: str) -> str:
        return "" if any(math.isnan(v) for v in pair) else f" [{scale * pair[0]:{fmt}}, {scale * pair[1]:{fmt}}]"

    for r in rows:
        p = ("-" if r["paper_time_per_iteration_s"] is None else
             f"{1e3 * r['paper_time_per_iteration_s']:.1f} / {r['paper_iterations']:,} / {r['paper_total_time_s']:.1f}")
        md.append(f"| {_method_label(r['method'])} | {r['n']} | {1e3 * r['time_per_iteration_s']:.2f}"
                  f"{ci(r['time_per_iteration_ci'], 1e3, '.2f')} | "
                  f"{r['iterations_to_converge']:,.0f}{ci(r['iterations_ci'], 1.0, ',.0f')}"
                  f" of {r['iterations_total']:,.0f} | {r['total_time_to_converge_s']:.2f}"
                  f"{ci(r['total_time_ci'], 1.0, '.2f')} | {p} |")
    (out / f"{name}.md").write_text("\n".join(md) + "\n")
    paths.append(out / f"{name}.md")
    return paths + _save(draw_table4(rows, level), out, name)


def table4_complexity(runs: Sequence[Run], out: Path) -> list[Path]:
    """Table IV: time per iteration (the loop's update time / gradient steps), iterations to converge
    under the stated rule (:func:`~uavtrack_rl.figures.stats.convergence_index` with
    ``experiment.converge_tolerance`` and ``converge_window_evals``) and their product, the total time
    to converge; per method, over seeds. Writes ``table4_complexity.md`` beside the CSV and a bar chart."""
    x = runs[0].experiment
    by_method: dict[str, list[Run]] = defaultdict(list)
    for run in runs:
        by_method[run.algo].append(run)
    raw = []
    for method in _method_order(by_method):
        mine = sorted(by_method[method], key=lambda r: r.seed)
        tpi, iters = [], []
        for run in mine:
            hist = run.results["history"]
            k = convergence_index([h["reward_sum"] for h in hist], x["converge_tolerance"], x["converge_window_evals"])
            tpi.append(run.results["time_per_iteration_s"])
            iters.append(hist[k]["iterations"])
        raw.append({"method": method, "seeds": [r.seed for r in mine], "time_per_iteration_values": tpi,
                    "iterations_values": iters,
                    "iterations_total": float(np.mean([r.results["iterations"] for r in mine])),
                    "preset": x.get("preset"), "converge_tolerance": x["converge_tolerance"],
                    "converge_window_evals": x["converge_window_evals"]})
    return _table4_output("table4_complexity", raw, x["ci_level"], out)


# -------------------------------------------------------------------------------- redraw from CSV
def redraw_from_csv(name: str, path: str | Path, out: str | Path) -> list[Path]:
    """Figure ``name`` from its own CSV (``NAME.csv`` as written here; Fig. 4 also reads
    ``NAME_summary.csv`` beside it): the statistics and gains are recomputed from the per-seed values
    it holds, and the CSV, gains, figure (and Table IV's Markdown) are rewritten in ``out``. Raises
    :class:`MultirunError` (one-line message) for an unknown name or a missing or foreign CSV."""
    path, out = Path(path), Path(out)
    if name not in FIGURES:
        raise MultirunError(f"unknown figure {name!r}: must be one of {sorted(FIGURES)} or 'all'")
    out.mkdir(parents=True, exist_ok=True)
    header = next(iter(_read_csv(path)), {})
    try:
        if name == "fig04_trajectories":
            return _redraw_fig04(path, out)
        if name == "table4_complexity":
            return _table4_output(name, read_table4_csv(path), DEFAULT_LEVEL, out)
        if name in CURVE_SPECS:
            raw, settings = read_curve_csv(path)
            return _curve_output(name, raw, settings, out)
        raw, theory, settings = read_error_csv(path)
        return _error_output(name, raw, theory, settings, out)
    except KeyError as err:
        raise MultirunError(f"{name}: {path} has no column {err} (columns: {', '.join(header)}); "
                            f"is it {name}'s CSV?") from None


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

__all__ = ["FIGURES", "METHOD_STYLE", "REFERENCE_STYLE", "error_points", "raw_error_rows", "error_rows",
           "error_gains", "curve_rows", "curve_gains", "table4_rows", "redraw_from_csv"] + list(FIGURES)
