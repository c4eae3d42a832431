"""Tests of the robust per-slot estimator and the tracking filter (docs/model.md §6.5): the ML
estimate coincides with TSWLS as the noise vanishes, beats it in the paper's noise, never leaks NaN;
the filter goes below the per-slot CRLB, survives missed reports, and its posterior CRLB is the
textbook recursion; the ``localization`` config group selects each estimator in the env."""

from __future__ import annotations

import doctest
import math

import pytest
import torch
from test_localization import _degenerate_batch, _monte_carlo, _random_geometries, _range_sums
from torchrl.envs.utils import check_env_specs

import uavtrack_rl.localization.robust as robust_module
from uavtrack_rl.algorithms.scripted import PursuitPolicy
from uavtrack_rl.config import ConfigError
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.envs.placement import sample_start
from uavtrack_rl.localization import (
    CVCovariance,
    TrackState,
    chi_square_quantile,
    crlb_rmse,
    fisher_information,
    init_track,
    ml_localize,
    pcrlb_init,
    pcrlb_step,
    position_rmse,
    track_step,
    tswls,
)
from uavtrack_rl.localization.diagnostics import SlotRecord, fallback_age, localization_report
from uavtrack_rl.localization.robust import levenberg_marquardt, receiver_frame
from uavtrack_rl.training.evaluation import evaluate

F64 = torch.float64
K_REF = 1.547e-5  # the paper's noise: sigma_m^2 = k (d_0 + d_m)^2 at full power (docs/model.md §5)
DROPPED_SCALE = 1.0e12  # the env's variance factor of a report that missed the deadline


def _weighted_residual(position, tx, rx, r, var):
    """``C(s) = sum_m (r_hat_m - r_m(s))^2 / sigma_m^2`` (eq. 2), ``(E,)``."""
    return ((r - _range_sums(position, tx, rx)) ** 2 / var).sum(-1)


# --- 1. the robust per-slot estimator ----------------------------------------------------------


def test_chi_square_quantile_values():
    assert abs(chi_square_quantile(0.999, 1) - 10.828) < 1e-3
    assert abs(chi_square_quantile(0.999, 4) - 18.467) < 1e-3
    assert abs(chi_square_quantile(0.95, 2) - (-2.0 * math.log(0.05))) < 1e-9  # exact for 2 dof


def test_ml_equals_tswls_as_noise_vanishes(monkeypatch):
    """Both estimators are efficient: their difference is second order in sigma. At the TSWLS
    tests' sigma / r = 1e-4 the median relative gap is below 1e-6 and ML never fits worse; at
    1e-7 every geometry agrees to 1e-6 relative; the gap shrinks 100x per decade of noise."""
    import test_localization

    gaps = {}
    for noise_rel in (1e-4, 1e-5, 1e-6, 1e-7):
        monkeypatch.setattr(test_localization, "NOISE_REL", noise_rel)
        mc = _monte_carlo(num_geometries=128, draws=50, seed=0)
        tx, rx, r, var = mc["args"]
        ts, ml = tswls(tx, rx, r, var), ml_localize(tx, rx, r, var)
        gap = (ml.position - ts.position).norm(dim=-1) / (ts.position - tx).norm(dim=-1)
        gaps[noise_rel] = gap
        assert ml.failed.double().mean().item() <= 0.003  # the 0.999 residual gate: ~0.1 % alarms
        if noise_rel == 1e-4:
            assert gap.median().item() < 1e-6
            cost_ml = _weighted_residual(ml.position, tx, rx, r, var)
            cost_ts = _weighted_residual(ts.position, tx, rx, r, var)
            assert (cost_ml <= cost_ts * (1 + 1e-9) + 1e-12).all()
            err_ml = (ml.position - mc["rep_target"]).pow(2).sum(-1).mean()
            err_ts = (ts.position - mc["rep_target"]).pow(2).sum(-1).mean()
            assert err_ml <= err_ts
    assert gaps[1e-7].max().item() < 1e-6
    ratio = gaps[1e-5].max().item() / gaps[1e-6].max().item()
    assert 50.0 < ratio < 200.0, ratio


