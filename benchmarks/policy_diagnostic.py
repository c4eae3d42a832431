"""What a trained value-based policy has learned: greedy-action diversity and ReLU activity (docs/results.md).

Loads ``RUN_DIR/checkpoint.pt`` (``weights_only``), rolls the greedy policy out on the run's own
evaluation scenarios (``train.eval_episodes`` x V slots, ``train.eval_seed``) and prints, per UAV:

- the number of distinct greedy actions over all visited states and the share of the most common
  one (a constant-action policy: 1 and 1.0);
- the last hidden layer's ReLU activity: the fraction of units active in at least one state and the
  mean fraction active per state. When the two are equal every unit is on in every state or in none,
  i.e. over the visited states the network is an affine function of the observation.

Run: ``python benchmarks/policy_diagnostic.py RUN_DIR``.
"""

from __future__ import annotations

import argparse

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from uavtrack_rl.algorithms import build_algorithm
from uavtrack_rl.config import to_structured
from uavtrack_rl.envs import make_env
from uavtrack_rl.training.trainer import read_checkpoint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir")
    args = parser.parse_args()
    state = read_checkpoint(args.run_dir, key="RUN_DIR")
    cfg = to_structured(state["config"])
    env = make_env(cfg, num_envs=cfg.train.eval_episodes, seed=cfg.train.eval_seed)
    algo = build_algorithm(env, cfg.algo, cfg.train.total_frames)
    algo.loss.load_state_dict(state["loss"])
    net = algo.policy[0].module.net  # MaskedGreedyHead's network: hidden() and linear_head()
    td = env.reset()
    observations, actions = [], []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(cfg.env.episode_slots):
            td = algo.policy(td)
            observations.append(td["agents", "observation"].clone())
            actions.append(td["agents", "action"].clone())
            _, td = env.step_and_maybe_reset(td)
        obs = torch.stack(observations)
        hidden, _ = net.hidden(obs.reshape(-1, *obs.shape[-2:]))  # (A, states, H)
    active = (hidden > 0).float()
    ever, per_state = active.amax(1).mean(-1), active.mean((1, 2))
    acts = torch.stack(actions).reshape(-1, obs.shape[-2])
    print(f"{args.run_dir}: {cfg.algo.name}, {acts.shape[0]} states")
    print(f"{'UAV':>4} {'distinct greedy actions':>24} {'top share':>10} {'units ever active':>18} "
          f"{'mean active per state':>22}")
    for m in range(acts.shape[-1]):
        _, counts = acts[:, m].unique(return_counts=True)
        print(f"{m:>4} {len(counts):>24} {counts.max().item() / counts.sum().item():>10.3f} "
              f"{ever[m].item():>18.3f} {per_state[m].item():>22.3f}")


if __name__ == "__main__":
    main()
