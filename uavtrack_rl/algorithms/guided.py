"""Guided exploration (issue 8): a share of the training scenarios flown by a reference policy.

A value-based learner is off-policy: what flies the scenarios it learns from does not change the
values it regresses to (its targets are the greedy bootstrap of its own network) nor the objective,
only which states and actions the replay buffer holds. Epsilon-greedy exploration around a nearly
constant greedy policy never flies a coherent formation, so the buffer holds almost no transitions
from the geometries the planner finds. ``algo.guide=planner`` (or ``pursuit``) lets that policy fly
the first ``round(algo.guide_fraction * num_envs)`` scenarios of every collected batch, whole
episodes at a time; the other scenarios keep the method's epsilon-greedy policy. Evaluation is the
learned greedy policy alone. ``algo.guide=none`` (the default) is the paper's protocol.
"""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

ACTION = ("agents", "action")

__all__ = ["GuidedExploration"]


class GuidedExploration(TensorDictModuleBase):
    """``exploration_policy`` whose first ``n_guided`` scenarios take ``guide``'s actions instead.

    Args:
        exploration_policy: the method's epsilon-greedy policy (a TensorDict module writing
            ``("agents", "action")`` ``(E, A)``).
        guide: a reference policy called on the same tensordict (e.g.
            :class:`~uavtrack_rl.algorithms.scripted.PlannerPolicy`); it writes its own actions.
        num_envs: ``E``, the scenarios of the training env.
        n_guided: how many of them (the first ones) the guide flies, ``0 <= n_guided <= E``.
    """

    def __init__(self, exploration_policy: TensorDictModuleBase, guide, num_envs: int, n_guided: int) -> None:
        super().__init__()
        if not 0 <= n_guided <= num_envs:
            raise ValueError(f"GuidedExploration: n_guided={n_guided} must lie in [0, {num_envs}]")
        self.policy, self.guide, self.n_guided = exploration_policy, guide, int(n_guided)
        self.in_keys = list(exploration_policy.in_keys)
        self.out_keys = list(exploration_policy.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = self.policy(tensordict)
        if self.n_guided == 0:
            return tensordict
        guided = tensordict[: self.n_guided].clone(False)  # new nodes, shared leaves: the guide writes apart
        guide_action = self.guide(guided).get(ACTION)
        action = tensordict.get(ACTION).clone()
        action[: self.n_guided] = guide_action.to(action.dtype)
        tensordict.set(ACTION, action)
        return tensordict
