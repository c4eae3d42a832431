"""The batched TorchRL environment of the paper's section II (docs/model.md).

One controlled *active* UAV (index 0: transmits, picks power, yaw, pitch) and ``n_passive`` passive
UAVs (receive the echo, pick yaw and pitch) track a target whose path is scripted. Each slot the BS
turns the passive UAVs' range sums into a position with TSWLS; the team reward is minus the
positioning error minus constraint penalties. All E scenarios step together; there is no Python loop
over scenarios or agents.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any, NamedTuple

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.data import Binary, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from uavtrack_rl.config import ChannelConfig, EnvConfig, validate_env_config
from uavtrack_rl.envs.placement import sample_start
from uavtrack_rl.envs.planning import CRLBPlanner
from uavtrack_rl.localization import CVCovariance, TrackState, crlb_rmse, tswls
from uavtrack_rl.localization import init_track, ml_localize, pcrlb_init, pcrlb_step, position_rmse, track_step
from uavtrack_rl.sim import (
    bs_link,
    capped_speed,
    distance,
    flight_energy,
    make_trajectory,
    range_variance,
    step_uavs,
    transmit_energy,
)

_DROPPED_VARIANCE_SCALE = 1e12  # a range that missed the deadline gets (almost) zero weight
_DB_TO_NEPER = math.log(10.0) / 10.0  # 10^(x/10) = exp(x * this)


@contextlib.contextmanager
def _intra_op_threads(n: int):
    """Run the block with ``n`` torch intra-op threads (``0``: unchanged), then restore the count.

    Results do not depend on it: the env's ops are elementwise or reduce within a row.
    """
    previous = torch.get_num_threads()
    if n <= 0 or n == previous:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _put(buffer: Tensor, idx: Tensor, value: Any) -> Tensor:
    """``buffer`` with rows ``idx`` replaced by ``value``, as a new tensor."""
    out = buffer.clone()
    out[idx] = value
    return out


class Measurement(NamedTuple):
    """What one sensing slot produces (all batched over the scenarios it was computed for)."""

    range_sums: Tensor  # (n, M) measured r_hat (m)
    estimate: Tensor  # (n, 3) BS estimate (m)
    error: Tensor  # (n,) ||s_hat - s|| (m)
    crlb: Tensor  # (n,) CRLB RMSE of this geometry (m)
    snr_db: Tensor  # (n, M) sensing SNR
    bs_snr_db: Tensor  # (n, M) passive-to-BS SNR
    outage: Tensor  # (n, M) bool, report missed the deadline
    failed: Tensor  # (n,) bool, TSWLS ill-conditioned or < 4 ranges reached the BS
    transmit_energy: Tensor  # (n,) active UAV's transmit energy this slot (J)
    track: Tensor  # (n, 27) packed TrackState of localization=tracking (float64); (n, 0) otherwise
    pcrlb_cov: Tensor  # (n, 21) packed posterior-CRLB covariance of localization=tracking; (n, 0) otherwise


class UAVTrackingEnv(EnvBase):
    """Cooperative multi-UAV 3D target tracking, batched over ``num_envs`` scenarios.

    Spec layout (docs/model.md §10), with E = ``num_envs``, A = ``1 + n_passive``, U = the active UAV's joint
    (power, yaw, pitch) action count:

    - ``("agents", "observation")`` ``(E, A, obs_dim)``: scaled position, ``cos/sin`` heading, scaled
      range sum (0 for the active UAV), optional estimate and teammate offsets, time and the BS's
      suggested move (``env.obs.planner_hint``);
    - ``("agents", "action")`` ``(E, A)`` categorical over U (power is the slowest digit),
      ``("agents", "action_mask")`` ``(E, A, U)`` (passive rows allow the first ``n_yaw*n_pitch``);
    - ``"state"`` ``(E, A*obs_dim)``; ``"reward"`` ``(E, 1)`` and ``("agents", "reward")`` ``(E, A, 1)``;
      ``done``/``terminated``/``truncated`` ``(E, 1)`` (the end at V slots is a truncation);
    - per-slot info: ``target_position``, ``estimate``, ``error_m``, ``crlb_m``, ``snr_db``,
      ``bs_snr_db``, ``outage``, ``localization_failed``, ``violations``, ``altitude_violations``,
      ``transmit_energy_j``, ``("agents", "flight_energy_j")``, ``step_count``; with
      ``localization.name = tracking`` also ``pcrlb_m`` (the posterior CRLB of the filter's model).

    Args:
        env_cfg: :class:`uavtrack_rl.config.EnvConfig`.
        channel_cfg: :class:`uavtrack_rl.config.ChannelConfig`.
        num_envs: E.
        device: torch device of every tensor.
        seed: seed of the env's own generator.
        dtype: float dtype of positions and observations.
        scenario_copies: ``C`` dividing ``num_envs``: every random draw (paths, starts, noise, shadowing)
            is made for ``num_envs / C`` scenarios and repeated for each copy, so rows
            ``c * num_envs / C + i`` all replay scenario ``i`` of an env of ``num_envs / C`` with the same
            seed, draw for draw: C policies evaluated on the same scenarios in one rollout. Every
            scenario then resets at once (an evaluation's episodes all end together).
    """

    batch_locked = True

    def __init__(self, env_cfg: EnvConfig, channel_cfg: ChannelConfig, num_envs: int = 1,
                 device: Any = "cpu", seed: int = 0, dtype: torch.dtype = torch.float32, scenario_copies: int = 1):
        validate_env_config(env_cfg, channel_cfg)
        if num_envs < 1:
            raise ValueError(f"invalid num_envs={num_envs!r}: must be >= 1")
        if scenario_copies < 1 or num_envs % scenario_copies:
            raise ValueError(f"invalid scenario_copies={scenario_copies!r}: must be >= 1 and divide num_envs={num_envs}")
        self.scenario_copies = scenario_copies
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.cfg, self.channel_cfg, self.dtype = env_cfg, channel_cfg, dtype
        self.num_envs = num_envs
        self.n_passive = env_cfg.n_passive
        self.n_agents = 1 + self.n_passive
        kin = env_cfg.kinematics
        f = dict(device=self.device, dtype=dtype)
        self._yaw_grid = torch.tensor([math.radians(a) for a in kin.yaw_grid_deg], **f)
        self._pitch_grid = torch.tensor([math.radians(a) for a in kin.pitch_grid_deg], **f)
        self._power_levels = torch.tensor(list(env_cfg.sensing.power_levels_w), **f)
        self._bs_position = torch.tensor(list(env_cfg.bs_position_m), **f)
        self.n_moves = len(kin.yaw_grid_deg) * len(kin.pitch_grid_deg)
        # Speed and flight energy depend on the pitch alone (one commanded speed): tabulate them.
        en = env_cfg.energy
        consts = dict(induced_power_w=en.induced_power_w, hover_induced_velocity_mps=en.hover_induced_velocity_mps,
                      parasite_coeff=en.parasite_coeff, weight_n=en.weight_n,
                      blade_profile_power_w=en.blade_profile_power_w, tip_speed_mps=en.tip_speed_mps)
        commanded = torch.full_like(self._pitch_grid, kin.speed_mps)
        self._speed_by_pitch = commanded if en.flight_cap_j is None else capped_speed(  # docs/model.md §8 [D]
            commanded, self._pitch_grid, kin.dt_s, en.flight_cap_j, include_blade_profile=en.include_blade_profile,
            **consts)
        self._flight_j_by_pitch = flight_energy(self._speed_by_pitch, self._pitch_grid, kin.dt_s,
                                                include_blade_profile=en.include_blade_profile, **consts)
        self.n_actions = len(env_cfg.sensing.power_levels_w) * self.n_moves
        self.full_power_offset = self.n_actions - self.n_moves  # the active UAV's action of move 0 at p_max
        # Per-action tables (docs/model.md §10: action = power index * n_moves + move, move = yaw index * n_pitch
        # + pitch index; a passive UAV's action is read as its move, action % n_moves): one gather
        # per quantity in the step instead of integer divisions (an int64 % over (E, A) alone cost
        # about 0.1 ms of a 5.6 ms step at E = 4096) and advanced indexing.
        n_pitch = len(kin.pitch_grid_deg)
        move = torch.arange(self.n_actions, device=self.device) % self.n_moves
        self._yaw_by_action = self._yaw_grid[move // n_pitch]
        self._pitch_by_action = self._pitch_grid[move % n_pitch]
        self._speed_by_action = self._speed_by_pitch[move % n_pitch]
        self._flight_j_by_action = self._flight_j_by_pitch[move % n_pitch]
        self._power_by_action = self._power_levels.repeat_interleave(self.n_moves)  # the active UAV's p_0
        mask = torch.zeros(self.n_agents, self.n_actions, dtype=torch.bool, device=self.device)
        mask[0] = True
        mask[1:, : self.n_moves] = True
        self._action_mask = mask.expand(num_envs, -1, -1)  # a constant view, never written to
        # env.obs.planner_hint: the BS's CRLB-greedy suggestion, from the same tables as the planner policy
        self._planner = (CRLBPlanner(self, env_cfg.obs.planner_hint_passes, "env.obs.planner_hint_passes")
                         if env_cfg.obs.planner_hint != "none" else None)
        self.obs_dim = (6 + 3 * env_cfg.obs.include_estimate + 3 * self.n_passive * env_cfg.obs.include_teammates
                        + env_cfg.obs.include_time + self.n_moves * (self._planner is not None))
        self._make_specs()
        # Per-scenario state buffers.
        e, a, v = num_envs, self.n_agents, env_cfg.episode_slots
        self._uav_pos = torch.zeros(e, a, 3, **f)
        self._heading = torch.zeros(e, a, **f)
        self._target_path = torch.zeros(e, v + 1, 3, **f)
        self._path_row = torch.arange(e, device=self.device) * (v + 1)  # row of (scenario, slot 0) in the flat path
        self._t = torch.zeros(e, dtype=torch.long, device=self.device)
        self._estimate = torch.zeros(e, 3, **f)
        self._range_sums = torch.zeros(e, self.n_passive, **f)
        self._last: Measurement | None = None  # latest measurement of every scenario
        self._set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        e, a, m, u = self.num_envs, self.n_agents, self.n_passive, self.n_actions
        dev, dt = self.device, self.dtype

        def real(*shape):
            return Unbounded(shape=(e, *shape), device=dev, dtype=dt)

        def flag(*shape):
            return Binary(n=shape[-1], shape=(e, *shape), device=dev, dtype=torch.bool)

        self.full_observation_spec = Composite(
            agents=Composite(
                observation=Unbounded(shape=(e, a, self.obs_dim), device=dev, dtype=dt),
                action_mask=Binary(n=u, shape=(e, a, u), device=dev, dtype=torch.bool),
                flight_energy_j=Unbounded(shape=(e, a, 1), device=dev, dtype=dt),
                shape=(e, a), device=dev),
            state=real(a * self.obs_dim),
            target_position=real(3), estimate=real(3), error_m=real(1), crlb_m=real(1),
            snr_db=real(m), bs_snr_db=real(m), outage=flag(m), localization_failed=flag(1),
            violations=real(1), altitude_violations=real(1), transmit_energy_j=real(1),
            step_count=Unbounded(shape=(e, 1), device=dev, dtype=torch.long),
            shape=(e,), device=dev)
        if self.cfg.localization.name == "tracking":
            self.full_observation_spec["pcrlb_m"] = real(1)
        self.full_action_spec = Composite(
            agents=Composite(
                action=Categorical(u, shape=(e, a), device=dev, dtype=torch.long,
                                   mask=self._action_mask.contiguous()),
                shape=(e, a), device=dev),
            shape=(e,), device=dev)
        self.full_reward_spec = Composite(
            reward=real(1),
            agents=Composite(reward=Unbounded(shape=(e, a, 1), device=dev, dtype=dt), shape=(e, a),
                             device=dev),
            shape=(e,), device=dev)
        self.full_done_spec = Composite(
            done=flag(1), terminated=flag(1), truncated=flag(1), shape=(e,), device=dev)

    # ------------------------------------------- what planners and scripted policies read
    # The env's own tables (shared, not copies: read them, never write them). A UAV's move is
    # ``yaw index * n_pitch + pitch index`` in ``[0, n_moves)``; the active UAV's action is
    # ``power index * n_moves + move`` (docs/model.md §10).
    @property
    def yaw_grid_rad(self) -> Tensor:
        """``(n_yaw,)`` the yaw grid (rad): a heading change or an absolute heading (``kinematics.yaw_mode``)."""
        return self._yaw_grid

    @property
    def pitch_grid_rad(self) -> Tensor:
        """``(n_pitch,)`` the pitch grid (rad)."""
        return self._pitch_grid

    @property
    def power_levels_w(self) -> Tensor:
        """``(P,)`` the active UAV's transmit powers (W) in config order (``sensing.power_levels_w``);
        the planner, the references and every reset slot transmit at the last one."""
        return self._power_levels

    @property
    def move_yaw_rad(self) -> Tensor:
        """``(n_moves,)`` each move's yaw (rad)."""
        return self._yaw_by_action[: self.n_moves]

    @property
    def move_pitch_rad(self) -> Tensor:
        """``(n_moves,)`` each move's pitch (rad)."""
        return self._pitch_by_action[: self.n_moves]

    @property
    def move_speed_mps(self) -> Tensor:
        """``(n_moves,)`` the speed each move flies (m/s): the commanded speed, or below it under
        ``energy.flight_cap_j`` (docs/model.md §8)."""
        return self._speed_by_action[: self.n_moves]

    @property
    def hint_planner(self) -> CRLBPlanner | None:
        """The planner behind ``env.obs.planner_hint=move`` (None without the hint): the move its
        one-hot columns mark, and its move -> action mapping."""
        return self._planner

    def true_target(self, slot: Tensor) -> Tensor:
        """``(E, 3)`` the true target position (m) at ``slot`` ``(E,)`` (clamped to ``[0, V]``) of each
        scenario's current episode. Ground truth the BS never sees: for analysis only (the
        ``oracle`` planner)."""
        slot = slot.clamp(0, self.cfg.episode_slots)
        return self._target_path.reshape(-1, 3).index_select(0, self._path_row + slot)

    # ---------------------------------------------------------------- seeding
    def _set_seed(self, seed: int | None) -> None:
        self._rng = torch.Generator(device=self.device)
        self._rng.manual_seed(0 if seed is None else int(seed))

    # ---------------------------------------------------------------- physics
    def _copied(self, draw, n: int):
        """``draw(n / C)`` with each of its tensors repeated ``C`` times along the rows (``scenario_copies``)."""
        c = self.scenario_copies
        if c == 1:
            return draw(n)
        out = draw(n // c)
        if isinstance(out, Tensor):
            return out.repeat(c, *[1] * (out.dim() - 1))
        return tuple(x.repeat(c, *[1] * (x.dim() - 1)) for x in out)

    def _normal(self, shape: torch.Size) -> Tensor:
        """Standard normals of ``shape`` (rows first) from the env's generator."""
        return self._copied(lambda n: torch.randn((n, *shape[1:]), generator=self._rng, device=self.device,
                                                  dtype=self.dtype), shape[0])

    def _trajectories(self, n: int) -> Tensor:
        """``(n, V+1, 3)`` target paths for ``n`` new episodes (docs/model.md §3)."""
        return self._copied(self._draw_trajectories, n)

    def _draw_trajectories(self, n: int) -> Tensor:
        t = self.cfg.trajectory
        common = dict(dt_s=self.cfg.kinematics.dt_s, device=self.device, dtype=self.dtype)
        offset = None
        if t.start_jitter_m > 0:
            offset = t.start_jitter_m * (2 * torch.rand(n, 3, generator=self._rng, device=self.device,
                                                        dtype=self.dtype) - 1)
        if t.name == "line":
            params = dict(start_m=t.start_m, end_m=t.end_m, speed_mps=t.speed_mps, offset=offset)
        elif t.name in ("c_curve", "s_curve"):
            phase = None
            if t.phase_jitter_deg > 0:
                phase = math.radians(t.phase_jitter_deg) * (
                    2 * torch.rand(n, generator=self._rng, device=self.device, dtype=self.dtype) - 1)
            params = dict(start_m=t.start_m, speed_mps=t.speed_mps, sweep_deg=t.sweep_deg,
                          climb_mps=t.climb_mps, heading_deg=t.heading_deg, offset=offset, phase=phase)
        else:
            params = dict(start_m=t.start_m, speed_mps=t.speed_mps, max_turn_deg=t.max_turn_deg,
                          max_pitch_deg=t.max_pitch_deg, min_altitude_m=t.min_altitude_m, offset=offset)
        return make_trajectory(t.name, n, self.cfg.episode_slots, generator=self._rng, **params, **common)

    def _measure(self, uav_pos: Tensor, target: Tensor, power_w: Tensor, previous: Tensor | None,
                 target_distance: Tensor) -> Measurement:
        """One sensing slot (docs/model.md §5-§7) for ``n`` scenarios: echo ranges, BS link, TSWLS, CRLB.

        ``target_distance`` is ``(n, A)`` ``||u_m - s||`` (active first).
        """
        cfg, ch = self.cfg, self.channel_cfg
        active, passive = uav_pos[:, 0], uav_pos[:, 1:]
        d0, dm = target_distance[:, 0], target_distance[:, 1:]  # (n,), (n, M)
        noise, sensing = cfg.noise, cfg.sensing
        variance, snr_db = range_variance(  # docs/model.md §5
            noise.model, power_w, d0, dm, k_ref=noise.k_ref, p_ref_w=noise.p_ref_w,
            bandwidth_hz=sensing.bandwidth_hz, processing_gain=noise.processing_gain,
            fixed_snr_db=noise.fixed_snr_db, noise_dbm=sensing.noise_dbm,
            calib_distance_m=noise.calib_distance_m)
        true_sums = d0.unsqueeze(-1) + dm  # eq. 2
        range_sums = true_sums + variance.sqrt() * self._normal(true_sums.shape)
        _, tx_energy = transmit_energy(power_w, torch.exp(snr_db * _DB_TO_NEPER), payload_bits=sensing.payload_bits,
                                       bandwidth_hz=sensing.bandwidth_hz)  # eqs. 5-6
        link = bs_link(  # docs/model.md §7, eqs. 7-12
            passive, self._bs_position, generator=self._rng, noise=self._normal(passive.shape[:-1]),
            X=ch.los_x, Y=ch.los_y,
            eta_los_db=ch.eta_los_db, eta_nlos_db=ch.eta_nlos_db, mu_los=ch.mu_los, mu_nlos=ch.mu_nlos,
            carrier_hz=cfg.link.carrier_hz, shadow_var_los_db2=ch.shadow_var_los_db2,
            shadow_var_nlos_db2=ch.shadow_var_nlos_db2, tx_power_w=cfg.link.tx_power_w,
            noise_dbm=sensing.noise_dbm, bandwidth_hz=sensing.bandwidth_hz,
            payload_bits=cfg.link.payload_bits, deadline_s=cfg.link.deadline_s)
        outage = link.outage
        # [D] a dropped report gets no weight; with < 4 reports the BS keeps its previous estimate.
        bs_variance = torch.where(outage, variance * _DROPPED_VARIANCE_SCALE, variance)
        estimate, failed, track, pcrlb_cov = self._localize(active, passive, range_sums, bs_variance,
                                                            previous, target)
        too_few = (~outage).sum(dim=-1) < 4
        if previous is not None and track.shape[-1] == 0:  # a filter keeps its prediction instead
            estimate = torch.where(too_few.unsqueeze(-1), previous, estimate)
        error = distance(estimate, target)
        crlb = crlb_rmse(target, active, passive, variance)
        return Measurement(range_sums, estimate, error, crlb, snr_db, link.snr_db, outage,
                           failed | too_few, tx_energy, track, pcrlb_cov)

    def _localize(self, active: Tensor, passive: Tensor, range_sums: Tensor, bs_variance: Tensor,
                  previous: Tensor | None, target: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """The BS's estimate (docs/model.md §6, ``localization.name``) for ``n`` scenarios.

        ``previous`` is None at a reset (the measured rows start an episode), else the previous
        estimate of every scenario. The estimators see only what the BS receives; ``target``
        (the truth) feeds the posterior CRLB of ``tracking`` alone, like ``crlb_rmse``. Returns
        the estimate ``(n, 3)``, the failure flag ``(n,)``, the packed filter state ``(n, 27)``
        and posterior-CRLB covariance ``(n, 21)`` (``(n, 0)`` for the per-slot estimators).
        """
        loc = self.cfg.localization
        none = range_sums.new_zeros(range_sums.shape[0], 0)
        if loc.name == "tswls":
            sol = tswls(active, passive, range_sums, bs_variance, refine_steps=loc.refine_steps,
                        fallback=previous, stage2=loc.stage2)
            return sol.position, sol.failed, none, none
        ml = dict(max_steps=loc.ml_max_steps, gate_prob=loc.residual_gate_prob, step_tol_m=loc.ml_step_tol_m)
        if loc.name == "ml":
            sol = ml_localize(active, passive, range_sums, bs_variance, previous=previous,
                              motion_scale_m=loc.motion_scale_m, **ml)
            return sol.position, sol.failed, none, none
        prior = dict(initial_speed_std_mps=loc.initial_speed_std_mps, max_position_std_m=loc.max_position_std_m)
        bound = dict(transmitter=active, receivers=passive, range_variances=bs_variance)
        dt = self.cfg.kinematics.dt_s
        if previous is None:  # a new track from the robust per-slot estimate (docs/model.md §6.5)
            per = ml_localize(active, passive, range_sums, bs_variance, **ml)
            track = init_track(per.position, per.fisher, **prior)
            position, failed = per.position, per.failed
            pcrlb = pcrlb_init(target, **bound, **prior)
        else:
            out = track_step(TrackState.unpack(self._last.track), active, passive, range_sums, bs_variance,
                             dt_s=dt, accel_psd=loc.accel_psd_m2ps3, **prior, **ml)
            track, position, failed = out.state, out.position, out.failed
            pcrlb = pcrlb_step(CVCovariance.unpack(self._last.pcrlb_cov), target, **bound, dt_s=dt,
                               accel_psd=loc.accel_psd_m2ps3)
        return position, failed, track.pack(), pcrlb.pack()

    def _observation(self) -> Tensor:
        """``(E, A, obs_dim)`` per-agent observations (docs/model.md §10) from the state buffers.

        Columns: scaled position (3), ``cos``/``sin`` heading (2), scaled range sum (0 for the
        active UAV), then the optional scaled estimate offset (3), teammates' offsets (3 (A-1)) and
        ``t / V``, then with ``env.obs.planner_hint=move`` a one-hot over the ``U`` moves: the
        planner's pick (``CRLBPlanner.plan_moves`` for the BS's last estimate, from the positions and
        headings as these columns report them, so it equals ``PlannerPolicy``'s move on the same
        state); each is written into one new buffer (no concatenation of temporaries). The offsets
        are in the world frame.
        """
        o, pos = self.cfg.obs, self._uav_pos
        out = torch.empty(self.num_envs, self.n_agents, self.obs_dim, device=self.device, dtype=self.dtype)
        torch.mul(pos, o.position_scale, out=out[..., 0:3])
        torch.cos(self._heading, out=out[..., 3])
        torch.sin(self._heading, out=out[..., 4])
        out[:, 0, 5] = 0.0
        torch.mul(self._range_sums, o.range_scale, out=out[:, 1:, 5])
        column = 6
        if o.include_estimate:
            torch.mul(self._estimate.unsqueeze(1) - pos, o.position_scale, out=out[..., column:column + 3])
            column += 3
        if o.include_teammates:  # the others' positions relative to the UAV, in index order (A-1 of them)
            rel = pos.unsqueeze(1) - pos.unsqueeze(2)  # (E, A, A, 3): [e, i, j] = u_j - u_i
            others = ~torch.eye(self.n_agents, dtype=torch.bool, device=self.device)
            width = 3 * (self.n_agents - 1)
            torch.mul(rel[:, others].view(pos.shape[0], self.n_agents, width), o.position_scale,
                      out=out[..., column:column + width])
            column += width
        if o.include_time:
            out[..., column] = (self._t.to(self.dtype) / self.cfg.episode_slots).unsqueeze(-1)
            column += 1
        if self._planner is not None:  # one-hot of the move the BS suggests (read from the columns above)
            position, heading = self._planner.observed_pose(out)
            moves = self._planner.plan_moves(position, heading, self._estimate, self._action_mask)
            hint = out[..., column:column + self.n_moves]
            hint.zero_()
            hint.scatter_(-1, moves.unsqueeze(-1), 1.0)
        return out

    def _violations(self, target_distance: Tensor) -> Tensor:
        """``(E,)`` number of violated distance constraints ((13e)-(13f)) this slot."""
        c, pos = self.cfg.constraints, self._uav_pos
        # All A(A-1)/2 pairs as A-1 shifted differences (cheaper than gathering pair indices), per coordinate.
        coords = pos.permute(2, 0, 1)  # (3, E, A), a view
        sq = torch.cat([coords[..., k:] - coords[..., :-k] for k in range(1, self.n_agents)], dim=-1).square_()
        d_pair = (sq[0] + sq[1]).add_(sq[2]).sqrt_()
        return (((target_distance < c.l_min_m) | (target_distance > c.l_max_m)).sum(-1)
                + ((d_pair < c.l_min_m) | (d_pair > c.l_max_m)).sum(-1))

    def _output(self, meas: Measurement, target: Tensor, violations: Tensor, altitude: Tensor,
                flight_j: Tensor, reward: Tensor | None, terminated: Tensor) -> TensorDict:
        e, a = self.num_envs, self.n_agents
        obs = self._observation()
        truncated = (self._t >= self.cfg.episode_slots).unsqueeze(-1)
        agents = {"observation": obs, "action_mask": self._action_mask,
                  "flight_energy_j": flight_j.unsqueeze(-1)}
        out = {
            "state": obs.reshape(e, a * self.obs_dim),
            "target_position": target, "estimate": meas.estimate,
            "error_m": meas.error.unsqueeze(-1), "crlb_m": meas.crlb.unsqueeze(-1),
            "snr_db": meas.snr_db, "bs_snr_db": meas.bs_snr_db, "outage": meas.outage,
            "localization_failed": meas.failed.unsqueeze(-1),
            "violations": violations.to(self.dtype).unsqueeze(-1),
            "altitude_violations": altitude.to(self.dtype).unsqueeze(-1),
            "transmit_energy_j": meas.transmit_energy.unsqueeze(-1),
            "step_count": self._t.unsqueeze(-1).clone(),
            **({"pcrlb_m": position_rmse(CVCovariance.unpack(meas.pcrlb_cov)).to(self.dtype).unsqueeze(-1)}
               if meas.pcrlb_cov.shape[-1] else {}),
            "terminated": terminated, "truncated": truncated, "done": terminated | truncated,
        }
        if reward is not None:
            out["reward"] = reward.unsqueeze(-1)
            agents["reward"] = reward.view(e, 1, 1).expand(e, a, 1).clone()
        out["agents"] = TensorDict(agents, batch_size=(e, a), device=self.device)
        return TensorDict(out, batch_size=(e,), device=self.device)

    # ------------------------------------------------------------ reset/step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        with _intra_op_threads(self.cfg.step_threads):
            return self._reset_scenarios(tensordict)

    def _reset_scenarios(self, tensordict: TensorDictBase | None) -> TensorDictBase:
        e = self.num_envs
        idx = torch.arange(e, device=self.device)
        if self._last is not None and tensordict is not None and "_reset" in tensordict.keys():
            idx = tensordict.get("_reset").reshape(e).nonzero().squeeze(-1)
        if idx.numel():
            cfg, init = self.cfg, self.cfg.init
            if self.scenario_copies > 1 and idx.numel() != e:
                raise RuntimeError("an env with scenario_copies > 1 resets all its scenarios at once")
            path = self._trajectories(idx.numel())
            pos, heading = self._copied(lambda n: sample_start(
                path[:n, 0], self.n_agents, mode=init.mode, radius_m=init.radius_m,
                distance_m=init.distance_m, l_min_m=cfg.constraints.l_min_m, z_min_m=cfg.kinematics.z_min_m,
                min_planarity=init.min_planarity, max_tries=init.max_tries, generator=self._rng)[:2], idx.numel())
            # Slot 0 is sensed at full power so the BS has a first estimate (docs/model.md §6.4 fallback).
            full_power, start_d = self._power_levels[-1].expand(idx.numel()), distance(pos, path[:, :1])
            meas = self._measure(pos, path[:, 0], full_power, None, start_d)
            # Out-of-place writes: tensors handed out by earlier steps must not change.
            self._target_path = _put(self._target_path, idx, path)
            self._uav_pos = _put(self._uav_pos, idx, pos)
            self._heading = _put(self._heading, idx, heading)
            self._t = _put(self._t, idx, 0)
            self._estimate = _put(self._estimate, idx, meas.estimate)
            self._range_sums = _put(self._range_sums, idx, meas.range_sums)
            self._last = meas if self._last is None else Measurement(
                *[_put(old, idx, new) for old, new in zip(self._last, meas)])
        target = self._current_target()
        zeros = torch.zeros(e, device=self.device, dtype=self.dtype)
        terminated = torch.zeros(e, 1, dtype=torch.bool, device=self.device)
        violations = self._violations(distance(self._uav_pos, target.unsqueeze(1)))
        return self._output(self._last, target, violations, zeros,
                            zeros.unsqueeze(-1).expand(e, self.n_agents), None, terminated)

    def _current_target(self) -> Tensor:
        """``(E, 3)`` the target at each scenario's current slot."""
        return self._target_path.reshape(-1, 3).index_select(0, self._path_row + self._t)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        with _intra_op_threads(self.cfg.step_threads):
            return self._step_scenarios(tensordict)

    def _step_scenarios(self, tensordict: TensorDictBase) -> TensorDictBase:
        cfg, kin = self.cfg, self.cfg.kinematics
        action = tensordict.get(("agents", "action")).long()
        if cfg.reward.mode == "distance_improvement":  # the diagnostic reward needs the slot's start
            start_distance = distance(self._uav_pos, self._current_target().unsqueeze(1)).mean(-1)
        flat = action.reshape(-1)  # power is the slowest digit (docs/model.md §10), moot for the passive UAVs
        yaw, pitch, speed, flight_j = (table.index_select(0, flat).view(action.shape) for table in (
            self._yaw_by_action, self._pitch_by_action, self._speed_by_action, self._flight_j_by_action))
        power_w = self._power_by_action.index_select(0, action[:, 0])
        self._uav_pos, self._heading, clipped = step_uavs(  # eq. 1
            self._uav_pos, self._heading, yaw, pitch, speed, kin.dt_s, yaw_mode=kin.yaw_mode,
            z_min_m=kin.z_min_m)
        self._t = (self._t + 1).clamp_max(cfg.episode_slots)
        target = self._current_target()
        target_distance = distance(self._uav_pos, target.unsqueeze(1))  # (E, A)
        previous = self._estimate
        meas = self._measure(self._uav_pos, target, power_w, previous, target_distance)
        self._estimate = meas.estimate
        self._range_sums = meas.range_sums
        self._last = meas
        # ((13e)-(13f)) distance constraints plus (6a) E <= E_max (which never binds: docs/model.md §5).
        violations = self._violations(target_distance) + (meas.transmit_energy > cfg.sensing.e_max_j)
        rw = cfg.reward
        if rw.mode == "paper":
            tracking_cost = meas.error.clamp_max(rw.error_clip_m)  # docs/model.md §9
        elif rw.mode == "distance":  # [D] diagnostic: mean UAV-target distance (m)
            tracking_cost = target_distance.mean(-1)
        else:  # [D] diagnostic "distance_improvement": minus its one-slot decrease (m)
            tracking_cost = target_distance.mean(-1) - start_distance
        reward = (-tracking_cost - rw.violation_penalty * violations
                  - rw.energy_weight * meas.transmit_energy)  # docs/model.md §9
        terminated = (violations > 0) if rw.terminate_on_violation else torch.zeros_like(violations, dtype=torch.bool)
        return self._output(meas, target, violations, clipped.sum(-1), flight_j, reward, terminated.unsqueeze(-1))
