"""Training throughput per method: collection rates beside the update time, in one run (docs/performance.md).

For every method and every scenario count E, in one process on one machine:

- **bare env**: ``step_and_maybe_reset`` with fixed pre-drawn (allowed) actions, no policy;
- **greedy + env**: the greedy policy (evaluation's) under ``torch.no_grad()`` and
  ``ExplorationType.DETERMINISTIC``, then the env step;
- **eps-greedy + env**: the exploration policy (the collector's) at a fixed epsilon (0.5), under
  ``ExplorationType.RANDOM``;
- **collector**: TorchRL's ``Collector`` with the exploration policy (the trainer's path, its
  bookkeeping included), frames per second over whole batches of ``E x 10`` frames;
- **ms/update**: one gradient update at batch 512 (buffer sampling, loss, backward, grad-norm clip,
  fused Adam), as the trainer does it; every method's updates are timed in rotation with the others'
  (``--updates`` rounds), so that drift hits all alike.

The three loops are timed in rotation (``--rounds``) and the median rate is reported, so that a
shared machine's drift hits every column alike. ``--reference`` adds TorchRL's ``EGreedyModule``
in place of the project's exploration and, for ZD-RL, the greedy action from the full ``U x N``
quantile head: the library's pieces as they are, measured in the same process.

Run: ``python benchmarks/train_throughput.py [--threads 2] [--sizes 256 4096] [--reference]``.
Prints a table, the issue's bars, then (last line) one JSON object with every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from typing import Callable

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import EGreedyModule, QValueModule

from uavtrack_rl.algorithms import build_algorithm
from uavtrack_rl.config import to_structured
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.modules import MaskedQuantileMean
from uavtrack_rl.objectives import total_loss
from uavtrack_rl.training.loops import learning_rewards, replay_rows

METHODS = ("zdrl", "vdn", "qmix", "idqn", "qtran")
ACTION, MASK = ("agents", "action"), ("agents", "action_mask")


def collection_rate(env, policy: Callable | None, steps: int, mode: ExplorationType) -> float:
    """Scenario-steps per second of ``steps`` calls of policy + ``step_and_maybe_reset``."""
    spec = env.full_action_spec[ACTION]
    actions = [spec.rand() for _ in range(8)]  # allowed actions, drawn before the clock starts
    td = env.reset()
    with torch.no_grad(), set_exploration_type(mode):
        for i in range(2 + steps):  # two steps warm up
            if i == 2:
                start = time.perf_counter()
            if policy is None:
                td.set(ACTION, actions[i % len(actions)])
            else:
                td = policy(td)
            _, td = env.step_and_maybe_reset(td)
    return steps * env.num_envs / (time.perf_counter() - start)


def collector_rate(env, policy, batches: int) -> float:
    frames_per_batch = env.num_envs * 10
    collector = Collector(env, policy, frames_per_batch=frames_per_batch,
                          total_frames=frames_per_batch * (batches + 1), auto_register_policy_transforms=False)
    elapsed, start = 0.0, time.perf_counter()
    for i, _ in enumerate(collector):
        if i:  # the first batch warms up
            elapsed += time.perf_counter() - start
        start = time.perf_counter()
    collector.shutdown()
    return frames_per_batch * batches / elapsed


def _one_batch(algo, env, batch_size: int):
    """One collector batch ``(E, T)`` of the method's exploration policy, at least 2 minibatches."""
    frames = max(2 * batch_size, env.num_envs * 10)
    collector = Collector(env, algo.exploration_policy, frames_per_batch=frames, total_frames=frames,
                          auto_register_policy_transforms=False)
    data = next(iter(collector))
    collector.shutdown()
    return data


def _update_stepper(algo, cfg, next_batch: Callable) -> Callable[[], float]:
    """One timed gradient update per call: ``next_batch()`` + loss + backward + clip + fused Adam (as
    the trainer); returns its seconds."""
    optim = torch.optim.Adam(algo.loss.parameters(), lr=cfg.algo.lr, fused=True)

    def step() -> float:
        t0 = time.perf_counter()
        out = algo.loss(next_batch())
        loss = total_loss(out)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(algo.loss.parameters(), cfg.algo.grad_clip_norm)
        optim.step()
        return time.perf_counter() - t0

    return step


def interleaved_medians(steppers: dict[str, Callable[[], float]], updates: int) -> dict[str, float]:
    """Median seconds per update of every method, the methods' updates taken in rotation (five
    warm-up rounds first), so that the machine's drift hits every method alike."""
    for _ in range(5):
        for step in steppers.values():
            step()
    times: dict[str, list[float]] = {name: [] for name in steppers}
    for _ in range(updates):
        for name, step in steppers.items():
            times[name].append(step())
    return {name: statistics.median(values) for name, values in times.items()}


