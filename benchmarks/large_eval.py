"""Trained runs and the references on a large fresh evaluation set, with paired intervals (docs/results.md).

A small evaluation set cannot rank policies whose mean errors differ by a few metres: the mean is a
heavy tail, and over 12 disjoint sets of 128 scenarios pursuit's mean error ranges 21-48 m and the
planner / pursuit ratio 0.55-1.23 (``--spread``); a run's own set is 2,048 scenarios in the quick
preset and 256 in the paper preset. This
command evaluates every run's greedy policy, random, pursuit and the planner on ``--episodes`` fresh
scenarios (``--seed``; the same starts and noise for every policy, as the trainer's evaluation), and
gives each policy's mean error with a 95 % bootstrap interval over scenarios and its ratio to
pursuit's with a paired interval (the same resampled scenarios for both). Runs may differ in their
``env.obs`` options (which change no random draw). Runs are grouped by their
parent directory and their name without its seed suffix (``row/zdrl_s0`` -> ``row/zdrl``; one
configuration, several seeds): the group's mean and range over seeds.

Beside random, pursuit and the planner it evaluates the best open-loop fixed-move policy
(:class:`~uavtrack_rl.algorithms.FixedMovePolicy`: the active UAV's move at full power and one
move shared by the passive UAVs, ``n_moves ** 2`` pairs), chosen on ``--selection-episodes``
training scenarios (``--selection-seed``, not the evaluation's) and judged on the large set.

``--merge FILE`` continues an earlier result (its last line, the same scenarios): the runs it holds
are kept as they are, only the others are evaluated, and the groups cover both (a study whose runs
finish on different machines; the references are evaluated again, identically, and a fixed-move
reference this call does not select, ``--selection-episodes 0``, is kept from the file).

``--agreement`` adds each run's share of UAV decisions that equal the planner's in the states its
own greedy policy visits (``algo.teacher=planner``'s imitation, or any run's). Run:
``python benchmarks/large_eval.py RUN_DIR... [--episodes 8192] [--seed 777] [--spread] [--agreement]``.
Prints a table, then (last line) one JSON object.
"""

from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from dataclasses import replace
from pathlib import Path
from statistics import mean

import torch

from uavtrack_rl.algorithms import FixedMovePolicy, build_algorithm
from uavtrack_rl.algorithms.configs import method_config
from uavtrack_rl.envs import make_env
from uavtrack_rl.evaluate import load_policy_factory
from uavtrack_rl.training.evaluation import evaluate, fixed_move_errors
from uavtrack_rl.training.sweep import REFERENCE_NAMES


