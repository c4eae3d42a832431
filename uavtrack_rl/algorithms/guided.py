"""Guided exploration (issue 8): a share of the training scenarios flown by a reference policy.

A value-based learner is off-policy: what flies the scenarios it learns from does not change the
values it regresses to (its targets are the greedy bootstrap of its own network) nor the objective,
only which states and actions the replay buffer holds. Epsilon-greedy exploration around a nearly
constant greedy policy never flies a coherent formation, so the buffer holds almost no transitions
from the geometries the planner finds. ``algo.guide=planner`` (or ``pursuit``) lets that policy fly
the first ``round(algo.guide_fraction * num_envs)`` scenarios of every collected batch, whole
episodes at a time; the other scenarios keep the method's epsilon-greedy policy. Evaluation is the
learned greedy policy alone. ``algo.guide=none`` (the default) is the paper's protocol.

Teacher labels (``algo.teacher``): :class:`TeacherLabels` asks a reference policy what it would do
in every collected state, whoever flies it, and writes that action beside the one taken
(``("agents", "teacher_action")``, kept in the replay buffer), as DAgger (Ross et al. 2011) labels
the learner's own states; the loss side is :class:`~uavtrack_rl.objectives.TeacherMarginLoss`.
"""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from uavtrack_rl.objectives.teacher import TEACHER_ACTION

ACTION = ("agents", "action")

__all__ = ["GuidedExploration", "TEACHER_ACTION", "TeacherLabels"]


class GuidedExploration(TensorDictModuleBase):
    """``exploration_policy`` whose first ``n_guided`` scenarios take ``guide``'s actions instead.

    Args:
        exploration_policy: the method's epsilon-greedy policy (a TensorDict module writing
            ``("agents", "action")`` ``(E, A)``).
        guide: a reference policy called on the same tensordict (e.g.
            :class:`~uavtrack_rl.algorithms.scripted.PlannerPolicy`); it writes its own actions;
            ``None``: copy the teacher's labels (``("agents", "teacher_action")``, written before
            by :class:`TeacherLabels` with the same reference policy) instead of asking again.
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
        if self.guide is None:
            guide_action = tensordict.get(TEACHER_ACTION)[: self.n_guided]
        else:
            guided = tensordict[: self.n_guided].clone(False)  # new nodes, shared leaves: the guide writes apart
            guide_action = self.guide(guided).get(ACTION)
        action = tensordict.get(ACTION).clone()
        action[: self.n_guided] = guide_action.to(action.dtype)
        tensordict.set(ACTION, action)
        return tensordict


class TeacherLabels(TensorDictModuleBase):
    """Writes ``teacher``'s action for every scenario as ``("agents", "teacher_action")`` ``(E, A)``,
    then runs ``policy`` (which chooses the action taken; it may read the labels, see
    :class:`GuidedExploration` with ``guide=None``).

    Args:
        policy: the exploration policy (epsilon-greedy, possibly guided).
        teacher: a reference policy called on a shallow copy of the tensordict (it writes apart).
    """

    def __init__(self, policy: TensorDictModuleBase, teacher) -> None:
        super().__init__()
        self.policy, self.teacher = policy, teacher
        self.in_keys = list(policy.in_keys)
        self.out_keys = [*policy.out_keys, TEACHER_ACTION]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(TEACHER_ACTION, self.teacher(tensordict.clone(False)).get(ACTION))
        return self.policy(tensordict)
