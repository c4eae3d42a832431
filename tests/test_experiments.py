"""The paper's experiments: configs, the sweep protocol, the evaluation command, the figure
command, launchers and the notebooks.

The end-to-end tests share one set of smoke multiruns (``uavtrack_rl.experiments.smoke_results``:
``preset=smoke``, one seed, two swept values), made once per test run, two multiruns at a time.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
from pathlib import Path

import pytest

from uavtrack_rl.algorithms import ALGORITHMS
from uavtrack_rl.config import ConfigError, to_structured, validate_env_config, validate_train_config
from uavtrack_rl.envs import compose_config
from uavtrack_rl.experiments import EXPERIMENTS, run_experiment, smoke_results

ROOT = Path(__file__).resolve().parent.parent
PRESETS = ("smoke", "quick", "paper")
ERROR_FIGURES = ("fig05_speed", "fig06_distance", "fig07_snr", "fig08_duration", "fig11_flight_energy")
JOBLIB = ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]
FIG05_VALUES = [10.0, 22.0]


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _results(multirun: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(multirun.glob("*/results.json"))]


@pytest.fixture(scope="session")
def smoke_root(tmp_path_factory) -> Path:
    """Every experiment under ``preset=smoke`` (Fig. 5 through the joblib launcher with 2 workers).
    ``UAVTRACK_TEST_SMOKE_ROOT`` names a folder made by the same call, to reuse while developing."""
    if os.environ.get("UAVTRACK_TEST_SMOKE_ROOT"):
        return Path(os.environ["UAVTRACK_TEST_SMOKE_ROOT"])
    root = tmp_path_factory.mktemp("experiments")
    smoke_results(root, extra={"fig05_speed": JOBLIB})
    return root


@pytest.fixture(scope="session")
def fig05_retrain(tmp_path_factory) -> Path:
    """Fig. 5 with ``sweep_mode=retrain``: one training per method and speed (seed 0)."""
    out = tmp_path_factory.mktemp("retrain") / "fig05_speed"
    proc = run_experiment("fig05_speed", out, ["algo=zdrl,vdn", "seed=0", f"experiment.values={FIG05_VALUES}",
                                               "sweep_mode=retrain"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


@pytest.fixture(scope="session")
def figures_dir(smoke_root, tmp_path_factory) -> Path:
    from uavtrack_rl.figures import draw_all

    out = tmp_path_factory.mktemp("figures")
    drawn, failed = draw_all(smoke_root, out, log=lambda message: None)
    assert not failed, failed
    return out


# ------------------------------------------------------------------------------ composition
def _sweep_jobs(name: str, preset: str, extra: list[str] = ()) -> tuple[list[list[str]], object]:
    """The job override lists Hydra's basic sweeper launches for ``+experiment=name preset=preset``."""
    from hydra import compose, initialize_config_dir
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import OmegaConf

    from uavtrack_rl import CONF_DIR

    overrides = [f"+experiment={name}", f"preset={preset}", *extra]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides, return_hydra_config=True)
    params = OmegaConf.to_container(cfg.hydra.sweeper.params, resolve=True)
    parsed = OverridesParser.create().parse_overrides([f"{k}={v}" for k, v in params.items()] + overrides)
    return BasicSweeper.split_arguments(parsed, None)[0], cfg


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_composes_under_every_preset(name, preset):
    jobs, cfg = _sweep_jobs(name, preset)
    root = to_structured({k: v for k, v in cfg.items() if k != "hydra"})
    validate_env_config(root.env, root.channel)
    validate_train_config(root)
    assert root.experiment.name == name
    x = root.experiment
    methods = {"fig09_quantiles": 1, "fig10_channel": 2, "fig12_learning_curves": 6,
               "table4_complexity": 6}.get(name, 3)
    seeds = 5 if name in ("fig12_learning_curves", "table4_complexity") else 3  # docs/experiments.md, Seeds and intervals
    values = len(x.values) if x.swept_key and root.sweep_mode == "retrain" else 1
    grid = {"fig04_trajectories": 4, "fig09_quantiles": 2 * 5 * 2, "fig10_channel": 3}.get(name, 1)
    assert len(jobs) == methods * seeds * values * grid
    # evaluate is the default under quick wherever the swept key allows it; paper retrains
    assert root.sweep_mode == ("evaluate" if x.evaluable and preset != "paper" else "retrain")
    first = to_structured(compose_config(jobs[0]))  # the first job's own composition validates too
    validate_train_config(first)


