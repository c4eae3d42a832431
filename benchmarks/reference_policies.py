"""Reference policies (ALGORITHMS.md 5): what they reach and what one slot of each costs.

Run: ``python benchmarks/reference_policies.py [--threads 1] [--episodes 128 256] [--cost-envs 256]``.

Prints two tables, then (last line) one JSON object with the figures:

1. mean / median positioning error, mean CRLB, reward sum per episode, violation and failure rates
   of ``random``, ``pursuit``, ``planner`` and ``planner`` with ``oracle`` on the evaluation
   scenarios (``evaluate`` with ``--eval-seed``, as every run's ``reference/*``) for each
   ``--episodes`` count;
2. milliseconds of one policy call (the decision, not the env step) at E = ``--cost-envs``, the
   minimum and the median over every slot of ``--repeats`` episodes, and the env step beside them
   as the unit: on a shared machine compare the ratios, not the absolute times.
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
    env = make_env(compose_config(overrides), num_envs=episodes, seed=eval_seed)
    out = {}
    for name, make in POLICIES.items():
        with torch.random.fork_rng():  # as Trainer.reference_policies: the same random actions
            torch.manual_seed(eval_seed)
            out[name], _ = evaluate(make(env), env, eval_seed)
    return out


def cost(overrides: list[str], num_envs: int, repeats: int) -> dict[str, dict[str, float]]:
    """Milliseconds per call of each policy and of ``env.step`` (min and median over slots)."""
    env = make_env(compose_config(overrides), num_envs=num_envs, seed=0)
    out = {}
    step_times = []
    for name, make in POLICIES.items():
        policy = make(env)
        times = []
        for ep in range(repeats + 1):  # the first episode warms up
            td = env.reset()
            for _ in range(env.cfg.episode_slots):
                start = time.perf_counter()
                td = policy(td)
                mid = time.perf_counter()
                td = env.step(td)["next"]
                if ep:
                    times.append(mid - start)
                    step_times.append(time.perf_counter() - mid)
        times.sort()
        out[name] = {"min_ms": 1e3 * times[0], "median_ms": 1e3 * times[len(times) // 2]}
    step_times.sort()
    out["env_step"] = {"min_ms": 1e3 * step_times[0], "median_ms": 1e3 * step_times[len(step_times) // 2]}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (1: steadiest on a shared 2-core VM)")
    parser.add_argument("--episodes", type=int, nargs="+", default=[128, 256], help="evaluation scenario counts")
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
    unit = c["env_step"]["min_ms"]
    print(f"\nper-slot cost at E={args.cost_envs}, {args.threads} thread(s)")
    print(f"{'policy':>15} {'min ms':>8} {'median ms':>10} {'min / env step':>15}")
    for name, t in c.items():
        print(f"{name:>15} {t['min_ms']:>8.2f} {t['median_ms']:>10.2f} {t['min_ms'] / unit:>15.2f}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
