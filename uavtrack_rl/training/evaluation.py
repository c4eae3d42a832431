"""Greedy evaluation on a fixed set of scenarios (docs/methods.md §3)."""

from __future__ import annotations

from typing import Any, Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from uavtrack_rl.algorithms.scripted import FixedMovePolicy
from uavtrack_rl.envs import UAVTrackingEnv


class BlockPolicies(TensorDictModuleBase):
    """K policies acting on consecutive row blocks of one batched env: policy ``k`` on rows
    ``k*rows .. (k+1)*rows``; the blocks' outputs are concatenated back into the input."""

    def __init__(self, policies: list[Callable[[TensorDictBase], TensorDictBase]], rows: int):
        super().__init__()
        self.policies, self.rows = list(policies), rows
        self.in_keys = list(getattr(policies[0], "in_keys", []))
        self.out_keys = list(getattr(policies[0], "out_keys", []))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        r = self.rows
        out = torch.cat([policy(tensordict[k * r:(k + 1) * r]) for k, policy in enumerate(self.policies)])
        return tensordict.update(out)


def evaluate(policy: Callable[[TensorDictBase], TensorDictBase], env: UAVTrackingEnv, seed: int
             ) -> tuple[dict[str, float], TensorDictBase]:
    """Run one episode in each of ``env``'s scenarios with ``policy``, greedily.

    The env is re-seeded with ``seed`` first, so every call sees the same starts and noise draws
    (comparable curves). Returns the metrics and the rollout ``(E, V)``.

    Metrics (over all scenarios and slots): ``error_m`` (mean), ``error_median_m``,
    ``error_rmse_m``, ``crlb_m`` (mean CRLB of the flown geometry), ``reward_sum`` (mean per
    episode), ``violation_rate`` (fraction of slots with any violated constraint),
    ``failure_rate`` (fraction of slots where TSWLS failed), ``outage_rate``.
    """
    env.set_seed(seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(env.cfg.episode_slots, policy, break_when_any_done=False)
    return rollout_metrics(rollout), rollout


def evaluate_copies(policies: list[Callable[[TensorDictBase], TensorDictBase]], env: UAVTrackingEnv, seed: int
                    ) -> list[tuple[dict[str, float], TensorDictBase]]:
    """:func:`evaluate` of K policies in one rollout: ``env`` holds K copies of the scenarios
    (``scenario_copies = K``), policy ``k`` flies copy ``k``; each gets the metrics and rollout that
    :func:`evaluate` on one copy alone gives."""
    k = len(policies)
    if env.scenario_copies != k:
        raise ValueError(f"evaluate_copies: {k} policies need an env with scenario_copies={k}, "
                         f"not {env.scenario_copies}")
    rows = env.num_envs // k
    _, rollout = evaluate(BlockPolicies(policies, rows), env, seed)
    return [(rollout_metrics(part), part) for part in (rollout[i * rows:(i + 1) * rows] for i in range(k))]


def rollout_metrics(rollout: TensorDictBase) -> dict[str, float]:
    """:func:`evaluate`'s metrics of a greedy rollout ``(E, V)``."""
    nxt = rollout.get("next")
    error = nxt.get("error_m").flatten().double()
    metrics: dict[str, Any] = {
        "error_m": error.mean().item(),
        "error_median_m": error.median().item(),
        "error_rmse_m": error.pow(2).mean().sqrt().item(),
        "crlb_m": nxt.get("crlb_m").double().mean().item(),
        "reward_sum": nxt.get("reward").double().sum(dim=1).mean().item(),
        "violation_rate": (nxt.get("violations") > 0).double().mean().item(),
        "failure_rate": nxt.get("localization_failed").double().mean().item(),
        "outage_rate": nxt.get("outage").double().mean().item(),
    }
    return metrics


def fixed_move_errors(env: UAVTrackingEnv, seed: int) -> torch.Tensor:
    """``(n_moves, n_moves)`` mean error (m) of every :class:`~uavtrack_rl.algorithms.FixedMovePolicy`
    (active move, passive move) on ``env``'s scenarios, all with the same starts and noise
    (:func:`evaluate` with ``seed``). Select on training scenarios and judge the chosen pair on others."""
    errors = torch.empty(env.n_moves, env.n_moves, dtype=torch.float64)
    for active in range(env.n_moves):
        for passive in range(env.n_moves):
            errors[active, passive] = evaluate(FixedMovePolicy(env, active, passive), env, seed)[0]["error_m"]
    return errors


def trajectory_figure(rollout: TensorDictBase, position_scale: float, index: int = 0, title: str = ""):
    """A 3D matplotlib figure of one scenario: true vs estimated target trajectory, and the UAVs' paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nxt = rollout.get("next")
    true = nxt.get("target_position")[index].cpu().numpy()
    est = nxt.get("estimate")[index].cpu().numpy()
    uavs = (nxt.get(("agents", "observation"))[index, :, :, :3] / position_scale).cpu().numpy()  # (V, A, 3)
    fig = plt.figure(figsize=(5, 4))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*true.T, "k-", lw=2, label="target (true)")
    ax.plot(*est.T, "r.--", markersize=3, label="estimate (TSWLS)")
    for a in range(uavs.shape[1]):
        ax.plot(*uavs[:, a].T, "-", lw=0.8, color="tab:blue" if a else "tab:orange",
                label=("active UAV" if a == 0 else "passive UAVs" if a == 1 else None))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    return fig
