"""How well can a per-UAV network copy the planner, and how far does the copy fly? (issue 8)

``algo.teacher=planner`` trains a learner toward the planner's moves. This measures the ceiling of
that route without any RL: the planner flies ``--envs`` scenarios for ``--slots`` slots (a share
``--explore`` of the UAV decisions replaced by random allowed actions, so the states are not only
the planner's), every visited state is labelled with the planner's moves, and five separate MLPs
(one per UAV, ``--width`` x 2 hidden ReLU layers, the learners' own observation: the estimate and
teammates in the body frame) are fitted by cross-entropy for ``--steps`` Adam steps:

- ``--target hard``: to the planner's chosen move;
- ``--target soft``: to ``softmax(-(cost - min cost) / --temperature)`` over the UAV's allowed moves,
  the planner's own cost of each candidate (CRLB + penalty, m) in its last coordinate-descent sweep,
  so near-equivalent moves share the label and the costly ones are marked;
- ``--target regret``: minimise the expected regret ``sum_a pi(a | o) min(cost(a) - min cost, --clip)``
  of the copy's softmax policy under the planner's cost (near-ties cost nothing, large mistakes
  the most).

``--dagger K`` adds K DAgger rounds (Ross et al. 2011): the copy flies (with the same share of
random decisions), the planner labels the states it visits, and the copy is fitted again on all
labels so far: whether the copy's own state distribution is what it lacks.

``--teammate-moves`` (an oracle of coordination, not a deployable policy) adds the other UAVs'
planner moves of the same slot to each UAV's input (one-hot), at training and at evaluation: how
much of the gap is that a decentralised policy cannot know its teammates' simultaneous choices,
which the planner's coordinate descent makes jointly.

Prints the held-out share of decisions equal to the planner's, then the copy's greedy policy
(active UAV at full power, as the planner) beside pursuit and the planner on ``--eval-episodes``
fresh scenarios (seed 777, as ``large_eval.py``). Run:
``python benchmarks/imitation_ceiling.py [--width 64] [--steps 3000] [--target hard|soft|regret] [--dagger K]
[--teammate-moves]``.
"""

from __future__ import annotations

import argparse
import time

import torch
from torch import nn

from uavtrack_rl.algorithms.scripted import PlannerPolicy, PursuitPolicy
from uavtrack_rl.config import evaluation_config, to_structured
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.training.evaluation import evaluate
from uavtrack_rl.training.runtime import keep_freed_memory

OBS = ["env.obs.include_estimate=true", "env.obs.include_teammates=true", "env.obs.frame=body"]
ACTION, OBSERVATION, MASK = ("agents", "action"), ("agents", "observation"), ("agents", "action_mask")


def labelled_states(env, planner: PlannerPolicy, slots: int, explore: float, flier=None):
    """Observations ``(N, A, D)``, the planner's moves ``(N, A)`` and costs ``(N, A, U)`` of the
    states ``flier`` (default: the planner itself) visits with a share ``explore`` of random decisions."""
    obs, moves, costs = [], [], []
    td = env.reset()
    spec = env.full_action_spec[ACTION]
    for _ in range(slots):
        move, cost = planner.plan(td, return_costs=True)
        obs.append(td.get(OBSERVATION).clone())
        moves.append(move.clone())
        costs.append(cost)
        action = planner.to_action(move) if flier is None else flier(td.clone(False)).get(ACTION)
        coin = torch.rand(action.shape) < explore
        td.set(ACTION, torch.where(coin, spec.rand(), action))
        td = env.step_mdp(env.step(td))
    return torch.cat(obs), torch.cat(moves), torch.cat(costs)


def with_teammate_moves(obs: torch.Tensor, moves: torch.Tensor, n_moves: int) -> torch.Tensor:
    """``(N, A, D)`` + the other UAVs' moves one-hot -> ``(N, A, D + (A - 1) U)``."""
    n, a = moves.shape
    onehot = nn.functional.one_hot(moves, n_moves).float()  # (N, A, U)
    others = torch.stack([onehot[:, [j for j in range(a) if j != m]].reshape(n, -1) for m in range(a)], 1)
    return torch.cat([obs, others], -1)


