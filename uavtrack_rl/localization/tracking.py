"""A tracking filter at the BS and its yardstick, the posterior CRLB (docs/model.md §6.5).

The BS sees the same target slot after slot. `track_step` is a batched iterated extended Kalman
filter (IEKF) with a constant-velocity (CV) motion model, fed by the per-slot range-sum reports.

* State ``x = [s; v]`` (m, m/s), covariance ``P`` in blocks ``P_pp``, ``P_pv``, ``P_vv``.
* Prediction (Bar-Shalom, Li, Kirubarajan 2001, sec. 6.3: continuous white-noise acceleration of
  power spectral density ``q``, the same on every axis): ``F = [[I, dt I], [0, I]]``,
  ``Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]``, ``x <- F x``, ``P <- F P F^T + Q``.
* Update: the measurement ``r_hat = r(s) + n`` (eq. 2) depends on the position alone, so the
  maximum a posteriori (MAP) position minimises ``C(s) + (s - s_pred)^T P_pp^-1 (s - s_pred)``
  (Levenberg-Marquardt from the prediction: the IEKF update); with ``D`` the Fisher
  information of the range sums at the MAP position (docs/model.md §6.2) the posterior is
  ``P_pp <- C = (P_pp^-1 + D)^-1``, ``K_v = P_pv^T P_pp^-1``, ``v <- v + K_v (s_map - s_pred)``,
  ``P_pv <- P_pv - (P_pp - C) K_v^T``, ``P_vv <- P_vv - K_v (P_pp - C) K_v^T``.
* Gate: the weighted residual ``C`` of the reports at the MAP position is tested against the
  per-slot estimator's chi-square gate (``M - 3`` degrees of freedom). For a correct track ``C``
  there lies between the ``chi2_{M-3}`` of the per-slot minimum and the ``chi2_M`` of the
  normalised innovation, so this gate is the stricter one: a false alarm only restarts the
  track, a missed loss keeps it on the wrong branch of the range-sum ambiguity (measured in
  development, pursuit / s_curve: mean error 0.70 x the mean per-slot CRLB with this gate, 0.745
  with the innovation's ``chi2_M`` on the MAP cost). Above the gate the track is *lost* if the per-slot
  estimate passes its own gate and is not flagged (the filter restarts from it), else the
  reports are an *outlier* and only the prediction is kept. Both are flagged ``failed``. The
  per-slot estimate is `.robust.ml_localize` without the prediction as a candidate: a fix
  independent of the track. (Measured in development on s_curve, c_curve, line and random
  targets with pursuit and random flight: giving it the prediction as a candidate, or also
  starting the MAP update from it, costs one more Levenberg-Marquardt run each and changes the
  mean error by less than the spread between those runs: mean error / mean CRLB 0.66-0.68 over
  the eight.)
* Start: ``s`` = the per-slot estimate, ``v = 0``; ``P_pp = (D + I / max_position_std_m^2)^-1``,
  ``P_vv = initial_speed_std_mps^2 I``.

The BS uses only what it receives: the UAVs' reported positions, the range sums and their variance
model, and its own past state; never the true target.

The yardstick (`pcrlb_init`, `pcrlb_step`) is the posterior CRLB of the same model (Tichavsky,
Muravchik, Nehorai 1998): with linear Gaussian dynamics its information recursion is
``J <- (Q + F J^-1 F^T)^-1 + E[H^T R^-1 H]``, i.e. the filter's covariance recursion with the Fisher
information evaluated at the *true* position (the env computes it, like the per-slot CRLB). Its
root ``sqrt(trace(P_pp))`` bounds the RMSE of any estimator averaged over the model's random
paths; on one given path smoother than the model (a straight line) an estimator can go below it.

Every 3x3 block is a tuple of ``(E,)`` tensors and every product is written out (the "structure of
arrays" layout of `._linalg`): no Python loop over scenarios, no LAPACK call.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from ._linalg import Sym3, sym3_adjugate
from .estimator import DEFAULT_COND_MAX
from .robust import (
    DEFAULT_GATE_PROB,
    DEFAULT_MAX_STEPS,
    DEFAULT_STEP_TOL_M,
    RobustResult,
    chi_square_quantile,
    fisher_at,
    levenberg_marquardt,
    ml_localize,
    receiver_frame,
)

__all__ = [
    "COV_SIZE",
    "CVCovariance",
    "DEFAULT_ACCEL_PSD_M2PS3",
    "DEFAULT_INITIAL_SPEED_STD_MPS",
    "DEFAULT_MAX_POSITION_STD_M",
    "TRACK_SIZE",
    "TrackResult",
    "TrackState",
    "cv_predict",
    "init_track",
    "pcrlb_init",
    "pcrlb_step",
    "position_rmse",
    "track_step",
]

#: Acceleration power spectral density ``q`` of the CV model (config
#: ``localization.accel_psd_m2ps3``): the targets turn at up to 15 deg per 1 s slot at 10 m/s,
#: i.e. accelerate by up to about 2.6 m/s^2, and ``q ~ a^2 dt``. Measured on s_curve
#: (``benchmarks/localization_diagnostic.py --estimators tracking --overrides
#: env.localization.accel_psd_m2ps3=Q``), mean error / mean CRLB for q = 1, 2, 5, 10, 20:
#: pursuit 0.770, 0.700, 0.672, 0.667, 0.714; random flight 0.656, 0.561, 0.502, 0.498, 0.507.
DEFAULT_ACCEL_PSD_M2PS3: float = 5.0
#: Prior standard deviation of each velocity component at the start (config
#: ``localization.initial_speed_std_mps``): the trajectories' speed is 10 m/s.
DEFAULT_INITIAL_SPEED_STD_MPS: float = 10.0
#: Prior standard deviation of each position component at the start, on top of the per-slot
#: Fisher information (config ``localization.max_position_std_m``): the UAVs start within 1 km.
DEFAULT_MAX_POSITION_STD_M: float = 1000.0

#: Columns of a packed `TrackState` (position 3, velocity 3, covariance 21) and of a packed
#: `CVCovariance` (21).
COV_SIZE: int = 21
TRACK_SIZE: int = 6 + COV_SIZE

Mat3 = tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]
"""A batch of general 3x3 matrices, row-major entries ``(E,)`` each."""
_SYM_IDX = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))  # the order of `Sym3`


class CVCovariance(NamedTuple):
    """The covariance of ``[s; v]`` in blocks: ``pp`` and ``vv`` symmetric, ``pv`` (row-major,
    ``pv[3 i + j] = cov(s_i, v_j)``); every entry ``(E,)``."""

    pp: Sym3
    pv: Mat3
    vv: Sym3

    def pack(self) -> Tensor:
        """``(E, 21)``."""
        return torch.stack([*self.pp, *self.pv, *self.vv], dim=1)

    @staticmethod
    def unpack(x: Tensor) -> "CVCovariance":
        """Inverse of `pack` for ``x`` ``(E, 21)``."""
        cols = x.T.contiguous().unbind(0)
        return CVCovariance(Sym3(*cols[:6]), tuple(cols[6:15]), Sym3(*cols[15:21]))


class TrackState(NamedTuple):
    """The filter's state: ``position`` ``(3, E)`` m and ``velocity`` ``(3, E)`` m/s (world frame)
    and their `CVCovariance`."""

    position: Tensor
    velocity: Tensor
    cov: CVCovariance

    def pack(self) -> Tensor:
        """``(E, 27)``: position, velocity, covariance."""
        return torch.cat([self.position.T, self.velocity.T, self.cov.pack()], dim=1)

    @staticmethod
    def unpack(x: Tensor) -> "TrackState":
        """Inverse of `pack` for ``x`` ``(E, 27)``."""
        mean = x[:, :6].T.contiguous()
        return TrackState(mean[:3], mean[3:], CVCovariance.unpack(x[:, 6:]))


# --- 3x3 block algebra (structure of arrays) ------------------------------------------------------


def _dot3(a: tuple[Tensor, Tensor, Tensor], b: tuple[Tensor, Tensor, Tensor]) -> Tensor:
    return torch.addcmul(torch.addcmul(a[0] * b[0], a[1], b[1]), a[2], b[2])


def _sym_rows(a: Sym3) -> tuple[tuple[Tensor, Tensor, Tensor], ...]:
    return ((a.a00, a.a01, a.a02), (a.a01, a.a11, a.a12), (a.a02, a.a12, a.a22))


def _mat_rows(m: Mat3) -> tuple[tuple[Tensor, Tensor, Tensor], ...]:
    return (m[0:3], m[3:6], m[6:9])


def _mat_cols(m: Mat3) -> tuple[tuple[Tensor, Tensor, Tensor], ...]:
    return ((m[0], m[3], m[6]), (m[1], m[4], m[7]), (m[2], m[5], m[8]))


def _sym3_inverse(a: Sym3) -> Sym3:
    adj, det = sym3_adjugate(a)
    inv_det = det.reciprocal()
    return Sym3(*(c * inv_det for c in adj))


def _sym3_add(a: Sym3, b: Sym3, alpha: float = 1.0) -> Sym3:
    return Sym3(*(torch.add(x, y, alpha=alpha) for x, y in zip(a, b)))


def _add_identity(a: Sym3, value: float | Tensor) -> Sym3:
    return a._replace(a00=a.a00 + value, a11=a.a11 + value, a22=a.a22 + value)


def _scaled_identity(like: Tensor, value: float) -> Sym3:
    zero = torch.zeros_like(like)
    full = torch.full_like(like, value)
    return Sym3(full, zero, zero, full.clone(), zero, full.clone())


# --- the CV model ---------------------------------------------------------------------------------


def _predict_cov(cov: CVCovariance, dt_s: float, accel_psd: float) -> CVCovariance:
    """``F P F^T + Q`` of the CV model (module docstring)."""
    pp, pv, vv = cov
    dt = dt_s
    q_pp, q_pv, q_vv = accel_psd * dt**3 / 3.0, accel_psd * dt**2 / 2.0, accel_psd * dt
    vv_rows = _sym_rows(vv)
    # P_pv + dt P_vv (+ Q_pv on the diagonal)
    new_pv = [torch.add(pv[3 * i + j], vv_rows[i][j], alpha=dt) for i in range(3) for j in range(3)]
    for i in range(3):
        new_pv[4 * i].add_(q_pv)
    # P_pp + dt (P_pv + P_pv^T) + dt^2 P_vv + Q_pp
    new_pp = Sym3(*(torch.add(pp[k], pv[3 * i + j] + pv[3 * j + i], alpha=dt).add_(vv_rows[i][j], alpha=dt * dt)
                    for k, (i, j) in enumerate(_SYM_IDX)))
    return CVCovariance(_add_identity(new_pp, q_pp), tuple(new_pv), _add_identity(vv, q_vv))


def cv_predict(state: TrackState, dt_s: float, accel_psd: float) -> TrackState:
    """One CV prediction ``x <- F x``, ``P <- F P F^T + Q`` (module docstring)."""
    return TrackState(torch.add(state.position, state.velocity, alpha=dt_s), state.velocity,
                      _predict_cov(state.cov, dt_s, accel_psd))


def _condition(cov: CVCovariance, info: Sym3) -> tuple[CVCovariance, Mat3]:
    """Posterior covariance after position information ``info`` (``D``), and ``K_v``.

    ``C = (P_pp^-1 + D)^-1``, ``K_v = P_pv^T P_pp^-1``, ``P_pv <- P_pv - (P_pp - C) K_v^T``,
    ``P_vv <- P_vv - K_v (P_pp - C) K_v^T`` (module docstring).
    """
    pp, pv, vv = cov
    pp_inv = _sym3_inverse(pp)
    post = _sym3_inverse(_sym3_add(pp_inv, info))
    shrink = _sym_rows(_sym3_add(pp, post, alpha=-1.0))  # P_pp - C
    inv_rows = _sym_rows(pp_inv)
    pv_cols = _mat_cols(pv)
    gain = tuple(_dot3(pv_cols[i], inv_rows[j]) for i in range(3) for j in range(3))  # K_v
    gain_rows = _mat_rows(gain)
    m = [[_dot3(shrink[i], gain_rows[j]) for j in range(3)] for i in range(3)]  # (P_pp - C) K_v^T
    new_pv = tuple(pv[3 * i + j] - m[i][j] for i in range(3) for j in range(3))
    m_cols = [(m[0][j], m[1][j], m[2][j]) for j in range(3)]
    new_vv = Sym3(*(vv[k] - _dot3(gain_rows[i], m_cols[j]) for k, (i, j) in enumerate(_SYM_IDX)))
    return CVCovariance(post, new_pv, new_vv), gain


def position_rmse(cov: CVCovariance) -> Tensor:
    """``sqrt(trace(P_pp))`` ``(E,)`` m (the posterior CRLB for a `pcrlb_step` covariance)."""
    return cov.pp.diagonal_sum().clamp_min(0.0).sqrt()


def _start_cov(info: Sym3, initial_speed_std_mps: float, max_position_std_m: float) -> CVCovariance:
    pp = _sym3_inverse(_add_identity(info, 1.0 / max_position_std_m**2))
    zero = torch.zeros_like(info.a00)
    return CVCovariance(pp, (zero,) * 9, _scaled_identity(zero, initial_speed_std_mps**2))


def init_track(position: Tensor, fisher: Sym3, *,
               initial_speed_std_mps: float = DEFAULT_INITIAL_SPEED_STD_MPS,
               max_position_std_m: float = DEFAULT_MAX_POSITION_STD_M,
               dtype: torch.dtype = torch.float64) -> TrackState:
    """A new track at ``position`` ``(E, 3)`` m with the per-slot Fisher information ``fisher``
    (m^-2, e.g. `RobustResult.fisher`) and zero velocity (module docstring), in ``dtype``."""
    cov = _start_cov(Sym3(*(x.to(dtype) for x in fisher)), initial_speed_std_mps, max_position_std_m)
    pos = position.to(dtype).T.contiguous()
    return TrackState(pos, torch.zeros_like(pos), cov)


def _true_fisher(target: Tensor, transmitter: Tensor, receivers: Tensor, range_variances: Tensor,
                 dtype: torch.dtype) -> Sym3:
    frame = receiver_frame(transmitter, receivers, torch.zeros_like(range_variances),
                           range_variances, dtype)
    return fisher_at(frame, (target.to(dtype) - frame.origin).T)[0]


def pcrlb_init(target: Tensor, transmitter: Tensor, receivers: Tensor, range_variances: Tensor, *,
               initial_speed_std_mps: float = DEFAULT_INITIAL_SPEED_STD_MPS,
               max_position_std_m: float = DEFAULT_MAX_POSITION_STD_M,
               compute_dtype: torch.dtype = torch.float64) -> CVCovariance:
    """The posterior CRLB's covariance at the start: the filter's start prior with the Fisher
    information at the true ``target`` ``(E, 3)`` (shapes as `ml_localize`)."""
    info = _true_fisher(target, transmitter, receivers, range_variances, compute_dtype)
    return _start_cov(info, initial_speed_std_mps, max_position_std_m)


def pcrlb_step(cov: CVCovariance, target: Tensor, transmitter: Tensor, receivers: Tensor,
               range_variances: Tensor, *, dt_s: float,
               accel_psd: float = DEFAULT_ACCEL_PSD_M2PS3) -> CVCovariance:
    """One step of the posterior-CRLB recursion (module docstring) at the true ``target``."""
    info = _true_fisher(target, transmitter, receivers, range_variances, cov.pp.a00.dtype)
    return _condition(_predict_cov(cov, dt_s, accel_psd), info)[0]


class TrackResult(NamedTuple):
    """Output of `track_step`.

    Attributes:
        position: ``(E, 3)`` m, the filtered position (the input's dtype), always finite.
        failed: ``(E,)`` bool, the reports failed the gate (track restarted or prediction kept).
        lost: ``(E,)`` bool, the track restarted from the per-slot estimate.
        state: the new `TrackState` (compute dtype).
        per_slot: the `RobustResult` of the per-slot estimator (independent of the track).
    """

    position: Tensor
    failed: Tensor
    lost: Tensor
    state: TrackState
    per_slot: RobustResult


def track_step(
    state: TrackState,
    transmitter: Tensor,
    receivers: Tensor,
    range_sums: Tensor,
    range_variances: Tensor,
    *,
    dt_s: float,
    accel_psd: float = DEFAULT_ACCEL_PSD_M2PS3,
    initial_speed_std_mps: float = DEFAULT_INITIAL_SPEED_STD_MPS,
    max_position_std_m: float = DEFAULT_MAX_POSITION_STD_M,
    max_steps: int = DEFAULT_MAX_STEPS,
    gate_prob: float = DEFAULT_GATE_PROB,
    step_tol_m: float = DEFAULT_STEP_TOL_M,
    cond_max: float = DEFAULT_COND_MAX,
) -> TrackResult:
    """Predict and update the tracks with one slot's reports (module docstring).

    Args:
        state: the tracks after the previous slot (`TrackState`, float64 entries ``(E,)``).
        transmitter, receivers, range_sums, range_variances: the slot's reports, shapes as
            `ml_localize` (a dropped report: a huge variance; it then carries no information).
        dt_s: slot length (s). accel_psd: the CV model's ``q`` (m^2/s^3).
        initial_speed_std_mps, max_position_std_m: the prior of a restarted track.
        max_steps, gate_prob, step_tol_m, cond_max: as `ml_localize` (the MAP update uses
            ``max_steps`` steps too).

    The covariance algebra runs in the state's dtype (float64); the per-slot estimate and the
    MAP refinement in the reports' dtype (see `ml_localize`, ``refine_dtype``).
    """
    work, refine = state.position.dtype, transmitter.dtype
    pred = cv_predict(state, dt_s, accel_psd)
    # the per-slot fix, independent of the track: the gate's alternative and a lost track's restart
    per = ml_localize(transmitter, receivers, range_sums, range_variances, max_steps=max_steps,
                      gate_prob=gate_prob, step_tol_m=step_tol_m, cond_max=cond_max)
    frame = receiver_frame(transmitter, receivers, range_sums, range_variances, refine)
    origin = frame.origin.T.to(work)  # (3, E)
    mu = torch.nan_to_num(pred.position - origin)  # the prediction, transmitter frame
    prior = (mu.to(refine), Sym3(*(x.to(refine) for x in _sym3_inverse(pred.cov.pp))))
    fit = levenberg_marquardt(frame, prior[0], max_steps, step_tol_m=step_tol_m, prior=prior)  # MAP
    info = fisher_at(frame, fit.position)[0]

    map_local = fit.position.to(work)
    updated_cov, gain = _condition(pred.cov, Sym3(*(x.to(work) for x in info)))
    velocity = pred.velocity + torch.stack(_mat3_apply(gain, map_local - mu))
    updated = TrackState(map_local + origin, velocity, updated_cov)

    # residual gate at the MAP position (module docstring), then lost track vs outlier reports
    gate = chi_square_quantile(gate_prob, max(receivers.shape[1] - 3, 1))
    consistent = fit.data_cost <= gate  # NaN -> False
    lost = ~consistent & per.gated & ~per.failed
    restart = init_track(per.position, per.fisher, initial_speed_std_mps=initial_speed_std_mps,
                         max_position_std_m=max_position_std_m, dtype=work)
    new = _select(consistent, updated, _select(lost, restart, pred))
    total = new.position.sum(dim=0) + new.velocity.sum(dim=0) + new.cov.pp.diagonal_sum()
    new = _select((total - total) == 0, new, pred)  # a non-finite update keeps the prediction
    return TrackResult(new.position.T.to(transmitter.dtype), ~consistent, lost, new, per)


def _mat3_apply(m: Mat3, v: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """``m @ v`` for a general 3x3 ``m`` (`Mat3`) and ``v`` ``(3, E)``."""
    cols = (v[0], v[1], v[2])
    return tuple(_dot3(row, cols) for row in _mat_rows(m))


def _select(mask: Tensor, a: TrackState, b: TrackState) -> TrackState:
    """Per scenario ``a`` where ``mask`` else ``b``."""
    pick = lambda x, y: torch.where(mask, x, y)  # noqa: E731
    cov = CVCovariance(Sym3(*map(pick, a.cov.pp, b.cov.pp)), tuple(map(pick, a.cov.pv, b.cov.pv)),
                       Sym3(*map(pick, a.cov.vv, b.cov.vv)))
    return TrackState(pick(a.position, b.position), pick(a.velocity, b.velocity), cov)

