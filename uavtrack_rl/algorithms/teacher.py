"""Teacher labels (``algo.teacher``): a reference policy's action in every collected state.

:class:`TeacherLabels` asks a reference policy what it would do in every collected state, whoever
flies it, and writes that action beside the one taken (``("agents", "teacher_action")``, kept in
the replay buffer), as DAgger (Ross et al. 2011) labels the learner's own states; the loss side is
:class:`~uavtrack_rl.objectives.TeacherMarginLoss`.
"""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from uavtrack_rl.keys import TEACHER_ACTION

ACTION = ("agents", "action")

__all__ = ["TeacherLabels"]


class TeacherLabels(TensorDictModuleBase):
    """Writes ``teacher``'s action for every scenario as ``("agents", "teacher_action")`` ``(E, A)``,
    then runs ``policy`` (which chooses the action taken).

    Args:
        policy: the exploration policy (epsilon-greedy).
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