@pytest.mark.parametrize("with_previous", [False, True])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_ml_degenerate_geometry_is_flagged_and_finite(dtype, with_previous):
    target, tx, rx, r, var = (x.to(dtype) for x in _degenerate_batch())
    good_target, good_tx, good_rx = (x.to(dtype) for x in _random_geometries(3, seed=15))
    tx_all, rx_all = torch.cat([tx, good_tx]), torch.cat([rx, good_rx])
    r_all = torch.cat([r, _range_sums(good_target, good_tx, good_rx)])
    var_all = torch.cat([var, torch.full((3, 4), 0.01, dtype=dtype)])
    n_bad = len(tx)
    previous = None
    if with_previous:
        previous = torch.cat([torch.zeros(n_bad, 3, dtype=dtype), good_target + 5.0])
    out = ml_localize(tx_all, rx_all, r_all, var_all, previous=previous)
    assert out.position.dtype == dtype and torch.isfinite(out.position).all()
    assert out.failed[:n_bad].all() and not out.failed[n_bad:].any()
    torch.testing.assert_close(out.position[n_bad:], good_target, rtol=0, atol=1e-2)


def _paper_batch(num: int = 4096, seed: int = 0):
    """docs/model.md §4 starts (UAVs uniform in a 1 km ball around the target, L_min, planarity rule) with
    one draw of the paper's ranging noise at full power; float64."""
    gen = torch.Generator().manual_seed(seed)
    target = torch.tensor([500.0, 500.0, 100.0], dtype=F64).expand(num, 3)
    pos, _, _ = sample_start(target, 5, mode="ball", radius_m=1000.0, distance_m=500.0, l_min_m=100.0,
                             z_min_m=10.0, min_planarity=0.05, max_tries=200, generator=gen)
    tx, rx = pos[:, 0], pos[:, 1:]
    true = _range_sums(target, tx, rx)
    var = K_REF * true**2  # sigma_m^2 = k (d_0 + d_m)^2
    r = true + var.sqrt() * torch.randn(true.shape, generator=gen, dtype=F64)
    return target, tx, rx, r, var, gen


def test_ml_beats_tswls_in_the_paper_noise():
    """Paper noise (sigma / r ~ 4e-3), the paper's random starts. Measured: TSWLS 44.9 m, ML
    34.2 m (2.5x and 1.9x the mean CRLB; the rest is the second minimum of the range-sum fit),
    and ML given a previous estimate 10 m off the target 14.3 m (0.80x the mean CRLB)."""
    target, tx, rx, r, var, gen = _paper_batch()
    bound = crlb_rmse(target, tx, rx, var).mean()
    err_ts = (tswls(tx, rx, r, var).position - target).norm(dim=-1).mean()
    err_ml = (ml_localize(tx, rx, r, var).position - target).norm(dim=-1).mean()
    assert err_ml < 0.85 * err_ts, (err_ml, err_ts)
    offset = torch.randn(target.shape, generator=gen, dtype=F64)
    previous = target + 10.0 * offset / offset.norm(dim=-1, keepdim=True)
    err_prev = (ml_localize(tx, rx, r, var, previous=previous).position - target).norm(dim=-1).mean()
    assert err_prev < bound, (err_prev, bound)


def test_levenberg_marquardt_never_increases_cost_and_map_is_stationary():
    target, tx, rx, r, var, gen = _paper_batch(num=512, seed=1)
    frame = receiver_frame(tx, rx, r, var, F64)
    start = (tswls(tx, rx, r, var).position - frame.origin).T.contiguous()
    ml = levenberg_marquardt(frame, start, 10)
    before = _weighted_residual(start.T + frame.origin, tx, rx, r, var)
    assert (ml.cost <= before * (1 + 1e-12)).all()
    torch.testing.assert_close(ml.cost, _weighted_residual(ml.position.T + frame.origin, tx, rx, r, var))
    # MAP with a Gaussian prior (mu, Lambda): J^T W res = Lambda (s - mu) at the optimum
    mu = (target - frame.origin).T.contiguous()
    info = fisher_information(target, tx, rx, var)  # any SPD information will do
    prior_info = robust_module.Sym3(*(info[:, i, j] for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))))
    refined = levenberg_marquardt(frame, mu, 20, prior=(mu, prior_info))
    assert refined.converged.double().mean().item() > 0.95  # measured 0.986 (slow in thin geometries)
    s = refined.position.T + frame.origin
    res = r - _range_sums(s, tx, rx)
    jac = (s - tx).unsqueeze(1) / (s - tx).norm(dim=-1)[:, None, None] + (s.unsqueeze(1) - rx) / (
        s.unsqueeze(1) - rx).norm(dim=-1, keepdim=True)
    grad = (jac * (res / var).unsqueeze(-1)).sum(1)
    pull = (info @ (refined.position - mu).T.unsqueeze(-1)).squeeze(-1)
    ok = refined.converged
    torch.testing.assert_close(grad[ok], pull[ok], rtol=1e-5, atol=1e-6)


