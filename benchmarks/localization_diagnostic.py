"""Positioning error against the physical limit, per BS estimator and policy (docs/model.md §6.5).

Run: ``python benchmarks/localization_diagnostic.py [--env s_curve] [--envs 512]
[--policies random pursuit] [--estimators tswls tswls_gn3 ml tracking] [--cost-envs 4096]
[--overrides env.localization.ml_max_steps=2 ...]`` (the overrides apply to every estimator).

For every policy x estimator it evaluates ``--envs`` scenarios of ``--env`` for the episode's 30
slots (greedy evaluation, ``--seed``: the same starts and noise for every estimator; the flight
differs because the policies react to the estimate), records what the BS received every slot, and
prints (see `uavtrack_rl.localization.diagnostics.localization_report`):

1. the error table: mean, median, mean per-slot CRLB, mean error / mean CRLB, quantiles of
   error / CRLB, outlier slots (error > 5 x CRLB) and flagged slots with their shares of the summed
   error, and the mean posterior CRLB (``tracking`` only);
2. where the outliers come from (flagged, second minimum, better fit missed; TSWLS stage 1 or the
   previous estimate already an outlier; outlier rate by geometry condition, range and fallback
   age);
3. the env step's cost at ``--cost-envs`` scenarios per estimator, measured in one process with the
   estimators interleaved (medians; the ratio to ``tswls`` is the figure to compare: this machine's
   absolute timings drift by 20 % and more).

The last line is one JSON object with every figure.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import torch

from uavtrack_rl.algorithms.scripted import PursuitPolicy, RandomPolicy
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.localization.diagnostics import SlotRecord, fallback_age, localization_report
from uavtrack_rl.training.evaluation import evaluate

ESTIMATORS = {
    "tswls": ["localization=tswls"],
    "tswls_gn3": ["localization=tswls", "env.localization.refine_steps=3"],
    "ml": ["localization=ml"],
    "tracking": ["localization=tracking"],
}
POLICIES = {"random": RandomPolicy, "pursuit": PursuitPolicy}
try:  # the CRLB planner reference, where this checkout has it (docs/methods.md §5)
    from uavtrack_rl.algorithms import PlannerPolicy

    POLICIES["planner"] = PlannerPolicy
except ImportError:
    pass


class _BSRecorder:
    """Records the inputs of every call of the env's BS estimator (``UAVTrackingEnv._localize``)."""

    def __init__(self, env):
        self.calls: list[tuple[torch.Tensor, ...]] = []
        inner = env._localize

        def localize(active, passive, range_sums, bs_variance, previous, target):
            if previous is not None:  # steps only: the reset slot is not evaluated
                self.calls.append((active, passive, range_sums, bs_variance, previous))
            return inner(active, passive, range_sums, bs_variance, previous, target)

        env._localize = localize

    def slots(self, rollout) -> SlotRecord:
        """`SlotRecord` of an ``(E, V)`` evaluation rollout, slots flattened scenario-major."""
        nxt = rollout.get("next")
        stacked = [torch.stack(x, dim=1) for x in zip(*self.calls)]  # (E, V, ...)
        failed = nxt.get("localization_failed").squeeze(-1)

        def flat(x):
            return x.reshape(-1, *x.shape[2:])

        return SlotRecord(*(flat(x) for x in stacked), estimate=flat(nxt.get("estimate")), failed=flat(failed),
                          fallback_age=flat(fallback_age(failed)), target=flat(nxt.get("target_position")),
                          crlb=flat(nxt.get("crlb_m").squeeze(-1)))


def _overrides(env_name: str, estimator: str, extra: list[str]) -> list[str]:
    return [f"env={env_name}", *ESTIMATORS[estimator], *extra]


def diagnose(env_name: str, estimator: str, policy: str, num_envs: int, seed: int, extra: list[str]) -> dict:
    env = make_env(compose_config(["recipe=paper", *_overrides(env_name, estimator, extra)]), num_envs=num_envs, seed=0)
    recorder = _BSRecorder(env)
    torch.manual_seed(seed)  # the random policy draws from the global generator
    _, rollout = evaluate(POLICIES[policy](env), env, seed=seed)
    report = localization_report(recorder.slots(rollout))
    nxt = rollout.get("next")
    if "pcrlb_m" in nxt.keys():
        report["pcrlb_mean_m"] = nxt.get("pcrlb_m").double().mean().item()
        report["error_over_pcrlb"] = report["error_mean_m"] / report["pcrlb_mean_m"]
    return report