def test_evaluate_refused_where_the_sweep_is_not_a_scenario():
    cfg = to_structured(compose_config(["+experiment=fig09_quantiles", "preset=quick", "sweep_mode=evaluate"]))
    with pytest.raises(ConfigError) as err:
        validate_train_config(cfg)
    assert "sweep_mode" in str(err.value) and "fig09_quantiles" in str(err.value)


def test_an_evaluate_point_out_of_range_stops_before_training():
    from uavtrack_rl.training.sweep import plan

    cfg = to_structured(compose_config(["+experiment=fig05_speed", "preset=smoke", "experiment.values=[10.0,-5.0]"]))
    with pytest.raises(ConfigError) as err:
        plan(cfg)
    assert "env.trajectory.speed_mps" in str(err.value) and "-5.0" in str(err.value)


def test_a_space_key_cannot_be_evaluable():
    cfg = to_structured(compose_config(["preset=smoke", "experiment.name=x", "experiment.swept_key=env.n_passive",
                                        "experiment.values=[4,5]", "experiment.nominal=4",
                                        "experiment.evaluable=true"]))
    with pytest.raises(ConfigError) as err:
        validate_train_config(cfg)
    assert "experiment.evaluable" in str(err.value) and "env.n_passive" in str(err.value)


# ------------------------------------------------------------------------ end to end + figures
def _check_point(name: str, multirun: Path, out: Path) -> None:
    """Recompute one drawn point from the runs' results.json and find it in the figure's CSV."""
    results = _results(multirun)
    zd = [r for r in results if r["algo"] == "zdrl"]
    assert zd, "every smoke experiment trains ZD-RL"
    if name in ERROR_FIGURES or name == "fig09_quantiles":
        rows = [r for r in _rows(out / f"{name}.csv") if r["kind"] == "method" and r["series"].startswith("zdrl")]
        row = rows[0]
        if name == "fig09_quantiles":
            mine = [r for r in zd if str(float(r["config"]["algo"]["n_quantiles"])) == str(float(row["x"]))
                    and r["trajectory"] == row["panel"] and row["series"].endswith(r["config"]["algo"]["tau_grid"])]
            expected = sum(r["scenarios"][0]["eval"]["error_m"] for r in mine) / len(mine)
        else:
            per_seed = [s["eval"]["error_m"] for r in zd for s in r["scenarios"] if float(s["x"]) == float(row["x"])]
            expected = sum(per_seed) / len(per_seed)
        assert math.isclose(float(row["mean"]), expected, rel_tol=1e-12)
        if int(row["n"]) >= 2:
            assert float(row["ci_low"]) <= float(row["mean"]) <= float(row["ci_high"])
        else:  # one seed: no interval (none is written)
            assert row["ci_low"] == row["ci_high"] == ""
        assert len(row["median_values"].split(";")) == int(row["n"])  # per-seed medians for the median panel
        refs = {r["series"] for r in _rows(out / f"{name}.csv") if r["kind"] == "reference"}
        assert {"random", "pursuit"} <= refs  # every error figure draws the references
        if any("planner" in s["reference"] for r in results for s in r["scenarios"]):
            assert "planner" in refs
    elif name == "fig04_trajectories":
        rows = _rows(out / f"{name}.csv")
        row = next(r for r in rows if r["method"] == "zdrl" and r["slot"] == "1")
        run = next(r for r in zd if r["trajectory"] == row["trajectory"] and r["seed"] == int(row["seed"]))
        episode = run["scenarios"][0]["episode"]
        assert math.isclose(float(row["true_x_m"]), episode["target_m"][0][0], rel_tol=1e-12)
        assert math.isclose(float(row["estimate_z_m"]), episode["estimate_m"][0][2], rel_tol=1e-12)
        assert len([r for r in rows if r["method"] == "zdrl" and r["trajectory"] == row["trajectory"]]) == \
            run["config"]["env"]["episode_slots"]
    elif name in ("fig10_channel", "fig12_learning_curves"):
        rows = [r for r in _rows(out / f"{name}.csv") if r["series"] == "zdrl"]
        last = max(rows, key=lambda r: int(r["eval_index"]))
        mine = [r for r in zd if name != "fig10_channel" or r["config"]["channel"]["name"] == last["panel"]]
        expected = sum(r["history"][-1]["reward_sum"] for r in mine) / len(mine)
        assert math.isclose(float(last["mean"]), expected, rel_tol=1e-12)
        assert int(float(last["iterations"])) == mine[0]["iterations"]
    else:  # table4_complexity
        row = next(r for r in _rows(out / f"{name}.csv") if r["method"] == "zdrl")
        expected = sum(r["time_per_iteration_s"] for r in zd) / len(zd)
        assert math.isclose(float(row["time_per_iteration_s"]), expected, rel_tol=1e-12)
        assert "| ZD-RL |" in (out / f"{name}.md").read_text()
        # Fig. 12's "fewer iterations to converge": 100 (theirs - ours) / theirs of the mean counts
        other = next(r for r in _rows(out / f"{name}.csv") if r["method"] != "zdrl")
        gain = next(r for r in _rows(out / f"{name}_gains.csv") if r["over"] == other["method"])
        ours, theirs = float(row["iterations_to_converge"]), float(other["iterations_to_converge"])
        assert gain["metric"] == "fewer iterations to converge"
        if theirs:
            assert math.isclose(float(gain["gain_pct"]), 100 * (theirs - ours) / theirs, rel_tol=1e-9)


