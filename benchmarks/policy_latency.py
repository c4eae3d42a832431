"""Decision latency of a trained run's policies on one CPU thread, against the 1 s slot.

    python benchmarks/policy_latency.py RUN_DIR [RUN_DIR ...] [--calls 10000]

For each run (exported on the fly into a temporary directory with :mod:`uavtrack_rl.export`) it
times, over ``--calls`` calls each (after a warm-up), fed observations recorded from the policy's own
greedy flights:

- one UAV (batch 1): the active UAV's decision (its network has the largest head) from its
  observation and mask: torch eager (the exported ``UAVPolicy`` module), TorchScript (the ``.pt``
  file), onnxruntime (the ``.onnx`` file, one ``InferenceSession``);
- the team (batch 5): the five UAVs' decisions of one slot: torch eager is the run's own TorchRL
  policy on a ``(1, 5)`` tensordict (one call for all UAVs, as in training and evaluation);
  TorchScript and onnxruntime call the five per-UAV models in turn (as five companion computers
  would, one after the other here).

It prints p50 and p99 in microseconds, the model sizes in KB (the active UAV's file; the five
files together) and the machine's load average, as a Markdown table (docs/ecosystem.md).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from uavtrack_rl import export  # noqa: E402


def percentiles(fn, calls: int, warmup: int = 200) -> tuple[float, float]:
    """p50 and p99 (microseconds) of ``fn(i)`` over ``calls`` calls after ``warmup``."""
    for i in range(warmup):
        fn(i)
    times = np.empty(calls)
    clock = time.perf_counter_ns
    for i in range(calls):
        t0 = clock()
        fn(i)
        times[i] = clock() - t0
    return float(np.percentile(times, 50)) / 1e3, float(np.percentile(times, 99)) / 1e3


def bench_run(run_dir: Path, calls: int) -> list[dict]:
    import onnxruntime as ort
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    cfg, algo, env = export.load_run(run_dir)
    policies = export.uav_policies(cfg, algo, env)
    out = Path(tempfile.mkdtemp(prefix="policy_latency_"))
    export.export_run(run_dir, out)
    spec = json.loads((out / export.SPEC_FILE).read_text())
    obs, mask = export.recorded_observations(cfg, algo.policy, min(calls, 10_000))
    n_obs = obs.shape[0]
    agents = spec["agents"]
    own = [mask[:, m, : a["n_actions"]].contiguous() for m, a in enumerate(agents)]
    rows_obs = [obs[:, m].contiguous() for m in range(len(agents))]
    options = ort.SessionOptions()
    options.intra_op_num_threads, options.inter_op_num_threads = 1, 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    sessions = [ort.InferenceSession(str(out / a["onnx"]), options, providers=["CPUExecutionProvider"])
                for a in agents]
    scripts = [torch.jit.load(str(out / a["torchscript"])) for a in agents]
    eager = list(policies.values())
    np_obs = [o.numpy() for o in rows_obs]
    np_mask = [m_.numpy() for m_ in own]

    def one(i):  # (1, obs_dim) slices: views, no copies in the timed call
        return i % n_obs, slice(i % n_obs, i % n_obs + 1)

    results = []
    with torch.no_grad():
        def eager_uav(i):
            _, s = one(i)
            eager[0](rows_obs[0][s], own[0][s])

        def script_uav(i):
            _, s = one(i)
            scripts[0](rows_obs[0][s], own[0][s])

        def onnx_uav(i):
            _, s = one(i)
            sessions[0].run(["action"], {"observation": np_obs[0][s], "action_mask": np_mask[0][s]})

        team_td = [TensorDict({"agents": TensorDict({"observation": obs[k:k + 1], "action_mask": mask[k:k + 1]},
                                                    [1, len(agents)])}, [1]) for k in range(min(n_obs, 2_000))]

        def eager_team(i):
            algo.policy(team_td[i % len(team_td)].clone(False))

        def script_team(i):
            _, s = one(i)
            for m, module in enumerate(scripts):
                module(rows_obs[m][s], own[m][s])

        def onnx_team(i):
            _, s = one(i)
            for m, session in enumerate(sessions):
                session.run(["action"], {"observation": np_obs[m][s], "action_mask": np_mask[m][s]})

        onnx_kb = [(out / a["onnx"]).stat().st_size / 1024 for a in agents]
        pt_kb = [(out / a["torchscript"]).stat().st_size / 1024 for a in agents]
        params_kb = sum(p.numel() * 4 for p in eager[0].parameters()) / 1024
        params_team_kb = sum(p.numel() * 4 for e in eager for p in e.parameters()) / 1024
        cases = (("UAV (batch 1)", "torch eager", eager_uav, params_kb),
                 ("UAV (batch 1)", "TorchScript", script_uav, pt_kb[0]),
                 ("UAV (batch 1)", "onnxruntime", onnx_uav, onnx_kb[0]),
                 ("team (batch 5)", "torch eager (TorchRL policy)", eager_team, params_team_kb),
                 ("team (batch 5)", "TorchScript x5", script_team, sum(pt_kb)),
                 ("team (batch 5)", "onnxruntime x5", onnx_team, sum(onnx_kb)))
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            for decision, runtime, fn, size in cases:
                p50, p99 = percentiles(fn, calls)
                results.append({"algo": cfg.algo.name, "decision": decision, "runtime": runtime,
                                "p50_us": p50, "p99_us": p99, "size_kb": size})
    return results


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", type=Path)
    parser.add_argument("--calls", type=int, default=10_000)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    rows = []
    load_before = os.getloadavg()
    for run_dir in args.run_dirs:
        rows += bench_run(run_dir, args.calls)
    load_after = os.getloadavg()
    import onnxruntime as ort

    print(f"torch {torch.__version__}, onnxruntime {ort.__version__}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, 1 thread, {args.calls} calls per row; load average (1 min) "
          f"{load_before[0]:.1f} before, {load_after[0]:.1f} after")
    print("| method | decision | runtime | p50 (us) | p99 (us) | model (KB) | share of the 1 s slot (p99) |")
    print("|---|---|---|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['algo']} | {r['decision']} | {r['runtime']} | {r['p50_us']:.1f} | {r['p99_us']:.1f} | "
              f"{r['size_kb']:.1f} | {r['p99_us'] / 1e6:.1e} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