def update_stepper(algo, cfg, env, batch_size: int) -> Callable[[], float]:
    """A timed gradient update on replay data collected by the method's policy."""
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(20_000), sampler=RandomSampler(),
                                    batch_size=batch_size)
    buffer.extend(replay_rows(_one_batch(algo, env, batch_size)))  # as the trainer stores it

    def sample():
        batch = buffer.sample()
        return batch if algo.prepare_batch is None else algo.prepare_batch(batch)

    return _update_stepper(algo, cfg, sample)


def ppo_update_stepper(algo, cfg, env, batch_size: int) -> Callable[[], float]:
    """A timed MAPPO / IPPO gradient step (a ``batch_size`` minibatch of ``ClipPPOLoss``) on a batch
    the actor collected, after the on-policy loop's reward transform and GAE."""
    data = learning_rewards(algo.prepare_batch(_one_batch(algo, env, batch_size)), cfg.algo)
    with torch.no_grad():
        algo.loss.value_estimator(data, params=algo.loss.critic_network_params,
                                  target_params=algo.loss.target_critic_network_params)
    flat = data.reshape(-1)
    return _update_stepper(algo, cfg, lambda: flat[torch.randint(flat.shape[0], (batch_size,))])


def reference_policies(algo, method: str, eps: float) -> dict[str, Callable]:
    """The pre-issue-10 acting paths on the same parameters: the full head (for ZD-RL the ``U x N``
    quantiles, then their masked mean) + TorchRL's ``QValueModule``, and TorchRL's ``EGreedyModule``."""
    net = algo.policy[0].module.net  # the network MaskedGreedyHead acts with
    obs = ("agents", "observation")
    if method == "zdrl":
        values = TensorDictSequential(
            TensorDictModule(net, in_keys=[obs], out_keys=[("agents", "action_quantiles")]),
            TensorDictModule(MaskedQuantileMean(), in_keys=[("agents", "action_quantiles"), MASK],
                             out_keys=[("agents", "action_value")]))
    else:
        values = TensorDictModule(net, in_keys=[obs], out_keys=[("agents", "action_value")])
    explore = algo.exploration
    greedy = TensorDictSequential(values, QValueModule(action_value_key=("agents", "action_value"),
                                                       action_mask_key=MASK, spec=explore.spec.clone(),
                                                       out_keys=[ACTION, ("agents", "action_value"),
                                                                 ("agents", "chosen_action_value")],
                                                       action_space="categorical"))
    egreedy = EGreedyModule(explore.spec.clone(), eps, eps, action_key=ACTION, action_mask_key=MASK)
    return {"greedy_ref": greedy, "eps_ref": TensorDictSequential(greedy, egreedy)}


