"""Wall time of ``train.num_seeds=K`` against one seed, whole commands (docs/performance.md).

Runs ``python train.py algo=METHOD env=s_curve recipe=paper preset=PRESET train.threads=THREADS
train.num_seeds=K`` and the same with ``train.num_seeds=1`` as subprocesses, alternated (pair ``i``
runs K first when ``i`` is even, 1 first when odd), each in a fresh run directory, and prints per
method the median wall time of each over the pairs, the median of the pairs' ratios and the ratio
per seed (ratio / K: what one seed costs in the K-seed process against a single run).

    python benchmarks/num_seeds_wall.py                        # ZD-RL and VDN, K = 5, 3 pairs
    python benchmarks/num_seeds_wall.py --methods zdrl --ks 5 10 --pairs 5
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def wall(method: str, k: int, preset: str, threads: int, out: Path) -> float:
    cmd = [sys.executable, str(ROOT / "train.py"), f"algo={method}", "env=s_curve", "recipe=paper",
           f"preset={preset}", f"train.threads={threads}", f"train.num_seeds={k}", "train.progress=false",
           f"hydra.run.dir={out}"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--methods", nargs="+", default=["zdrl", "vdn"])
    parser.add_argument("--ks", nargs="+", type=int, default=[5])
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for method in args.methods:
            for k in args.ks:
                one, many = [], []
                for pair in range(args.pairs):
                    order = (k, 1) if pair % 2 == 0 else (1, k)
                    for n in order:
                        seconds = wall(method, n, args.preset, args.threads, Path(tmp) / f"{method}_{n}_{pair}")
                        (many if n == k else one).append(seconds)
                ratios = [m / o for m, o in zip(many, one)]
                rows.append((method, k, statistics.median(one), statistics.median(many), statistics.median(ratios)))
                print(f"{method} K={k}: 1 seed {[round(x, 1) for x in one]} s, {k} seeds {[round(x, 1) for x in many]} s",
                      flush=True)
    print(f"\npreset={args.preset}, train.threads={args.threads}, medians over {args.pairs} alternated pairs")
    print(f"{'method':8s} {'K':>3s} {'1 seed (s)':>11s} {'K seeds (s)':>12s} {'ratio':>6s} {'per seed':>9s}")
    for method, k, one, many, ratio in rows:
        print(f"{method:8s} {k:3d} {one:11.1f} {many:12.1f} {ratio:6.2f} {ratio / k:9.2f}")


if __name__ == "__main__":
    main()
