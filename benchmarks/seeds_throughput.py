"""What training K seeds as one batched model would buy on this machine: the update step, three ways.

A training at ``preset=paper`` spends about 94 % of its time in gradient updates (batch 512), so a
K-seed model pays only if one update of K seeds costs much less than K updates. For ZD-RL and VDN
under ``recipe=paper`` this times one update of K seeds (loss, backward, per-seed gradient-norm
clip, Adam) as

- ``sequential``: K single-run updates one after another (each seed its own loss module and Adam,
  exactly the trainer's step): what K single runs cost;
- ``vmap``: the K seeds' parameters (online and target) stacked along a seed dim and the *same*
  TorchRL loss module evaluated under ``torch.vmap`` (``TensorDict.to_module`` inside), one
  backward, per-seed clip on the stacked gradients, one Adam over the stacked leaves: the generic
  batched model (every method's loss as it is). ZD-RL runs its generic head here (its fused head
  is a custom autograd function, not a functorch one);
- ``fold`` (VDN only, a lower bound): the agents' MLPs of all K seeds as one
  ``StackedMultiAgentMLP`` with ``K x A`` agents (one ``baddbmm`` per layer, the mixer and TD loss
  written out): what the tightest hand-batched model could reach.

Each seed samples its own batch from its own 2,000-transition buffer. Rounds alternate the
variants and K; the table prints the median over ``--rounds`` of the milliseconds per seed-update.

    python benchmarks/seeds_throughput.py                       # K = 1, 5, 10; 1 thread
    python benchmarks/seeds_throughput.py --threads 2 --ks 1 5
    python benchmarks/seeds_throughput.py --device cuda --ks 1 5 10 30
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import torch
from tensordict import TensorDict

from uavtrack_rl.envs import compose_config
from uavtrack_rl.modules import StackedMultiAgentMLP
from uavtrack_rl.objectives import total_loss
from uavtrack_rl.training.trainer import Trainer


def seeds(method: str, k: int, run_root: str, device: str) -> list[Trainer]:
    """K trainers of ``method`` (seeds 0..K-1) on ``device`` whose buffers hold 2,000 transitions each."""
    cfg = compose_config([f"algo={method}", "recipe=paper", "preset=paper", "env=s_curve", f"device={device}"])
    out = []
    for seed in range(k):
        cfg.seed = seed
        trainer = Trainer(cfg, f"{run_root}/{method}_{seed}")
        with torch.no_grad():
            data = trainer.env.rollout(125, trainer.algo.exploration_policy, break_when_any_done=False)
        trainer.loop._store(data)
        out.append(trainer)
    return out


def clip_per_seed(grads: list[torch.Tensor], k: int, max_norm: float) -> None:
    """Gradient-norm clipping per seed on stacked gradients whose leading dim is seed-major (``K`` or
    ``K x A`` rows): one seed's norm never scales another's step."""
    norms = torch.stack([g.reshape(k, -1).pow(2).sum(-1) for g in grads]).sum(0).sqrt()
    scale = (max_norm / (norms + 1e-6)).clamp(max=1.0).unsqueeze(-1)
    for g in grads:
        g.view(k, -1).mul_(scale)


def sequential_update(trainers: list[Trainer]) -> None:
    for tr in trainers:
        tr.loop._gradient_step(tr.algo.loss(tr.loop.buffer.sample()))


class VmapUpdate:
    """The K seeds' loss-module tensors stacked; one vmapped loss, backward, clip and Adam."""

    def __init__(self, trainers: list[Trainer], clip: float):
        self.trainers, self.clip = trainers, clip
        self.template = copy.deepcopy(trainers[0].algo.loss)  # the seeds' own modules stay as they are
        self.template.__dict__["_quantile_head"] = None  # ZD-RL: the generic (functorch-safe) head
        self.state = torch.stack([TensorDict.from_module(t.algo.loss).data for t in trainers]).clone()
        names = {name for name, _ in self.template.named_parameters()}
        self.leaves = []
        for key in self.state.keys(True, True):
            if ".".join(key) in names:
                leaf = self.state.get(key).requires_grad_()
                self.leaves.append(leaf)
        self.optimizer = torch.optim.Adam(self.leaves, lr=5e-4, fused=True)

    def _loss(self, state, batch):
        with state.to_module(self.template):
            return total_loss(self.template(batch))

    def __call__(self) -> None:
        batch = torch.stack([t.loop.buffer.sample() for t in self.trainers])
        losses = torch.vmap(self._loss, (0, 0), randomness="different")(self.state, batch)
        self.optimizer.zero_grad(set_to_none=True)
        losses.sum().backward()
        clip_per_seed([leaf.grad for leaf in self.leaves], len(self.trainers), self.clip)
        self.optimizer.step()


