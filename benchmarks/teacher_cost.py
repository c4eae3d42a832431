"""What the teacher's large-margin term costs per gradient update (issue 10, sixth session).

ZD-RL and VDN on the default recipe's env (the BS's suggested move in the observation), with
``algo.teacher=none`` and ``planner``: one update at batch 512 as the trainer makes it (buffer
sampling, loss, backward, grad-norm clip, fused Adam; ``train_throughput.update_stepper`` on the
method's own collected batch, teacher labels kept as the trainer keeps them), the two settings'
updates taken in rotation (``train_throughput.interleaved_medians``) so that the machine's drift
hits both alike. ``TeacherMarginLoss`` runs the online network a second time for every action's
value, so the difference is about one more forward and backward of the per-UAV nets.

Run: ``python benchmarks/teacher_cost.py [--threads 2] [--updates 100]``.
"""

from __future__ import annotations

import argparse

import torch

from train_throughput import interleaved_medians, update_stepper  # this directory (the script's path)
from uavtrack_rl.algorithms import build_algorithm
from uavtrack_rl.config import to_structured
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.training.runtime import keep_freed_memory

NUM_ENVS, BATCH_SIZE = 512, 512


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--updates", type=int, default=100, help="rotations of the timed updates (median)")
    parser.add_argument("--methods", nargs="+", default=["zdrl", "vdn"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    keep_freed_memory()
    for method in args.methods:
        steppers = {}
        for teacher in ("none", "planner"):
            torch.manual_seed(0)
            cfg = to_structured(compose_config([f"algo={method}", f"algo.teacher={teacher}",
                                                f"num_envs={NUM_ENVS}", f"train.batch_size={BATCH_SIZE}"]))
            env = make_env(cfg, num_envs=NUM_ENVS, seed=0)
            steppers[teacher] = update_stepper(build_algorithm(env, cfg.algo, 10**6), cfg, env, BATCH_SIZE)
        ms = {name: 1e3 * s for name, s in interleaved_medians(steppers, args.updates).items()}
        print(f"{method} ms per update: no teacher {ms['none']:.2f}, teacher {ms['planner']:.2f} "
              f"(+{ms['planner'] - ms['none']:.2f}, x{ms['planner'] / ms['none']:.2f})")


if __name__ == "__main__":
    main()