# --- 2. the tracking filter -----------------------------------------------------------------------


def test_pcrlb_recursion_matches_dense_formula():
    """``J <- (Q + F J^-1 F^T)^-1 + H^T D H`` with dense 6x6 algebra (Tichavsky et al. 1998)."""
    target, tx, rx = _random_geometries(64, seed=21)
    var = torch.full((64, 4), 0.5, dtype=F64)
    dt, q, speed_std, pos_std = 1.0, 5.0, 10.0, 1000.0
    eye = torch.eye(3, dtype=F64)
    f = torch.eye(6, dtype=F64)
    f[:3, 3:] = dt * eye
    qm = q * torch.cat([torch.cat([dt**3 / 3 * eye, dt**2 / 2 * eye], 1),
                        torch.cat([dt**2 / 2 * eye, dt * eye], 1)])
    info = torch.zeros(64, 6, 6, dtype=F64)
    info[:, :3, :3] = fisher_information(target, tx, rx, var) + eye / pos_std**2
    info[:, 3:, 3:] = eye / speed_std**2
    cov = pcrlb_init(target, tx, rx, var, initial_speed_std_mps=speed_std, max_position_std_m=pos_std)
    for k in range(3):
        moved = target + torch.tensor([10.0, 0.0, 1.0], dtype=F64) * (k + 1)
        cov = pcrlb_step(cov, moved, tx, rx, var, dt_s=dt, accel_psd=q)
        info = torch.linalg.inv(qm + f @ torch.linalg.inv(info) @ f.T)
        info[:, :3, :3] += fisher_information(moved, tx, rx, var)
    dense = torch.linalg.inv(info)
    packed = cov.pack()
    idx = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
    expect = torch.stack([dense[:, i, j] for i, j in idx]
                         + [dense[:, i, 3 + j] for i in range(3) for j in range(3)]
                         + [dense[:, 3 + i, 3 + j] for i, j in idx], dim=1)
    torch.testing.assert_close(packed, expect, rtol=1e-8, atol=1e-10)
    torch.testing.assert_close(position_rmse(cov), dense[:, :3, :3].diagonal(dim1=1, dim2=2).sum(-1).sqrt())
    assert torch.equal(CVCovariance.unpack(packed).pack(), packed)


def _straight_line_run(num: int, slots: int, missed: dict[int, str] | None = None, seed: int = 3):
    """A target on a straight line at 10 m/s, five UAVs flying the same velocity around it (a
    constant formation), the paper's noise; ``num`` independent noise draws. ``missed``: slot ->
    "dropped" (every report past the deadline) or "nan" (corrupted reports)."""
    gen = torch.Generator().manual_seed(seed)
    formation = torch.tensor([[300.0, 250.0, 150.0], [-350.0, 200.0, -50.0], [250.0, -300.0, 50.0],
                              [-200.0, -250.0, 200.0], [50.0, 100.0, 350.0]], dtype=F64)
    velocity = torch.tensor([10.0, 0.0, 0.0], dtype=F64)
    start = torch.tensor([500.0, 500.0, 100.0], dtype=F64)
    rows = []
    for t in range(slots):
        target = (start + t * velocity).expand(num, 3)
        uavs = target.unsqueeze(1) + formation
        tx, rx = uavs[:, 0], uavs[:, 1:]
        true = _range_sums(target, tx, rx)
        var = K_REF * true**2
        r = true + var.sqrt() * torch.randn(true.shape, generator=gen, dtype=F64)
        kind = (missed or {}).get(t)
        if kind == "dropped":
            var = var * DROPPED_SCALE
        elif kind == "nan":
            r = torch.full_like(r, float("nan"))
        rows.append((target, tx, rx, r, var, crlb_rmse(target, tx, rx, K_REF * true**2)))
    errors, bounds, pcrlbs, failed = [], [], [], []
    target, tx, rx, r, var, bound = rows[0]
    per = ml_localize(tx, rx, r, var)
    state = init_track(per.position, per.fisher)
    cov = pcrlb_init(target, tx, rx, var)
    for target, tx, rx, r, var, bound in rows[1:]:
        out = track_step(state, tx, rx, r, var, dt_s=1.0)
        state = out.state
        cov = pcrlb_step(cov, target, tx, rx, var, dt_s=1.0)
        assert torch.isfinite(out.position).all() and torch.isfinite(state.pack()).all()
        errors.append((out.position - target).pow(2).sum(-1).mean().sqrt())
        bounds.append(bound.mean())
        pcrlbs.append(position_rmse(cov).mean())
        failed.append(out.failed.double().mean())
    return torch.stack(errors), torch.stack(bounds), torch.stack(pcrlbs), torch.stack(failed)


