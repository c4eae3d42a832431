"""What a trained value-based policy has learned: greedy-action diversity and ReLU activity (docs/results.md).

Loads ``RUN_DIR/checkpoint.pt`` (``weights_only``), rolls the greedy policy out on the run's own
evaluation scenarios (``train.eval_episodes`` x V slots, ``train.eval_seed``) and prints, per UAV:

- the number of distinct greedy actions over all visited states and the share of the most common
  one (a constant-action policy: 1 and 1.0);
- the last hidden layer's ReLU activity: the fraction of units active in at least one state and the
  mean fraction active per state. When the two are equal every unit is on in every state or in none,
  i.e. over the visited states the network is an affine function of the observation;
- for the methods whose joint value is the UAVs' values summed (VDN; ZD-RL with the paper's sum
  mixer, the quantile means) or each UAV's own (IDQN: their mean), the joint value of the greedy
  actions against the discounted return the episode then realised (``algo.gamma``, scaled by
  ``algo.reward_scale`` as the learner saw it; the sum ends with the episode: its missing tail weighs gamma^(V - t) at slot t),
  at slots 0 and V/2: their means over scenarios and their correlation across scenarios.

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
    observations, actions, values, rewards = [], [], [], []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(cfg.env.episode_slots):
            td = algo.policy(td)
            observations.append(td["agents", "observation"].clone())
            actions.append(td["agents", "action"].clone())
            values.append(td["agents", "chosen_action_value"][..., 0].clone())  # (E, A)
            step, td = env.step_and_maybe_reset(td)
            rewards.append(step["next", "reward"][..., 0].clone())  # (E,) the team's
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
    joint = {"vdn": lambda v: v.sum(-1), "idqn": lambda v: v.mean(-1)}
    if cfg.algo.name == "zdrl" and algo.loss.mixer_network_params.is_empty():  # the sum mixer
        joint["zdrl"] = joint["vdn"]
    if cfg.algo.name not in joint:
        return
    r, returns, acc = torch.stack(rewards), [], 0.0
    for t in reversed(range(r.shape[0])):
        acc = r[t] + cfg.algo.gamma * acc
        returns.append(acc)
    realized = torch.stack(returns[::-1]) * cfg.algo.reward_scale  # (V, E)
    predicted = joint[cfg.algo.name](torch.stack(values))  # (V, E)
    for t in (0, r.shape[0] // 2):
        corr = torch.corrcoef(torch.stack([predicted[t], realized[t]]))[0, 1].item()
        print(f"slot {t}: joint value of the greedy actions {predicted[t].mean().item():9.1f}, discounted return "
              f"realised {realized[t].mean().item():9.1f}, correlation across scenarios {corr:.2f}")


if __name__ == "__main__":
    main()
