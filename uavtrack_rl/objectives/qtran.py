"""QTRAN-base: value factorisation by transformation (Son et al. 2019; docs/methods.md §2).

Environment-agnostic: the loss sees agent groups, actions, masks, a team reward and a state.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import ValueEstimators, distance_loss
from torchrl.objectives.value import ValueEstimatorBase

from uavtrack_rl.objectives._discount import bootstrap_discount

__all__ = ["QTranLoss", "TD_LOSSES"]

TD_LOSSES = ("l2", "smooth_l1", "l1")


class QTranLoss(LossModule):
    r"""The QTRAN-base loss (Son et al., ICML 2019, eqs. 6-7 there; docs/methods.md §2).

    Three networks: per-agent utilities :math:`Q_m(o_m, u_m)` (the policy acts greedily on them),
    a joint action value :math:`Q_{jt}(s, u)` on ``[state, one-hot joint action]`` and a state value
    :math:`V_{jt}(s)`. With :math:`\bar u_m = \arg\max_{u \in \mathcal{A}_m(o_m)} Q_m(o_m, u)` the
    greedy joint action over each agent's *allowed* actions,

    .. math::

        \mathcal{L} = \mathcal{L}_{td} + \lambda_{opt} \mathcal{L}_{opt}
            + \lambda_{nopt} \mathcal{L}_{nopt},

        \mathcal{L}_{td} = \ell\big(Q_{jt}(s, u) - y\big), \qquad
            y = r + \gamma (1 - \text{terminated})\, Q_{jt}^-(s', \bar u'),

        \mathcal{L}_{opt} = \Big(\sum_m Q_m(o_m, \bar u_m) - \hat Q_{jt}(s, \bar u) + V_{jt}(s)\Big)^2,

        \mathcal{L}_{nopt} = \Big(\min\big[0,\ \sum_m Q_m(o_m, u_m) - \hat Q_{jt}(s, u)
            + V_{jt}(s)\big]\Big)^2,

    each averaged over the batch. :math:`\hat Q_{jt}` is :math:`Q_{jt}` detached: :math:`\mathcal{L}_{td}`
    alone trains :math:`Q_{jt}`, the two constraint terms train the utilities and :math:`V_{jt}`.
    :math:`\ell` is ``td_loss``: ``"l2"`` (:math:`x^2`, the paper), ``"smooth_l1"`` (Huber with
    threshold 1, :math:`x^2/2` inside) or ``"l1"``. The next greedy joint action
    :math:`\bar u'_m = \arg\max_{u \in \mathcal{A}_m(o'_m)} Q_m(o'_m, u)` uses the target utilities
    (``double_q=False``) or the online ones (``double_q=True``), over the allowed actions of
    ``("next", action_mask)``; :math:`Q_{jt}^-` is the target joint network. Bootstrapping stops
    only at ``terminated`` (a time limit is not a termination).

    Target parameters are created for the utilities and :math:`Q_{jt}` (not for :math:`V_{jt}`,
    which no target uses), so :class:`~torchrl.objectives.HardUpdate` and
    :class:`~torchrl.objectives.SoftUpdate` work on this loss unchanged.

    Args:
        local_value_network (TensorDictModuleBase): writes the per-agent utilities
            ``action_value`` ``(*B, A, U)`` from the agents' observations (masked or not: the loss
            masks them itself), e.g. :func:`~uavtrack_rl.modules.make_qtran_networks`'s
            ``utility_network`` or its greedy ``policy``.
        joint_value_network (TensorDictModuleBase): reads ``state`` and ``action`` (``(*B, A)``
            indices) and writes ``joint_action_value`` ``Q_jt(s, u)`` ``(*B, 1)``.
        state_value_network (TensorDictModuleBase): reads ``state``, writes ``state_value``
            ``V_jt(s)`` ``(*B, 1)``.

    Keyword Args:
        gamma (float): discount factor (paper Table III: 0.9).
        lambda_opt (float): weight of :math:`\mathcal{L}_{opt}` (QTRAN: 1.0).
        lambda_nopt (float): weight of :math:`\mathcal{L}_{nopt}` (QTRAN: 0.1).
        td_loss (str): :math:`\ell`, one of ``"l2"``, ``"smooth_l1"``, ``"l1"``. Defaults to ``"l2"``.
        double_q (bool): ``True``: the online utilities pick :math:`\bar u'`. Defaults to ``False``.
        reduction (str): ``"mean"`` (default), ``"sum"`` or ``"none"`` over the batch.
        use_prioritized_weights (str or bool): weight every term's samples by ``priority_weight``
            when present (``"auto"``, as TorchRL's DQN losses).

    Returns a TensorDict with ``loss`` (the weighted total, the one to backpropagate) and the three
    unweighted terms ``loss_td``, ``loss_opt``, ``loss_nopt`` (detached, for logging; do not add
    them to ``loss``; :meth:`loss_terms` gives them with their gradients). Writes ``td_error``
    (:math:`|Q_{jt}(s, u) - y|`, detached, ``(*B, 1)``) into the input, for a prioritized sampler.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from uavtrack_rl.modules import make_agents_action_spec, make_qtran_networks
        >>> from uavtrack_rl.objectives import QTranLoss
        >>> B, A, U, obs_dim, state_dim = 32, 5, 100, 6, 30
        >>> nets = make_qtran_networks(obs_dim, state_dim, A, U, make_agents_action_spec(A, U))
        >>> loss = QTranLoss(nets.utility_network, nets.joint_value_network,
        ...                  nets.state_value_network, gamma=0.9)
        >>> def step():
        ...     return {"agents": TensorDict({"observation": torch.randn(B, A, obs_dim),
        ...                                   "action_mask": torch.ones(B, A, U, dtype=torch.bool)},
        ...                                  [B, A]),
        ...             "state": torch.randn(B, state_dim)}
        >>> td = TensorDict({**step(), "next": TensorDict({
        ...     **step(),
        ...     "reward": torch.randn(B, 1),
        ...     "done": torch.zeros(B, 1, dtype=torch.bool),
        ...     "terminated": torch.zeros(B, 1, dtype=torch.bool)}, [B])}, [B])
        >>> td["agents", "action"] = torch.randint(U, (B, A))
        >>> out = loss(td)
        >>> sorted(out.keys()), td["td_error"].shape
        (['loss', 'loss_nopt', 'loss_opt', 'loss_td'], torch.Size([32, 1]))
    """

    @dataclass
    class _AcceptedKeys:
        """Maintains default values for all configurable tensordict keys.

        This class defines which tensordict keys can be set using '.set_keys(key_name=key_value)'
        and their default values.

        Attributes:
            action_value (NestedKey): where the utility network writes ``Q_m(o_m, .)``
                ``(*B, A, U)``. Defaults to ``("agents", "action_value")``.
            action (NestedKey): the agents' actions (categorical index, ``(*B, A)``); also what the
                joint network reads. Defaults to ``("agents", "action")``.
            action_mask (NestedKey): the allowed-action mask (bool ``(*B, A, U)``), read now (for
                ``u_bar``) and under ``"next"`` (for ``u_bar'``); all actions allowed when absent.
                Defaults to ``("agents", "action_mask")``.
            joint_action_value (NestedKey): where the joint network writes ``Q_jt`` ``(*B, 1)``.
                Defaults to ``"joint_action_value"``.
            state_value (NestedKey): where the state-value network writes ``V_jt`` ``(*B, 1)``.
                Defaults to ``"state_value"``.
            priority (NestedKey): where ``|Q_jt - y|`` is written. Defaults to ``"td_error"``.
            reward (NestedKey): team reward ``(*B, 1)`` under ``"next"``. Defaults to ``"reward"``.
            done (NestedKey): under ``"next"``. Defaults to ``"done"``.
            terminated (NestedKey): under ``"next"``; bootstrapping stops only here.
                Defaults to ``"terminated"``.
            priority_weight (NestedKey): importance weights of a prioritized sampler.
                Defaults to ``"priority_weight"``.
            steps_to_next_obs (NestedKey): slots to the ``"next"`` observation of an n-step
                transition: the target discounts by ``gamma ** k``. Defaults to ``"steps_to_next_obs"``.
        """

        action_value: NestedKey = ("agents", "action_value")
        action: NestedKey = ("agents", "action")
        action_mask: NestedKey = ("agents", "action_mask")
        joint_action_value: NestedKey = "joint_action_value"
        state_value: NestedKey = "state_value"
        priority: NestedKey = "td_error"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        priority_weight: NestedKey = "priority_weight"
        steps_to_next_obs: NestedKey = "steps_to_next_obs"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0
    out_keys = ["loss", "loss_td", "loss_opt", "loss_nopt"]
    _schedulable_buffers = frozenset({"gamma"})

    local_value_network: TensorDictModule
    local_value_network_params: TensorDictParams
    target_local_value_network_params: TensorDictParams
    joint_value_network: TensorDictModule
    joint_value_network_params: TensorDictParams
    target_joint_value_network_params: TensorDictParams
    state_value_network: TensorDictModule
    state_value_network_params: TensorDictParams
    target_state_value_network_params: TensorDictParams  # a detached view: V_jt has no target copy

    def __init__(
        self,
        local_value_network: TensorDictModuleBase,
        joint_value_network: TensorDictModuleBase,
        state_value_network: TensorDictModuleBase,
        *,
        gamma: float,
        lambda_opt: float = 1.0,
        lambda_nopt: float = 0.1,
        td_loss: str = "l2",
        double_q: bool = False,
        reduction: str = "mean",
        use_prioritized_weights: str | bool = "auto",
    ) -> None:
        super().__init__()
        self._in_keys = None
        for name, net in (("local_value_network", local_value_network),
                          ("joint_value_network", joint_value_network),
                          ("state_value_network", state_value_network)):
            if not isinstance(net, TensorDictModuleBase):
                raise TypeError(f"{name} must be a TensorDictModuleBase, got {type(net)}.")
        if td_loss not in TD_LOSSES:
            raise ValueError(f"td_loss={td_loss!r} is not supported; allowed: {TD_LOSSES}.")
        if lambda_opt < 0 or lambda_nopt < 0:
            raise ValueError(f"lambda_opt and lambda_nopt must be >= 0, got {lambda_opt}, {lambda_nopt}.")

        self.convert_to_functional(local_value_network, "local_value_network", create_target_params=True)
        self.convert_to_functional(joint_value_network, "joint_value_network", create_target_params=True)
        self.convert_to_functional(state_value_network, "state_value_network", create_target_params=False)

        self.register_buffer("gamma", torch.tensor(float(gamma)))
        self.lambda_opt = float(lambda_opt)
        self.lambda_nopt = float(lambda_nopt)
        self.td_loss = td_loss
        self.double_q = double_q
        self.reduction = reduction
        self.use_prioritized_weights = use_prioritized_weights

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        # the one-step target is built in forward; no value estimator to forward keys to
        self._set_in_keys()

    def _set_in_keys(self):
        value_keys = [*self.local_value_network.in_keys, *self.joint_value_network.in_keys,
                      *self.state_value_network.in_keys, self.tensor_keys.action_mask]
        next_keys = [k for k in value_keys if k != self.tensor_keys.action]  # u' is chosen here
        keys = [
            self.tensor_keys.action,
            ("next", self.tensor_keys.reward),
            ("next", self.tensor_keys.done),
            ("next", self.tensor_keys.terminated),
            *value_keys,
            *[("next", *_as_tuple(key)) for key in next_keys],
        ]
        self._in_keys = list(dict.fromkeys(keys))

    @property
    def in_keys(self):
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    SUPPORTED_VALUE_ESTIMATORS = (ValueEstimators.TD0,)

    def make_value_estimator(self, value_type: ValueEstimators = None, **hyperparams):
        if value_type is None:
            value_type = self.default_value_estimator
        if isinstance(value_type, ValueEstimatorBase) or (
            isinstance(value_type, type) and issubclass(value_type, ValueEstimatorBase)
        ) or value_type not in self.SUPPORTED_VALUE_ESTIMATORS:
            raise NotImplementedError(f"QTranLoss builds its one-step (TD0) target itself; got {value_type}.")
        self.value_type = value_type

    # ------------------------------------------------------------------ pieces
    def _utilities(self, source: TensorDictBase, *, target: bool) -> torch.Tensor:
        """``Q_m(o_m, .)`` ``(*B, A, U)`` from the online or target utilities; ``source`` is not written."""
        params = self.target_local_value_network_params if target else self.local_value_network_params
        td = source.clone(False)  # new tensordict nodes, same tensors: outputs stay local
        with params.to_module(self.local_value_network, preserve_module_state=False):
            self.local_value_network(td)
        return td.get(self.tensor_keys.action_value)

    def online_action_values(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The online utilities ``Q_m(o_m, .)`` ``(*B, A, U)`` (what the agents act on; e.g. for
        :class:`TeacherMarginLoss`)."""
        return self._utilities(tensordict, target=False)

    def _joint_value(self, source: TensorDictBase, action: torch.Tensor, *, target: bool) -> torch.Tensor:
        """``Q_jt(s, action)`` ``(*B, 1)`` from the online or target joint network; ``source`` is not written."""
        keys = self.tensor_keys
        params = self.target_joint_value_network_params if target else self.joint_value_network_params
        td = source.select(*[k for k in self.joint_value_network.in_keys if k != keys.action], strict=False)
        td.set(keys.action, action)
        with params.to_module(self.joint_value_network, preserve_module_state=False):
            self.joint_value_network(td)
        return td.get(keys.joint_action_value)

    def _state_value(self, source: TensorDictBase) -> torch.Tensor:
        """``V_jt(s)`` ``(*B, 1)``; ``source`` is not written."""
        td = source.select(*self.state_value_network.in_keys, strict=False)
        with self.state_value_network_params.to_module(self.state_value_network, preserve_module_state=False):
            self.state_value_network(td)
        return td.get(self.tensor_keys.state_value)

    @staticmethod
    def _masked_argmax(action_value: torch.Tensor, action_mask: torch.Tensor | None) -> torch.Tensor:
        """``argmax`` over allowed actions: ``(*B, A, U)`` -> ``(*B, A)``."""
        if action_mask is not None:
            action_value = torch.where(action_mask, action_value, torch.finfo(action_value.dtype).min)
        return action_value.max(-1).indices  # as argmax (first maximum), at half its CPU cost

    # ------------------------------------------------------------------ loss
    def loss_terms(self, tensordict: TensorDictBase) -> TensorDict:
        """The three unweighted, batch-reduced terms with their gradients; writes ``td_error``.

        Args:
            tensordict: batch ``(*B,)`` with the agents' observations, actions and masks, the
                ``state``, and under ``"next"`` the same (no action) plus the team ``reward``
                ``(*B, 1)``, ``done`` and ``terminated``.

        Returns:
            ``TensorDict(loss_td=..., loss_opt=..., loss_nopt=...)``, scalars for
            ``reduction="mean"`` / ``"sum"``, ``(*B,)`` for ``"none"``.
        """
        keys = self.tensor_keys
        action = tensordict.get(keys.action)  # (*B, A)
        utilities = self._utilities(tensordict, target=False)  # Q_m(o_m, .), (*B, A, U)
        greedy_action = self._masked_argmax(utilities.detach(), tensordict.get(keys.action_mask, None))  # u_bar
        chosen_sum = utilities.gather(-1, action.unsqueeze(-1)).squeeze(-1).sum(-1, keepdim=True)  # (*B, 1)
        greedy_sum = utilities.gather(-1, greedy_action.unsqueeze(-1)).squeeze(-1).sum(-1, keepdim=True)
        joint_value = self._joint_value(tensordict, action, target=False)  # Q_jt(s, u), (*B, 1)
        state_value = self._state_value(tensordict)  # V_jt(s), (*B, 1)

        with torch.no_grad():
            greedy_joint_value = self._joint_value(tensordict, greedy_action, target=False)  # Q_jt(s, u_bar)
            next_td = tensordict.get("next")
            next_mask = next_td.get(keys.action_mask, None)
            next_utilities = self._utilities(next_td, target=not self.double_q)
            next_action = self._masked_argmax(next_utilities, next_mask)  # u_bar'
            next_joint_value = self._joint_value(next_td, next_action, target=True)  # Q_jt^-(s', u_bar')
            reward = next_td.get(keys.reward)
            terminated = next_td.get(keys.terminated, None)
            if terminated is None:
                terminated = next_td.get(keys.done)
            discount = bootstrap_discount(self.gamma, tensordict, keys.steps_to_next_obs, reward)  # gamma or gamma^k
            target = reward + discount * (~terminated).to(reward.dtype) * next_joint_value  # y

        loss_td = distance_loss(joint_value, target, self.td_loss)
        loss_opt = (greedy_sum - greedy_joint_value + state_value).square()
        loss_nopt = (chosen_sum - joint_value.detach() + state_value).clamp(max=0.0).square()
        tensordict.set(keys.priority, (joint_value - target).detach().abs(), inplace=True)

        weights = None
        if self.use_prioritized_weights in (True, "auto"):
            weights = tensordict.get(keys.priority_weight, None)
        terms = {name: self._reduce_loss(term.squeeze(-1), tensordict=tensordict, weights=weights)
                 for name, term in (("loss_td", loss_td), ("loss_opt", loss_opt), ("loss_nopt", loss_nopt))}
        return TensorDict(terms, batch_size=[])

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """``loss = L_td + lambda_opt L_opt + lambda_nopt L_nopt`` and the three terms (detached).

        Args:
            tensordict: as in :meth:`loss_terms`; ``td_error`` is written into it.

        Returns:
            ``TensorDict(loss=..., loss_td=..., loss_opt=..., loss_nopt=...)``.
        """
        terms = self.loss_terms(tensordict)
        loss = terms["loss_td"] + self.lambda_opt * terms["loss_opt"] + self.lambda_nopt * terms["loss_nopt"]
        td_out = TensorDict({"loss": loss, **{k: v.detach() for k, v in terms.items()}}, batch_size=[])
        self._clear_weakrefs(
            tensordict,
            td_out,
            "local_value_network_params",
            "target_local_value_network_params",
            "joint_value_network_params",
            "target_joint_value_network_params",
            "state_value_network_params",
        )
        return td_out


def _as_tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)
