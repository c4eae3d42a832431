"""Wall time of ``train.num_seeds=K`` against one seed, whole commands (docs/performance.md).

Runs ``python train.py algo=METHOD env=s_curve recipe=paper preset=PRESET train.threads=THREADS
train.num_seeds=K`` and the same with ``train.num_seeds=1`` as subprocesses, alternated (pair ``i``
runs K first when ``i`` is even, 1 first when odd), each in a fresh run directory, and prints per
method the median wall time of each over the pairs, the median of the pairs' ratios, the ratio
per seed (ratio / K: what one seed costs in the K-seed process against a single run) and the
median update time per iteration (Table IV's unit) of the single run and, per seed, of the K-seed one.

    python benchmarks/num_seeds_wall.py                        # ZD-RL and VDN, K = 5, 3 pairs
    python benchmarks/num_seeds_wall.py --methods zdrl --ks 5 10 --pairs 5
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def wall(method: str, k: int, preset: str, threads: int, out: Path) -> tuple[float, float]:
    """The command's wall time (s) and its runs' mean update time per iteration (ms, ``results.json``)."""
    cmd = [sys.executable, str(ROOT / "train.py"), f"algo={method}", "env=s_curve", "recipe=paper",
           f"preset={preset}", f"train.threads={threads}", f"train.num_seeds={k}", "train.progress=false",
           f"hydra.run.dir={out}"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    seconds = time.perf_counter() - t0
    runs = sorted(out.glob("seed*/results.json")) or [out / "results.json"]
    per_iteration = [json.loads(p.read_text())["time_per_iteration_s"] * 1e3 for p in runs]
    return seconds, statistics.mean(per_iteration)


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
                times: dict[int, list[tuple[float, float]]] = {1: [], k: []}
                for pair in range(args.pairs):
                    for n in (k, 1) if pair % 2 == 0 else (1, k):
                        times[n].append(wall(method, n, args.preset, args.threads, Path(tmp) / f"{method}_{n}_{pair}"))
                one, many = ([w for w, _ in times[n]] for n in (1, k))
                ratios = [m / o for m, o in zip(many, one)]
                rows.append((method, k, statistics.median(one), statistics.median(many), statistics.median(ratios),
                             statistics.median(u for _, u in times[1]), statistics.median(u for _, u in times[k])))
                print(f"{method} K={k}: 1 seed {[round(x, 1) for x in one]} s, {k} seeds {[round(x, 1) for x in many]} s",
                      flush=True)
    print(f"\npreset={args.preset}, train.threads={args.threads}, medians over {args.pairs} alternated pairs")
    print("update ms/it: each run's update time per iteration (results.json); K seeds: the mean over its seeds")
    print(f"{'method':8s} {'K':>3s} {'1 seed (s)':>11s} {'K seeds (s)':>12s} {'ratio':>6s} {'per seed':>9s} "
          f"{'update ms/it, 1':>16s} {'K':>6s}")
    for method, k, one, many, ratio, it_one, it_many in rows:
        print(f"{method:8s} {k:3d} {one:11.1f} {many:12.1f} {ratio:6.2f} {ratio / k:9.2f} {it_one:16.2f} {it_many:6.2f}")


if __name__ == "__main__":
    main()
