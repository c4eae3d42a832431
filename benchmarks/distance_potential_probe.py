"""Probe (issue 8), not an option of the package: ZD-RL trained with potential-based shaping on the
UAVs' mean distance to the BS's estimate, ``Phi(s) = -kappa mean_m ||estimate - u_m||`` (m), read
from the observation (``env.obs.include_estimate=true``, columns 6-8, scaled by 1e-3), added to the
paper's reward before the library's own ``learning_rewards``. It leaves the optimal policy unchanged
(Ng et al. 1999) and the evaluation is the paper's.

Run: ``python benchmarks/distance_potential_probe.py KAPPA OUT_DIR [overrides ...]``, e.g.
``python benchmarks/distance_potential_probe.py 2 runs/probe algo=zdrl train.updates_per_batch=128
env.obs.include_teammates=true``.
"""
from __future__ import annotations

import sys

import torch

import uavtrack_rl.training.loops as loops
from uavtrack_rl.envs import compose_config
from uavtrack_rl.training import Trainer

REWARD_KEYS = (("next", "reward"), ("next", "agents", "reward"))


def main() -> None:
    kappa, out, overrides = float(sys.argv[1]), sys.argv[2], sys.argv[3:]
    library_rewards = loops.learning_rewards

    def shaped(td, algo_cfg):
        def phi(obs):  # -kappa x the UAVs' mean distance to the estimate (m), (*B, 1)
            return -kappa * obs[..., 6:9].norm(dim=-1).mean(-1, keepdim=True) / 1e-3

        alive = 1.0 - td.get(("next", "terminated")).float()
        bonus = algo_cfg.gamma * alive * phi(td.get(("next", "agents", "observation"))) \
            - phi(td.get(("agents", "observation")))
        for key in REWARD_KEYS:
            if key in td.keys(True):
                reward = td.get(key)
                td.set(key, reward + (bonus if reward.dim() == bonus.dim() else bonus.unsqueeze(-2)))
        return library_rewards(td, algo_cfg)

    loops.learning_rewards = shaped  # the off-policy loop looks it up at call time
    torch.set_num_threads(1)
    cfg = compose_config(["recipe=paper", "env=s_curve", "env.obs.include_estimate=true", "train.threads=1", "train.progress=false",
                          *overrides])
    results = Trainer(cfg, out).train()

    def fmt(e):
        return f"{e['error_m']:.1f}/{e['error_median_m']:.1f}/{e['crlb_m']:.1f}"

    print(out, "mean/median/CRLB (m) per evaluation", [round(x["error_m"], 1) for x in results["history"]],
          "final", fmt(results["eval"]), "| references", {k: fmt(v) for k, v in results["reference"].items()})


if __name__ == "__main__":
    main()
