"""The CRLB planner of this checkout against another one, in one process: time and same decisions.

Checks an optimisation of :class:`~uavtrack_rl.envs.planning.CRLBPlanner` (issue 10, seventh
session): the other checkout's package is imported beside this one (``compare_env_step.import_other``),
both build an env from the same config and seed, and the same states (the BS's estimate and the
UAVs' reported poses and masks, captured along episodes flown by random and pursuit in turn, from
this checkout's env) are planned by both planners alternately (which one goes first alternates).
Every decision is compared (``torch.equal`` on the moves) and so is every candidate's cost
(``return_costs``: the last sweep's ``(E, A, U)``), bit for bit; the planner's cost per call is the
median of the thread's CPU time (with ``--threads 1`` the work itself) and of wall time.

Run (e.g. against main)::

    git -C /path/to/repo worktree add /tmp/main-checkout main
    python benchmarks/compare_planner.py --other /tmp/main-checkout [--num-envs 256 1024] [--episodes 3]

Prints one line per E, then one JSON line.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf

from compare_env_step import OTHER, import_other  # this directory (the script's path)
from uavtrack_rl.algorithms import PursuitPolicy, RandomPolicy
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.training.runtime import keep_freed_memory


def capture(env, episodes: int) -> list[tuple[torch.Tensor, ...]]:
    """``(position, heading, estimate, mask)`` at every slot of ``episodes`` episodes, random and
    pursuit taking turns slot by slot (what the env's suggestion and the planner policy read)."""
    policies, states = (RandomPolicy(env), PursuitPolicy(env)), []
    planner = env._planner
    for _ in range(episodes):
        td = env.reset()
        for t in range(env.cfg.episode_slots):
            position, heading = planner.observed_pose(td["agents", "observation"])
            states.append((position, heading, env._estimate.clone(), env._action_mask.clone()))
            td = env.step(policies[t % 2](td))["next"]
    return states


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--other", type=Path, required=True, help="a checkout of this repository (e.g. main)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--num-envs", type=int, nargs="+", default=[256, 1024])
    parser.add_argument("--episodes", type=int, default=3, help="episodes of captured states per E")
    parser.add_argument("--rounds", type=int, default=3, help="times each planner plans every state")
    parser.add_argument("--overrides", nargs="*", default=["env=s_curve"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    keep_freed_memory()  # as the trainer (train.malloc_tuning) and the other benchmarks
    results = []
    with tempfile.TemporaryDirectory() as workdir:
        other_envs = import_other(args.other.resolve(), Path(workdir))
        other_planning = importlib.import_module(f"{OTHER}.envs.planning")
        # the default recipe's env (it carries the suggestion, so it has a planner), as plain data
        cfg = OmegaConf.create(OmegaConf.to_container(compose_config(args.overrides)))
        for num_envs in args.num_envs:
            env = make_env(cfg, num_envs=num_envs, seed=0)
            passes = env.cfg.obs.planner_hint_passes
            planners = {"other": other_planning.CRLBPlanner(other_envs.make_env(cfg, num_envs=num_envs, seed=0), passes),
                        "this": env._planner}
            states = capture(env, args.episodes)
            wall, cpu = {"other": [], "this": []}, {"other": [], "this": []}
            moves_differ = costs_differ = decisions = 0
            for r in range(args.rounds):
                for i, state in enumerate(states):
                    order = list(planners) if (i + r) % 2 else list(planners)[::-1]
                    out = {}
                    for name in order:
                        start, start_cpu = time.perf_counter(), time.thread_time()
                        out[name] = planners[name].plan_moves(*state, return_costs=True)
                        wall[name].append(time.perf_counter() - start)
                        cpu[name].append(time.thread_time() - start_cpu)
                    if r == 0:
                        (m_this, c_this), (m_other, c_other) = out["this"], out["other"]
                        moves_differ += int((m_this != m_other).sum())
                        costs_differ += int((c_this != c_other).sum())
                        decisions += m_this.numel()
            med = {k: 1e3 * statistics.median(v) for k, v in wall.items()}
            med_cpu = {k: 1e3 * statistics.median(v) for k, v in cpu.items()}
            row = {"num_envs": num_envs, "decisions": decisions, "moves_differ": moves_differ,
                   "costs_differ": costs_differ, "costs_compared": decisions * env.n_moves,
                   "wall_ms": med, "cpu_ms": med_cpu}
            results.append(row)
            print(f"E={num_envs}: {decisions} decisions, {moves_differ} moves and {costs_differ} of "
                  f"{row['costs_compared']} candidate costs differ; per call CPU this {med_cpu['this']:.2f} ms, "
                  f"other {med_cpu['other']:.2f} ms (this / other {med_cpu['this'] / med_cpu['other']:.3f}); "
                  f"wall {med['this']:.2f} / {med['other']:.2f} ms ({med['this'] / med['other']:.3f})")
    print(json.dumps({"threads": args.threads, "loadavg": os.getloadavg()[0], "rows": results,
                      "other": str(args.other)}))


if __name__ == "__main__":
    main()
