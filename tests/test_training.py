"""The trainer, train.py and the method registry: smoke runs, determinism, resume, config errors."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from uavtrack_rl.algorithms import ALGORITHMS
from uavtrack_rl.config import ConfigError
from uavtrack_rl.envs import compose_config
from uavtrack_rl.training import RESULTS, Trainer

ROOT = Path(__file__).resolve().parent.parent
TIMING = {"wall_time_s", "time_per_iteration_s", "time_s"}


def _walk_numbers(tree):
    if isinstance(tree, dict):
        for v in tree.values():
            yield from _walk_numbers(v)
    elif isinstance(tree, list):
        for v in tree:
            yield from _walk_numbers(v)
    elif isinstance(tree, (int, float)) and not isinstance(tree, bool):
        yield tree


@pytest.mark.parametrize("method", sorted(ALGORITHMS))
def test_every_method_trains_under_smoke(method, tmp_path):
    cfg = compose_config([f"algo={method}", "preset=smoke"])
    results = Trainer(cfg, tmp_path).train()
    on_disk = json.loads((tmp_path / RESULTS).read_text())
    for key in ("iterations", "frames", "wall_time_s", "time_per_iteration_s"):
        assert key in on_disk
    assert all(math.isfinite(x) for x in _walk_numbers(on_disk))
    assert math.isfinite(on_disk["eval"]["error_m"]) and math.isfinite(on_disk["eval"]["crlb_m"])
    assert math.isfinite(on_disk["eval"]["reward_sum"])
    for ref in ("random", "pursuit", "planner"):
        assert math.isfinite(on_disk["reference"][ref]["error_m"])
    if method not in ("pursuit", "random", "planner"):
        assert results["iterations"] == 2 * _iterations_per_batch(method, ["preset=smoke"])  # 2 batches
        assert results["frames"] == 960
        assert (tmp_path / "checkpoint.pt").exists()
        assert any(p.name.startswith("events.out.tfevents") for p in (tmp_path / "tb").rglob("*"))


def _strip_timing(results):
    out = {k: v for k, v in results.items() if k not in TIMING}
    return json.dumps(out, sort_keys=True)


def test_same_seed_same_results(tmp_path):
    cfg = compose_config(["algo=zdrl", "preset=smoke"])
    a = Trainer(cfg, tmp_path / "a").train()
    b = Trainer(cfg, tmp_path / "b").train()
    assert _strip_timing(a) == _strip_timing(b)
    c = Trainer(compose_config(["algo=zdrl", "preset=smoke", "seed=1"]), tmp_path / "c").train()
    assert _strip_timing(a) != _strip_timing(c)


@pytest.mark.parametrize("override, key", [
    ("algo.lrr=0.1", "algo.lrr"),
    ("train.batch_sise=3", "train.batch_sise"),
])
def test_misspelled_key_fails_before_training(override, key, tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "train.py"), override, "preset=smoke",
                           f"hydra.run.dir={tmp_path}"], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert key.split(".")[-1] in proc.stderr + proc.stdout
    assert not (tmp_path / RESULTS).exists()


@pytest.mark.parametrize("override, key", [
    ("algo.tau_grid=uniform", "algo.tau_grid"),
    ("algo.gamma=1.5", "algo.gamma"),
    ("train.frames_per_batch=100", "train.frames_per_batch"),
])
def test_invalid_value_fails_before_training(override, key, tmp_path):
    cfg = compose_config(["preset=smoke", override])
    with pytest.raises(ConfigError) as err:
        Trainer(cfg, tmp_path)
    assert key in str(err.value)


def _iterations_per_batch(method: str, cfg_overrides: list[str]) -> int:
    from uavtrack_rl.config import to_structured

    cfg = to_structured(compose_config([f"algo={method}"] + cfg_overrides))
    if cfg.algo.name in ("mappo", "ippo"):  # on-policy: epochs x minibatches per collected batch
        return cfg.algo.ppo_epochs * cfg.algo.num_minibatches
    return cfg.train.updates_per_batch


@pytest.mark.parametrize("method", ["vdn", "mappo"])
def test_killed_run_resumes_with_continuous_counters(method, tmp_path):
    run_dir = tmp_path / "run"
    overrides = ["preset=smoke", "train.total_frames=9600", "train.eval_every_batches=5", "train.threads=1"]
    args = [sys.executable, str(ROOT / "train.py"), f"algo={method}", *overrides, f"hydra.run.dir={run_dir}"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)
    ckpt = run_dir / "checkpoint.pt"
    deadline = time.time() + 120
    while not ckpt.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert ckpt.exists(), "no checkpoint was written"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (run_dir / RESULTS).exists(), "the run finished before it was killed; make it longer"
    import torch

    saved = torch.load(ckpt, weights_only=True)["counters"]  # a checkpoint holds tensors and containers only
    assert saved["frames"] > 0
    resumed = subprocess.run([sys.executable, str(ROOT / "train.py"), f"resume={run_dir}"],
                             capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    results = json.loads((run_dir / RESULTS).read_text())
    assert results["frames"] == 9600 and results["batches"] == 20
    # every batch's updates exactly once: none lost or repeated across the kill
    assert results["iterations"] == _iterations_per_batch(method, overrides) * 20
    frames = [h["frames"] for h in results["history"]]
    assert frames == sorted(frames) and frames[-1] == 9600


def test_checkpoint_that_needs_unpickling_is_refused(tmp_path):
    import torch

    from uavtrack_rl.training.trainer import read_checkpoint

    torch.save({"counters": {"frames": 1}, "payload": Path("not/a/tensor")}, tmp_path / "checkpoint.pt")
    with pytest.raises(ValueError) as err:
        read_checkpoint(tmp_path)
    assert "resume=" in str(err.value) and "refuses" in str(err.value)


def test_results_split_wall_time(tmp_path):
    results = Trainer(compose_config(["algo=vdn", "preset=smoke"]), tmp_path).train()
    parts = results["time_s"]
    assert set(parts) == {"wall", "collect", "update", "eval"}
    assert min(parts.values()) > 0
    assert parts["collect"] + parts["update"] + parts["eval"] <= parts["wall"]


@pytest.mark.parametrize("launcher", ["basic", "joblib"])
def test_multirun_sweep(launcher, tmp_path):
    args = [sys.executable, str(ROOT / "train.py"), "-m", "algo=zdrl,vdn", "seed=0,1", "preset=smoke",
            "train.total_frames=480", f"hydra.sweep.dir={tmp_path}", f"hydra/launcher={launcher}"]
    if launcher == "joblib":
        args.append("hydra.launcher.n_jobs=2")
    proc = subprocess.run(args, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    runs = sorted(tmp_path.glob("*/results.json"))
    assert len(runs) == 4
    combos = {(json.loads(p.read_text())["algo"], json.loads(p.read_text())["seed"]) for p in runs}
    assert combos == {("zdrl", 0), ("zdrl", 1), ("vdn", 0), ("vdn", 1)}


def test_hard_target_update_lands_on_the_kth_finished_episode():
    import torch

    from uavtrack_rl.algorithms import build_algorithm
    from uavtrack_rl.config import to_structured
    from uavtrack_rl.envs import make_env

    cfg = to_structured(compose_config(["algo=vdn", "algo.target_update_episodes=3", "recipe=paper"]))
    env = make_env(cfg, num_envs=2)
    algo = build_algorithm(env, cfg.algo, total_frames=100)
    online = algo.loss.local_value_network_params
    target = algo.loss.target_local_value_network_params
    with torch.no_grad():
        for p in online.values(True, True):
            p.add_(1.0)
    for _ in range(2):  # two finished episodes: no copy yet
        algo.target_updater.step()
        assert not torch.equal(next(iter(online.values(True, True))), next(iter(target.values(True, True))))
    algo.target_updater.step()  # the third: copied
    for p, q in zip(online.values(True, True), target.values(True, True)):
        assert torch.equal(p, q)


@pytest.mark.parametrize("overrides", [
    ["algo=zdrl", "algo.mean_mixer=qmix", "algo.tau_grid=midpoint"],
    ["algo=zdrl", "algo.double_q=true", "algo.soft_update_tau=0.05"],
    ["algo=idqn", "algo.double_q=true"],
])
def test_method_variants_train(overrides, tmp_path):
    results = Trainer(compose_config(overrides + ["preset=smoke", "recipe=paper"]), tmp_path).train()
    assert results["iterations"] == 4 and math.isfinite(results["eval"]["error_m"])


def test_double_q_refused_where_the_library_loss_lacks_it(tmp_path):
    with pytest.raises(ValueError) as err:
        Trainer(compose_config(["algo=vdn", "algo.double_q=true", "preset=smoke"]), tmp_path)
    assert "algo.double_q" in str(err.value)


@pytest.mark.parametrize("preset", ["smoke", "quick", "paper", "ci_learn"])
def test_every_preset_composes_and_validates(preset):
    from uavtrack_rl.config import to_structured, validate_env_config, validate_train_config

    cfg = to_structured(compose_config([f"preset={preset}", "recipe=paper"]))
    validate_env_config(cfg.env, cfg.channel)
    validate_train_config(cfg)
    assert cfg.train.total_frames % cfg.train.frames_per_batch == 0  # whole batches, exact frame counts
    if preset == "paper":  # Table III / IV scale
        batches = cfg.train.total_frames // cfg.train.frames_per_batch
        assert cfg.train.batch_size == 512 and cfg.train.buffer_size == 2000
        assert batches * cfg.train.updates_per_batch >= 200_000  # about 2e5 iterations


def test_rows_with_nan_never_enter_the_buffer():
    import torch
    from tensordict import TensorDict

    from uavtrack_rl.training.loops import finite_rows as _finite

    td = TensorDict({"state": torch.zeros(4, 3), "next": {"reward": torch.zeros(4, 1)},
                     "agents": TensorDict({"observation": torch.zeros(4, 5, 6)}, [4, 5])}, [4])
    td["next", "reward"][1] = float("nan")
    td["agents", "observation"][2, 3, 0] = float("inf")
    assert _finite(td).tolist() == [True, False, False, True]


def test_a_stored_reference_is_returned_for_its_own_key_only(tmp_path):
    """shared_reference evaluates once per key in a multirun's store: a second call with the same
    scenario config returns the stored metrics (to the last digit: floats round-trip through JSON),
    another evaluation seed is another key, and outside a multirun (no store) it always evaluates."""
    from uavtrack_rl.config import to_structured
    from uavtrack_rl.training.references import shared_reference

    calls = []

    def compute():
        calls.append(1)
        return {"error_m": 1 / 3, "reward_sum": -1234.5678901234567}

    cfg = to_structured(compose_config(["env=s_curve", "preset=smoke"]))
    first = shared_reference(cfg, "planner", compute, directory=tmp_path)
    assert shared_reference(cfg, "planner", compute, directory=tmp_path) == first and len(calls) == 1
    assert shared_reference(cfg, "pursuit", compute, directory=tmp_path) == first and len(calls) == 2
    other = to_structured(compose_config(["env=s_curve", "preset=smoke", "train.eval_seed=7"]))
    shared_reference(other, "planner", compute, directory=tmp_path)
    assert len(calls) == 3 and len(list(tmp_path.glob("*.json"))) == 3
    shared_reference(cfg, "planner", compute)  # not inside a Hydra multirun: nothing stored
    assert len(calls) == 4
