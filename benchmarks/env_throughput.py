"""Environment throughput: scenario-steps per second, and env step vs bare TSWLS solve.

Run: ``python benchmarks/env_throughput.py [--threads 2] [--sizes 1 256 4096 16384]``.
Prints a table, then (last line) one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import torch

from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.localization import tswls


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def time_env_step(num_envs: int, device: str, episodes: int, overrides: list[str]) -> float:
    """Median seconds of one ``env.step`` (TorchRL wrapper included) over ``episodes`` x V slots."""
    env = make_env(compose_config(overrides), num_envs=num_envs, device=device, seed=0)
    spec = env.full_action_spec["agents", "action"]
    times = []
    for ep in range(episodes + 1):  # the first episode warms up
        td = env.reset()
        for _ in range(env.cfg.episode_slots):
            td["agents", "action"] = spec.rand()
            _sync(device)
            start = time.perf_counter()
            out = env.step(td)
            _sync(device)
            if ep:
                times.append(time.perf_counter() - start)
            td = out["next"]
    times.sort()
    return times[len(times) // 2]


def time_tswls(num_envs: int, device: str, repeats: int, overrides: list[str]) -> float:
    """Median seconds of one bare batched TSWLS solve on the env's own start geometries."""
    env = make_env(compose_config(overrides), num_envs=num_envs, device=device, seed=0)
    env.reset()
    pos, target = env._uav_pos, env._current_target()
    d0 = (target - pos[:, 0]).norm(dim=-1, keepdim=True)
    dm = (pos[:, 1:] - target.unsqueeze(1)).norm(dim=-1)
    variance = env.cfg.noise.k_ref * (d0 + dm) ** 2
    sums = d0 + dm + variance.sqrt() * torch.randn_like(dm)
    times = []
    for i in range(repeats + 5):
        _sync(device)
        start = time.perf_counter()
        tswls(pos[:, 0], pos[:, 1:], sums, variance)
        _sync(device)
        if i >= 5:
            times.append(time.perf_counter() - start)
    times.sort()
    return times[len(times) // 2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (CI machine: 2)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 256, 4096, 16384])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--overrides", nargs="*", default=["env=s_curve"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    result: dict = {"threads": args.threads, "cpu": platform.processor() or platform.machine(),
                    "torch": torch.__version__, "steps_per_s": {}}
    print(f"{'device':>6} {'E':>6} {'step ms':>9} {'scenario-steps/s':>17}")
    for device in devices:
        result["steps_per_s"][device] = {}
        for e in args.sizes:
            t = time_env_step(e, device, args.episodes, args.overrides)
            result["steps_per_s"][device][str(e)] = e / t
            print(f"{device:>6} {e:>6} {1e3 * t:>9.3f} {e / t:>17,.0f}")
    ref = 4096
    for device in devices:
        t_step = time_env_step(ref, device, args.episodes, args.overrides)
        t_solve = time_tswls(ref, device, 50, args.overrides)
        result.setdefault("step_over_tswls", {})[device] = t_step / t_solve
        result.setdefault("tswls_ms", {})[device] = 1e3 * t_solve
        print(f"{device}: E={ref} env step {1e3 * t_step:.3f} ms / bare TSWLS {1e3 * t_solve:.3f} ms"
              f" = {t_step / t_solve:.2f}x")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