def scenario_errors(policy, env, seed: int, agreement: bool = False):
    """``(E,)`` each scenario's mean error over its slots (greedy, the env re-seeded with ``seed``;
    torch's global generator too, for the random policy, as the trainer runs its references), and
    a dict of the median error over all slots, the mean CRLB and the mean sum of rewards per
    episode (Fig. 12's measure); ``agreement`` adds to it
    ``planner_agreement`` ``(A,)``, the share of each UAV's decisions that equal the planner's in
    the same state (the planner asked on every state the policy visited)."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        metrics, rollout = evaluate(policy, env, seed)
    errors = rollout.get(("next", "error_m")).squeeze(-1).double().mean(-1)
    extra = {"error_median_m": metrics["error_median_m"], "crlb_m": metrics["crlb_m"],
             "reward_sum": metrics["reward_sum"]}
    if agreement:
        planner, action = reference("planner", env), ("agents", "action")
        same = [(planner(rollout[:, t].clone(False)).get(action) == rollout[:, t].get(action)).double().mean(0)
                for t in range(rollout.shape[1])]
        extra["planner_agreement"] = torch.stack(same).mean(0).tolist()
    return errors, extra


def bootstrap(per_scenario: torch.Tensor, baseline: torch.Tensor | None, resamples: int = 2000,
              level: float = 0.95) -> tuple[float, float, float]:
    """The mean over scenarios (or its ratio to ``baseline``'s, paired) and its bootstrap interval."""
    g = torch.Generator().manual_seed(0)
    idx = torch.randint(len(per_scenario), (resamples, len(per_scenario)), generator=g)
    stat = per_scenario[idx].mean(-1)
    point = per_scenario.mean()
    if baseline is not None:
        stat, point = stat / baseline[idx].mean(-1), point / baseline.mean()
    lo, hi = torch.quantile(stat, torch.tensor([(1 - level) / 2, (1 + level) / 2], dtype=stat.dtype))
    return point.item(), lo.item(), hi.item()


def group_of(run: str) -> str:
    """``a/b/row/zdrl_s0`` -> ``row/zdrl``; ``a/config/s0`` -> ``config``: one configuration's seeds."""
    path = Path(run)
    method = re.sub(r"_?s\d+$", "", path.name)
    return f"{path.parent.name}/{method}" if method else path.parent.name


def reference(name: str, env):
    """A reference policy as the trainer's and the evaluation command's references are built."""
    return build_algorithm(env, method_config(name), 0).policy


def spread_of_small_sets(cfg, sets: int = 12, size: int = 128) -> None:
    """Pursuit's and the planner's mean error on ``sets`` disjoint sets of ``size`` scenarios."""
    rows = []
    for k in range(sets):
        env = make_env(cfg, num_envs=size, seed=1000 + k)
        p = scenario_errors(reference("pursuit", env), env, 1000 + k)[0].mean().item()
        q = scenario_errors(reference("planner", env), env, 1000 + k)[0].mean().item()
        rows.append((p, q, q / p))
    print(f"{sets} sets of {size} scenarios: pursuit {min(r[0] for r in rows):.1f}-{max(r[0] for r in rows):.1f} m, "
          f"planner {min(r[1] for r in rows):.1f}-{max(r[1] for r in rows):.1f} m, planner / pursuit "
          f"{min(r[2] for r in rows):.2f}-{max(r[2] for r in rows):.2f} (mean {mean(r[2] for r in rows):.2f})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", help="run directories (each holding checkpoint.pt)")
    parser.add_argument("--episodes", type=int, default=8192)
    parser.add_argument("--seed", type=int, default=777)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--selection-episodes", type=int, default=256,
                        help="training scenarios the fixed-move pair is chosen on (0: no fixed-move reference)")
    parser.add_argument("--selection-seed", type=int, default=4242)
    parser.add_argument("--spread", action="store_true", help="also the references on 12 sets of 128 scenarios")
    parser.add_argument("--agreement", action="store_true",
                        help="also each run's share of UAV decisions equal to the planner's on its own states")
    parser.add_argument("--merge", type=Path, help="an earlier result (JSON) whose runs are kept, not evaluated again")
    args = parser.parse_args()
    earlier = json.loads(args.merge.read_text()) if args.merge and args.merge.exists() else None
    if earlier is not None and (earlier["episodes"], earlier["seed"]) != (args.episodes, args.seed):
        raise SystemExit(f"--merge {args.merge}: its scenarios ({earlier['episodes']}, seed {earlier['seed']}) "
                         f"are not --episodes {args.episodes} --seed {args.seed}")
    torch.set_num_threads(args.threads)
    cfg, _ = load_policy_factory(args.runs[0])
    env = make_env(cfg, num_envs=args.episodes, seed=args.seed)
    if args.spread:
        spread_of_small_sets(cfg)
    errors = {name: scenario_errors(reference(name, env), env, args.seed) for name in REFERENCE_NAMES}
    pursuit = errors["pursuit"][0]
    result: dict = {"episodes": args.episodes, "seed": args.seed, "policies": {}}
    if args.selection_episodes:
        table = fixed_move_errors(make_env(cfg, num_envs=args.selection_episodes, seed=args.selection_seed),
                                  args.selection_seed)
        active, passive = divmod(int(table.argmin()), table.shape[1])
        name = f"fixed_move ({active}, {passive})"
        errors[name] = scenario_errors(FixedMovePolicy(env, active, passive), env, args.seed)
        result["fixed_move"] = {"active_move": active, "passive_move": passive,
                                "selection_error_m": table.min().item(), "selection_range_m":
                                [table.min().item(), table.max().item()], "selection_episodes": args.selection_episodes}
        print(f"fixed moves on {args.selection_episodes} training scenarios (seed {args.selection_seed}): "
              f"{table.min():.2f}-{table.max():.2f} m over {table.numel()} pairs; best (active {active}, "
              f"passive {passive})")
    print(f"{args.episodes} scenarios (seed {args.seed}); mean error (m) [95 % interval], ratio to pursuit [paired]")

    def report(name: str, per_scenario: torch.Tensor, extra: dict) -> float:
        m, lo, hi = bootstrap(per_scenario, None)
        r, rlo, rhi = bootstrap(per_scenario, pursuit)
        result["policies"][name] = {"error_m": m, "ci": [lo, hi], "over_pursuit": r, "over_pursuit_ci": [rlo, rhi],
                                    **extra}
        show(name, result["policies"][name])
        return m

    def show(name: str, entry: dict, note: str = "") -> None:
        (lo, hi), (rlo, rhi) = entry["ci"], entry["over_pursuit_ci"]
        print(f"{name:48s} {entry['error_m']:6.2f} [{lo:6.2f}, {hi:6.2f}]   {entry['over_pursuit']:5.3f} "
              f"[{rlo:5.3f}, {rhi:5.3f}]   median {entry['error_median_m']:.2f}, CRLB {entry['crlb_m']:.2f}{note}",
              flush=True)

    for name, (per_scenario, extra) in errors.items():
        report(name, per_scenario, extra)
    if earlier is not None and "fixed_move" in earlier:
        result.setdefault("fixed_move", earlier["fixed_move"])
    groups: dict[str, list[float]] = defaultdict(list)
    for name, kept in (earlier or {}).get("policies", {}).items():
        is_run = group_of(name) in earlier.get("groups", {})
        if is_run or name not in result["policies"]:  # a run, or a reference not evaluated here (the fixed move)
            result["policies"][name] = kept
            show(name, kept, f" (kept from {args.merge})")
        if is_run:
            groups[group_of(name)].append(kept["error_m"])
    envs = {repr(cfg.env.obs): env}  # the observation options change no draw: the same scenarios and noise
    for run in args.runs:
        if run in result["policies"]:
            continue
        run_cfg, policy_for = load_policy_factory(run)
        if replace(run_cfg.env, obs=cfg.env.obs) != cfg.env or run_cfg.channel != cfg.channel:
            raise SystemExit(f"{run}: its scenario differs from {args.runs[0]}'s (beyond env.obs); "
                             "evaluate them separately")
        key = repr(run_cfg.env.obs)
        if key not in envs:
            envs[key] = make_env(run_cfg, num_envs=args.episodes, seed=args.seed)
        run_env = envs[key]
        per_scenario, extra = scenario_errors(policy_for(run_env), run_env, args.seed, agreement=args.agreement)
        groups[group_of(run)].append(report(run, per_scenario, extra))
        if args.agreement:
            same = extra["planner_agreement"]
            print(f"{'':48s} planner's decisions taken: active {same[0]:.3f}, passive "
                  f"{sum(same[1:]) / len(same[1:]):.3f} (chance about {1 / run_env.n_moves:.3f})", flush=True)
    for group, values in groups.items():
        line = f"{group}: mean over {len(values)} seeds {mean(values):.2f} m ({min(values):.2f}-{max(values):.2f})"
        line += f", {mean(values) / pursuit.mean().item():.3f} x pursuit"
        result.setdefault("groups", {})[group] = {"mean": mean(values), "min": min(values), "max": max(values)}
        print(line)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
