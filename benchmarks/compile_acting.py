"""``torch.compile`` on the acting path (issue 10, item 3): is the compiled greedy head faster?

Builds VDN at E = 4096 (s_curve), compiles its ``MaskedGreedyHead.forward`` (``dynamic=False``),
checks that the compiled and eager heads choose the same actions, and prints the compile time and the
median ms per call of both, interleaved (30 rounds, one thread by default).

Run: ``python benchmarks/compile_acting.py [--threads 1] [--envs 4096] [--algo vdn]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from uavtrack_rl.algorithms import build_algorithm
from uavtrack_rl.config import to_structured
from uavtrack_rl.envs import compose_config, make_env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--envs", type=int, default=4096)
    parser.add_argument("--algo", default="vdn")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cfg = to_structured(compose_config(["recipe=paper", f"algo={args.algo}", f"num_envs={args.envs}", "env=s_curve"]))
    env = make_env(cfg, num_envs=args.envs, seed=0)
    head = build_algorithm(env, cfg.algo, total_frames=10**6).policy[0].module  # MaskedGreedyHead
    td = env.reset()
    obs, mask = td["agents", "observation"], td["agents", "action_mask"]
    start = time.perf_counter()
    compiled = torch.compile(head.forward, dynamic=False)
    with torch.no_grad():
        first = compiled(obs, mask)
        compile_s = time.perf_counter() - start
        same = torch.equal(first[0], head(obs, mask)[0])
        times: dict[str, list[float]] = {"eager": [], "compiled": []}
        for _ in range(30):
            for name, call in (("eager", head), ("compiled", compiled)):
                t = time.perf_counter()
                call(obs, mask)
                times[name].append(time.perf_counter() - t)
    med = {k: 1e3 * statistics.median(v) for k, v in times.items()}
    print(f"{args.algo}, E = {args.envs}, {args.threads} thread(s): compile {compile_s:.1f} s, same actions {same}, "
          f"eager {med['eager']:.2f} ms, compiled {med['compiled']:.2f} ms per call")


if __name__ == "__main__":
    main()
