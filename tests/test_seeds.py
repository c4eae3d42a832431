"""train.num_seeds: K single runs in one process (uavtrack_rl.training.seeds), and the env's scenario copies."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from uavtrack_rl.algorithms.scripted import PursuitPolicy
from uavtrack_rl.config import ConfigError
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.figures.runs import load_multirun
from uavtrack_rl.training import RESULTS, Trainer
from uavtrack_rl.training.evaluation import evaluate, evaluate_copies
from uavtrack_rl.training.seeds import SeedRuns
from uavtrack_rl.training.entry import run

ROOT = Path(__file__).resolve().parent.parent
SMOKE = ["preset=smoke", "train.threads=1"]


def _params(trainer: Trainer) -> list[torch.Tensor]:
    return [p.detach().clone() for p in trainer.algo.loss.parameters()]


def test_scenario_copies_replay_the_single_env_draw_for_draw():
    cfg = compose_config(["algo=zdrl", "env=random"])
    one = make_env(cfg, num_envs=12, seed=5)
    three = make_env(cfg, num_envs=36, seed=5, scenario_copies=3)
    metrics, single = evaluate(PursuitPolicy(one), one, 9)
    # three policies, one rollout: each copy is its policy's rollout on the single env, draw for draw
    out = evaluate_copies([PursuitPolicy(three)] * 3, three, 9)
    for copy_metrics, rollout in out:
        for key in ("target_position", "estimate", "error_m", "crlb_m", "reward"):
            assert torch.equal(rollout.get(("next", key)), single.get(("next", key)))
        # the SNR's dB diagnostic goes through a vectorised log10 whose last bits depend on the batch
        # length on some CPUs (a few ulp seen on one AMD EPYC); it feeds nothing above
        torch.testing.assert_close(rollout.get(("next", "bs_snr_db")), single.get(("next", "bs_snr_db")),
                                   rtol=1e-6, atol=0.0)
        assert copy_metrics == metrics
    with pytest.raises(ValueError, match="scenario_copies"):
        make_env(cfg, num_envs=10, seed=5, scenario_copies=3)


def test_each_seed_is_its_single_run(tmp_path):
    """A seed of a K-seed run starts from its single run's parameters and, on the same batch, takes
    the single run's update (loss, gradient norm, parameters) to float tolerance; seeds differ."""
    cfg = compose_config(["algo=zdrl", *SMOKE, "seed=3", "train.num_seeds=2"])
    seeds = SeedRuns(cfg, tmp_path / "k").trainers
    single = Trainer(compose_config(["algo=zdrl", *SMOKE, "seed=4"]), tmp_path / "single")
    for a, b in zip(_params(seeds[1]), _params(single)):
        assert torch.equal(a, b)
    assert not all(torch.equal(a, b) for a, b in zip(_params(seeds[0]), _params(seeds[1])))
    with torch.no_grad():
        data = single.env.rollout(8, single.algo.exploration_policy, break_when_any_done=False)
    single.loop._store(data)
    batch = single.loop.buffer.sample()
    logs_single = single.loop._gradient_step(single.algo.loss(batch.clone()))
    logs_seed = seeds[1].loop._gradient_step(seeds[1].algo.loss(batch.clone()))
    assert logs_seed["loss"] == pytest.approx(logs_single["loss"], rel=1e-6)
    assert logs_seed["grad_norm"] == pytest.approx(logs_single["grad_norm"], rel=1e-5)
    for a, b in zip(_params(seeds[1]), _params(single)):
        torch.testing.assert_close(a, b)


def test_one_seeds_huge_gradient_leaves_another_seeds_step_unchanged(tmp_path):
    cfg = compose_config(["algo=vdn", "algo.td_loss=l2", *SMOKE, "train.num_seeds=2"])  # l2: the gradient grows with the error
    seeds = SeedRuns(cfg, tmp_path / "k").trainers
    twin = SeedRuns(cfg, tmp_path / "twin").trainers  # the same two seeds, the same initial parameters
    with torch.no_grad():
        data = seeds[0].env.rollout(8, seeds[0].algo.exploration_policy, break_when_any_done=False)
    seeds[0].loop._store(data)
    batch = seeds[0].loop.buffer.sample()
    huge = batch.clone()
    huge.set(("next", "reward"), huge.get(("next", "reward")) * 1e6)
    logs = seeds[0].loop._gradient_step(seeds[0].algo.loss(huge))
    assert logs["grad_norm"] > 1e3 * seeds[0].cfg.algo.grad_clip_norm
    for tr in (seeds[1], twin[1]):
        tr.loop._gradient_step(tr.algo.loss(batch.clone()))
    for a, b in zip(_params(seeds[1]), _params(twin[1])):
        assert torch.equal(a, b)


