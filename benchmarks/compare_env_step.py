"""Env step of this checkout against another one, in one process: time and bit-identity.

Checks an optimisation of the env step (issue 10): the other checkout's ``uavtrack_rl`` package is
copied under another name (``uavtrack_rl_other``) into a temporary directory and imported beside
this one; both envs are built from the same config and seed, stepped alternately with the same
actions (which of the two steps first alternates), and every output is compared bit for bit
(``torch.equal``) at each step. Alternating
makes a shared machine's load hit both alike.

Run (e.g. against main)::

    git -C /path/to/repo worktree add /tmp/main-checkout main   # or: git archive main | tar -x -C /tmp/main-checkout
    python benchmarks/compare_env_step.py --other /tmp/main-checkout [--threads 1] [--num-envs 4096]

Prints medians of wall time and of the thread's CPU time per step (the latter with ``--threads 1``),
the bare TSWLS solve timed alongside, and the ratios; then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf

import uavtrack_rl
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.localization import tswls
from uavtrack_rl.training.runtime import keep_freed_memory

OTHER = "uavtrack_rl_other"


def import_other(checkout: Path, workdir: Path):
    """``checkout``'s ``uavtrack_rl`` imported as :data:`OTHER` (sources copied, imports renamed)."""
    target = workdir / OTHER
    shutil.copytree(checkout / "uavtrack_rl", target)
    pattern = re.compile(r"\buavtrack_rl\b")
    for path in target.rglob("*.py"):
        path.write_text(pattern.sub(OTHER, path.read_text()))
    sys.path.insert(0, str(workdir))
    import importlib

    return importlib.import_module(f"{OTHER}.envs")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--other", type=Path, required=True, help="a checkout of this repository (e.g. main)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--num-envs", type=int, default=4096)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--overrides", nargs="*", default=["env=s_curve"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    keep_freed_memory()  # as the trainer (train.malloc_tuning) and the other benchmarks
    with tempfile.TemporaryDirectory() as workdir:
        other_envs = import_other(args.other.resolve(), Path(workdir))
        # one composed config, handed to both as plain data (each validates it with its own schema)
        cfg = OmegaConf.create(OmegaConf.to_container(compose_config(["recipe=paper", *args.overrides])))
        envs = {"other": other_envs.make_env(cfg, num_envs=args.num_envs, seed=0),
                "this": make_env(cfg, num_envs=args.num_envs, seed=0)}
        tds = {name: env.reset() for name, env in envs.items()}
        spec = envs["this"].full_action_spec["agents", "action"]
        env = envs["this"]
        pos, target = env._uav_pos, env._current_target()
        d0 = (target - pos[:, 0]).norm(dim=-1, keepdim=True)
        dm = (pos[:, 1:] - target.unsqueeze(1)).norm(dim=-1)
        variance = env.cfg.noise.k_ref * (d0 + dm) ** 2
        sums = d0 + dm + variance.sqrt() * torch.randn_like(dm)
        wall = {"other": [], "this": [], "tswls": []}
        cpu = {"other": [], "this": [], "tswls": []}
        compared = 0
        for i in range(args.steps + 5):
            action = spec.rand()
            order = list(envs) if i % 2 else list(envs)[::-1]  # alternate who goes first: no position bias
            calls = [(name, lambda name=name: envs[name].step(tds[name].set(("agents", "action"), action)))
                     for name in order]
            calls.append(("tswls", lambda: tswls(pos[:, 0], pos[:, 1:], sums, variance)))
            outs = {}
            for name, call in calls:
                start, start_cpu = time.perf_counter(), time.thread_time()
                outs[name] = call()
                if i >= 5:
                    wall[name].append(time.perf_counter() - start)
                    cpu[name].append(time.thread_time() - start_cpu)
            nexts = {name: outs[name]["next"] for name in envs}
            for key in nexts["this"].keys(True, True):
                if not torch.equal(nexts["this"][key], nexts["other"][key]):
                    raise AssertionError(f"step {i}: {key} differs between the checkouts")
            compared += 1
            done = (i + 1) % env.cfg.episode_slots == 0
            tds = {name: (envs[name].reset() if done else nexts[name]) for name in envs}
    med = {k: 1e3 * statistics.median(v) for k, v in wall.items()}
    med_cpu = {k: 1e3 * statistics.median(v) for k, v in cpu.items()}
    result = {"num_envs": args.num_envs, "threads": args.threads, "steps_compared_bit_identical": compared,
              "wall_ms": med, "cpu_ms": med_cpu, "loadavg": os.getloadavg()[0],
              "this": str(Path(uavtrack_rl.__file__).parent.parent), "other": str(args.other)}
    print(f"E={args.num_envs}, {args.threads} thread(s), {compared} steps with bit-identical outputs")
    print(f"{'':>8} {'wall ms':>9} {'CPU ms':>9}")
    for name in ("other", "this", "tswls"):
        print(f"{name:>8} {med[name]:>9.3f} {med_cpu[name]:>9.3f}")
    for clock, m in (("wall", med), ("CPU", med_cpu)):
        print(f"{clock}: this / other = {m['this'] / m['other']:.3f}; step / TSWLS: other "
              f"{m['other'] / m['tswls']:.2f}x, this {m['this'] / m['tswls']:.2f}x")
    print(f"load average (1 min): {result['loadavg']:.1f}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
