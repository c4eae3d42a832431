"""One off-policy trainer for every value-based method (ALGORITHMS.md 3), plus scripted runs.

Library pieces: TorchRL ``Collector`` over the vectorised env, ``TensorDictReplayBuffer`` with
``LazyTensorStorage`` and ``RandomSampler`` (uniform), TorchRL ``TensorboardLogger``, the methods'
own TorchRL losses and target updaters, tqdm. What this file adds: the shared protocol (counters,
evaluation schedule, reference policies, checkpoints, resume, ``results.json``).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from tqdm.auto import tqdm

from uavtrack_rl.algorithms import Algorithm, build_algorithm
from uavtrack_rl.algorithms.scripted import PlannerPolicy, PursuitPolicy, RandomPolicy
from uavtrack_rl.config import RootConfig, to_structured, validate_env_config, validate_train_config
from uavtrack_rl.envs import make_env
from uavtrack_rl.training.evaluation import evaluate, trajectory_figure

CHECKPOINT = "checkpoint.pt"
RESULTS = "results.json"
# What the replay buffer keeps of a transition (the info outputs stay out of it).
BUFFER_KEYS = [
    ("agents", "observation"), ("agents", "action"), ("agents", "action_mask"), "state",
    ("next", "agents", "observation"), ("next", "agents", "action_mask"), ("next", "state"),
    ("next", "reward"), ("next", "agents", "reward"), ("next", "done"), ("next", "terminated"),
    ("next", "truncated"),
]


def _finite(td) -> torch.Tensor:
    """``(B,)`` rows whose floating entries are all finite (NaN never enters the buffer)."""
    ok = torch.ones(td.batch_size, dtype=torch.bool, device=td.device)
    for value in td.values(True, True):
        if value.is_floating_point():
            ok &= torch.isfinite(value).flatten(len(td.batch_size)).all(-1)
    return ok


class Trainer:
    """Trains ``cfg.algo`` on ``cfg.env`` and writes the run into ``run_dir``.

    Counters: ``frames`` (joint transitions collected), ``episodes`` (finished), ``iterations``
    (gradient updates), ``batches`` (collector batches). A checkpoint holds the loss module (online
    and target parameters), optimiser, exploration state, counters, RNG states and the evaluation
    history; ``resume=True`` continues from it with the same counters.
    """

    def __init__(self, cfg: Any, run_dir: str | Path, resume: bool | dict[str, Any] = False):
        self.cfg: RootConfig = to_structured(cfg)
        validate_env_config(self.cfg.env, self.cfg.channel)
        validate_train_config(self.cfg)
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        t = self.cfg.train
        if t.threads:
            torch.set_num_threads(t.threads)
        torch.manual_seed(self.cfg.seed)
        self.env = make_env(self.cfg, num_envs=self.cfg.num_envs, seed=self.cfg.seed)
        self.eval_env = make_env(self.cfg, num_envs=t.eval_episodes, seed=t.eval_seed)
        self.algo: Algorithm = build_algorithm(self.env, self.cfg.algo, t.total_frames)
        self.counters = {"frames": 0, "episodes": 0, "iterations": 0, "batches": 0}
        self.history: list[dict[str, Any]] = []
        self.reference: dict[str, dict[str, float]] = {}
        self.wall_time_s = 0.0
        self.update_time_s = 0.0
        self.optimizer = None
        if self.algo.trainable:
            self.optimizer = torch.optim.Adam(self.algo.loss.parameters(), lr=self.cfg.algo.lr, fused=True)
        self._logger = None
        if resume:
            self.load_checkpoint(resume if isinstance(resume, dict) else None)

    # ------------------------------------------------------------ logging
    @property
    def logger(self):
        if self._logger is None:
            from torchrl.record.loggers import TensorboardLogger

            self._logger = TensorboardLogger(exp_name="tb", log_dir=str(self.run_dir))
        return self._logger

    def _log(self, group: str, metrics: dict[str, float]) -> None:
        """Scalars under ``group/`` against iterations, and under ``group/by_frames/`` against frames."""
        it, frames = self.counters["iterations"], self.counters["frames"]
        for key, value in metrics.items():
            self.logger.log_scalar(f"{group}/{key}", value, step=it)
            self.logger.log_scalar(f"{group}/by_frames/{key}", value, step=frames)

    # -------------------------------------------------------- checkpoints
    def save_checkpoint(self, buffer=None) -> None:
        state = {
            "counters": dict(self.counters), "history": self.history, "reference": self.reference,
            "wall_time_s": self.wall_time_s, "update_time_s": self.update_time_s,
            "torch_rng": torch.get_rng_state(), "env_rng": self.env._rng.get_state(),
            "config": asdict(self.cfg),
        }
        if self.algo.trainable:
            state["loss"] = self.algo.loss.state_dict()
            state["optimizer"] = self.optimizer.state_dict()
            state["exploration"] = self.algo.exploration.state_dict()
            state["target_counter"] = getattr(self.algo.target_updater, "counter", 0)
        if buffer is not None and self.cfg.train.save_buffer and len(buffer):
            state["buffer"] = buffer[:]
        tmp = self.run_dir / (CHECKPOINT + ".tmp")
        torch.save(state, tmp)
        os.replace(tmp, self.run_dir / CHECKPOINT)  # atomic: a kill never leaves half a checkpoint

    def load_checkpoint(self, state: dict[str, Any] | None = None) -> dict[str, Any]:
        """Restore from ``state`` (a loaded checkpoint) or from ``run_dir``'s checkpoint."""
        if state is None:
            state = read_checkpoint(self.run_dir)
        self.counters = state["counters"]
        self.history, self.reference = state["history"], state["reference"]
        self.wall_time_s, self.update_time_s = state["wall_time_s"], state["update_time_s"]
        torch.set_rng_state(state["torch_rng"])
        self.env._rng.set_state(state["env_rng"])
        if self.algo.trainable:
            self.algo.loss.load_state_dict(state["loss"])
            self.optimizer.load_state_dict(state["optimizer"])
            self.algo.exploration.load_state_dict(state["exploration"])
            if hasattr(self.algo.target_updater, "counter"):
                self.algo.target_updater.counter = state["target_counter"]
        self._resumed_buffer = state.get("buffer")
        return state

    # ---------------------------------------------------------- evaluation
    def evaluate(self, policy, tag: str | None = "eval", figure: bool = True) -> dict[str, float]:
        metrics, rollout = evaluate(policy, self.eval_env, self.cfg.train.eval_seed)
        if tag is not None:
            self._log(tag, metrics)
            if figure:
                fig = trajectory_figure(rollout, self.cfg.env.obs.position_scale,
                                        title=f"{self.cfg.algo.name} {self.cfg.env.trajectory.name}, "
                                              f"iteration {self.counters['iterations']}")
                self.logger.experiment.add_figure(f"{tag}/trajectory", fig, global_step=self.counters["iterations"])
        return metrics

    def reference_policies(self) -> None:
        """Random, pursuit and planner (ALGORITHMS.md 5) on the evaluation scenarios (once per run)."""
        for name, policy in (("random", RandomPolicy(self.eval_env)), ("pursuit", PursuitPolicy(self.eval_env)),
                             ("planner", PlannerPolicy(self.eval_env))):
            with torch.random.fork_rng():  # the same random actions in every run, whatever the method
                torch.manual_seed(self.cfg.train.eval_seed)
                self.reference[name] = self.evaluate(policy, tag=f"reference/{name}", figure=False)

    # ------------------------------------------------------------- training
    def _update(self, buffer) -> dict[str, float]:
        algo, clip = self.algo, self.cfg.algo.grad_clip_norm
        batch = buffer.sample()
        if algo.prepare_batch is not None:
            batch = algo.prepare_batch(batch)
        out = algo.loss(batch)
        loss = out["loss"]
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(algo.loss.parameters(), clip)
        self.optimizer.step()
        if not algo.per_episode_target_update:
            algo.target_updater.step()
        self.counters["iterations"] += 1
        logs = {k: v.item() for k, v in out.items() if k.startswith("loss")}
        logs["grad_norm"] = grad_norm.item()
        return logs

    def train(self) -> dict[str, Any]:
        """Run (or continue) training; returns the ``results.json`` content."""
        from torchrl.collectors import Collector
        from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

        cfg, t = self.cfg, self.cfg.train
        start = time.perf_counter() - self.wall_time_s
        if not self.reference:
            self.reference_policies()
        if not self.algo.trainable:  # scripted: evaluation only
            # A scripted policy is shaped by its env: build it again on the evaluation env.
            policy = build_algorithm(self.eval_env, self.cfg.algo, t.total_frames).policy
            self.history.append({**self.counters, **self.evaluate(policy)})
            self.wall_time_s = time.perf_counter() - start
            return self.write_results()
        if not self.history:
            self.history.append({**self.counters, **self.evaluate(self.algo.policy)})
        buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(t.buffer_size, device=self.env.device),
                                        sampler=RandomSampler(), batch_size=t.batch_size)
        if getattr(self, "_resumed_buffer", None) is not None:
            buffer.extend(self._resumed_buffer)
        # Whole batches only, so the frame counter ends exactly at a multiple of frames_per_batch.
        remaining = (t.total_frames - self.counters["frames"]) // t.frames_per_batch * t.frames_per_batch
        collector = None
        if remaining > 0:
            collector = Collector(self.env, self.algo.exploration_policy, frames_per_batch=t.frames_per_batch,
                                  total_frames=remaining, auto_register_policy_transforms=False,
                                  device=self.env.device)
        bar = tqdm(total=t.total_frames, initial=self.counters["frames"], unit="frame", disable=not t.progress,
                   dynamic_ncols=True, desc=f"{cfg.algo.name}")
        last_eval = self.history[-1]
        try:
            for data in collector or []:
                data = data.reshape(-1).select(*BUFFER_KEYS)
                n = data.numel()
                ok = _finite(data)
                data = data[ok] if not ok.all() else data
                buffer.extend(data)
                self.counters["frames"] += n
                self.counters["batches"] += 1
                finished = int(data.get(("next", "done")).sum())
                self.counters["episodes"] += finished
                self.algo.exploration.step(n)
                logs: dict[str, float] = {}
                t0 = time.perf_counter()
                if len(buffer) >= max(t.batch_size, t.init_random_frames):
                    for _ in range(t.updates_per_batch):
                        logs = self._update(buffer)
                self.update_time_s += time.perf_counter() - t0
                if self.algo.per_episode_target_update:
                    for _ in range(finished):
                        self.algo.target_updater.step()
                logs.update(epsilon=float(self.algo.exploration.eps), episodes=self.counters["episodes"],
                            reward=data.get(("next", "reward")).mean().item())
                self._log("train", logs)
                self.wall_time_s = time.perf_counter() - start
                self._log("time", {"wall_s": self.wall_time_s, "update_s": self.update_time_s})
                b = self.counters["batches"]
                out_of_time = t.max_minutes is not None and self.wall_time_s > 60 * t.max_minutes
                last = self.counters["frames"] + t.frames_per_batch > t.total_frames or out_of_time
                if b % t.eval_every_batches == 0 or last:
                    last_eval = {**self.counters, **self.evaluate(self.algo.policy)}
                    self.history.append(last_eval)
                if b % t.checkpoint_every_batches == 0 and not last:  # the last one is saved below
                    self.save_checkpoint(buffer)
                bar.update(n)
                bar.set_postfix(it=self.counters["iterations"], err=f"{last_eval['error_m']:.1f}m")
                if out_of_time:
                    break
        finally:
            bar.close()
            if collector is not None:
                collector.shutdown()
        self.wall_time_s = time.perf_counter() - start
        self.save_checkpoint(buffer)
        return self.write_results()

    def write_results(self) -> dict[str, Any]:
        final = self.history[-1] if self.history else {}
        it = self.counters["iterations"]
        results = {
            "algo": self.cfg.algo.name, "trajectory": self.cfg.env.trajectory.name, "seed": self.cfg.seed,
            **self.counters,
            "wall_time_s": self.wall_time_s,
            "time_per_iteration_s": self.update_time_s / it if it else None,
            "eval": {k: v for k, v in final.items() if k not in self.counters},
            "reference": self.reference,
            "history": self.history,
        }
        with open(self.run_dir / RESULTS, "w") as fh:
            json.dump(results, fh, indent=2, default=float)
        if self._logger is not None:
            self.logger.experiment.flush()
        return results


