"""Training throughput per method: seconds per gradient update at batch 512, env frames/s.

Run: ``python benchmarks/train_throughput.py [--threads 2] [--updates 50]``. Every method runs in
the same process on the same machine, on the same replay data shape. Prints a table, then (last
line) one JSON object ``{"zdrl": {"s_per_update": ..., "frames_per_s": ...}, "vdn": {...}, ...}``.
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

from uavtrack_rl.algorithms import build_algorithm
from uavtrack_rl.config import to_structured
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.training.trainer import BUFFER_KEYS

METHODS = ("zdrl", "vdn", "qmix", "idqn", "qtran")


def bench(method: str, updates: int, batch_size: int, num_envs: int, batches: int) -> dict[str, float]:
    cfg = to_structured(compose_config([f"algo={method}", f"num_envs={num_envs}"]))
    torch.manual_seed(0)
    env = make_env(cfg, num_envs=num_envs, seed=0)
    algo = build_algorithm(env, cfg.algo, total_frames=10**6)
    optim = torch.optim.Adam(algo.loss.parameters(), lr=cfg.algo.lr, fused=True)  # as the trainer
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(20_000), sampler=RandomSampler(), batch_size=batch_size)
    frames_per_batch = num_envs * 10
    collector = Collector(env, algo.exploration_policy, frames_per_batch=frames_per_batch,
                          total_frames=frames_per_batch * (batches + 1), auto_register_policy_transforms=False)
    collect_times = []
    start = time.perf_counter()
    for i, data in enumerate(collector):
        if i:  # the first batch warms up
            collect_times.append(time.perf_counter() - start)
        buffer.extend(data.reshape(-1).select(*BUFFER_KEYS))
        start = time.perf_counter()
    collector.shutdown()
    update_times = []
    for i in range(updates + 5):
        t0 = time.perf_counter()
        batch = buffer.sample()
        if algo.prepare_batch is not None:
            batch = algo.prepare_batch(batch)
        loss = algo.loss(batch)["loss"]
        optim.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(algo.loss.parameters(), cfg.algo.grad_clip_norm)
        optim.step()
        if i >= 5:
            update_times.append(time.perf_counter() - t0)
    update_times.sort()
    return {"s_per_update": update_times[len(update_times) // 2],
            "frames_per_s": frames_per_batch * len(collect_times) / sum(collect_times)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--updates", type=int, default=50)
    parser.add_argument("--batch-size", type=int, default=512)
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--batches", type=int, default=3, help="collector batches timed per method")
    parser.add_argument("--methods", nargs="+", default=list(METHODS))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    results = {}
    print(f"{'method':>7} {'ms/update':>10} {'env frames/s':>13}")
    for method in args.methods:
        r = bench(method, args.updates, args.batch_size, args.num_envs, args.batches)
        results[method] = r
        print(f"{method:>7} {1e3 * r['s_per_update']:>10.2f} {r['frames_per_s']:>13,.0f}")
    if "zdrl" in results and "vdn" in results:
        print(f"ZD-RL / VDN time per update: {results['zdrl']['s_per_update'] / results['vdn']['s_per_update']:.2f}")
    if "zdrl" in results and "qtran" in results:  # paper Table IV: 0.0079 / 0.0090 = 0.88
        print(f"QTRAN / ZD-RL time per update: "
              f"{results['qtran']['s_per_update'] / results['zdrl']['s_per_update']:.2f} (paper 0.88)")
    print(json.dumps(results))


if __name__ == "__main__":
    main()
