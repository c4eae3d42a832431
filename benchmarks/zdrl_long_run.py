"""ZD-RL over a long run: the loss, the gradient norm and the quantile atoms' range as training goes.

Trains ZD-RL with the project's own trainer (``preset=paper``, ``recipe=paper`` and ``env=s_curve``
unless overridden) and, every ``--every`` gradient steps, prints one line: iterations, the last
update's loss and pre-clip gradient norm, the last evaluation's mean error, and the per-agent
quantile atoms ``Z_i(o, a, tau_k)`` of the online network on a fixed probe set (the evaluation
env's reset states and every allowed action): for the lowest and the top atom their mean and
range, and the quantile mean's range. The returns are about -400 to -2,500 per episode at gamma
0.9 (per-slot rewards of -1 to -1,000 m), so every atom should stay within about [-1e4, 0]; an
atom far outside that, or a loss growing by orders of magnitude, is divergence. The lines also go
to ``RUN_DIR/long_run.csv``. The run checkpoints as any training does; ``--resume`` continues it.

    python benchmarks/zdrl_long_run.py --grid paper --seed 1 --out runs/long/paper_s1
    python benchmarks/zdrl_long_run.py --grid midpoint --seed 1 --out runs/long/midpoint_s1
    python benchmarks/zdrl_long_run.py --grid paper --out runs/long/smoke preset=smoke --every 4

Extra arguments are Hydra overrides (``train.max_minutes=50``, ``train.buffer_size=20000``).
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import torch

from uavtrack_rl.envs import compose_config
from uavtrack_rl.training.trainer import Trainer

FIELDS = ["iterations", "frames", "loss", "grad_norm", "eval_error_m", "atom1_mean", "atom1_min", "atom1_max",
          "top_atom_mean", "top_atom_min", "top_atom_max", "qmean_min", "qmean_max"]


class LongRunTrainer(Trainer):
    """The project's trainer, printing the atoms' range every ``every`` gradient steps."""

    def __init__(self, cfg, run_dir, every: int, resume: bool = False):
        super().__init__(cfg, run_dir, resume=resume)
        if self.cfg.algo.name != "zdrl":
            raise SystemExit(f"invalid value algo={self.cfg.algo.name}: this check reads ZD-RL's quantile atoms")
        self.every = every
        self._next = (self.counters["iterations"] // every + 1) * every
        self._probe = self.eval_env.reset()
        self._csv = Path(run_dir) / "long_run.csv"
        if not self._csv.exists():
            self._csv.write_text(",".join(FIELDS) + "\n")
        else:  # resumed: the lines written after the checkpoint come again
            lines = self._csv.read_text().splitlines()
            kept = [lines[0]] + [ln for ln in lines[1:] if int(ln.split(",")[0]) <= self.counters["iterations"]]
            self._csv.write_text("\n".join(kept) + "\n")

    @torch.no_grad()
    def atoms(self) -> dict[str, float]:
        loss = self.algo.loss
        td = self._probe.clone()
        with loss.local_value_network_params.to_module(loss.local_value_network):
            loss.local_value_network(td)
        z = td.get(loss.tensor_keys.action_quantiles)  # (E, A, U, N)
        allowed = self._probe.get(("agents", "action_mask"))  # (E, A, U)
        first, top, mean = z[..., 0][allowed], z[..., -1][allowed], z.mean(-1)[allowed]
        return {"atom1_mean": first.mean().item(), "atom1_min": first.min().item(), "atom1_max": first.max().item(),
                "top_atom_mean": top.mean().item(), "top_atom_min": top.min().item(),
                "top_atom_max": top.max().item(), "qmean_min": mean.min().item(), "qmean_max": mean.max().item()}

    def _log(self, group: str, metrics: dict[str, float]) -> None:
        super()._log(group, metrics)
        if group != "train" or self.counters["iterations"] < self._next:
            return
        self._next = (self.counters["iterations"] // self.every + 1) * self.every
        row = {"iterations": self.counters["iterations"], "frames": self.counters["frames"],
               "loss": metrics.get("loss", math.nan), "grad_norm": metrics.get("grad_norm", math.nan),
               "eval_error_m": self.history[-1]["error_m"], **self.atoms()}
        with open(self._csv, "a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=FIELDS).writerow(row)
        print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--grid", choices=["paper", "midpoint"], default="paper", help="algo.tau_grid")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=5000, help="gradient steps between two lines")
    parser.add_argument("--out", required=True, help="the run directory")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    args, overrides = parser.parse_known_args()
    cfg = compose_config(["algo=zdrl", "env=s_curve", "recipe=paper", "preset=paper", "train.threads=1",
                          "train.progress=false", f"algo.tau_grid={args.grid}", f"seed={args.seed}", *overrides])
    trainer = LongRunTrainer(cfg, args.out, args.every, resume=args.resume)
    result = trainer.train()
    print(f"final eval: mean error {result['eval']['error_m']:.2f} m after {trainer.counters['iterations']} "
          f"iterations; lines in {trainer._csv}")


if __name__ == "__main__":
    main()