class FoldUpdate:
    """VDN with the K seeds' agent MLPs as one ``K x A``-agent stacked MLP (a lower bound)."""

    def __init__(self, trainers: list[Trainer], clip: float, gamma: float):
        env = trainers[0].env
        self.trainers, self.clip, self.gamma, self.k, self.a = trainers, clip, gamma, len(trainers), env.n_agents
        cfg = trainers[0].cfg.algo

        def mlp():
            return StackedMultiAgentMLP(n_agent_inputs=env.obs_dim, n_agent_outputs=env.n_actions,
                                        n_agents=self.k * self.a, centralized=False, share_params=False,
                                        depth=cfg.hidden_layers, num_cells=cfg.hidden_units,
                                        activation_class=torch.nn.ReLU, device=env.device)
        self.online, self.target = mlp(), mlp()
        self.target.load_state_dict(self.online.state_dict())
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=5e-4, fused=True)

    def __call__(self) -> None:
        k, a = self.k, self.a
        b = torch.cat([t.loop.buffer.sample() for t in self.trainers])  # (K * 512,), seed-major
        obs = b.get(("agents", "observation"))
        n = obs.shape[0] // k

        def fold(x):  # (K * n, A, F) -> (n, K * A, F)
            return x.reshape(k, n, a, -1).transpose(0, 1).reshape(n, k * a, -1)
        q = self.online(fold(obs))
        chosen = q.gather(-1, fold(b.get(("agents", "action")).unsqueeze(-1))).reshape(n, k, a).sum(-1)
        with torch.no_grad():
            nq = self.target(fold(b.get(("next", "agents", "observation"))))
            nq = nq.masked_fill(~fold(b.get(("next", "agents", "action_mask"))), -torch.inf)
            nxt = nq.max(-1).values.reshape(n, k, a).sum(-1)
            reward = b.get(("next", "reward")).reshape(k, n).T
            alive = (~b.get(("next", "terminated"))).reshape(k, n).T.float()
            target = reward + self.gamma * alive * nxt
        loss = torch.nn.functional.mse_loss(chosen, target, reduction="none").mean(0).sum()  # per-seed means
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        clip_per_seed([p.grad for p in self.online.parameters()], k, self.clip)  # agents seed-major
        self.optimizer.step()


def time_it(step, n: int) -> float:
    step()  # warm-up
    sync = torch.cuda.synchronize if torch.cuda.is_available() else (lambda: None)
    sync()
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    sync()
    return (time.perf_counter() - t0) / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ks", type=int, nargs="+", default=[1, 5, 10])
    parser.add_argument("--methods", nargs="+", default=["zdrl", "vdn"])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--updates", type=int, default=10, help="updates per timing")
    parser.add_argument("--runs", default="/tmp/seeds_throughput")
    parser.add_argument("--device", default="cpu", help="the config key device (cpu, cuda)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    steps = {}
    for method in args.methods:
        for k in args.ks:
            trainers = seeds(method, k, args.runs, args.device)
            torch.set_num_threads(args.threads)  # the trainer sets its own
            cfg = trainers[0].cfg.algo
            steps[(method, k, "sequential")] = lambda t=trainers: sequential_update(t)
            steps[(method, k, "vmap")] = VmapUpdate(trainers, cfg.grad_clip_norm)
            if method == "vdn":
                steps[(method, k, "fold")] = FoldUpdate(trainers, cfg.grad_clip_norm, cfg.gamma)
    times = {key: [] for key in steps}
    for r in range(args.rounds):
        order = list(steps) if r % 2 == 0 else list(reversed(steps))
        for key in order:
            times[key].append(time_it(steps[key], args.updates) / key[1] * 1e3)
    print(f"ms per seed-update (median of {args.rounds} alternated rounds, {args.updates} updates each), "
          f"batch 512, {args.threads} thread(s)")
    print("| method | K | sequential | vmap | fold | best / K=1 sequential |")
    print("|---|---|---|---|---|---|")
    for method in args.methods:
        base = statistics.median(times[(method, args.ks[0], "sequential")])
        for k in args.ks:
            med = {v: statistics.median(times[(method, k, v)]) for v in ("sequential", "vmap", "fold")
                   if (method, k, v) in times}
            cells = [f"{med[v]:.2f}" if v in med else "-" for v in ("sequential", "vmap", "fold")]
            print(f"| {method} | {k} | " + " | ".join(cells) + f" | {min(med.values()) / base:.2f} |")


if __name__ == "__main__":
    main()