def test_filter_goes_below_the_per_slot_crlb_on_a_straight_line():
    """Measured (2000 draws): RMSE / per-slot CRLB 0.90 after one update, 0.78 after four, 0.75
    in steady state; RMSE / posterior CRLB 0.90-0.99 (below 1: the bound averages over the CV
    model's random accelerations, and this target has none)."""
    rmse, bound, pcrlb, failed = _straight_line_run(num=2000, slots=20)
    assert (pcrlb <= bound).all()  # information only adds: the PCRLB is below the per-slot CRLB
    assert (rmse < bound).all(), (rmse / bound)
    assert (rmse[3:] < 0.85 * bound[3:]).all(), (rmse / bound)
    assert (rmse[-5:] < 0.8 * bound[-5:]).all(), (rmse / bound)
    assert ((rmse / pcrlb > 0.85) & (rmse / pcrlb < 1.05)).all(), (rmse / pcrlb)
    assert failed.mean().item() < 0.01


@pytest.mark.parametrize("kind", ["dropped", "nan"])
def test_filter_is_finite_through_a_missed_report(kind):
    """Slot 8's reports are lost (past the deadline: no information) or corrupted (NaN): the
    filter keeps its prediction, stays finite, and is back below the per-slot CRLB after.
    Measured: RMSE / per-slot CRLB 0.76 before, 1.12 at the missed slot, 0.85 and 0.80 after."""
    rmse, bound, pcrlb, failed = _straight_line_run(num=1000, slots=16, missed={8: kind})
    assert torch.isfinite(rmse).all()
    assert rmse[7].item() < 1.5 * bound[7].item()  # slot 8 (index 7): the prediction alone
    assert (rmse[8:] < bound[8:]).all(), (rmse / bound)
    if kind == "nan":
        assert failed[7].item() == 1.0 and failed[8:].max().item() < 0.05


# --- 3. the diagnostic ------------------------------------------------------------------------------


def test_fallback_age_counts_flagged_runs():
    failed = torch.tensor([[False, True, True, False, True], [True, True, True, True, False]])
    expected = torch.tensor([[0, 1, 2, 0, 1], [1, 2, 3, 4, 0]])
    assert torch.equal(fallback_age(failed), expected)


def test_localization_report_shares_add_up():
    target, tx, rx, r, var, gen = _paper_batch(num=2048, seed=2)
    crlb = crlb_rmse(target, tx, rx, var)
    ts = tswls(tx, rx, r, var)
    failed = ts.failed.view(64, 32)
    record = SlotRecord(tx, rx, r, var, previous=target, estimate=ts.position, failed=ts.failed,
                        fallback_age=fallback_age(failed).flatten(), target=target, crlb=crlb)
    rep = localization_report(record)
    error = (ts.position - target).norm(dim=-1)
    assert rep["error_mean_m"] == pytest.approx(error.mean().item())
    assert rep["outliers"]["slots"] == pytest.approx((error > 5 * crlb).double().mean().item())
    assert 0 < rep["outliers"]["slots"] < 0.2
    src = rep["sources"]
    assert src["flagged"] + src["second_minimum"] + src["better_fit_missed"] == pytest.approx(1.0)
    for key in ("by_condition", "by_range", "by_fallback_age"):
        for field in ("slots", "outlier_share", "error_share"):
            assert sum(b[field] for b in rep[key]) == pytest.approx(1.0), (key, field)
    exact = localization_report(record._replace(estimate=target))  # the truth: no outlier at all
    assert exact["error_mean_m"] == 0.0 and exact["outliers"]["slots"] == 0.0