def step_cost(env_name: str, estimators: list[str], num_envs: int, rounds: int, steps: int, extra: list[str]
              ) -> dict[str, dict[str, float]]:
    """Median wall and CPU (this thread's) ms of one ``env.step`` (TorchRL wrapper included) per
    estimator, the estimators interleaved. On a loaded machine the CPU time is the steadier
    figure: the wall time also counts the time slices other processes take."""
    envs = {n: make_env(compose_config(["recipe=paper", *_overrides(env_name, n, extra)]), num_envs=num_envs, seed=0)
            for n in estimators}
    tds = {n: env.reset() for n, env in envs.items()}
    spec = next(iter(envs.values())).full_action_spec["agents", "action"]
    wall: dict[str, list[float]] = {n: [] for n in envs}
    cpu: dict[str, list[float]] = {n: [] for n in envs}
    for r in range(rounds + 1):  # round 0 warms up
        for n, env in envs.items():
            td = tds[n]
            for _ in range(steps):
                td["agents", "action"] = spec.rand()
                start, start_cpu = time.perf_counter(), time.thread_time()
                out = env.step(td)
                if r:
                    wall[n].append(time.perf_counter() - start)
                    cpu[n].append(time.thread_time() - start_cpu)
                td = out["next"]
                if td["done"].any():
                    td = env.reset()
            tds[n] = td

    def median_ms(t: list[float]) -> float:
        return 1e3 * sorted(t)[len(t) // 2]

    return {n: {"wall_ms": median_ms(wall[n]), "cpu_ms": median_ms(cpu[n])} for n in envs}


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="s_curve")
    parser.add_argument("--envs", type=int, default=512, help="evaluation scenarios")
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), choices=list(POLICIES))
    parser.add_argument("--estimators", nargs="+", default=list(ESTIMATORS), choices=list(ESTIMATORS))
    parser.add_argument("--seed", type=int, default=12345, help="evaluation seed (train.eval_seed)")
    parser.add_argument("--cost-envs", type=int, default=4096, help="E of the step-cost measurement; 0: skip")
    parser.add_argument("--cost-rounds", type=int, default=12)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--overrides", nargs="*", default=[], help="Hydra overrides for every estimator")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    result: dict = {"env": args.env, "envs": args.envs, "seed": args.seed, "threads": args.threads,
                    "overrides": args.overrides,
                    "cpu": platform.processor() or platform.machine(), "torch": torch.__version__, "rows": {}}

    print(f"## {args.env}, {args.envs} scenarios x 30 slots, evaluation seed {args.seed}"
          f"{', ' + ' '.join(args.overrides) if args.overrides else ''}\n")
    print("| policy | estimator | mean error (m) | median (m) | mean CRLB (m) | mean error / mean CRLB "
          "| error / CRLB q50 / q90 / q99 | outlier slots (> 5 x CRLB), share of error "
          "| flagged slots, share of error | mean PCRLB (m) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for policy in args.policies:
        for est in args.estimators:
            rep = diagnose(args.env, est, policy, args.envs, args.seed, args.overrides)
            result["rows"][f"{policy}/{est}"] = rep
            pcrlb = f"{rep['pcrlb_mean_m']:.2f}" if "pcrlb_mean_m" in rep else "-"
            print(f"| {policy} | {est} | {rep['error_mean_m']:.2f} | {rep['error_median_m']:.2f} "
                  f"| {rep['crlb_mean_m']:.2f} | **{rep['error_over_crlb']:.3f}** "
                  f"| {rep['ratio_q50']:.2f} / {rep['ratio_q90']:.2f} / {rep['ratio_q99']:.1f} "
                  f"| {_pct(rep['outliers']['slots'])}, {_pct(rep['outliers']['error_share'])} "
                  f"| {_pct(rep['flagged']['slots'])}, {_pct(rep['flagged']['error_share'])} | {pcrlb} |")

    print("\n### Where the outliers come from (shares of the outlier slots)\n")
    print("| policy | estimator | flagged | second minimum | better fit missed | TSWLS stage 1 already an outlier "
          "| previous estimate already an outlier "
          "| minimum nearest the truth is an outlier | outlier rate by stage-1 condition "
          f"({', '.join(b['bin'] for b in next(iter(result['rows'].values()))['by_condition'])}) "
          f"| by mean range ({', '.join(b['bin'] for b in next(iter(result['rows'].values()))['by_range'])}) "
          "| error share by fallback age (0, 1, 2, >= 3) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for key, rep in result["rows"].items():
        policy, est = key.split("/")
        src = rep["sources"]
        rates = " / ".join(_pct(b["outlier_rate"]) for b in rep["by_condition"])
        ranges = " / ".join(_pct(b["outlier_rate"]) for b in rep["by_range"])
        ages = " / ".join(_pct(b["error_share"]) for b in rep["by_fallback_age"])
        print(f"| {policy} | {est} | {_pct(src['flagged'])} | {_pct(src['second_minimum'])} | {_pct(src['better_fit_missed'])} "
              f"| {_pct(src['stage1_already_outlier'])} | {_pct(src['previous_already_outlier'])} "
              f"| {_pct(src['truth_minimum_is_outlier'])} "
              f"| {rates} | {ranges} | {ages} |")

    if args.cost_envs:
        cost = step_cost(args.env, args.estimators, args.cost_envs, args.cost_rounds, steps=3, extra=args.overrides)
        result["step_cost"] = cost
        base = cost.get("tswls")
        print(f"\n### Env step at E = {args.cost_envs} ({args.threads} thread(s), median of "
              f"{3 * args.cost_rounds} steps per estimator, interleaved)\n")
        print("| estimator | wall ms per step | / tswls | CPU ms per step | / tswls |")
        print("|---|---|---|---|---|")
        for n, c in cost.items():
            ratios = (f"{c['wall_ms'] / base['wall_ms']:.2f}", f"{c['cpu_ms'] / base['cpu_ms']:.2f}") if base else ("-", "-")
            print(f"| {n} | {c['wall_ms']:.2f} | {ratios[0]} | {c['cpu_ms']:.2f} | {ratios[1]} |")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
