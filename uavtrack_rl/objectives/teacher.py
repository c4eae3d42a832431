"""A teacher's large-margin loss beside a value-based method's own loss (``algo.teacher``; docs/methods.md §6).

DQfD's supervised term (Hester et al. 2018, eq. 2) on every UAV's values,

    ``J_E = max_a [Q_m(o_m, a) + l(a_E, a)] - Q_m(o_m, a_E)``,  ``l(a_E, a) = margin * [a != a_E]``,

averaged over the batch and the UAVs, with the max over the allowed actions and ``a_E`` the
teacher's action in that state (``("agents", "teacher_action")``, written at collection by
:class:`~uavtrack_rl.algorithms.teacher.TeacherLabels`). It is zero once the teacher's action leads
every other allowed action by ``margin``; where the method's own loss (its TD or quantile
regression, unchanged) ranks an action far above the teacher's, that evidence wins. Unlike DQfD the
labels cover every stored state, the learner's own included (DAgger's labelling), not only the
teacher's. ``Q_m`` is the method's per-UAV action value: ZD-RL's quantile mean, VDN / QMIX / IDQN's
``Q_m``, QTRAN's utility. The loss does not change the reward nor the evaluation, but it does bias
the greedy policy toward the teacher: ``algo.teacher=none`` (the default) is the paper's method.
"""

from __future__ import annotations

from typing import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor
from torchrl.objectives import LossModule

from uavtrack_rl.keys import TEACHER_ACTION
from uavtrack_rl.objectives._terms import total_loss

ACTION_MASK = ("agents", "action_mask")

__all__ = ["TeacherMarginLoss", "large_margin_loss", "online_action_values"]


def large_margin_loss(values: Tensor, teacher_action: Tensor, action_mask: Tensor | None, margin: float) -> Tensor:
    """DQfD's ``J_E`` (module docstring), mean over the rows whose teacher action is allowed.

    Args:
        values: ``(*B, A, U)`` per-UAV action values (differentiable).
        teacher_action: ``(*B, A)`` the teacher's action indices.
        action_mask: ``(*B, A, U)`` allowed actions, or None (all allowed).
        margin: ``l(a_E, a)`` for ``a != a_E`` (value units), ``>= 0``.
    """
    index = teacher_action.long().unsqueeze(-1)
    teacher_value = values.gather(-1, index).squeeze(-1)  # (*B, A)
    augmented = values + torch.full_like(values, margin).scatter(-1, index, 0.0)
    valid = torch.ones_like(teacher_value, dtype=torch.bool)
    if action_mask is not None:
        augmented = augmented.masked_fill(~action_mask, -torch.inf)
        valid = action_mask.gather(-1, index).squeeze(-1)
    gap = augmented.max(-1).values - teacher_value  # >= 0 where the teacher's action is allowed
    return torch.where(valid, gap, 0.0).sum() / valid.sum().clamp_min(1)


def _torchrl_value_network(loss: LossModule) -> tuple[str, TensorDictModuleBase] | None:
    """TorchRL's per-agent value network of ``QMixerLoss`` (VDN, QMIX) or ``DQNLoss`` (IDQN): the
    attribute name and the module run under ``<name>_params``; None for other losses."""
    for name in ("local_value_network", "value_network"):  # QMixerLoss, DQNLoss
        network: TensorDictModuleBase | None = getattr(loss, name, None)
        if network is not None and hasattr(loss, f"{name}_params"):
            return name, network
    return None


def online_action_values(loss: LossModule) -> Callable[[TensorDictBase], Tensor]:
    """``td -> (*B, A, U)`` the online per-UAV action values of ``loss``'s method, with gradients.

    This project's losses say how (``online_action_values``: ZD-RL's quantile means, QTRAN's
    utilities); TorchRL's ``QMixerLoss`` (VDN, QMIX) and ``DQNLoss`` (IDQN) run their value network
    under its functional parameters and read ``tensor_keys.action_value``.
    """
    own = getattr(loss, "online_action_values", None)
    if own is not None:
        return own
    found = _torchrl_value_network(loss)
    if found is None:
        raise TypeError(f"TeacherMarginLoss: no per-agent value network found in {type(loss).__name__}")
    name, network = found
    key = loss.tensor_keys.action_value

    def values(td: TensorDictBase) -> Tensor:
        td = td.clone(False)  # new nodes, same tensors: the network writes apart
        with getattr(loss, f"{name}_params").to_module(network, preserve_module_state=False):
            network(td)
        return td.get(key)

    return values


