"""ZD-RL: distributional value decomposition trained with the quantile Huber loss (paper III-B).

Environment-agnostic: the loss sees agent groups, actions, masks, a team reward and a state.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torch.nn import functional as F
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import ValueEstimators
from torchrl.objectives.value import ValueEstimatorBase

from uavtrack_rl.modules.quantile import QuantileAgentNet
from uavtrack_rl.objectives._discount import bootstrap_discount

__all__ = ["ZDRLLoss", "quantile_fractions", "quantile_huber_loss", "TAU_GRIDS"]

TAU_GRIDS = ("paper", "midpoint")


def quantile_fractions(
    n_quantiles: int,
    grid: str = "paper",
    *,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """The quantile fractions ``tau_1..tau_N`` shared by all agents, shape ``(N,)``.

    Args:
        n_quantiles: ``N``.
        grid: ``"paper"``: ``tau_i = i / N`` (section III-A, as written; ``tau_N = 1``) or
            ``"midpoint"``: ``tau_i = (2i - 1) / (2N)`` (QR-DQN).
    """
    if n_quantiles < 1:
        raise ValueError(f"n_quantiles must be >= 1, got {n_quantiles}.")
    if grid not in TAU_GRIDS:
        raise ValueError(f"tau_grid={grid!r} is not supported; allowed: {TAU_GRIDS}.")
    i = torch.arange(1, n_quantiles + 1, dtype=dtype, device=device)
    if grid == "paper":
        return i / n_quantiles
    return (2 * i - 1) / (2 * n_quantiles)


def quantile_huber_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    taus: torch.Tensor,
    eta: float = 1.0,
    *,
    reduction: str = "mean",
) -> torch.Tensor:
    """Quantile Huber loss of eq. 18.

    ``u_ij = target_j - pred_i``;
    ``loss = mean_batch sum_i mean_j |tau_i - 1{u_ij < 0}| * G_eta(u_ij) / eta`` with
    ``G_eta(u) = u^2 / 2`` if ``|u| <= eta`` else ``eta (|u| - eta / 2)``. The asymmetric weight uses
    the predicted side's fraction ``tau_i`` and the detached sign of ``u``.

    Args:
        pred: predicted quantiles ``(*B, N)``, ``pred[..., i]`` at fraction ``taus[i]``.
        target: target samples ``(*B, N')`` (no gradient expected).
        taus: fractions ``(N,)``.
        eta: Huber threshold (paper's eta).
        reduction: ``"mean"`` (over the batch, a scalar), ``"sum"`` or ``"none"`` (``(*B,)``).
    """
    pred_i = pred.unsqueeze(-1).expand(*pred.shape, target.shape[-1])  # (*B, N, N')
    target_j = target.unsqueeze(-2).expand_as(pred_i)
    huber = F.huber_loss(pred_i, target_j, reduction="none", delta=eta)  # G_eta(u_ij)
    weight = (taus.unsqueeze(-1) - (target_j < pred_i).to(pred.dtype)).abs()  # 1{u_ij < 0}: no grad
    per_sample = (weight * huber).mean(-1).sum(-1) / eta  # sum_i mean_j, (*B,)
    if reduction == "none":
        return per_sample
    if reduction == "sum":
        return per_sample.sum()
    if reduction == "mean":
        return per_sample.mean()
    raise ValueError(f"reduction={reduction!r}; allowed: 'mean', 'sum', 'none'.")


def _find_quantile_head(
    network: TensorDictModuleBase, quantiles_key: NestedKey
) -> TensorDictModule | None:
    """The :class:`QuantileAgentNet` module that alone produces ``quantiles_key``, if any.

    It must be the network's first module (so it reads raw tensordict entries) and no later
    module may overwrite ``quantiles_key``; then the loss may call its cheaper heads directly.
    """
    first = network
    while isinstance(first, TensorDictSequential):
        first = first.module[0]
    if not (
        isinstance(first, TensorDictModule)
        and isinstance(first.module, QuantileAgentNet)
        and len(first.in_keys) == 1
        and list(first.out_keys) == [quantiles_key]
    ):
        return None
    for module in network.modules():
        if (
            module is not first
            and isinstance(module, TensorDictModuleBase)
            and not isinstance(module, TensorDictSequential)
            and quantiles_key in module.out_keys
        ):
            return None
    return first


class ZDRLLoss(LossModule):
    r"""The ZD-RL loss (Z function decomposition, paper section III, eqs. 17-18).

    Each agent ``m`` has a quantile network giving ``Z_m(o_m, a, tau_i)``, ``i = 1..N``, at the
    fixed fractions ``tau`` (:func:`quantile_fractions`). The agents' chosen-action quantiles are
    mixed into the global ``Z_T`` by a mixer (:class:`~uavtrack_rl.modules.ZDMixer`, eq. 17):

    .. math::

        Z_T(o, a, \tau_i) = \sum_m M_m(o_m, a_m)
            + \sum_m \big(Z_m(o_m, a_m, \tau_i) - M_m(o_m, a_m)\big),
        \qquad M_m = \tfrac1N \textstyle\sum_i Z_m(o_m, a_m, \tau_i).

    The target uses the greedy next joint action over *allowed* actions,
    :math:`a'_m = \arg\max_{a \in \mathcal{A}_m(o'_m)} M_m(o'_m, a)`, evaluated with the target
    network (``double_q=False``, DFAC) or the online network (``double_q=True``), and the target
    networks' quantiles :math:`y_j = R + \gamma (1 - \text{terminated}) Z_T^-(o', a', \tau_j)`
    (no gradient). With :math:`u_{ij} = y_j - Z_T(o, a, \tau_i)` the loss is (eq. 18)

    .. math::

        \mathcal{L} = \mathbb{E}_{\text{batch}} \sum_{i=1}^N \frac1N \sum_{j=1}^N
            \big|\tau_i - \mathbb{1}\{u_{ij} < 0\}\big| \, \frac{G_\eta(u_{ij})}{\eta},

    :math:`G_\eta` the Huber function (:func:`quantile_huber_loss`). Eq. 19's "+" is a typo; the
    loss is minimised.

    Target parameters for both networks are created here, so :class:`~torchrl.objectives.HardUpdate`
    and :class:`~torchrl.objectives.SoftUpdate` work on this loss unchanged.

    Args:
        local_value_network (TensorDictModuleBase): writes the per-agent quantiles
            ``action_quantiles`` ``(*B, A, U, N)`` from the agents' observations, e.g.
            ``make_zdrl_actor(...).value_network``.
        mixer_network (TensorDictModule or nn.Module): maps ``chosen_action_quantiles``
            ``(*B, A, N)`` (and, if it needs it, ``state``) to ``global_quantiles`` ``(*B, N)``,
            e.g. :func:`~uavtrack_rl.modules.make_zd_mixer_module`. A bare
            :class:`~uavtrack_rl.modules.ZDMixer` is wrapped with the default keys.

    Keyword Args:
        gamma (float): discount factor (paper Table III: 0.9).
        n_quantiles (int, optional): ``N``; read from ``mixer_network`` when omitted.
        tau_grid (str): ``"paper"`` (``i/N``) or ``"midpoint"`` (``(2i-1)/(2N)``).
        huber_eta (float): the Huber threshold eta. Defaults to 1.0.
        double_q (bool): ``False``: the target network picks ``a'`` (DFAC); ``True``: the online
            network picks ``a'``, the target network evaluates it. Defaults to ``False``.
        reduction (str): ``"mean"`` (default), ``"sum"`` or ``"none"`` over the batch.
        use_prioritized_weights (str or bool): weight samples by ``priority_weight`` when present
            (``"auto"``, as TorchRL's DQN losses).
        fast_head (bool, optional): when ``local_value_network`` starts with a
            :class:`~uavtrack_rl.modules.QuantileAgentNet` (as ``make_zdrl_actor`` builds it), the
            online pass evaluates only the taken action's ``N`` head rows and the target pass the
            quantile-averaged head for the argmax plus ``a'``'s ``N`` rows, instead of the full
            ``U x N`` head: the same numbers (up to float rounding) at a fraction of the cost.
            ``None`` (default): use it when possible; ``True``: require it; ``False``: always
            evaluate ``local_value_network`` and gather.

    Writes ``td_error`` (the per-sample loss, detached, ``(*B, 1)``) into the input, for a
    prioritized sampler.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from uavtrack_rl.modules import (
        ...     make_agents_action_spec, make_zdrl_actor, make_zd_mixer_module)
        >>> from uavtrack_rl.objectives import ZDRLLoss
        >>> B, A, U, N, obs_dim = 32, 5, 100, 8, 6
        >>> actor = make_zdrl_actor(obs_dim, A, U, N, make_agents_action_spec(A, U))
        >>> loss = ZDRLLoss(actor.value_network, make_zd_mixer_module(A, N), gamma=0.9)
        >>> def agents():
        ...     return TensorDict({"observation": torch.randn(B, A, obs_dim),
        ...                        "action_mask": torch.ones(B, A, U, dtype=torch.bool)}, [B, A])
        >>> td = TensorDict({
        ...     "agents": agents().update({"action": torch.randint(U, (B, A))}),
        ...     "next": TensorDict({
        ...         "agents": agents(),
        ...         "reward": torch.randn(B, 1),
        ...         "done": torch.zeros(B, 1, dtype=torch.bool),
        ...         "terminated": torch.zeros(B, 1, dtype=torch.bool)}, [B]),
        ... }, [B])
        >>> out = loss(td)
        >>> out["loss"].shape, td["td_error"].shape
        (torch.Size([]), torch.Size([32, 1]))
    """

    @dataclass
    class _AcceptedKeys:
        """Maintains default values for all configurable tensordict keys.

        This class defines which tensordict keys can be set using '.set_keys(key_name=key_value)'
        and their default values.

        Attributes:
            action_quantiles (NestedKey): where the local value network writes the per-agent
                quantiles ``(*B, A, U, N)``. Defaults to ``("agents", "action_quantiles")``.
            chosen_action_quantiles (NestedKey): where the chosen-action quantiles ``(*B, A, N)``
                are written for the mixer. Defaults to ``("agents", "chosen_action_quantiles")``.
            global_quantiles (NestedKey): where the mixer writes ``Z_T`` ``(*B, N)``.
                Defaults to ``"chosen_action_quantiles"``.
            action (NestedKey): the agents' actions (categorical index, ``(*B, A)``).
                Defaults to ``("agents", "action")``.
            action_mask (NestedKey): the allowed-action mask (bool ``(*B, A, U)``), read under
                ``"next"`` for the target argmax; all actions allowed when absent.
                Defaults to ``("agents", "action_mask")``.
            state (NestedKey): the global state, used to wrap a bare mixer that needs it.
                Defaults to ``"state"``.
            priority (NestedKey): where the per-sample loss is written. Defaults to ``"td_error"``.
            reward (NestedKey): team reward ``(*B, 1)`` under ``"next"``. Defaults to ``"reward"``.
            done (NestedKey): under ``"next"``. Defaults to ``"done"``.
            terminated (NestedKey): under ``"next"``; bootstrapping stops only here (a time
                limit is not a termination). Defaults to ``"terminated"``.
            priority_weight (NestedKey): importance weights of a prioritized sampler.
                Defaults to ``"priority_weight"``.
            steps_to_next_obs (NestedKey): slots between a sample's observation and its
                ``"next"`` one (n-step transitions, TorchRL's ``MultiStepTransform``): the target
                discounts by ``gamma ** k``; ``gamma`` when absent. Defaults to ``"steps_to_next_obs"``.
        """

        action_quantiles: NestedKey = ("agents", "action_quantiles")
        chosen_action_quantiles: NestedKey = ("agents", "chosen_action_quantiles")
        global_quantiles: NestedKey = "chosen_action_quantiles"
        action: NestedKey = ("agents", "action")
        action_mask: NestedKey = ("agents", "action_mask")
        state: NestedKey = "state"
        priority: NestedKey = "td_error"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        priority_weight: NestedKey = "priority_weight"
        steps_to_next_obs: NestedKey = "steps_to_next_obs"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0
    out_keys = ["loss"]
    _schedulable_buffers = frozenset({"gamma"})

    local_value_network: TensorDictModule
    local_value_network_params: TensorDictParams
    target_local_value_network_params: TensorDictParams
    mixer_network: TensorDictModule
    mixer_network_params: TensorDictParams
    target_mixer_network_params: TensorDictParams

    def __init__(
        self,
        local_value_network: TensorDictModuleBase,
        mixer_network: TensorDictModule | nn.Module,
        *,
        gamma: float,
        n_quantiles: int | None = None,
        tau_grid: str = "paper",
        huber_eta: float = 1.0,
        double_q: bool = False,
        reduction: str = "mean",
        use_prioritized_weights: str | bool = "auto",
        fast_head: bool | None = None,
    ) -> None:
        super().__init__()
        self._in_keys = None
        if not isinstance(local_value_network, TensorDictModuleBase):
            raise TypeError(
                "local_value_network must be a TensorDictModuleBase writing "
                f"{self.tensor_keys.action_quantiles!r}, got {type(local_value_network)}."
            )
        if not isinstance(mixer_network, TensorDictModuleBase):
            in_keys = [self.tensor_keys.chosen_action_quantiles]
            if getattr(mixer_network, "needs_state", False):
                in_keys.append(self.tensor_keys.state)
            mixer_network = TensorDictModule(
                mixer_network, in_keys=in_keys, out_keys=[self.tensor_keys.global_quantiles]
            )
        if n_quantiles is None:
            n_quantiles = getattr(mixer_network.module, "n_quantiles", None)
            if n_quantiles is None:
                raise ValueError("n_quantiles was not given and the mixer does not define it.")
        if huber_eta <= 0:
            raise ValueError(f"huber_eta must be > 0, got {huber_eta}.")

        self.convert_to_functional(
            local_value_network, "local_value_network", create_target_params=True
        )
        self.convert_to_functional(mixer_network, "mixer_network", create_target_params=True)

        self.register_buffer("gamma", torch.tensor(float(gamma)))
        self.register_buffer("taus", quantile_fractions(n_quantiles, tau_grid))
        self.n_quantiles = n_quantiles
        self.tau_grid = tau_grid
        self.huber_eta = float(huber_eta)
        self.double_q = double_q
        self.reduction = reduction
        self.use_prioritized_weights = use_prioritized_weights
        self.fast_head = fast_head
        self._set_quantile_head()

    def _set_quantile_head(self) -> None:
        head = None
        if self.fast_head is not False:
            module = _find_quantile_head(self.local_value_network, self.tensor_keys.action_quantiles)
            if module is not None:
                name = next(
                    name
                    for name, sub in self.local_value_network.named_modules()
                    if sub is module.module
                )
                # where the QuantileAgentNet's stacked MLP parameters sit in the functional params
                params_key = (*name.split("."), "mlp", "params") if name else ("mlp", "params")
                head = (module.module, _as_tuple(module.in_keys[0]), params_key)
            elif self.fast_head:
                raise ValueError(
                    "fast_head=True needs a local_value_network whose first module is a "
                    "TensorDictModule(QuantileAgentNet) writing "
                    f"{self.tensor_keys.action_quantiles!r} (see make_zdrl_actor)."
                )
        # kept out of the module tree: its parameters are the local value network's
        self.__dict__["_quantile_head"] = head
        mixer = self.mixer_network
        self.__dict__["_mixer_direct"] = (
            type(mixer) is TensorDictModule
            and getattr(mixer, "_kwargs", None) is None
            and getattr(mixer, "method", None) is None
            and len(mixer.out_keys) == 1
        )

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        # the one-step target is built in forward; no value estimator to forward keys to
        self._set_quantile_head()
        self._set_in_keys()

    def _set_in_keys(self):
        value_keys = [*self.local_value_network.in_keys, *self.mixer_network.in_keys]
        value_keys = [k for k in value_keys if k != self.tensor_keys.chosen_action_quantiles]
        keys = [
            self.tensor_keys.action,
            ("next", self.tensor_keys.reward),
            ("next", self.tensor_keys.done),
            ("next", self.tensor_keys.terminated),
            *value_keys,
            *[("next", *_as_tuple(key)) for key in value_keys],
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
            raise NotImplementedError(
                f"ZDRLLoss builds its one-step (TD0) distributional target itself; got {value_type}."
            )
        self.value_type = value_type

    def _gather_actions(self, action_quantiles: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``(*B, A, U, N)`` gathered at ``action`` ``(*B, A)`` -> ``(*B, A, N)``."""
        index = action.unsqueeze(-1).unsqueeze(-1).expand(*action.shape, 1, self.n_quantiles)
        return action_quantiles.gather(-2, index).squeeze(-2)

    @staticmethod
    def _masked_argmax(action_value: torch.Tensor, action_mask: torch.Tensor | None) -> torch.Tensor:
        """``argmax`` over allowed actions: ``(*B, A, U)`` -> ``(*B, A)``."""
        if action_mask is not None:
            action_value = torch.where(action_mask, action_value, torch.finfo(action_value.dtype).min)
        return action_value.max(-1).indices  # = argmax (first maximum), faster on CPU

    def online_action_values(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``M_m(o_m, a)`` ``(*B, A, U)``: the online quantile means of every action (with gradients;
        unmasked), as the greedy policy ranks them (e.g. for :class:`TeacherMarginLoss`)."""
        if self._quantile_head is not None:
            net, observation_key, params_key = self._quantile_head
            return net.action_means(tensordict.get(observation_key), self.local_value_network_params.get(params_key))
        td = tensordict.clone(False)
        with self.local_value_network_params.to_module(self.local_value_network, preserve_module_state=False):
            self.local_value_network(td)
        return td.get(self.tensor_keys.action_quantiles).mean(-1)

    def _agent_quantiles_fast(self, tensordict: TensorDictBase, with_values: bool = False) -> tuple[torch.Tensor, ...]:
        """Chosen quantiles ``Z_m(o, a)`` and target ``Z_m^-(o', a')``, both ``(*B, A, N)``, and
        with ``with_values`` the online quantile means ``(*B, A, U)`` of the same body pass (else None).

        Calls the :class:`QuantileAgentNet` heads with the functional parameters directly:
        the taken action's rows online, the quantile-averaged head for ``a'``.
        """
        net, observation_key, params_key = self._quantile_head
        params = self.local_value_network_params.get(params_key)
        action = tensordict.get(self.tensor_keys.action)
        chosen = net.chosen_quantiles(tensordict.get(observation_key), action, params, with_means=with_values)
        chosen, values = chosen if with_values else (chosen, None)
        with torch.no_grad():
            next_observation = tensordict.get(("next", *observation_key))
            next_mask = tensordict.get(("next", *_as_tuple(self.tensor_keys.action_mask)), None)
            target_params = self.target_local_value_network_params.get(params_key)
            if self.double_q:  # the online network picks a', the target network evaluates it
                next_action = self._masked_argmax(net.action_means(next_observation, params), next_mask)
                next_chosen = net.chosen_quantiles(next_observation, next_action, target_params)
            else:
                next_chosen = net.greedy_quantiles(next_observation, next_mask, target_params)[1]
        return chosen, next_chosen, values

    def _agent_quantiles_generic(self, tensordict: TensorDictBase, with_values: bool = False) -> tuple[torch.Tensor, ...]:
        """As :meth:`_agent_quantiles_fast`, from the full ``(*B, A, U, N)`` output of the network."""
        keys = self.tensor_keys
        td = tensordict.clone(False)  # new tensordict nodes, same tensors: outputs stay local
        with self.local_value_network_params.to_module(
            self.local_value_network, preserve_module_state=False
        ):
            self.local_value_network(td)
        chosen = self._gather_actions(td.get(keys.action_quantiles), td.get(keys.action))
        values = td.get(keys.action_quantiles).mean(-1) if with_values else None
        next_td = td.get("next")
        next_mask = next_td.get(keys.action_mask, None)
        with torch.no_grad():
            if self.double_q:
                with self.local_value_network_params.to_module(
                    self.local_value_network, preserve_module_state=False
                ):
                    self.local_value_network(next_td)
                next_mean = next_td.get(keys.action_quantiles).mean(-1)
                next_action = self._masked_argmax(next_mean, next_mask)
            with self.target_local_value_network_params.to_module(
                self.local_value_network, preserve_module_state=False
            ):
                self.local_value_network(next_td)
            next_quantiles = next_td.get(keys.action_quantiles)
            if not self.double_q:
                next_action = self._masked_argmax(next_quantiles.mean(-1), next_mask)
            next_chosen = self._gather_actions(next_quantiles, next_action)
        return chosen, next_chosen, values

    def _mix(self, source: TensorDictBase, chosen: torch.Tensor, *, target: bool) -> torch.Tensor:
        """Eq. 17 through the (online or target) mixer: ``(*B, A, N)`` -> ``Z_T`` ``(*B, N)``.

        ``source`` provides the mixer's other inputs (e.g. ``state``) and is not written to.
        """
        params = self.target_mixer_network_params if target else self.mixer_network_params
        if params.is_empty():  # e.g. the paper's sum mixer: nothing to swap in
            return self._call_mixer(source, chosen)
        with params.to_module(self.mixer_network, preserve_module_state=False):
            return self._call_mixer(source, chosen)

    def _call_mixer(self, source: TensorDictBase, chosen: torch.Tensor) -> torch.Tensor:
        keys = self.tensor_keys
        mixer = self.mixer_network
        if self._mixer_direct:  # a plain TensorDictModule: call its module on the tensors
            inputs = [
                chosen if key == keys.chosen_action_quantiles else source.get(key)
                for key in mixer.in_keys
            ]
            return mixer.module(*inputs)
        td = source.clone(False)
        td.set(keys.chosen_action_quantiles, chosen)
        return mixer(td).get(keys.global_quantiles)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Computes the ZD-RL loss on a batch of joint transitions; writes ``td_error``.

        Args:
            tensordict: batch ``(*B,)`` with the agents' observations, actions and masks, the
                mixer's inputs (e.g. ``state``), and under ``"next"`` the same observations plus
                the team ``reward`` ``(*B, 1)``, ``done`` and ``terminated``.

        Returns:
            ``TensorDict(loss=<scalar>)``.
        """
        return self.forward_with_action_values(tensordict, with_values=False)[0]

    def forward_with_action_values(self, tensordict: TensorDictBase,
                                   with_values: bool = True) -> tuple[TensorDict, torch.Tensor | None]:
        """:meth:`forward`'s output and :meth:`online_action_values` ``(*B, A, U)`` from the same
        online body pass (one forward and one backward through the agents' network for both), for a
        loss term on every action such as :class:`TeacherMarginLoss`'s; None without ``with_values``."""
        keys = self.tensor_keys
        if self._quantile_head is not None:
            chosen, next_chosen, values = self._agent_quantiles_fast(tensordict, with_values)
        else:
            chosen, next_chosen, values = self._agent_quantiles_generic(tensordict, with_values)

        pred = self._mix(tensordict, chosen, target=False)  # Z_T(o, a, tau_i), (*B, N), eq. 17
        with torch.no_grad():  # y_j = R + gamma^k (1 - terminated) Z_T^-(o', a', tau_j), k = 1 or n
            next_td = tensordict.get("next")
            next_global = self._mix(next_td, next_chosen, target=True)
            reward = next_td.get(keys.reward)  # (*B, 1)
            terminated = next_td.get(keys.terminated, None)
            if terminated is None:
                terminated = next_td.get(keys.done)
            discount = bootstrap_discount(self.gamma, tensordict, keys.steps_to_next_obs, reward)  # gamma or gamma^k
            target = reward + discount * (~terminated).to(reward.dtype) * next_global

        loss = quantile_huber_loss(pred, target, self.taus, self.huber_eta, reduction="none")  # eq. 18
        tensordict.set(keys.priority, loss.detach().unsqueeze(-1), inplace=True)
        weights = None
        if self.use_prioritized_weights in (True, "auto"):
            weights = tensordict.get(keys.priority_weight, None)
        loss = self._reduce_loss(loss, tensordict=tensordict, weights=weights)
        td_out = TensorDict(loss=loss)
        self._clear_weakrefs(
            tensordict,
            td_out,
            "local_value_network_params",
            "target_local_value_network_params",
            "mixer_network_params",
            "target_mixer_network_params",
        )
        return td_out, values


def _as_tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)