@pytest.mark.experiments
@pytest.mark.parametrize("name", EXPERIMENTS)
def test_experiment_runs_end_to_end_and_its_figure_matches_the_runs(name, smoke_root, figures_dir):
    from uavtrack_rl.figures.runs import expected_jobs

    multirun = smoke_root / name
    jobs = expected_jobs(multirun)
    results = _results(multirun)
    assert len(results) == len(jobs) >= 1  # every job of the sweep finished
    assert all(r["experiment"]["name"] == name and r["experiment"]["preset"] == "smoke" for r in results)
    for suffix in (".png", ".pdf", ".csv"):
        path = figures_dir / f"{name}{suffix}"
        assert path.exists() and path.stat().st_size > 0, path
    _check_point(name, multirun, figures_dir)


@pytest.mark.experiments
def test_fig12_has_all_six_methods(smoke_root):
    if "qtran" not in ALGORITHMS:
        pytest.skip("QTRAN (algo=qtran) is not in this checkout's registry yet; Fig. 12 runs the other five")
    assert {r["algo"] for r in _results(smoke_root / "fig12_learning_curves")} == \
        {"zdrl", "vdn", "qmix", "qtran", "idqn", "mappo"}


@pytest.mark.experiments
def test_fig05_evaluate_trains_once_per_method_and_seed_and_matches_retrain(smoke_root, fig05_retrain, tmp_path):
    from uavtrack_rl.figures import draw

    evaluate, retrain = _results(smoke_root / "fig05_speed"), _results(fig05_retrain)
    # evaluate: one training per (method, seed), each evaluated at every speed
    assert sorted((r["algo"], r["seed"]) for r in evaluate) == [("vdn", 0), ("vdn", 1), ("zdrl", 0), ("zdrl", 1)]
    assert all([s["x"] for s in r["scenarios"]] == FIG05_VALUES and r["iterations"] > 0 for r in evaluate)
    assert all(r["config"]["env"]["trajectory"]["speed_mps"] == 10.0 for r in evaluate)  # trained at the nominal
    # retrain: one training per (method, speed)
    assert sorted((r["algo"], r["config"]["env"]["trajectory"]["speed_mps"]) for r in retrain) == \
        [("vdn", 10.0), ("vdn", 22.0), ("zdrl", 10.0), ("zdrl", 22.0)]
    assert all(len(r["scenarios"]) == 1 for r in retrain)
    points = {}
    for mode, multirun in (("evaluate", smoke_root / "fig05_speed"), ("retrain", fig05_retrain)):
        draw("fig05_speed", multirun, tmp_path / mode)
        points[mode] = sorted((r["series"], float(r["x"])) for r in _rows(tmp_path / mode / "fig05_speed.csv")
                              if r["kind"] != "setting")
    # 2 methods + 3 references (random, pursuit, planner), at 2 speeds each
    assert points["evaluate"] == points["retrain"] and len(points["evaluate"]) == 5 * 2
    # the nominal point of evaluate and the same training of retrain see the same scenarios: equal references
    ref = {m: [r for r in _rows(tmp_path / m / "fig05_speed.csv") if r["series"] == "pursuit"] for m in points}
    assert [r["mean"] for r in ref["evaluate"]] == [r["mean"] for r in ref["retrain"]]