class _FirstValues:
    """Keeps the per-agent values ``key`` of the first call of a TorchRL loss's value network while
    armed (a forward hook). ``QMixerLoss`` and ``DQNLoss`` start their forward with the online
    network on the batch's observations, with gradients, and keep its every-action output to
    themselves; taking it from there spares the teacher term a second forward and backward
    (``tests/test_teacher.py`` checks it equals :func:`online_action_values`)."""

    def __init__(self, network: TensorDictModuleBase, key) -> None:
        self.key, self.armed, self.values = key, False, None
        network.register_forward_hook(self._keep)

    def _keep(self, module, args, output) -> None:
        if self.armed:
            self.values, self.armed = output.get(self.key), False

    def __call__(self, loss: LossModule, tensordict: TensorDictBase) -> tuple[TensorDictBase, Tensor | None]:
        self.armed, self.values = True, None
        try:
            out = loss(tensordict)
        finally:
            self.armed = False
        values, self.values = self.values, None
        return out, values


class TeacherMarginLoss(LossModule):
    """``loss``'s terms plus ``loss_teacher = weight * J_E`` (module docstring).

    The output holds ``loss = L + loss_teacher`` (``L``: ``loss``'s ``loss``, or the sum of its
    ``loss_*`` terms), and, detached for the logs, ``loss_value = L``, ``loss_teacher`` and
    ``loss``'s other entries. Target networks stay ``loss``'s (build the target updater on it).

    Args:
        loss: the method's own loss module.
        weight: ``lambda`` (``algo.teacher_weight``), ``>= 0``.
        margin: ``l(a_E, a)`` (``algo.teacher_margin``), ``>= 0``, value units.
        action_values: how to get the online per-UAV values (default :func:`online_action_values`).
    """

    def __init__(self, loss: LossModule, weight: float, margin: float,
                 action_values: Callable[[TensorDictBase], Tensor] | None = None) -> None:
        super().__init__()
        if weight < 0 or margin < 0:
            raise ValueError(f"TeacherMarginLoss: weight={weight} and margin={margin} must both be >= 0")
        self.base = loss
        self.weight, self.margin = float(weight), float(margin)
        self.__dict__["_action_values"] = action_values or online_action_values(loss)  # not a submodule
        # the method's own forward hands out the values it computes anyway (one body pass for both
        # terms): this project's losses say so, TorchRL's keep them and a hook takes them
        own = action_values is None and hasattr(loss, "forward_with_action_values")
        found = _torchrl_value_network(loss) if action_values is None and not own else None
        self.__dict__["_own_values"] = own
        self.__dict__["_first_values"] = None if found is None else _FirstValues(found[1], loss.tensor_keys.action_value)

    @property
    def _share(self) -> bool:
        """Whether the margin term ranks the values of the method's own pass."""
        return self._own_values or self._first_values is not None

    def _base_and_values(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, Tensor | None]:
        """The method's loss output and, where it shares them, the online values of its own pass."""
        if self._own_values:
            return self.base.forward_with_action_values(tensordict)
        if self._first_values is not None:
            return self._first_values(self.base, tensordict)
        return self.base(tensordict), None

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        base, values = self._base_and_values(tensordict)
        if values is None:  # a loss that does not share: a second forward of the online network
            values = self._action_values(tensordict)
        own = total_loss(base)
        j_e = large_margin_loss(values, tensordict.get(TEACHER_ACTION), tensordict.get(ACTION_MASK, None), self.margin)
        teacher = self.weight * j_e
        out = TensorDict({key: value.detach() for key, value in base.items()})
        out.update({"loss": own + teacher, "loss_value": own.detach(), "loss_teacher": teacher.detach()})
        return out