class Copy(nn.Module):
    """Five separate 2-layer MLPs on standardised observations: ``(N, A, D)`` -> move logits ``(N, A, U)``."""

    def __init__(self, obs: torch.Tensor, n_moves: int, width: int):
        super().__init__()
        self.register_buffer("mu", obs.mean(0))
        self.register_buffer("sd", obs.std(0) + 1e-6)
        self.nets = nn.ModuleList(nn.Sequential(nn.Linear(obs.shape[-1], width), nn.ReLU(), nn.Linear(width, width),
                                                nn.ReLU(), nn.Linear(width, n_moves)) for _ in range(obs.shape[1]))

    def forward(self, obs: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
        x = (obs - self.mu) / self.sd
        logits = torch.stack([net(x[:, m]) for m, net in enumerate(self.nets)], 1)
        return logits.masked_fill(~allowed, -1e9)


class CopyPolicy:
    """The copy's greedy move for every UAV, the active UAV at full power (as the planner)."""

    def __init__(self, copy: Copy, planner: PlannerPolicy, teammate_moves: bool = False):
        self.copy, self.planner, self.teammate_moves = copy, planner, teammate_moves

    def __call__(self, td):
        obs = td.get(OBSERVATION)
        if self.teammate_moves:
            obs = with_teammate_moves(obs, self.planner.plan(td), self.planner.n_moves)
        with torch.no_grad():
            move = self.copy(obs, self.planner.allowed_moves(td.get(MASK))).argmax(-1)
        td.set(ACTION, self.planner.to_action(move))
        return td


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", type=int, default=512)
    parser.add_argument("--slots", type=int, default=200)
    parser.add_argument("--explore", type=float, default=0.2)
    parser.add_argument("--width", type=int, default=64)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--target", choices=["hard", "soft", "regret"], default="hard")
    parser.add_argument("--clip", type=float, default=10.0, help="m, the largest regret counted (--target regret)")
    parser.add_argument("--temperature", type=float, default=1.0, help="m of cost (--target soft)")
    parser.add_argument("--teammate-moves", action="store_true", help="oracle: the others' planner moves as input")
    parser.add_argument("--dagger", type=int, default=0, help="DAgger rounds after the first fit")
    parser.add_argument("--eval-episodes", type=int, default=8192)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    keep_freed_memory()
    torch.manual_seed(args.seed)
    cfg = to_structured(compose_config(["recipe=paper", "env=s_curve", *OBS]))
    env = make_env(cfg, num_envs=args.envs, seed=args.seed)
    planner = PlannerPolicy(env)

    def prepare(obs, moves, costs):
        """The inputs, labels, allowed moves, cost gaps (m) and the fitting target of labelled states."""
        allowed = torch.isfinite(costs)
        if args.teammate_moves:
            obs = with_teammate_moves(obs, moves, planner.n_moves)
        gap = torch.where(allowed, costs - costs.min(-1, keepdim=True).values, 0.0).float()
        if args.target == "soft":
            target = torch.softmax(torch.where(allowed, -gap / args.temperature, -torch.inf), -1)
        elif args.target == "regret":
            target = gap.clamp_max(args.clip)
        else:
            target = nn.functional.one_hot(moves, planner.n_moves).float()
        return obs, moves, allowed, gap, target

    def fit(data, rows) -> torch.Tensor:
        obs, _, allowed, _, target = data
        for _ in range(args.steps):
            b = rows[torch.randint(len(rows), (2048,))]
            logp = torch.log_softmax(copy(obs[b], allowed[b]), -1)
            if args.target == "regret":  # the expected regret of the copy's softmax policy
                loss = (logp.exp() * target[b]).sum(-1).mean()
            else:
                loss = -(target[b] * logp.clamp_min(-1e4)).sum(-1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        return loss

    data = prepare(*labelled_states(env, planner, args.slots, args.explore))
    obs, moves, allowed, gap, _ = data  # the held-out decisions below are from this first set
    n = obs.shape[0]
    order = torch.randperm(n)
    train, test = order[: int(0.9 * n)], order[int(0.9 * n):]
    copy = Copy(obs[train], planner.n_moves, args.width)
    opt = torch.optim.Adam(copy.parameters(), lr=1e-3)
    t0 = time.perf_counter()
    loss = fit(data, train)
    for _ in range(args.dagger):  # DAgger: the copy flies, the planner labels its states, refit on all
        more = prepare(*labelled_states(env, planner, args.slots, args.explore,
                                        flier=CopyPolicy(copy, planner, args.teammate_moves)))
        train = torch.cat([train, torch.arange(len(more[0])) + data[0].shape[0]])
        data = tuple(torch.cat([old, new]) for old, new in zip(data, more))
        loss = fit(data, train)
    with torch.no_grad():
        pick = copy(obs[test], allowed[test]).argmax(-1, keepdim=True)
        agree = (pick.squeeze(-1) == moves[test]).float().mean(0)
        regret_m = gap[test].gather(-1, pick).squeeze(-1)  # (N, A) the planner's cost above its best
        chance = (gap[test] * allowed[test]).sum(-1) / allowed[test].sum(-1)
    print(f"{n} labelled states ({args.envs} scenarios x {args.slots} slots, explore {args.explore}"
          f"{f'; {args.dagger} DAgger rounds of as many' if args.dagger else ''}); "
          f"{args.target} targets{f' T={args.temperature}' if args.target == 'soft' else ''}, width {args.width}, "
          f"{args.steps} steps ({time.perf_counter() - t0:.0f} s), final loss {loss.item():.3f}"
          f"{', with the teammates planner moves (oracle)' if args.teammate_moves else ''}")
    print(f"held-out decisions equal to the planner's: active {agree[0]:.3f}, passive "
          f"{agree[1:].mean():.3f} (chance {1 / planner.n_moves:.3f}); the copy's move above the planner's "
          f"cost: mean {regret_m.mean():.3f} m, share over 1 m {(regret_m > 1).float().mean():.4f} "
          f"(a random allowed move: mean {chance.mean():.2f} m)")
    eval_env = make_env(evaluation_config(cfg), num_envs=args.eval_episodes, seed=777)
    for name, policy in (("pursuit", PursuitPolicy(eval_env)), ("planner", PlannerPolicy(eval_env)),
                         ("copy", CopyPolicy(copy, PlannerPolicy(eval_env), args.teammate_moves))):
        with torch.random.fork_rng():
            torch.manual_seed(777)
            metrics, _ = evaluate(policy, eval_env, 777)
        print(f"{name:8s} on {args.eval_episodes} scenarios: mean error {metrics['error_m']:.2f} m, median "
              f"{metrics['error_median_m']:.2f} m, CRLB {metrics['crlb_m']:.2f} m", flush=True)


if __name__ == "__main__":
    main()
