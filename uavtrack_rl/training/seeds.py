"""``train.num_seeds = K``: K seeds of one method trained in one process (docs/methods.md §3).

Seeds ``seed .. seed+K-1``. Each one is a single run (:class:`~uavtrack_rl.training.Trainer`) with
the config ``seed=s, train.num_seeds=1``: its own initial parameters (built from its seed exactly
as the single run builds them), replay buffer, optimiser and Adam state, exploration schedule and
draws, target updates and gradient clipping, the same fixed evaluation scenarios, and its own
folder ``seed<s>/`` with the single run's layout (TensorBoard, ``checkpoint.pt``,
``results.json``), so every reader of runs takes it as K runs and ``resume=<run>/seed<s>``
continues one seed alone as a single run.

What the K seeds share, and what that saves:

- one process: imports, Hydra and the config, once;
- the reference policies (random, pursuit, planner): evaluated once on the evaluation scenarios
  every seed uses, copied into every seed's results and TensorBoard;
- collection: one TorchRL ``Collector`` over one env of ``K x num_envs`` scenarios, seed ``k``
  acting (with its own exploration policy) on rows ``k*num_envs .. (k+1)*num_envs`` and learning
  from exactly those. The env's draws come from one generator seeded with ``seed``, so a seed's
  training scenarios here are not the ones its single run would draw; every other stream is its own;
- evaluation: one rollout of an env holding K copies of the evaluation scenarios
  (``scenario_copies``), seed ``k``'s greedy policy flying copy ``k``: draw for draw the single
  run's evaluation, so the same metrics;
- TensorBoard's trajectory figure at every evaluation for the first seed, at the first and the
  last for the others (about 0.3 s a figure).

A seed's updates stay its own loss module's, one seed after another: on this project's CPU
measurements, the K seeds' networks stacked into one batched model (one ``baddbmm`` per layer for
K x A agents) were no faster for VDN and slower for ZD-RL (docs/performance.md, "Many seeds in one
process").

Checkpoints: every seed saves its own at the single run's schedule, all written first and then
renamed into place together. Resuming continues every seed from its own checkpoint; a seed that is
behind (a kill between two renames) catches up while the others wait, its rows' transitions unused.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from uavtrack_rl.config import RootConfig, to_structured
from uavtrack_rl.envs import make_env
from uavtrack_rl.training.evaluation import BlockPolicies, evaluate_copies
from uavtrack_rl.training.trainer import CHECKPOINT, RESULTS, Trainer

SEED_DIR = "seed{}"


def seed_config(cfg: RootConfig, seed: int) -> RootConfig:
    """The single run a K-seed run holds for ``seed``: ``cfg`` with ``seed`` and ``train.num_seeds=1``."""
    return replace(cfg, seed=seed, train=replace(cfg.train, num_seeds=1))


def seed_dirs(run_dir: str | Path, cfg: RootConfig) -> list[tuple[int, Path]]:
    """``(seed, folder)`` of every seed of a K-seed run in ``run_dir``."""
    return [(s, Path(run_dir) / SEED_DIR.format(s)) for s in range(cfg.seed, cfg.seed + cfg.train.num_seeds)]


class SeedRuns:
    """Trains the ``train.num_seeds`` seeds of ``cfg`` into ``run_dir/seed<s>/`` (module docstring).

    ``states`` are the seeds' loaded checkpoints (resume), in seed order, or None for a new run.
    """

    def __init__(self, cfg: Any, run_dir: str | Path, states: list[dict[str, Any]] | None = None):
        self.cfg: RootConfig = to_structured(cfg)
        self.run_dir = Path(run_dir)
        dirs = seed_dirs(self.run_dir, self.cfg)
        states = states or [False] * len(dirs)
        self.trainers = [Trainer(seed_config(self.cfg, s), path, resume=state)
                         for (s, path), state in zip(dirs, states)]
        for tr in self.trainers[1:]:  # trajectory figures at every evaluation: the first seed's only
            tr.figures = False
        self.env = None
        if self.trainers[0].algo.trainable:
            batches = min(tr.counters["batches"] for tr in self.trainers)
            # resumed: a new stream for the scenarios still to come, fixed by the seed and the progress
            self.env = make_env(self.cfg, num_envs=len(dirs) * self.cfg.num_envs,
                                seed=self.cfg.seed + 1_000_003 * batches)
        self._eval_envs: dict[int, Any] = {}

    def _begin(self) -> list[float | None]:
        """Every seed's :meth:`Trainer.begin`; the references evaluated once, by the first seed, and
        copied into the others' results and logs."""
        first = self.trainers[0]
        starts = [first.begin(first_evaluation=False)]
        for tr in self.trainers[1:]:
            if not tr.reference:
                tr.reference = copy.deepcopy(first.reference)
                for name, metrics in tr.reference.items():
                    tr._log(f"reference/{name}", metrics)
            starts.append(tr.begin(first_evaluation=False))
        return starts

    def _evaluate(self, which: list[int], last: set[int] = frozenset()) -> None:
        """The greedy policies of the seeds ``which`` in one rollout over copies of the evaluation
        scenarios (each seed's metrics are those of its single run's evaluation), into their
        histories and logs; the evaluation time split evenly. ``last``: seeds at their final one."""
        if not which:
            return
        t = self.cfg.train
        if len(which) not in self._eval_envs:
            self._eval_envs[len(which)] = make_env(self.cfg, num_envs=len(which) * t.eval_episodes,
                                                   seed=t.eval_seed, scenario_copies=len(which))
        t0 = time.perf_counter()
        out = evaluate_copies([self.trainers[i].algo.policy for i in which], self._eval_envs[len(which)],
                              t.eval_seed)
        share = (time.perf_counter() - t0) / len(which)
        for i, (metrics, rollout) in zip(which, out):
            tr = self.trainers[i]
            tr.record_evaluation(metrics, rollout, share, figure=tr.figures or i in last)
            tr.history.append({**tr.counters, **metrics})

    def train(self) -> list[dict[str, Any]]:
        """Run (or continue) every seed; returns their ``results.json`` contents, in seed order."""
        from torchrl.collectors import Collector

        cfg, t = self.cfg, self.cfg.train
        starts = self._begin()
        if starts[0] is None:  # scripted: every seed evaluated by begin
            return [tr.write_results() for tr in self.trainers]
        self._evaluate([i for i, tr in enumerate(self.trainers) if not tr.history])
        k, rows = len(self.trainers), cfg.num_envs
        remaining = max(tr.remaining_frames() for tr in self.trainers)
        collector = None
        if remaining > 0:
            policy = BlockPolicies([tr.algo.exploration_policy for tr in self.trainers], rows)
            collector = Collector(self.env, policy, frames_per_batch=k * t.frames_per_batch,
                                  total_frames=k * remaining, auto_register_policy_transforms=False,
                                  device=self.env.device, trust_policy=True)  # the seeds' own policies
        active = [tr.remaining_frames() > 0 for tr in self.trainers]
        bar = tqdm(total=k * t.total_frames, initial=sum(tr.counters["frames"] for tr in self.trainers),
                   unit="frame", disable=not t.progress, dynamic_ncols=True, desc=f"{cfg.algo.name} x{k} seeds")
        try:
            t0 = time.perf_counter()
            for data in collector or []:
                share = (time.perf_counter() - t0) / sum(active)
                ran, ended = [], set()
                for i, tr in enumerate(self.trainers):
                    if active[i]:  # a seed behind the others (resumed from an older checkpoint) catches up
                        if tr.after_batch(data[i * rows:(i + 1) * rows], share, starts[i], together=True):
                            ended.add(i)
                        ran.append(i)
                self._evaluate([i for i in ran if self.trainers[i].eval_due], ended)
                for i in ended:
                    active[i] = False
                self._finish([i for i in ran if i in ended or self.trainers[i].counters["batches"]
                              % t.checkpoint_every_batches == 0], starts, ended)
                bar.update(len(ran) * data.numel() // k)
                bar.set_postfix(it=self.trainers[0].counters["iterations"],
                                err="/".join(f"{tr.history[-1]['error_m']:.0f}" for tr in self.trainers) + "m")
                if not any(active):
                    break
                t0 = time.perf_counter()
        finally:
            bar.close()
            if collector is not None:
                collector.shutdown()
        stopped = [i for i in range(k) if active[i] or collector is None]  # resumed at or past its end
        self._finish(stopped, starts, set(stopped))
        return [json.loads((tr.run_dir / RESULTS).read_text()) for tr in self.trainers]

    def _finish(self, which: list[int], starts: list[float], ended: set[int]) -> None:
        """Checkpoints of the seeds ``which``, all written beside their own and then renamed into
        place together; the ``ended`` ones with their wall time and ``results.json``."""
        for i in which:
            tr = self.trainers[i]
            if i in ended:
                tr.timers["wall_s"] = time.perf_counter() - starts[i]
                tr.write_results()
            tr.save_checkpoint(replace_now=False)
        for i in which:
            tmp = self.trainers[i].run_dir / (CHECKPOINT + ".tmp")
            tmp.replace(self.trainers[i].run_dir / CHECKPOINT)


__all__ = ["SeedRuns", "seed_config", "seed_dirs"]
