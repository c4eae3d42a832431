"""What the teacher's large-margin term costs per gradient update.

ZD-RL and VDN on the default recipe's env (the BS's suggested move in the observation), with
``algo.teacher=none`` and ``planner``: one update at batch 512 as the trainer makes it (buffer
sampling, loss, backward, grad-norm clip, fused Adam; ``train_throughput.update_stepper`` on the
method's own collected batch, teacher labels kept as the trainer keeps them), the settings'
updates taken in rotation (``train_throughput.interleaved_medians``) so that the machine's drift
hits all alike. Three settings: no teacher; the teacher term on a separate pass of the online
network for every action's value (``TeacherMarginLoss(..., action_values=online_action_values(loss))``,
an earlier form: one more forward and backward of the per-UAV nets); and the trainer's
form, which ranks the values the method's own forward computes (one body pass for both terms).

Run: ``python benchmarks/teacher_cost.py [--threads 2] [--updates 100]``.
"""

from __future__ import annotations

import argparse

import torch

from train_throughput import interleaved_medians, update_stepper  # this directory (the script's path)
from uavtrack_rl.algorithms import build_algorithm
from uavtrack_rl.config import to_structured
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.objectives import TeacherMarginLoss, online_action_values

NUM_ENVS, BATCH_SIZE = 512, 512


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--updates", type=int, default=100, help="rotations of the timed updates (median)")
    parser.add_argument("--methods", nargs="+", default=["zdrl", "vdn"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    for method in args.methods:
        steppers = {}
        for setting in ("none", "separate", "shared"):
            torch.manual_seed(0)
            teacher = "none" if setting == "none" else "planner"
            cfg = to_structured(compose_config([f"algo={method}", f"algo.teacher={teacher}",
                                                f"num_envs={NUM_ENVS}", f"train.batch_size={BATCH_SIZE}"]))
            env = make_env(cfg, num_envs=NUM_ENVS, seed=0)
            algo = build_algorithm(env, cfg.algo, 10**6)
            if setting == "separate":
                base = algo.loss.base
                algo.loss = TeacherMarginLoss(base, cfg.algo.teacher_weight, cfg.algo.teacher_margin,
                                              action_values=online_action_values(base))
            steppers[setting] = update_stepper(algo, cfg, env, BATCH_SIZE)
        ms = {name: 1e3 * s for name, s in interleaved_medians(steppers, args.updates).items()}
        print(f"{method} ms per update: no teacher {ms['none']:.2f}, teacher on a separate pass "
              f"{ms['separate']:.2f} (x{ms['separate'] / ms['none']:.2f}), teacher on the shared pass "
              f"{ms['shared']:.2f} (x{ms['shared'] / ms['none']:.2f}); shared / separate "
              f"{ms['shared'] / ms['separate']:.2f}")


if __name__ == "__main__":
    main()
