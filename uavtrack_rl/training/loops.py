"""The two ways a method turns collected batches into gradient updates (docs/methods.md §2-§3).

The protocol (:class:`uavtrack_rl.training.Trainer`) owns the env, the collector, the counters, the
evaluation schedule, logging, checkpoints and ``results.json``; it hands every collected batch
``(E, T)`` to one of these loops and gets back the metrics to log:

- :class:`OffPolicyLoop` (ZD-RL, VDN, QMIX, QTRAN, IDQN): uniform replay
  (``TensorDictReplayBuffer`` + ``LazyTensorStorage`` + ``RandomSampler``), ``updates_per_batch``
  sampled updates per batch, target-network updates, epsilon annealing; ``algo.n_steps > 1``
  stores n-step transitions (TorchRL's ``MultiStepTransform``);
- :class:`OnPolicyLoop` (MAPPO, IPPO): TorchRL's ``GAE`` on the batch just collected, then
  ``algo.ppo_epochs`` passes of ``algo.num_minibatches`` shuffled minibatches of ``ClipPPOLoss``.

An *iteration* is one gradient step in both (the paper's Table IV unit).
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase

from uavtrack_rl.algorithms import Algorithm
from uavtrack_rl.keys import TEACHER_ACTION
from uavtrack_rl.objectives import total_loss

# What the replay buffer keeps of a transition: what the agents observe, do and get (the env's
# info outputs stay out of it).
BUFFER_KEYS = [
    ("agents", "observation"), ("agents", "action"), ("agents", "action_mask"), "state",
    ("next", "agents", "observation"), ("next", "agents", "action_mask"), ("next", "state"),
    ("next", "reward"), ("next", "agents", "reward"), ("next", "done"), ("next", "terminated"),
    ("next", "truncated"),
]
REWARD_KEYS = (("next", "reward"), ("next", "agents", "reward"))
# TorchRL's key for the slots between a transition's observation and its "next" one: its value
# estimators (VDN, QMIX, IDQN) and this project's losses (ZD-RL, QTRAN) discount by gamma ** it.
STEPS_KEY = "steps_to_next_obs"
# Buffer keys only some configurations have (n-step transitions; algo.teacher).
OPTIONAL_BUFFER_KEYS = [STEPS_KEY, TEACHER_ACTION]
_DONE_KEYS = ("done", "terminated", "truncated")
_DIAGNOSTICS = ("entropy", "kl_approx", "clip_fraction")  # ClipPPOLoss outputs logged beside the losses


def finite_rows(td: TensorDictBase) -> torch.Tensor:
    """``(B,)`` rows whose floating entries are all finite (NaN never enters a buffer or a loss)."""
    ok = torch.ones(td.batch_size, dtype=torch.bool, device=td.device)
    for value in td.values(True, True):
        if value.is_floating_point():
            ok &= torch.isfinite(value).flatten(len(td.batch_size)).all(-1)
    return ok


def learning_rewards(td: TensorDictBase, algo_cfg: Any) -> TensorDictBase:
    """The rewards a method learns from: the env's, multiplied by ``algo.reward_scale`` (a scale
    does not change the optimal policy; the evaluation always uses the env's own reward and error).
    Team and per-agent rewards alike."""
    if algo_cfg.reward_scale == 1.0:
        return td
    for key in REWARD_KEYS:
        if key in td.keys(True):
            td.set(key, td.get(key) * algo_cfg.reward_scale)
    return td


def replay_rows(data: TensorDictBase) -> TensorDictBase:
    """What the replay buffer keeps of a collected batch, one row per transition: ``BUFFER_KEYS``
    and whichever ``OPTIONAL_BUFFER_KEYS`` the batch holds (n-step counts, teacher labels)."""
    return data.select(*BUFFER_KEYS).update(data.select(*OPTIONAL_BUFFER_KEYS, strict=False)).reshape(-1)


class _Loop:
    """What both loops share: the optimiser step and the iteration counter."""

    def __init__(self, algo: Algorithm, optimizer: torch.optim.Optimizer, cfg: Any, counters: dict[str, int]):
        self.algo, self.optimizer, self.cfg, self.counters = algo, optimizer, cfg, counters

    def _gradient_step(self, out: TensorDictBase) -> dict[str, float]:
        """Backward of ``out["loss"]`` (or the sum of its ``loss_*`` terms), clip, Adam; count it."""
        loss = total_loss(out)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.algo.loss.parameters(), self.cfg.algo.grad_clip_norm)
        self.optimizer.step()
        self.counters["iterations"] += 1
        logs = {k: v.item() for k, v in out.items() if (k.startswith("loss") or k in _DIAGNOSTICS) and v.numel() == 1}
        logs["grad_norm"] = grad_norm.item()
        return logs

    # Checkpoint hooks: what of the loop's own state a checkpoint keeps.
    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


class OffPolicyLoop(_Loop):
    """Replay, sampled updates, target-network updates and epsilon annealing (docs/methods.md §3)."""

    def __init__(self, algo: Algorithm, optimizer: torch.optim.Optimizer, cfg: Any, counters: dict[str, int],
                 device: torch.device):
        super().__init__(algo, optimizer, cfg, counters)
        from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

        t = cfg.train
        self.buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(t.buffer_size, device=device),
                                             sampler=RandomSampler(), batch_size=t.batch_size)
        self.multistep = None
        if cfg.algo.n_steps > 1:
            from torchrl.envs.transforms import MultiStepTransform

            self.multistep = MultiStepTransform(cfg.algo.n_steps, cfg.algo.gamma,
                                                reward_keys=[key[1:] for key in REWARD_KEYS])

    def n_step(self, data: TensorDictBase) -> TensorDictBase:
        """``(E, T)`` one-step transitions -> n-step ones (``algo.n_steps``), TorchRL's
        ``MultiStepTransform``: the discounted sum of the next ``k <= n`` rewards (the window ends
        early at ``done``), ``"next"`` ``k`` slots on, ``steps_to_next_obs = k``. It holds back
        each batch's last ``n`` slots until the next batch completes them (the first batch gives
        ``T - n``). Added here: the window's flags are its *last* slot's (TorchRL keeps the first
        slot's), so a termination inside the window stops the bootstrap."""
        if self.multistep is None:
            return data
        for key in _DONE_KEYS:  # carried to the window's end like an observation
            data.set(("next", "window_end", key), data.get(("next", key)))
        data = self.multistep.inv(data)
        if data is None:  # fewer than n slots seen so far
            return None
        for key in _DONE_KEYS:
            data.set(("next", key), data.get(("next", "window_end", key)))
        data.set(STEPS_KEY, data.get(STEPS_KEY).unsqueeze(-1))  # (E, T, 1), as the team reward
        return data

    def process(self, data: TensorDictBase) -> tuple[int, dict[str, float]]:
        """Store the batch, run ``updates_per_batch`` updates; returns (episodes finished, logs)."""
        t, algo = self.cfg.train, self.algo
        finished = int(data.get(("next", "done")).sum())
        algo.exploration.step(data.numel())
        data = self.n_step(data)
        if data is not None:
            self._store(data)
        logs: dict[str, float] = {}
        if len(self.buffer) >= max(t.batch_size, t.init_random_frames):
            for _ in range(t.updates_per_batch):
                batch = learning_rewards(self.buffer.sample(), self.cfg.algo)
                if algo.prepare_batch is not None:
                    batch = algo.prepare_batch(batch)
                logs = self._gradient_step(algo.loss(batch))
                if not algo.per_episode_target_update:
                    algo.target_updater.step()
        if algo.per_episode_target_update:
            for _ in range(finished):
                algo.target_updater.step()
        logs["epsilon"] = float(algo.exploration.eps)
        return finished, logs

    def _store(self, data: TensorDictBase) -> None:
        data = replay_rows(data)
        ok = finite_rows(data)
        self.buffer.extend(data[ok] if not ok.all() else data)

    def state_dict(self) -> dict[str, Any]:
        if not self.cfg.train.save_buffer or not len(self.buffer):
            return {}
        return {"buffer": self.buffer[:].to_dict()}  # plain tensors: loadable with weights_only=True

    def load_state_dict(self, state: dict[str, Any]) -> None:
        from tensordict import TensorDict

        if state.get("buffer") is not None:
            # one row per stored transition (from_dict alone infers an empty batch size: one row)
            stored = TensorDict.from_dict(state["buffer"], batch_dims=1)
            self.buffer.extend(stored)


class OnPolicyLoop(_Loop):
    """GAE on the batch just collected, then ``algo.ppo_epochs`` passes of shuffled minibatches.

    GAE cuts each trajectory at ``done`` and stops bootstrapping only at ``terminated``: at the
    V-slot time limit (a truncation) the advantage bootstraps from ``V(s')`` (docs/methods.md §2, §7).
    Rewards go through :func:`learning_rewards` first (``algo.reward_scale`` scales the value target).
    """

    def process(self, data: TensorDictBase) -> tuple[int, dict[str, float]]:
        algo, a = self.algo, self.cfg.algo
        finished = int(data.get(("next", "done")).sum())
        data = learning_rewards(algo.prepare_batch(data), a)
        with torch.no_grad():
            algo.loss.value_estimator(data, params=algo.loss.critic_network_params,
                                      target_params=algo.loss.target_critic_network_params)
        flat = data.reshape(-1)
        ok = finite_rows(flat)
        flat = flat[ok] if not ok.all() else flat
        size = flat.shape[0] // a.num_minibatches
        logs: dict[str, float] = {}
        for _ in range(a.ppo_epochs):
            order = torch.randperm(flat.shape[0], device=flat.device)
            for k in range(a.num_minibatches):
                logs = self._gradient_step(algo.loss(flat[order[k * size:(k + 1) * size]]))
        return finished, logs


__all__ = ["OffPolicyLoop", "OnPolicyLoop", "BUFFER_KEYS", "STEPS_KEY", "finite_rows", "learning_rewards",
           "replay_rows"]