def bench(method: str, num_envs: int, args) -> dict[str, float]:
    cfg = to_structured(compose_config(["recipe=paper", f"algo={method}", f"num_envs={num_envs}", *args.overrides]))
    torch.manual_seed(0)
    env = make_env(cfg, num_envs=num_envs, seed=0)
    algo = build_algorithm(env, cfg.algo, total_frames=10**6)
    algo.exploration.eps.fill_(args.eps)
    loops = {"bare": (None, ExplorationType.RANDOM),
             "greedy": (algo.policy, ExplorationType.DETERMINISTIC),
             "eps_greedy": (algo.exploration_policy, ExplorationType.RANDOM)}
    if args.reference:
        ref = reference_policies(algo, method, args.eps)
        loops["greedy_ref"] = (ref["greedy_ref"], ExplorationType.DETERMINISTIC)
        loops["eps_ref"] = (ref["eps_ref"], ExplorationType.RANDOM)
    steps = max(args.min_steps, args.scenario_steps // num_envs)
    rates: dict[str, list[float]] = {name: [] for name in loops}
    for _ in range(args.rounds):
        for name, (policy, mode) in loops.items():
            rates[name].append(collection_rate(env, policy, steps, mode))
    out = {name: statistics.median(values) for name, values in rates.items()}
    out.update({f"{name}_range": [min(values), max(values)] for name, values in rates.items()})
    out["collector"] = collector_rate(env, algo.exploration_policy, args.batches)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (CI machine: 2)")
    parser.add_argument("--methods", nargs="+", default=list(METHODS))
    parser.add_argument("--ppo-methods", nargs="*", default=["mappo"], help="on-policy methods (update time)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[256, 4096], help="scenario counts E")
    parser.add_argument("--eps", type=float, default=0.5, help="epsilon of the exploration policy")
    parser.add_argument("--scenario-steps", type=int, default=40_960,
                        help="scenario-steps per timed loop (E=256: 160 env steps)")
    parser.add_argument("--min-steps", type=int, default=20,
                        help="env steps per timed loop at least (E=4096: 20; with 10, one method's rounds spread 170k-312k steps/s)")
    parser.add_argument("--rounds", type=int, default=5, help="rotations of the timed loops (median)")
    parser.add_argument("--batches", type=int, default=2, help="collector batches timed per method and E")
    parser.add_argument("--updates", type=int, default=50)
    parser.add_argument("--batch-size", type=int, default=512)
    parser.add_argument("--reference", action="store_true",
                        help="also time TorchRL's EGreedyModule and ZD-RL's full-head greedy action")
    parser.add_argument("--overrides", nargs="*", default=["env=s_curve"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    result: dict = {"threads": args.threads, "cpu": platform.processor() or platform.machine(),
                    "torch": torch.__version__, "eps": args.eps, "loadavg_start": os.getloadavg()[0],
                    "methods": {}}
    head = f"{'method':>6} {'E':>5} {'bare env':>10} {'greedy+env':>11} {'eps+env':>10} {'eps/bare':>8} {'collector':>10}"
    if args.reference:
        head += f" {'greedy ref':>11} {'eps ref':>10}"
    print(head + f" {'ms/update':>9}   (scenario-steps/s; eps = {args.eps})")
    def stepper_of(method: str) -> Callable[[], float]:
        cfg = to_structured(compose_config(["recipe=paper", f"algo={method}", *args.overrides]))
        torch.manual_seed(0)
        env = make_env(cfg, num_envs=256, seed=0)
        algo = build_algorithm(env, cfg.algo, total_frames=10**6)
        make = ppo_update_stepper if algo.on_policy else update_stepper
        return make(algo, cfg, env, args.batch_size)

    rates = {method: {str(e): bench(method, e, args) for e in args.sizes} for method in args.methods}
    s_update = interleaved_medians({m: stepper_of(m) for m in [*args.methods, *args.ppo_methods]}, args.updates)
    for method, per_e in rates.items():
        result["methods"][method] = {"by_num_envs": per_e, "s_per_update": s_update[method]}
        for e, r in per_e.items():
            line = (f"{method:>6} {e:>5} {r['bare']:>10,.0f} {r['greedy']:>11,.0f} {r['eps_greedy']:>10,.0f}"
                    f" {r['eps_greedy'] / r['bare']:>8.2f} {r['collector']:>10,.0f}")
            if args.reference:
                line += f" {r['greedy_ref']:>11,.0f} {r['eps_ref']:>10,.0f}"
            print(line + f" {1e3 * s_update[method]:>9.2f}", flush=True)
    for method in args.ppo_methods:  # on-policy: no epsilon-greedy collection to time, the update only
        result["methods"][method] = {"by_num_envs": {}, "s_per_update": s_update[method]}
        print(f"{method:>6} {'':>5} {'(on-policy: update only)':>53} {1e3 * s_update[method]:>9.2f}", flush=True)
    result["loadavg_end"] = os.getloadavg()[0]
    methods = result["methods"]
    for method, paper in (("qtran", 0.0079 / 0.0090), ("mappo", 0.0147 / 0.0090)):  # Table IV ratios
        if method in methods and "zdrl" in methods:
            ratio = methods[method]["s_per_update"] / methods["zdrl"]["s_per_update"]
            print(f"{method} / ZD-RL time per update: {ratio:.2f} (paper {paper:.2f})")
    print(f"load average (1 min) at start {result['loadavg_start']:.1f}, at end {result['loadavg_end']:.1f}")
    bars = {}
    for method, m in methods.items():
        for e, r in m["by_num_envs"].items():
            bars[f"{method} E={e}: eps-greedy >= 0.5 x bare env"] = r["eps_greedy"] / r["bare"] >= 0.5
    if "zdrl" in methods and "vdn" in methods:
        for e in methods["zdrl"]["by_num_envs"]:
            z, v = methods["zdrl"]["by_num_envs"][e]["greedy"], methods["vdn"]["by_num_envs"][e]["greedy"]
            bars[f"E={e}: ZD-RL greedy >= VDN greedy ({z / v:.2f}x)"] = z >= v
        ratio = methods["zdrl"]["s_per_update"] / methods["vdn"]["s_per_update"]
        result["zdrl_over_vdn_update"] = ratio
        bars[f"ZD-RL update <= 1.0 x VDN's ({ratio:.2f}x)"] = ratio <= 1.0
    for bar, ok in bars.items():
        print(f"  [{'ok' if ok else 'MISSED'}] {bar}")
    result["bars"] = bars
    print(json.dumps(result))


if __name__ == "__main__":
    main()
