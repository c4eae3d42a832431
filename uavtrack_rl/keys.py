"""TensorDict keys that more than one part of the package reads or writes.

``TEACHER_ACTION``: the teacher's action for every UAV, ``(E, A)`` (``algo.teacher``). Written at
collection by :class:`~uavtrack_rl.algorithms.teacher.TeacherLabels`, kept in the replay buffer by
:mod:`uavtrack_rl.training.loops`, read by :class:`~uavtrack_rl.objectives.TeacherMarginLoss`.
"""

TEACHER_ACTION = ("agents", "teacher_action")

__all__ = ["TEACHER_ACTION"]
