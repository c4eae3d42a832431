"""The training protocol shared by every method (docs/methods.md §3-§4), plus scripted runs.

Library pieces: TorchRL ``Collector`` over the vectorised env, TorchRL ``TensorboardLogger``, the
methods' own TorchRL losses, tqdm. What this file adds: the protocol written once (config
validation, env construction, reference policies, evaluation schedule, counters, TensorBoard,
checkpoints, resume, the time split, ``results.json``). How a collected batch becomes gradient
updates is one of two small loops beside it (:mod:`uavtrack_rl.training.loops`).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tqdm.auto import tqdm

from uavtrack_rl.algorithms import Algorithm, build_algorithm
from uavtrack_rl.algorithms.scripted import PursuitPolicy, RandomPolicy, estimate_planner
from uavtrack_rl.config import RootConfig, to_structured, validate_env_config, validate_train_config
from uavtrack_rl.envs import make_env
from uavtrack_rl.training.evaluation import evaluate, trajectory_figure
from uavtrack_rl.training.references import shared_reference
from uavtrack_rl.training.loops import BUFFER_KEYS, OffPolicyLoop, OnPolicyLoop  # noqa: F401 (BUFFER_KEYS: public)

CHECKPOINT = "checkpoint.pt"
RESULTS = "results.json"
TIMERS = ("wall_s", "collect_s", "update_s", "eval_s")


class Trainer:
    """Trains ``cfg.algo`` on ``cfg.env`` and writes the run into ``run_dir``.

    Counters: ``frames`` (joint transitions collected), ``episodes`` (finished), ``iterations``
    (gradient steps), ``batches`` (collector batches). Timers (seconds): ``wall_s`` split into
    ``collect_s`` (policy + env inside the collector), ``update_s`` (the loop's learning work) and
    ``eval_s`` (evaluations, references included). A checkpoint holds the loss module (online and
    target parameters), optimiser, exploration state, the loop's own state, counters, timers, RNG
    states and the evaluation history; ``resume=True`` continues from it with the same counters.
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
        self.timers = dict.fromkeys(TIMERS, 0.0)
        self.history: list[dict[str, Any]] = []
        self.reference: dict[str, dict[str, float]] = {}
        self.extra_results: dict[str, Any] = {}  # what results.json adds after training (an experiment's scenarios)
        self.figures = True  # the trajectory figure at every evaluation (else at the first and the last only)
        self.eval_due = False  # whether the last batch was followed by an evaluation (after_batch)
        self.optimizer = None
        self.loop = None
        if self.algo.trainable:
            self.optimizer = torch.optim.Adam(self.algo.loss.parameters(), lr=self.cfg.algo.lr, fused=True)
            if self.algo.on_policy:
                self.loop = OnPolicyLoop(self.algo, self.optimizer, self.cfg, self.counters)
            else:
                self.loop = OffPolicyLoop(self.algo, self.optimizer, self.cfg, self.counters, self.env.device)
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
    def save_checkpoint(self, replace_now: bool = True) -> None:
        """Write ``checkpoint.pt`` atomically (a kill never leaves half of one); ``replace_now=False``
        leaves it as ``checkpoint.pt.tmp`` for the caller to rename."""
        state = {
            "counters": dict(self.counters), "history": self.history, "reference": self.reference,
            "timers": dict(self.timers),
            "torch_rng": torch.get_rng_state(), "env_rng": self.env._rng.get_state(),
            "config": asdict(self.cfg),
        }
        if self.algo.trainable:
            state["loss"] = self.algo.loss.state_dict()
            state["optimizer"] = self.optimizer.state_dict()
            state["loop"] = self.loop.state_dict()
            if self.algo.exploration is not None:
                state["exploration"] = self.algo.exploration.state_dict()
            state["target_counter"] = getattr(self.algo.target_updater, "counter", 0)
        tmp = self.run_dir / (CHECKPOINT + ".tmp")
        torch.save(state, tmp)
        if replace_now:
            os.replace(tmp, self.run_dir / CHECKPOINT)

    def load_checkpoint(self, state: dict[str, Any] | None = None) -> dict[str, Any]:
        """Restore from ``state`` (a loaded checkpoint) or from ``run_dir``'s checkpoint."""
        if state is None:
            state = read_checkpoint(self.run_dir)
        self.counters.update(state["counters"])  # in place: the loop holds the same dict
        self.history, self.reference = state["history"], state["reference"]
        self.timers.update(state["timers"])
        torch.set_rng_state(state["torch_rng"])
        self.env._rng.set_state(state["env_rng"])
        if self.algo.trainable:
            self.algo.loss.load_state_dict(state["loss"])
            self.optimizer.load_state_dict(state["optimizer"])
            self.loop.load_state_dict(state["loop"])
            if self.algo.exploration is not None:
                self.algo.exploration.load_state_dict(state["exploration"])
            if hasattr(self.algo.target_updater, "counter"):
                self.algo.target_updater.counter = state["target_counter"]
        return state

    # ---------------------------------------------------------- evaluation
    def evaluate(self, policy, tag: str | None = "eval", figure: bool = True) -> dict[str, float]:
        """``policy`` on the fixed evaluation scenarios; logged under ``tag`` (with the trajectory figure)."""
        t0 = time.perf_counter()
        metrics, rollout = evaluate(policy, self.eval_env, self.cfg.train.eval_seed)
        return self.record_evaluation(metrics, rollout, time.perf_counter() - t0, tag, figure)

    def record_evaluation(self, metrics: dict[str, float], rollout: TensorDictBase, seconds: float,
                          tag: str | None = "eval", figure: bool = True) -> dict[str, float]:
        """An evaluation's metrics and rollout logged under ``tag``; ``seconds`` of it into ``eval_s``."""
        t0 = time.perf_counter() - seconds
        if tag is not None:
            self._log(tag, metrics)
            if figure:
                fig = trajectory_figure(rollout, self.cfg.env.obs.position_scale,
                                        title=f"{self.cfg.algo.name} {self.cfg.env.trajectory.name}, "
                                              f"iteration {self.counters['iterations']}")
                self.logger.experiment.add_figure(f"{tag}/trajectory", fig, global_step=self.counters["iterations"])
        self.timers["eval_s"] += time.perf_counter() - t0
        return metrics

    def reference_policies(self) -> None:
        """Random, pursuit and planner (docs/methods.md §5) on the evaluation scenarios (once per run); the
        planner is the evaluation env's own suggestion where it carries the same one."""
        for name, make in (("random", RandomPolicy), ("pursuit", PursuitPolicy), ("planner", estimate_planner)):
            def run(make=make) -> dict[str, float]:
                return self.evaluate(make(self.eval_env), tag=None, figure=False)
            self.reference[name] = shared_reference(self.cfg, name, run)  # seeded; once per multirun
            self._log(f"reference/{name}", self.reference[name])

    # ------------------------------------------------------------- training
    def begin(self, first_evaluation: bool = True) -> float | None:
        """Before the first batch: the references and (``first_evaluation``) the first evaluation
        where the run has none. Returns the ``perf_counter`` origin of the run's wall time (resumed
        runs go on counting), or None for a scripted method, which is then evaluated and done."""
        start = time.perf_counter() - self.timers["wall_s"]
        if not self.reference:
            self.reference_policies()
        if not self.algo.trainable:  # scripted: evaluation only
            # A scripted policy is shaped by its env: build it again on the evaluation env.
            policy = build_algorithm(self.eval_env, self.cfg.algo, self.cfg.train.total_frames).policy
            self.history.append({**self.counters, **self.evaluate(policy)})
            self.timers["wall_s"] = time.perf_counter() - start
            return None
        if not self.history and first_evaluation:
            self.history.append({**self.counters, **self.evaluate(self.algo.policy)})
        return start

    def remaining_frames(self) -> int:
        """Frames still to collect, whole batches only (the frame counter ends exactly at a multiple
        of ``frames_per_batch``)."""
        t = self.cfg.train
        return max(0, (t.total_frames - self.counters["frames"]) // t.frames_per_batch * t.frames_per_batch)

    def after_batch(self, data: TensorDictBase, collect_s: float, start: float, together: bool = False) -> bool:
        """One collected batch ``(E, T)`` through the loop, then the schedule: counters, logs, the
        evaluation and checkpoint due. ``collect_s`` is this run's share of the collection time.
        Returns whether training ends after it (the budget or ``train.max_minutes`` is reached);
        the final checkpoint is then :meth:`finish`'s. ``together``: the caller runs the evaluation
        due (``self.eval_due``) and saves the checkpoint due, as
        :class:`~uavtrack_rl.training.seeds.SeedRuns` does for all its seeds at once."""
        t = self.cfg.train
        t1 = time.perf_counter()
        self.timers["collect_s"] += collect_s
        n = data.numel()
        finished, logs = self.loop.process(data)
        self.timers["update_s"] += time.perf_counter() - t1
        self.counters["frames"] += n
        self.counters["batches"] += 1
        self.counters["episodes"] += finished
        logs.update(episodes=self.counters["episodes"], reward=data.get(("next", "reward")).mean().item())
        self._log("train", logs)
        b = self.counters["batches"]
        out_of_time = t.max_minutes is not None and time.perf_counter() - start > 60 * t.max_minutes
        last = self.counters["frames"] + t.frames_per_batch > t.total_frames or out_of_time
        self.eval_due = b % t.eval_every_batches == 0 or last
        if self.eval_due and not together:
            self.history.append({**self.counters, **self.evaluate(self.algo.policy, figure=self.figures or last)})
        self.timers["wall_s"] = time.perf_counter() - start
        self._log("time", self.timers)
        if not together and b % t.checkpoint_every_batches == 0 and not last:  # the last one: finish
            self.save_checkpoint()
        return last

    def finish(self, start: float) -> dict[str, Any]:
        """After the last batch: the wall time, the final checkpoint and ``results.json``."""
        self.timers["wall_s"] = time.perf_counter() - start
        self.save_checkpoint()
        return self.write_results()

    def train(self) -> dict[str, Any]:
        """Run (or continue) training; returns the ``results.json`` content."""
        from torchrl.collectors import Collector

        t = self.cfg.train
        start = self.begin()
        if start is None:
            return self.write_results()
        remaining = self.remaining_frames()
        collector = None
        if remaining > 0:
            collector = Collector(self.env, self.algo.exploration_policy, frames_per_batch=t.frames_per_batch,
                                  total_frames=remaining, auto_register_policy_transforms=False,
                                  device=self.env.device)
        bar = tqdm(total=t.total_frames, initial=self.counters["frames"], unit="frame", disable=not t.progress,
                   dynamic_ncols=True, desc=f"{self.cfg.algo.name}")
        try:
            t0 = time.perf_counter()
            for data in collector or []:
                last = self.after_batch(data, time.perf_counter() - t0, start)
                bar.update(data.numel())
                bar.set_postfix(it=self.counters["iterations"], err=f"{self.history[-1]['error_m']:.1f}m",
                                collect_fps=f"{self.counters['frames'] / max(self.timers['collect_s'], 1e-9):.0f}")
                if last:
                    break
                t0 = time.perf_counter()
        finally:
            bar.close()
            if collector is not None:
                collector.shutdown()
        return self.finish(start)

    def write_results(self) -> dict[str, Any]:
        """Write ``run_dir/results.json`` (the only writer of it) and return its content: the
        counters, timers, final evaluation, references and history, then ``extra_results``."""
        final = self.history[-1] if self.history else {}
        it = self.counters["iterations"]
        results = {
            "algo": self.cfg.algo.name, "trajectory": self.cfg.env.trajectory.name, "seed": self.cfg.seed,
            **self.counters,
            "wall_time_s": self.timers["wall_s"],
            "time_per_iteration_s": self.timers["update_s"] / it if it else None,
            "time_s": {k.removesuffix("_s"): v for k, v in self.timers.items()},
            "eval": {k: v for k, v in final.items() if k not in self.counters},
            "reference": self.reference,
            "history": self.history,
            **self.extra_results,
        }
        with open(self.run_dir / RESULTS, "w") as fh:
            json.dump(results, fh, indent=2, default=float)
        if self._logger is not None:
            self.logger.experiment.flush()
        return results


def read_checkpoint(run_dir: str | Path, key: str = "resume") -> dict[str, Any]:
    """The checkpoint of ``run_dir``; a missing or unsafe one is a bad value of ``key`` (the config key
    or command-line argument that named the directory)."""
    path = Path(run_dir) / CHECKPOINT
    if not path.exists():
        seeds = sorted(p.parent.name for p in Path(run_dir).glob(f"seed*/{CHECKPOINT}"))
        hint = f" (a train.num_seeds run: each of its seed folders {seeds} is a run)" if seeds else ""
        raise FileNotFoundError(f"invalid config value {key}={str(run_dir)!r}: no {CHECKPOINT} there{hint}")
    try:
        return torch.load(path, weights_only=True)  # never unpickles code: safe for runs made by others
    except Exception as err:  # torch raises UnpicklingError (and others) for objects it will not load
        raise ValueError(f"invalid config value {key}={str(run_dir)!r}: {path} holds more than tensors and "
                         f"plain containers, which this loader refuses ({type(err).__name__}: "
                         f"{str(err).splitlines()[0]})") from err


__all__ = ["Trainer", "read_checkpoint", "CHECKPOINT", "RESULTS"]