def test_k_seed_run_writes_single_run_folders(tmp_path):
    cfg = compose_config(["algo=vdn", *SMOKE, "seed=7", "train.num_seeds=3"])
    results = run(cfg, tmp_path)
    assert [r["seed"] for r in results] == [7, 8, 9]
    for r, seed in zip(results, (7, 8, 9)):
        folder = tmp_path / f"seed{seed}"
        on_disk = json.loads((folder / RESULTS).read_text())
        assert on_disk["seed"] == seed and on_disk["frames"] == 960 and on_disk["iterations"] == 4
        assert on_disk["reference"] == results[0]["reference"]  # the references, once for all
        assert (folder / "checkpoint.pt").exists()
        saved = torch.load(folder / "checkpoint.pt", weights_only=True)["config"]
        assert saved["seed"] == seed and saved["train"]["num_seeds"] == 1  # a single run's checkpoint
    assert len({r["eval"]["error_m"] for r in results}) == 3
    # each seed's evaluations are its single run's evaluation of its policy: re-evaluate seed 8 alone
    tr = Trainer(json.loads(json.dumps(torch.load(tmp_path / "seed8" / "checkpoint.pt",
                                                  weights_only=True)["config"])), tmp_path / "seed8", resume=True)
    assert tr.evaluate(tr.algo.policy, tag=None)["error_m"] == pytest.approx(results[1]["eval"]["error_m"], rel=1e-6)


def test_num_seeds_must_be_positive(tmp_path):
    with pytest.raises(ConfigError, match="train.num_seeds"):
        run(compose_config(["algo=vdn", *SMOKE, "train.num_seeds=0"]), tmp_path)


def test_killed_k_seed_run_resumes_every_seed(tmp_path):
    run_dir = tmp_path / "run"
    overrides = [*SMOKE, "train.total_frames=9600", "train.eval_every_batches=5", "train.num_seeds=2"]
    args = [sys.executable, str(ROOT / "train.py"), "algo=vdn", *overrides, f"hydra.run.dir={run_dir}"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)
    ckpts = [run_dir / f"seed{s}" / "checkpoint.pt" for s in (0, 1)]
    deadline = time.time() + 180
    while not all(c.exists() for c in ckpts) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert all(c.exists() for c in ckpts), "no checkpoints were written"
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not any((run_dir / f"seed{s}" / RESULTS).exists() for s in (0, 1)), "finished before the kill"
    saved = [torch.load(c, weights_only=True)["counters"]["frames"] for c in ckpts]
    assert min(saved) > 0
    resumed = subprocess.run([sys.executable, str(ROOT / "train.py"), f"resume={run_dir}"],
                             capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    for s in (0, 1):
        results = json.loads((run_dir / f"seed{s}" / RESULTS).read_text())
        assert results["seed"] == s and results["frames"] == 9600 and results["batches"] == 20
        assert results["iterations"] == 2 * 20  # every batch's updates exactly once across the kill
        frames = [h["frames"] for h in results["history"]]
        assert frames == sorted(frames) and frames[-1] == 9600


def test_figure_reader_takes_a_k_seed_job_as_k_runs(tmp_path):
    root = tmp_path / "multirun"
    # seed=0 replaces the experiment's seed sweep: one job, seeds 0 and 1
    args = [sys.executable, str(ROOT / "train.py"), "-m", "+experiment=fig12_learning_curves", "algo=vdn", "seed=0",
            *SMOKE, "train.num_seeds=2", f"hydra.sweep.dir={root}"]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    runs = load_multirun(root, ["fig12_learning_curves"])
    assert sorted(r.seed for r in runs) == [0, 1] and {r.algo for r in runs} == {"vdn"}