@pytest.mark.experiments
def test_a_multirun_evaluates_each_reference_once_per_scenario(smoke_root):
    """fig05 under sweep_mode=evaluate: 4 runs x 2 speeds x 3 references, stored once per speed and
    reference in the sweep's .references/ (the trainer's own nominal-point references share the
    sweep's key), and every run's references are the stored ones. That a stored reference equals a
    fresh evaluation is the evaluation command's test below (it stores nothing)."""
    from uavtrack_rl.training.references import REFERENCE_NAMES

    stored = [json.loads(p.read_text()) for p in sorted((smoke_root / "fig05_speed" / ".references").glob("*.json"))]
    assert len(stored) == len(FIG05_VALUES) * len(REFERENCE_NAMES)
    for r in _results(smoke_root / "fig05_speed"):
        for point in r["scenarios"]:
            assert all(point["reference"][name] in stored for name in REFERENCE_NAMES)
        assert all(r["reference"][name] in stored for name in REFERENCE_NAMES)


# ---------------------------------------------------------------------- the evaluation command
def _job(smoke_root: Path, algo: str = "zdrl", seed: int = 0) -> tuple[Path, dict]:
    for path in sorted((smoke_root / "fig05_speed").glob("*/results.json")):
        r = json.loads(path.read_text())
        if r["algo"] == algo and r["seed"] == seed:
            return path.parent, r
    raise AssertionError("no such job")


@pytest.mark.experiments
def test_evaluate_command_reproduces_the_final_evaluation(smoke_root, tmp_path, capsys):
    from uavtrack_rl.evaluate import main

    run_dir, results = _job(smoke_root)
    out = tmp_path / "nominal.json"
    assert main([str(run_dir), "--out", str(out)]) == 0
    record = json.loads(out.read_text())
    for key, value in results["eval"].items():
        assert math.isclose(record["eval"][key], value, rel_tol=1e-9, abs_tol=1e-12), key
    for ref in ("random", "pursuit"):
        assert math.isclose(record["reference"][ref]["error_m"], results["reference"][ref]["error_m"], rel_tol=1e-9)
    assert "zdrl" in capsys.readouterr().out
    # at 22 m/s it reproduces sweep_mode=evaluate's point (the same code path)
    assert main([str(run_dir), "env.trajectory.speed_mps=22", "--out", str(tmp_path / "v22.json")]) == 0
    fast = json.loads((tmp_path / "v22.json").read_text())
    point = next(s for s in results["scenarios"] if s["x"] == 22.0)
    assert math.isclose(fast["eval"]["error_m"], point["eval"]["error_m"], rel_tol=1e-9)
    assert fast["eval"]["error_m"] != record["eval"]["error_m"]


