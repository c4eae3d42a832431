"""Environment throughput: scenario-steps per second, and env step vs bare TSWLS solve.

The step/TSWLS ratio (the project's bar: at most 3x at E = 4096, docs/performance.md) alternates one env step and one
bare solve, so the machine's load hits both alike, and reports wall-clock medians and, with
``--threads 1``, the thread's CPU time (which a shared machine's preemption does not inflate).

Run: ``python benchmarks/env_throughput.py [--threads 2] [--sizes 1 256 4096 16384]``.
Prints a table, then (last line) one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import torch

from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.localization import tswls


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def time_env_step(num_envs: int, device: str, episodes: int, overrides: list[str]) -> float:
    """Median seconds of one ``env.step`` (TorchRL wrapper included) over ``episodes`` x V slots."""
    env = make_env(compose_config(["recipe=paper", *overrides]), num_envs=num_envs, device=device, seed=0)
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


def tswls_inputs(env):
    """The bare TSWLS problem of the env's current geometry: ``(u_0, u_m, r_m, sigma_m^2)``."""
    pos, target = env._uav_pos, env._current_target()
    d0 = (target - pos[:, 0]).norm(dim=-1, keepdim=True)
    dm = (pos[:, 1:] - target.unsqueeze(1)).norm(dim=-1)
    variance = env.cfg.noise.k_ref * (d0 + dm) ** 2
    sums = d0 + dm + variance.sqrt() * torch.randn_like(dm)
    return pos[:, 0], pos[:, 1:], sums, variance


def step_over_tswls(num_envs: int, device: str, steps: int, overrides: list[str]) -> dict[str, float]:
    """Env step (TorchRL wrapper included) against the bare TSWLS solve, timed alternately.

    One env step, then one TSWLS solve, ``steps`` times, so that a shared machine's load hits
    both alike; medians of wall time and, on CPU with one thread, of the thread's CPU time, which
    does not count the time the thread spends descheduled (with more threads it would miss the
    helpers' share).
    """
    env = make_env(compose_config(["recipe=paper", *overrides]), num_envs=num_envs, device=device, seed=0)
    spec = env.full_action_spec["agents", "action"]
    td = env.reset()
    args = tswls_inputs(env)
    wall = {"step": [], "tswls": []}
    cpu = {"step": [], "tswls": []}
    for i in range(steps + 5):
        td["agents", "action"] = spec.rand()
        for name, call in (("step", lambda: env.step(td)), ("tswls", lambda: tswls(*args))):
            _sync(device)
            start, start_cpu = time.perf_counter(), time.thread_time()
            out = call()
            _sync(device)
            if i >= 5:
                wall[name].append(time.perf_counter() - start)
                cpu[name].append(time.thread_time() - start_cpu)
            if name == "step":
                td = out["next"] if (i + 1) % env.cfg.episode_slots else env.reset()
    med = {k: statistics.median(v) for k, v in wall.items()}
    out = {"step_ms": 1e3 * med["step"], "tswls_ms": 1e3 * med["tswls"], "ratio": med["step"] / med["tswls"]}
    if device == "cpu" and torch.get_num_threads() == 1:
        med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
        out.update(step_cpu_ms=1e3 * med_cpu["step"], tswls_cpu_ms=1e3 * med_cpu["tswls"],
                   ratio_cpu=med_cpu["step"] / med_cpu["tswls"])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (CI machine: 2)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 256, 4096, 16384])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--ratio-steps", type=int, default=200, help="alternated step/TSWLS pairs at E=4096")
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
        r = step_over_tswls(ref, device, args.ratio_steps, args.overrides)
        result.setdefault("step_over_tswls", {})[device] = r["ratio"]
        result.setdefault("tswls_ms", {})[device] = r["tswls_ms"]
        result.setdefault("step_ms", {})[device] = r["step_ms"]
        line = (f"{device}: E={ref} env step {r['step_ms']:.3f} ms / bare TSWLS {r['tswls_ms']:.3f} ms"
                f" = {r['ratio']:.2f}x (wall-clock medians, alternated)")
        if "ratio_cpu" in r:
            result.setdefault("step_over_tswls_cpu", {})[device] = r["ratio_cpu"]
            line += (f"; thread CPU time {r['step_cpu_ms']:.3f} / {r['tswls_cpu_ms']:.3f} ms"
                     f" = {r['ratio_cpu']:.2f}x")
        print(line)
    result["loadavg"] = os.getloadavg()[0]
    print(f"load average (1 min): {result['loadavg']:.1f}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
