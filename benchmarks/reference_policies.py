"""Reference policies (docs/methods.md §5): what they reach and what one slot of each costs.

Run: ``python benchmarks/reference_policies.py [--threads 1] [--episodes 2048 128 256] [--cost-envs 256]``.

Prints two tables, then (last line) one JSON object with the figures:

1. mean / median positioning error, mean CRLB, reward sum per episode, violation and failure rates
   of ``random``, ``pursuit``, ``planner`` and ``planner`` with ``oracle`` on the evaluation
   scenarios (``evaluate`` with ``--eval-seed``, as every run's ``reference/*``) for each
   ``--episodes`` count;
2. milliseconds of one policy call (the decision, not the env step) at E = ``--cost-envs``: the
   wall-clock minimum and median over every slot of ``--repeats`` episodes, and the median CPU
   time of the calling thread (with ``--threads 1`` the work itself, steadier than wall time on
   a shared machine), with the env step beside them as the unit: compare ratios, not absolute times.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import torch

from uavtrack_rl.algorithms import PlannerPolicy, PursuitPolicy, RandomPolicy
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.training.evaluation import evaluate

POLICIES = {
    "random": RandomPolicy,
    "pursuit": PursuitPolicy,
    "planner": PlannerPolicy,
    "planner_oracle": lambda env: PlannerPolicy(env, oracle=True),
}


def quality(overrides: list[str], episodes: int, eval_seed: int) -> dict[str, dict[str, float]]:
    """Each policy's evaluation metrics on ``episodes`` fixed scenarios (the trainer's protocol)."""
    env = make_env(compose_config(["recipe=paper", *overrides]), num_envs=episodes, seed=eval_seed)
    out = {}
    for name, make in POLICIES.items():
        with torch.random.fork_rng():  # as Trainer.reference_policies: the same random actions
            torch.manual_seed(eval_seed)
            out[name], _ = evaluate(make(env), env, eval_seed)
    return out


def cost(overrides: list[str], num_envs: int, repeats: int) -> dict[str, dict[str, float]]:
    """Milliseconds per call of each policy and of ``env.step``: wall min / median, thread-CPU median."""
    env = make_env(compose_config(["recipe=paper", *overrides]), num_envs=num_envs, seed=0)
    out = {}
    step_wall, step_cpu = [], []

    def summary(wall: list[float], cpu: list[float]) -> dict[str, float]:
        wall, cpu = sorted(wall), sorted(cpu)
        return {"min_ms": 1e3 * wall[0], "median_ms": 1e3 * wall[len(wall) // 2],
                "cpu_median_ms": 1e3 * cpu[len(cpu) // 2]}

    for name, make in POLICIES.items():
        policy = make(env)
        wall, cpu = [], []
        for ep in range(repeats + 1):  # the first episode warms up
            td = env.reset()
            for _ in range(env.cfg.episode_slots):
                w0, c0 = time.perf_counter(), time.thread_time()
                td = policy(td)
                w1, c1 = time.perf_counter(), time.thread_time()
                td = env.step(td)["next"]
                if ep:
                    wall.append(w1 - w0)
                    cpu.append(c1 - c0)
                    step_wall.append(time.perf_counter() - w1)
                    step_cpu.append(time.thread_time() - c1)
        out[name] = summary(wall, cpu)
    out["env_step"] = summary(step_wall, step_cpu)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (1: steadiest on a shared 2-core VM)")
    parser.add_argument("--episodes", type=int, nargs="+", default=[2048, 128, 256], help="evaluation scenario counts")
    parser.add_argument("--eval-seed", type=int, default=12345, help="the presets' train.eval_seed")
    parser.add_argument("--cost-envs", type=int, default=256, help="E of the per-slot cost")
    parser.add_argument("--repeats", type=int, default=2, help="timed episodes per policy")
    parser.add_argument("--overrides", nargs="*", default=["env=s_curve"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    result: dict = {"threads": args.threads, "cpu": platform.processor() or platform.machine(),
                    "torch": torch.__version__, "overrides": args.overrides, "quality": {}}
    print(f"{'E':>5} {'policy':>15} {'mean err m':>11} {'median m':>9} {'CRLB m':>8} {'reward sum':>11} "
          f"{'viol':>6} {'fail':>6}")
    for episodes in args.episodes:
        q = quality(args.overrides, episodes, args.eval_seed)
        result["quality"][str(episodes)] = q
        for name, m in q.items():
            print(f"{episodes:>5} {name:>15} {m['error_m']:>11.2f} {m['error_median_m']:>9.2f} {m['crlb_m']:>8.2f} "
                  f"{m['reward_sum']:>11.1f} {m['violation_rate']:>6.3f} {m['failure_rate']:>6.3f}")
    c = cost(args.overrides, args.cost_envs, args.repeats)
    result["cost_ms"] = {str(args.cost_envs): c}
    unit = c["env_step"]["cpu_median_ms"]
    print(f"\nper-slot cost at E={args.cost_envs}, {args.threads} thread(s)")
    print(f"{'policy':>15} {'wall min ms':>12} {'wall median ms':>15} {'CPU median ms':>14} {'CPU / env step':>15}")
    for name, t in c.items():
        print(f"{name:>15} {t['min_ms']:>12.2f} {t['median_ms']:>15.2f} {t['cpu_median_ms']:>14.2f} "
              f"{t['cpu_median_ms'] / unit:>15.2f}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