# --- 4. the config group in the env ---------------------------------------------------------------


def _env(num_envs, overrides, seed=0):
    return make_env(compose_config(list(overrides)), num_envs=num_envs, seed=seed)


@pytest.mark.parametrize("name", ["tswls", "ml", "tracking"])
@pytest.mark.parametrize("trajectory", ["line", "random"])
def test_localization_group_selects_the_estimator(name, trajectory):
    env = _env(16, [f"env={trajectory}", f"localization={name}"])
    assert env.cfg.localization.name == name
    check_env_specs(env, seed=0)
    td = env.rollout(5, break_when_any_done=False)
    assert ("pcrlb_m" in td["next"].keys()) == (name == "tracking")
    for key in td.keys(True, True):
        if td[key].is_floating_point():
            assert torch.isfinite(td[key]).all(), key
    if name == "tracking":  # the posterior bound never exceeds the per-slot one
        assert (td["next", "pcrlb_m"] <= td["next", "crlb_m"] * (1 + 1e-5)).all()


def test_default_is_the_papers_tswls():
    a = _env(8, [])
    b = _env(8, ["localization=tswls"])
    assert a.cfg.localization.name == "tswls"
    torch.manual_seed(0)
    ra = a.rollout(4, break_when_any_done=False)
    torch.manual_seed(0)
    rb = b.rollout(4, break_when_any_done=False)
    assert torch.equal(ra["next", "estimate"], rb["next", "estimate"])


def test_tracking_partial_reset_restarts_only_masked_tracks():
    env = _env(8, ["localization=tracking"])
    td = env.reset()
    for _ in range(3):
        td["agents", "action"] = env.full_action_spec["agents", "action"].rand()
        td = env.step(td)["next"]
    track, bound = env._last.track.clone(), env._last.pcrlb_cov.clone()
    reset = torch.zeros(8, 1, dtype=torch.bool)
    reset[[2, 5]] = True
    env.reset(td.set("_reset", reset))
    keep = ~reset.squeeze(-1)
    assert torch.equal(env._last.track[keep], track[keep])
    assert torch.equal(env._last.pcrlb_cov[keep], bound[keep])
    restarted = TrackState.unpack(env._last.track[~keep])
    assert torch.equal(restarted.velocity, torch.zeros_like(restarted.velocity))  # a new track
    torch.testing.assert_close(restarted.position.T.float(), env._last.estimate[~keep])


@pytest.mark.parametrize(
    "override, key",
    [
        ("env.localization.name=kalman", "env.localization.name"),
        ("env.localization.residual_gate_prob=1.5", "env.localization.residual_gate_prob"),
        ("env.localization.ml_max_steps=0", "env.localization.ml_max_steps"),
        ("env.localization.accel_psd_m2ps3=-1", "env.localization.accel_psd_m2ps3"),
        ("env.localization.motion_scale_m=0", "env.localization.motion_scale_m"),
    ],
)
def test_bad_localization_config_names_key(override, key):
    with pytest.raises(ConfigError) as err:
        _env(2, ["localization=tracking", override])
    assert key in str(err.value) and "must" in str(err.value)


def test_estimator_bars_pursuit_s_curve():
    """The estimators' bars, pursuit on s_curve, 512 scenarios x 30 slots (evaluation seed 12345):
    mean error <= 1.15 x the mean per-slot CRLB with ``ml`` (measured 0.96) and <= 0.8 x with
    ``tracking`` (measured 0.70); TSWLS is at 1.95x."""
    ratios = {}
    for name in ("tswls", "ml", "tracking"):
        env = _env(512, ["env=s_curve", f"localization={name}"])
        metrics, _ = evaluate(PursuitPolicy(env), env, seed=12345)
        ratios[name] = metrics["error_m"] / metrics["crlb_m"]
    assert ratios["ml"] <= 1.15 and ratios["tracking"] <= 0.8, ratios
    assert ratios["tswls"] > 1.5, ratios  # the gap the issue is about


def test_docstring_examples():
    assert doctest.testmod(robust_module).failed == 0
