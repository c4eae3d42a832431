"""The action gap the paper's reward holds, against its noise (issue 8: why the learners plateau).

From the same states (pursuit flies every scenario for ``--t0`` slots), the env is copied (all its
state, its noise generator included) and each branch takes one first joint action, then pursuit
flies to the episode's end. Per scenario, the branch's discounted return ``G`` (the paper's reward,
``gamma`` = ``algo.gamma``) is measured twice: with the same noise draws as the other branches
(common random numbers: the paired difference is the action's effect) and with fresh noise (the
spread a learner sees: ``sigma`` = the std of ``G`` over the noise at a fixed state and action).
First joint actions: pursuit's own, the planner's, one UAV's pursuit action replaced by a uniform
random allowed one (each UAV in turn), and every UAV random.

Reported per branch: the mean return difference to pursuit's first action ``Delta`` (+ = better),
its standard error over scenarios, the noise std ``sigma`` of one return, and ``(2 sigma /
Delta)^2``: how many independent returns from one state it takes to rank that first action against
pursuit's at two standard errors, which is what a TD learner's regression averages over.

Run: ``python benchmarks/action_gap.py [--envs 1024] [--t0 10] [--overrides ...]``.
Prints a table, then (last line) one JSON object.
"""

from __future__ import annotations

import argparse
import copy
import json

import torch

from uavtrack_rl.algorithms.scripted import PlannerPolicy, PursuitPolicy
from uavtrack_rl.config import to_structured
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.training.runtime import keep_freed_memory

ACTION = ("agents", "action")


def branch_return(env, td, policy, first_action: torch.Tensor, gamma: float, noise_seed: int | None):
    """Discounted return per scenario ``(E,)`` of ``first_action`` then ``policy`` to the episode's end,
    on copies of ``env``, ``td`` and ``policy``; ``noise_seed`` reseeds the copy's generator."""
    env, td, policy = copy.deepcopy(env), td.clone(), copy.deepcopy(policy)
    if noise_seed is not None:
        env._rng.manual_seed(noise_seed)
    total = torch.zeros(env.num_envs)
    discount, alive = 1.0, torch.ones(env.num_envs, dtype=torch.bool)
    td.set(ACTION, first_action.clone())
    while True:
        td = env.step(td)
        nxt = td.get("next")
        total += discount * nxt.get("reward").squeeze(-1) * alive
        alive &= ~nxt.get("done").squeeze(-1)
        if not alive.any():
            return total
        discount *= gamma
        td = policy(env.step_mdp(td))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--t0", type=int, default=10, help="slots flown by pursuit before the branch")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--overrides", nargs="*", default=["env=s_curve"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    keep_freed_memory()
    cfg = to_structured(compose_config(["recipe=paper", *args.overrides]))
    torch.manual_seed(args.seed)
    env = make_env(cfg, num_envs=args.envs, seed=args.seed)
    pursuit, planner = PursuitPolicy(env), PlannerPolicy(env, passes=cfg.algo.passes)
    spec = env.full_action_spec[ACTION]
    td = pursuit(env.reset())
    for _ in range(args.t0):  # pursuit flies to the branch point
        td = pursuit(env.step_mdp(env.step(td)))
    gamma = cfg.algo.gamma
    base = td.get(ACTION).clone()
    firsts = {"pursuit": base, "planner": planner(td.clone()).get(ACTION).clone()}
    draw = spec.rand()
    for m in range(env.n_agents):
        one = base.clone()
        one[:, m] = draw[:, m]
        firsts[f"uav{m} random"] = one
    firsts["all random"] = draw
    same = {name: branch_return(env, td, pursuit, a, gamma, None) for name, a in firsts.items()}
    fresh = {name: branch_return(env, td, pursuit, a, gamma, 10_000 + i) for i, (name, a) in enumerate(firsts.items())}
    sigma_noise = ((same["pursuit"] - fresh["pursuit"]).std() / 2 ** 0.5).item()  # one return's noise std
    print(f"E = {args.envs}, branch at slot {args.t0} of {cfg.env.episode_slots}, gamma {gamma}; "
          f"pursuit's return from there: mean {same['pursuit'].mean():.1f}, noise std of one return "
          f"{sigma_noise:.1f}, std over scenarios {same['pursuit'].std():.1f}")
    print(f"{'first joint action':>20} {'Delta (+ better)':>17} {'s.e.':>7} {'sigma':>7} {'(2 sigma/Delta)^2':>18}")
    result = {"envs": args.envs, "t0": args.t0, "gamma": gamma, "sigma_pursuit": sigma_noise, "branches": {}}
    for name in firsts:
        diff = same[name] - same["pursuit"]
        sigma = ((same[name] - fresh[name]).std() / 2 ** 0.5).item()
        delta, se = diff.mean().item(), (diff.std() / len(diff) ** 0.5).item()
        need = (2 * sigma / abs(delta)) ** 2 if name != "pursuit" and delta != 0 else float("nan")
        result["branches"][name] = {"delta": delta, "se": se, "sigma": sigma, "returns_needed": need}
        print(f"{name:>20} {delta:>17.2f} {se:>7.2f} {sigma:>7.1f} {need:>18,.0f}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