def _flat_hparams(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested config -> ``{"a.b": scalar}`` as TensorBoard's hparams need (lists and None as text)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flat_hparams(value, name + "."))
        else:
            flat[name] = value if isinstance(value, (int, float, str, bool)) else str(value)
    return flat


def read_checkpoint(run_dir: str | Path) -> dict[str, Any]:
    """The checkpoint of ``run_dir``; a missing one is a bad ``resume`` value."""
    path = Path(run_dir) / CHECKPOINT
    if not path.exists():
        raise FileNotFoundError(f"invalid config value resume={str(run_dir)!r}: no {CHECKPOINT} there")
    return torch.load(path, weights_only=False)


def run(cfg: Any, run_dir: str | Path) -> dict[str, Any]:
    """Entry point of ``train.py``: a new run in ``run_dir``, or ``cfg.resume`` continued in place
    with the configuration it was started with."""
    state = None
    if cfg.resume:
        run_dir = Path(cfg.resume)
        state = read_checkpoint(run_dir)
        cfg = OmegaConf.create(state["config"])
        cfg.resume = str(run_dir)
    trainer = Trainer(cfg, run_dir, resume=state or False)
    if trainer.algo.trainable:
        trainer.logger.log_hparams(_flat_hparams(asdict(trainer.cfg)))
    results = trainer.train()
    return results


__all__ = ["Trainer", "run"]