@pytest.mark.experiments
@pytest.mark.parametrize("override, key", [
    ("env.n_passive=5", "env.n_passive"),
    ("env.obs.include_estimate=true", "env.obs.include_estimate"),
    ("env.kinematics.yaw_grid_deg=[-15,0,15]", "env.kinematics.yaw_grid_deg"),
    ("algo.hidden_units=32", "algo.hidden_units"),
    ("env.trajectory.speed_mps=-3", "env.trajectory.speed_mps"),
    ("env.no_such_key=1", "env.no_such_key"),
])
def test_evaluate_command_refuses_what_the_policy_cannot_face(override, key, smoke_root, capsys):
    from uavtrack_rl.evaluate import main

    run_dir, _ = _job(smoke_root)
    assert main([str(run_dir), override]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and key in err


def test_evaluate_command_refuses_a_checkpoint_that_needs_unpickling(tmp_path):
    import torch

    from uavtrack_rl.evaluate import evaluate_run

    torch.save({"config": {}, "payload": Path("not/a/tensor")}, tmp_path / "checkpoint.pt")
    with pytest.raises(ValueError) as err:
        evaluate_run(tmp_path)
    assert "RUN_DIR=" in str(err.value) and "refuses" in str(err.value)


def test_distance_start_and_group_overrides_make_a_scenario():
    from uavtrack_rl.training.sweep import scenario_config

    base = to_structured(compose_config(["preset=smoke", "env.init.radius_m=800"]))
    cfg = scenario_config(base, ["env.init.mode=distance", "env.init.distance_m=300", "channel=dense_urban", "env=line",
                                 "localization=ml"])
    assert cfg.env.localization.name == "ml"
    assert (cfg.env.init.mode, cfg.env.init.distance_m) == ("distance", 300.0)
    assert cfg.channel.name == "dense_urban" and cfg.channel.los_x == 12.08
    assert cfg.env.trajectory.name == "line" and cfg.env.trajectory.speed_mps is None
    assert cfg.env.init.radius_m == 800.0  # the run's own settings stay


# --------------------------------------------------------------------------- figure command errors
@pytest.mark.experiments
def test_partial_multirun_gives_a_one_line_message(smoke_root, tmp_path, capsys):
    from uavtrack_rl.figures.__main__ import main

    partial = tmp_path / "fig05_speed"
    shutil.copytree(smoke_root / "fig05_speed", partial)
    victim = sorted(partial.glob("*/results.json"))[2]
    victim.unlink()
    assert main(["fig05_speed", str(partial), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "1 of 4 jobs" in err and f"#{victim.parent.name}" in err and "Traceback" not in err


@pytest.mark.experiments
def test_mixed_or_wrong_multirun_gives_a_one_line_message(smoke_root, tmp_path, capsys):
    from uavtrack_rl.figures.__main__ import main

    mixed = tmp_path / "mixed"
    mixed.mkdir()
    shutil.copytree(next((smoke_root / "fig06_distance").glob("0")), mixed / "0")
    shutil.copytree(next((smoke_root / "fig07_snr").glob("0")), mixed / "1")
    for args, words in ((["fig06_distance", str(mixed)], "mixes runs"),
                        (["fig06_distance", str(smoke_root / "fig07_snr")], "holds fig07_snr runs"),
                        (["fig06_distance", str(tmp_path / "nothing")], "is not a folder"),
                        (["fig99", str(mixed)], "unknown figure")):
        assert main([*args, "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err, err


def test_statistics_follow_the_stated_rules():
    from uavtrack_rl.figures.stats import convergence_index, percent_gain, smooth, summarize

    # converged: the first evaluation after which the smoothed reward stays within 5 % of its final value
    rewards = [-1000, -600, -300, -210, -200, -205, -198, -200]
    smoothed = smooth(rewards, 1)
    assert list(smoothed) == rewards
    assert convergence_index(rewards, 0.05, 1) == 3  # -210 is within 10 of -200, -300 is not
    assert convergence_index(rewards, 0.05, 3) == 5  # the 3-evaluation average reaches the band later
    s = summarize([1.0, 2.0, 6.0], level=0.95)
    assert s["mean"] == 3.0 and s["median"] == 2.0 and s["ci_low"] < 1.0 and s["ci_high"] > 6.0  # wider than [min, max]
    assert summarize([1.0, 2.0, 6.0], level=0.95, lower=0.0)["ci_low"] == 0.0  # clipped where every value lies
    one = summarize([4.0], level=0.95)
    assert math.isnan(one["ci_low"]) and math.isnan(one["ci_high"])  # one seed: no interval
    gain = percent_gain([60.0, 60.0], [100.0, 100.0], lower_is_better=True, level=0.95, paired=True)
    assert gain["gain_pct"] == pytest.approx(40.0) and gain["ci_low"] == gain["ci_high"] == pytest.approx(40.0)
    reward_gain = percent_gain([-60.0, -70.0], [-100.0, -100.0], lower_is_better=False, level=0.95, paired=True)
    assert reward_gain["gain_pct"] == pytest.approx(35.0)


def test_t_interval_of_three_values_is_the_textbook_one():
    """1, 2, 3: mean 2, s = 1, t_{0.975, 2} = 4.302653 (the table value): 2 -+ 4.302653 / sqrt(3)."""
    from uavtrack_rl.figures.stats import t_interval

    low, high = t_interval([1.0, 2.0, 3.0], 0.95)
    assert low == pytest.approx(2 - 4.302653 / math.sqrt(3), abs=1e-6) == pytest.approx(-0.484138, abs=1e-6)
    assert high == pytest.approx(4.484138, abs=1e-6)
    assert t_interval([5.0, 5.0, 5.0], 0.95) == (5.0, 5.0)
    import numpy as np
    from scipy import stats

    for values, level in (([41.2, 43.7, 42.0], 0.95), ([38.6, 56.7, 69.1, 40.0, 51.5], 0.9)):
        expected = stats.t.interval(level, len(values) - 1, loc=np.mean(values), scale=stats.sem(values))
        assert t_interval(values, level) == pytest.approx(expected, rel=1e-12)


def test_a_three_seed_t_interval_is_wider_than_the_seeds_range():
    """With n = 3 the 95 % t half-width is 4.30 s / sqrt(3) = 2.48 s, and no value lies further than
    (n - 1) s / sqrt(n) = 1.15 s from the mean: the interval always holds [min, max] strictly (where the
    95 % percentile bootstrap of 3 values is [min, max] itself)."""
    import numpy as np

    from uavtrack_rl.figures.stats import t_interval

    rng = np.random.default_rng(1)
    for values in rng.lognormal(3.5, 0.4, size=(200, 3)):
        low, high = t_interval(values, 0.95)
        assert low < values.min() and high > values.max()


def test_figure_csvs_name_their_interval_columns_and_method():
    """Every committed figure CSV has the interval columns the figures draw and states the interval
    method (setting row or column); the gains CSVs name Fieller's method per row."""
    folder = ROOT / "docs" / "figures"
    expected = {
        "fig05_speed": ("ci_low", "ci_high", "median_ci_low", "median_ci_high", "values", "median_values"),
        "fig12_learning_curves": ("ci_low", "ci_high", "values", "frames", "iterations"),
        "table4_complexity": ("time_per_iteration_ci", "iterations_ci", "total_time_ci", "interval"),
    }
    for name, columns in expected.items():
        rows = _rows(folder / f"{name}.csv")
        assert set(columns) <= set(rows[0]), name
        stated = {r["values"] for r in rows if r.get("kind") == "setting" and r["series"] == "interval"}
        stated |= {r["interval"] for r in rows if "interval" in r}
        assert stated == {"Student-t over the per-seed values"}, name
    for path in folder.glob("*_gains.csv"):
        rows = _rows(path)
        assert {"gain_pct", "ci_low", "ci_high", "n_pairs", "interval"} <= set(rows[0]), path.name
        assert {r["interval"] for r in rows} <= {"Fieller, paired by seed", "Fieller, unpaired"}, path.name


def test_t_interval_covers_95_percent_with_three_seeds_and_the_percentile_bootstrap_75():
    """With 3 normal seeds the t interval covers the true mean 95 % of the time; [min, max] of the seeds (the
    95 % percentile bootstrap of 3 values) covers it 1 - 2 (1/2)^3 = 75 % of the time. 20,000 draws: the
    binomial standard error is 0.15 % (95 %) and 0.3 % (75 %)."""
    import numpy as np
    from scipy.stats import t

    from uavtrack_rl.figures.stats import t_interval

    rng = np.random.default_rng(0)
    draws = rng.normal(10.0, 3.0, size=(20_000, 3))
    half = t.ppf(0.975, 2) * draws.std(axis=1, ddof=1) / math.sqrt(3)
    centre = draws.mean(axis=1)
    assert abs(np.mean(np.abs(centre - 10.0) <= half) - 0.95) < 0.006
    assert abs(np.mean((draws.min(axis=1) <= 10.0) & (draws.max(axis=1) >= 10.0)) - 0.75) < 0.012
    low, high = t_interval(draws[0], 0.95)  # the module's function is the same formula
    assert (low, high) == pytest.approx((centre[0] - half[0], centre[0] + half[0]))


def test_fieller_gain_interval_reduces_to_the_t_interval_when_the_baseline_has_no_spread():
    """If every seed of the baseline gives 100, the gain 100 (1 - a/100) = 100 - a has the t interval of
    100 - a_s: the paired Fieller interval must equal it; the unpaired one (min(n) - 1 degrees of freedom)
    too. A baseline mean not significantly away from 0 makes the set unbounded."""
    from uavtrack_rl.figures.stats import percent_gain, ratio_interval, t_interval

    ours = [60.0, 70.0, 65.0, 80.0]
    low, high = t_interval([100.0 - a for a in ours], 0.95)
    for paired in (True, False):
        g = percent_gain(ours, [100.0] * 4, lower_is_better=True, level=0.95, paired=paired)
        assert (g["ci_low"], g["ci_high"]) == pytest.approx((low, high))
    assert percent_gain(ours, [100.0] * 4, True, 0.95, paired=True)["interval"] == "Fieller, paired by seed"
    assert ratio_interval([1.0, 2.0, 3.0], [-1.0, 0.5, 1.0], 0.95, paired=True) == (-math.inf, math.inf)


def test_every_figure_redraws_from_its_committed_csv_with_the_same_numbers(tmp_path):
    """docs/figures/NAME.csv holds the per-seed values: a redraw from it rewrites the same CSV, gains and
    Table IV Markdown byte for byte (the statistics are recomputed, not copied), and draws the figure."""
    from uavtrack_rl.figures import FIGURES, redraw_all

    folder = ROOT / "docs" / "figures"
    drawn, failed = redraw_all(folder, tmp_path, log=lambda message: None)
    assert not failed and set(drawn) == set(FIGURES)
    for path in tmp_path.glob("*.csv"):
        assert path.read_text() == (folder / path.name).read_text(), path.name
    assert (tmp_path / "table4_complexity.md").read_text() == (folder / "table4_complexity.md").read_text()
    for name in FIGURES:
        assert (tmp_path / f"{name}.png").stat().st_size > 0


def test_a_csv_redraw_recomputes_the_interval_from_the_per_seed_values(tmp_path):
    """A stale interval in a figure CSV is replaced by the t interval of the row's per-seed values, and the
    gain by Fieller's interval paired by seed; a CSV of another figure gives a one-line error."""
    from uavtrack_rl.figures import MultirunError, redraw_from_csv
    from uavtrack_rl.figures.stats import percent_gain, t_interval

    src = ROOT / "docs" / "figures" / "fig05_speed.csv"
    rows = _rows(src)
    for row in rows:
        if row["kind"] == "method":
            row["ci_low"], row["ci_high"] = "0.0", "1e9"
    stale = tmp_path / "in" / "fig05_speed.csv"
    stale.parent.mkdir()
    with open(stale, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    redraw_from_csv("fig05_speed", stale, tmp_path / "out")
    out = _rows(tmp_path / "out" / "fig05_speed.csv")
    zd = next(r for r in out if r["series"] == "zdrl" and float(r["x"]) == 22.0)
    values = [float(v) for v in zd["values"].split(";")]
    assert (float(zd["ci_low"]), float(zd["ci_high"])) == pytest.approx(t_interval(values, 0.95))
    vdn = next(r for r in out if r["series"] == "vdn" and float(r["x"]) == 22.0)
    gain = next(r for r in _rows(tmp_path / "out" / "fig05_speed_gains.csv") if r["over"] == "vdn"
                and float(r["x"]) == 22.0)
    expected = percent_gain(values, [float(v) for v in vdn["values"].split(";")], True, 0.95, paired=True)
    assert (float(gain["ci_low"]), float(gain["ci_high"])) == pytest.approx((expected["ci_low"], expected["ci_high"]))
    assert gain["interval"] == "Fieller, paired by seed" and gain["n_pairs"] == "3"
    with pytest.raises(MultirunError, match="has no column"):
        redraw_from_csv("table4_complexity", src, tmp_path / "out")


def test_the_figure_command_redraws_from_a_csv(tmp_path, capsys):
    from uavtrack_rl.figures.__main__ import main

    src = ROOT / "docs" / "figures" / "fig10_channel.csv"
    assert main(["fig10_channel", "--from-csv", str(src), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "fig10_channel.png").stat().st_size > 0
    assert main(["fig10_channel", "--out", str(tmp_path)]) == 2  # neither a multirun nor a CSV
    assert "either MULTIRUN_DIR or --from-csv" in capsys.readouterr().err


# ------------------------------------------------------------------------ resume of a requeued job
def test_a_restarted_job_continues_from_its_own_checkpoint(tmp_path):
    from uavtrack_rl.training import run

    overrides = ["algo=vdn", "preset=smoke", "train.threads=1", "recipe=paper"]
    first = run(compose_config(overrides + ["train.max_minutes=0"]), tmp_path)  # stops after one batch
    assert first["batches"] == 1 and (tmp_path / "checkpoint.pt").exists()
    again = run(compose_config(overrides), tmp_path)  # the same job started again (e.g. requeued)
    assert again["batches"] == 2 and again["frames"] == 960 and again["iterations"] == 4
    assert [h["frames"] for h in again["history"]] == [0, 480, 960]
    with pytest.raises(ValueError) as err:
        run(compose_config(overrides + ["algo.lr=0.01"]), tmp_path)
    assert "hydra.run.dir=" in str(err.value) and "algo.lr" in str(err.value)


# ------------------------------------------------------------------------------------- launchers
def test_slurm_launcher_preset_composes_with_its_cluster_settings():
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="extra [slurm] not installed")
    from hydra import compose, initialize_config_dir

    from uavtrack_rl import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", return_hydra_config=True,
                      overrides=["hydra/launcher=slurm", "hydra.launcher.partition=gpu", "+experiment=fig05_speed"])
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher") and launcher.partition == "gpu"
    for key in ("timeout_min", "gpus_per_node", "cpus_per_task", "array_parallelism"):
        assert launcher[key] is not None


def test_launcher_presets_name_their_settings():
    from omegaconf import OmegaConf

    slurm = OmegaConf.load(ROOT / "conf/hydra/launcher/slurm.yaml")
    assert slurm.defaults == ["submitit_slurm"]
    assert {"partition", "timeout_min", "gpus_per_node", "cpus_per_task", "array_parallelism"} <= set(slurm)
    ray = OmegaConf.load(ROOT / "conf/hydra/launcher/ray.yaml")
    assert ray.defaults == ["ray"] and {"num_cpus", "num_gpus"} <= set(ray.ray.remote)


# ------------------------------------------------------------------------------------- notebooks
def _execute(notebook: Path, cwd: Path, env: dict[str, str] | None = None) -> None:
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(notebook, as_version=4)
    old = {k: os.environ.get(k) for k in (env or {})}
    os.environ.update(env or {})
    try:
        nbclient.NotebookClient(nb, timeout=900, kernel_name="python3",
                                resources={"metadata": {"path": str(cwd)}}).execute()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors


def test_quickstart_notebook_executes(tmp_path):
    _execute(ROOT / "notebooks" / "quickstart.ipynb", tmp_path)


@pytest.mark.experiments
def test_reproduce_paper_notebook_executes(smoke_root, tmp_path):
    out = tmp_path / "figures"
    _execute(ROOT / "notebooks" / "reproduce_paper.ipynb", tmp_path,
             {"UAVTRACK_RESULTS": str(smoke_root), "UAVTRACK_FIGURES": str(out)})
    assert {p.stem for p in out.glob("*.png")} == set(EXPERIMENTS)


def test_reproduction_report_tables_are_the_csvs_numbers(tmp_path):
    """REPRODUCTION.md's generated tables equal what scripts/reproduction_table.py makes from the
    committed figure CSVs (its numbers are the CSVs', the paper-budget section's tables included),
    and at the quick budget (everything before that section) no verdict says "not reproduced": a
    miss reads "not reached at the quick budget"."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("reproduction_table", ROOT / "scripts" / "reproduction_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    report = tmp_path / "REPRODUCTION.md"
    shutil.copy(ROOT / "REPRODUCTION.md", report)
    folder = tmp_path / "figures"
    shutil.copytree(ROOT / "docs" / "figures", folder)  # the script also writes table4_ratios.csv there
    module.write(report, folder)
    text = (ROOT / "REPRODUCTION.md").read_text()
    assert report.read_text() == text
    quick = text.split("## At the paper's budget")[0]  # where a miss may read "not reproduced"
    assert "not reproduced" not in quick and "not reached at the quick budget" in quick
    assert "bootstrap interval" not in text and "Student-t" in text and "Fieller" in text


def _script(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_paper_budget_reward_gain_is_judged_on_the_large_set(tmp_path):
    """Where every seed's final policy has its sum of rewards on the 8,192 scenarios, the paper-budget
    table's Fig. 12 gain is that one (Fieller, paired), not the runs' own 256-scenario one: ZD-RL's
    rewards -1000, -1100, -1200 against VDN's -1500, -1400, -1300 are a gain of
    100 (1400 - 1100) / 1400 = 21.43 %. A seed evaluated there for its error only (seed 3) stays out
    of the gain and in the error ratio."""
    summary, table = _script("paper_budget_summary"), _script("reproduction_table")
    pb = tmp_path / "paper_budget"
    pb.mkdir()
    entry = {"error_m": 40.0, "ci": [39.0, 41.0], "over_pursuit": 1.1, "over_pursuit_ci": [1.0, 1.2],
             "error_median_m": 12.0, "crlb_m": 20.0}
    policies = {"pursuit": dict(entry, error_m=34.0)}
    for k, (zd, vdn) in enumerate(((-1000, -1500), (-1100, -1400), (-1200, -1300))):
        policies[f"runs/scaling/it32000/zdrl_s{k}"] = dict(entry, error_m=40.0 + k, reward_sum=zd)
        policies[f"runs/scaling/it32000/vdn_s{k}"] = dict(entry, error_m=42.0 - k, reward_sum=vdn)
    policies["runs/scaling/it32000/zdrl_s3"] = policies["runs/scaling/it32000/vdn_s3"] = dict(entry)
    (pb / "scaling_32000.json").write_text(json.dumps({"episodes": 8192, "seed": 777, "policies": policies}))
    rows = summary.scaling(pb)
    (gain,) = [r for r in rows if r["kind"] == "reward_gain"]
    assert gain["series"] == "zdrl/vdn" and gain["n"] == 3 and gain["seeds"] == "0;1;2"
    (ratio,) = [r for r in rows if r["kind"] == "ratio"]
    assert ratio["n"] == 4
    assert gain["error_m"] == pytest.approx(100 * 300 / 1400)
    assert gain["ci_low"] < gain["error_m"] < gain["ci_high"]
    (vdn_row,) = [line for line in table.paper_budget(tmp_path) if "gain over VDN" in line]
    assert "21.4 %" in vdn_row and "n = 3 pairs (seeds 0, 1, 2), 8,192 scenarios" in vdn_row
