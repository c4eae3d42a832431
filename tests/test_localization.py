"""Tests of `uavtrack_rl.localization` (docs/model.md §6): TSWLS reaches the CRLB, the CRLB is the Fisher
bound of the range-sum model, the paper's Lemma 2 number, and failure handling never leaks NaN."""

from __future__ import annotations

import doctest
import math

import pytest
import torch

import uavtrack_rl.localization.crlb as crlb_module
import uavtrack_rl.localization.estimator as estimator_module
import uavtrack_rl.localization.theory as theory_module
from uavtrack_rl.localization import (
    DEFAULT_COND_MAX,
    DEFAULT_MAX_RMSE_M,
    crlb_rmse,
    fisher_information,
    lemma2_bound,
    range_sum_jacobian,
    theorem2_error,
    tswls,
)

F64 = torch.float64
NOISE_REL = 1.0e-4  # sigma / r of the Monte-Carlo test (docs/model.md §6.1: efficient once <= 3e-4)
RANGE_M = (100.0, 1000.0)
MIN_SEPARATION_M = 100.0  # L_min
MIN_THICKNESS = 0.2  # smallest / largest singular value of the centred 5-UAV constellation


def _unit_vectors(gen: torch.Generator, shape: tuple[int, ...]) -> torch.Tensor:
    v = torch.randn(*shape, 3, generator=gen, dtype=F64)
    return v / v.norm(dim=-1, keepdim=True)


def _random_geometries(
    num: int, seed: int, num_receivers: int = 4
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``num`` non-degenerate geometries: target anywhere in a 2 km box, 1 + M UAVs at 100-1000 m
    from it in random directions; redrawn while near-coplanar or closer than L_min pairwise.

    Returns target ``(num, 3)``, transmitter ``(num, 3)``, receivers ``(num, M, 3)`` in m.
    """
    gen = torch.Generator().manual_seed(seed)
    kept: list[torch.Tensor] = []
    targets: list[torch.Tensor] = []
    batch = 4 * num
    while sum(len(k) for k in kept) < num:
        target = (torch.rand(batch, 3, generator=gen, dtype=F64) - 0.5) * 2000.0
        dist = RANGE_M[0] + (RANGE_M[1] - RANGE_M[0]) * torch.rand(
            batch, num_receivers + 1, 1, generator=gen, dtype=F64
        )
        uavs = target.unsqueeze(1) + dist * _unit_vectors(gen, (batch, num_receivers + 1))
        sv = torch.linalg.svdvals(uavs - uavs.mean(dim=1, keepdim=True))
        pair = torch.cdist(uavs, uavs) + torch.eye(num_receivers + 1, dtype=F64) * 1e9
        ok = (sv[:, -1] / sv[:, 0] >= MIN_THICKNESS) & (pair.amin(dim=(1, 2)) >= MIN_SEPARATION_M)
        kept.append(uavs[ok])
        targets.append(target[ok])
    uavs = torch.cat(kept)[:num]
    return torch.cat(targets)[:num], uavs[:, 0], uavs[:, 1:]


def _range_sums(target, transmitter, receivers):
    """Noise-free range sums ``||u_0 - s|| + ||s - u_m||`` (eq. 2), ``(E, M)``."""
    return (target - transmitter).norm(dim=-1, keepdim=True) + (
        target.unsqueeze(1) - receivers
    ).norm(dim=-1)


def _monte_carlo(num_geometries: int, draws: int, seed: int, num_receivers: int = 4):
    """Geometries repeated ``draws`` times with independent equal-sigma noise (batched)."""
    target, tx, rx = _random_geometries(num_geometries, seed, num_receivers)
    r = _range_sums(target, tx, rx)
    sigma = NOISE_REL * r.mean(dim=-1, keepdim=True).expand_as(r)
    var = sigma**2
    gen = torch.Generator().manual_seed(seed + 1)

    def rep(x: torch.Tensor) -> torch.Tensor:
        return x.repeat_interleave(draws, dim=0)

    noise = torch.randn(num_geometries * draws, num_receivers, generator=gen, dtype=F64)
    r_hat = rep(r) + noise * rep(sigma)
    return dict(
        target=target, tx=tx, rx=rx, var=var, crlb=crlb_rmse(target, tx, rx, var),
        args=(rep(tx), rep(rx), r_hat, rep(var)), rep_target=rep(target), draws=draws,
    )


def _rmse_ratio(mc, estimate: torch.Tensor) -> torch.Tensor:
    """Per-geometry RMSE / CRLB, ``(num_geometries,)``."""
    sq = (estimate.to(F64) - mc["rep_target"]).pow(2).sum(-1).view(-1, mc["draws"])
    return sq.mean(dim=1).sqrt() / mc["crlb"]


@pytest.fixture(scope="module")
def monte_carlo():
    return _monte_carlo(num_geometries=128, draws=2000, seed=0)


# --- 1. TSWLS reaches the CRLB (docs/model.md §6.1 reference behaviour) ---------------------------------


def test_tswls_reaches_crlb_and_stage1_does_not(monte_carlo):
    out = tswls(*monte_carlo["args"])
    ratio = _rmse_ratio(monte_carlo, out.position)
    ratio1 = _rmse_ratio(monte_carlo, out.stage1)
    median, p90 = ratio.median().item(), ratio.quantile(0.9).item()
    assert 0.97 <= median <= 1.03, f"RMSE/CRLB median {median:.4f}"
    assert p90 <= 1.05, f"RMSE/CRLB 90th percentile {p90:.4f}"
    # stage 1 alone ignores d_0 = ||s'||: measurably above the bound (docs/model.md §6.1: 1.03x to 8.5x)
    assert ratio1.median().item() >= 1.2, ratio1.median().item()
    assert ratio1.quantile(0.9).item() >= 2.0, ratio1.quantile(0.9).item()
    assert (ratio1 >= ratio - 0.02).all()  # never clearly better than TSWLS on any geometry
    assert out.failed.double().mean().item() < 0.01


def test_tswls_reaches_crlb_with_more_receivers():
    """M = 6: the over-determined stage 1 (second weighted solve) path."""
    mc = _monte_carlo(num_geometries=48, draws=1000, seed=3, num_receivers=6)
    ratio = _rmse_ratio(mc, tswls(*mc["args"]).position)
    assert 0.97 <= ratio.median().item() <= 1.03
    assert ratio.quantile(0.9).item() <= 1.05


def test_noise_free_estimate_is_exact_and_failure_follows_cond():
    target, tx, rx = _random_geometries(256, seed=5)
    args = (tx, rx, _range_sums(target, tx, rx), torch.full((256, 4), 1e-2, dtype=F64))
    out = tswls(*args, cond_max=math.inf)
    assert not out.failed.any()
    assert (out.position - target).norm(dim=-1).max().item() < 1e-6
    assert (out.stage1 - target).norm(dim=-1).max().item() < 1e-6
    # with the default threshold only the ill-conditioned rows (a few per cent) are flagged
    flagged = tswls(*args).failed
    assert torch.equal(flagged, out.cond > DEFAULT_COND_MAX)
    assert flagged.double().mean().item() < 0.03


def test_stage2_false_returns_stage1(monte_carlo):
    args = tuple(a[:4000] for a in monte_carlo["args"])
    both, only1 = tswls(*args), tswls(*args, stage2=False)
    torch.testing.assert_close(only1.position, both.stage1)


# --- 2. CRLB = Fisher bound of the range-sum model (docs/model.md §6.2) ------------------------------------


def test_crlb_matches_finite_difference_fisher():
    target, tx, rx = _random_geometries(64, seed=7)
    gen = torch.Generator().manual_seed(8)
    var = (0.05 + torch.rand(64, 4, generator=gen, dtype=F64)) ** 2  # unequal sigmas
    step_m = 1e-3
    jac_fd = torch.empty(64, 4, 3, dtype=F64)
    for j in range(3):  # central differences of r(s) (eq. 2)
        e = torch.zeros(3, dtype=F64)
        e[j] = step_m
        jac_fd[..., j] = (_range_sums(target + e, tx, rx) - _range_sums(target - e, tx, rx)) / (
            2 * step_m
        )
    info_fd = jac_fd.transpose(1, 2) @ (jac_fd / var.unsqueeze(-1))  # H^T Sigma^-1 H
    bound_fd = torch.linalg.inv(info_fd).diagonal(dim1=-2, dim2=-1).sum(-1).sqrt()
    torch.testing.assert_close(range_sum_jacobian(target, tx, rx), jac_fd, rtol=0, atol=1e-8)
    torch.testing.assert_close(fisher_information(target, tx, rx, var), info_fd, rtol=1e-7, atol=0)
    torch.testing.assert_close(crlb_rmse(target, tx, rx, var), bound_fd, rtol=1e-7, atol=0)


def test_crlb_float32_input():
    target, tx, rx = _random_geometries(64, seed=9)
    var = torch.full((64, 4), 1e-2, dtype=F64)
    ref = crlb_rmse(target, tx, rx, var)
    got = crlb_rmse(target.float(), tx.float(), rx.float(), var.float())  # float64 inside
    assert got.dtype == torch.float32
    torch.testing.assert_close(got.double(), ref, rtol=1e-5, atol=0)


# --- 3. The paper's theory numbers (docs/model.md §6.3) -----------------------------------------------------


def test_lemma2_bound_is_paper_value():
    assert abs(lemma2_bound(100, 100, 1.547e-5) - 1.18) < 0.01
    assert isinstance(lemma2_bound(100.0, 100.0, 1.547e-5), float)
    t = lemma2_bound(torch.tensor([100.0, 200.0], dtype=F64), 100.0, 1.547e-5)
    torch.testing.assert_close(t, torch.tensor([1.18, 1.77], dtype=F64), rtol=0, atol=0.01)
    torch.testing.assert_close(
        lemma2_bound(100.0, 100.0, torch.tensor(1.547e-5, dtype=F64)), t[0], rtol=1e-12, atol=0
    )


def _geometry_from_unit_vectors(e0: torch.Tensor, em: torch.Tensor, d_m: float, d_0: float):
    """Target at the origin, transmitter at -d_0 e0, receivers at -d_m e_m."""
    target = torch.zeros(1, 3, dtype=F64)
    return target, (-d_0 * e0).unsqueeze(0), (-d_m * em).unsqueeze(0)


def test_theorem2_geometry_factors():
    """sqrt(trace((M^T M)^-1)): 1.299 for a regular tetrahedron of receivers, 1.101 at the
    optimum, both below Lemma 2's 1.5; with equal noise Theorem 2 equals the CRLB."""
    k, d_m, d_0 = 1.547e-5, 100.0, 100.0
    e0 = torch.tensor([0.0, 0.0, 1.0], dtype=F64)
    tetra = torch.tensor([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=F64) / 3**0.5
    c = (2 * 3**0.5 - 3) / 3  # optimal e_m . e_0
    phi = torch.arange(4, dtype=F64) * math.pi / 2
    sin_c = math.sqrt(1 - c * c)
    best = torch.stack([sin_c * phi.cos(), sin_c * phi.sin(), torch.full((4,), c, dtype=F64)], -1)
    scale = math.sqrt(k) * (d_m + d_0)
    for em, factor in ((tetra, 1.299), (best, 1.101)):
        target, tx, rx = _geometry_from_unit_vectors(e0, em, d_m, d_0)
        geometry = range_sum_jacobian(target, tx, rx)
        err = theorem2_error(k, d_m, d_0, geometry)
        assert abs(err.item() / scale - factor) < 1e-3
        var = torch.full((1, 4), k * (d_m + d_0) ** 2, dtype=F64)
        torch.testing.assert_close(crlb_rmse(target, tx, rx, var), err, rtol=1e-10, atol=0)
        assert err.item() < lemma2_bound(d_m, d_0, k)
    # no random 1 + 4 geometry beats the optimum
    gen = torch.Generator().manual_seed(11)
    em = _unit_vectors(gen, (20000, 4))
    geometry = e0 + em  # rows g_m with d_m = d_0 (target at origin)
    factors = theorem2_error(1.0, 0.5, 0.5, geometry)
    assert factors.min().item() >= 1.1009


def test_theorem2_degenerate_geometry_is_capped():
    flat = torch.tensor([[[1.0, 0, 0], [0, 1, 0], [1, 1, 0], [-1, 0, 0]]], dtype=F64)
    assert theorem2_error(1e-5, 100.0, 100.0, flat).item() == DEFAULT_MAX_RMSE_M


# --- 4. Degenerate geometry never leaks NaN (docs/model.md §6.4) -------------------------------------


def _degenerate_batch():
    """Rows: exactly coplanar (target in the plane, noise-free and noisy), coplanar UAVs with the
    target off the plane, two coincident receivers, all receivers at the transmitter, all zeros,
    a NaN range sum, a NaN transmitter, an infinite variance."""
    gen = torch.Generator().manual_seed(13)
    rows = []
    xy = (torch.rand(5, 2, generator=gen, dtype=F64) - 0.5) * 1500.0
    plane = torch.cat([xy, torch.full((5, 1), 120.0, dtype=F64)], dim=1)
    in_plane = torch.tensor([30.0, -40.0, 120.0], dtype=F64)
    off_plane = torch.tensor([30.0, -40.0, 400.0], dtype=F64)
    for target, noisy in ((in_plane, False), (in_plane, True), (off_plane, False)):
        rows.append((target, plane[0], plane[1:], noisy))
    target, tx, rx = _random_geometries(1, seed=14)
    coincident = rx[0].clone()
    coincident[1] = coincident[0]
    rows.append((target[0], tx[0], coincident, False))
    rows.append((target[0], tx[0], tx[0].expand(4, 3), False))
    target = torch.stack([r[0] for r in rows])
    tx = torch.stack([r[1] for r in rows])
    rx = torch.stack([r[2] for r in rows])
    r = _range_sums(target, tx, rx)
    var = torch.full_like(r, 0.01)
    noise = 0.1 * torch.randn(r.shape, generator=gen, dtype=F64)
    noisy = torch.tensor([row[3] for row in rows]).unsqueeze(-1)
    r = torch.where(noisy, r + noise, r)
    # all-zero inputs
    target = torch.cat([target, torch.zeros(1, 3, dtype=F64)])
    tx = torch.cat([tx, torch.zeros(1, 3, dtype=F64)])
    rx = torch.cat([rx, torch.zeros(1, 4, 3, dtype=F64)])
    r = torch.cat([r, torch.zeros(1, 4, dtype=F64)])
    var = torch.cat([var, torch.zeros(1, 4, dtype=F64)])
    # a NaN measurement on a good geometry
    target = torch.cat([target, target[3:4]])
    tx, rx = torch.cat([tx, tx[3:4]]), torch.cat([rx, rx[3:4] + 10.0])
    r = torch.cat([r, torch.tensor([[float("nan"), 900.0, 900.0, 900.0]], dtype=F64)])
    var = torch.cat([var, var[:1]])
    # a NaN transmitter position, an infinite variance (no information from one receiver)
    target = torch.cat([target, target[3:4], target[3:4]])
    tx = torch.cat([tx, torch.full((1, 3), float("nan"), dtype=F64), tx[3:4]])
    rx = torch.cat([rx, rx[3:4] + 10.0, rx[3:4] + 10.0])
    r_good = _range_sums(target[-1:], tx[-1:], rx[-1:])
    r = torch.cat([r, r_good, r_good])
    var = torch.cat([var, var[:1], torch.tensor([[0.01, 0.01, 0.01, float("inf")]], dtype=F64)])
    return target, tx, rx, r, var


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_degenerate_geometry_is_flagged_and_finite(dtype):
    target, tx, rx, r, var = (x.to(dtype) for x in _degenerate_batch())
    good_target, good_tx, good_rx = (x.to(dtype) for x in _random_geometries(3, seed=15))
    good_r = _range_sums(good_target, good_tx, good_rx)
    # mix well-conditioned rows into the batch: they must be unaffected
    tx_all, rx_all = torch.cat([tx, good_tx]), torch.cat([rx, good_rx])
    r_all = torch.cat([r, good_r])
    var_all = torch.cat([var, torch.full_like(good_r, 0.01)])
    n_bad = len(tx)

    out = tswls(tx_all, rx_all, r_all, var_all, refine_steps=2)
    assert out.position.dtype == dtype and out.stage1.dtype == dtype
    assert torch.isfinite(out.position).all() and torch.isfinite(out.stage1).all()
    assert out.failed[:n_bad].all() and not out.failed[n_bad:].any()
    torch.testing.assert_close(out.position[n_bad:], good_target, rtol=0, atol=1e-2)

    fallback = torch.arange(3 * len(tx_all), dtype=dtype).view(-1, 3)
    out_fb = tswls(tx_all, rx_all, r_all, var_all, fallback=fallback)
    assert torch.equal(out_fb.failed, out.failed)
    assert torch.equal(out_fb.position[:n_bad], fallback[:n_bad])
    torch.testing.assert_close(out_fb.position[n_bad:], good_target, rtol=0, atol=1e-2)

    bound = crlb_rmse(target, tx, rx, var)
    assert torch.isfinite(bound).all() and (bound > 0).all()
    assert (bound <= DEFAULT_MAX_RMSE_M).all()
    # target in the UAVs' plane, receivers all at the transmitter, all zeros, NaN: J singular
    assert (bound[[0, 1, 4, 5, 7]] == DEFAULT_MAX_RMSE_M).all()
    assert torch.isfinite(fisher_information(target, tx, rx, var)[[0, 1, 2, 3, 4, 5, 6, 8]]).all()


def test_near_coplanar_is_flagged():
    """UAVs within +-0.1 m of a plane at a 1 km scale: stage 1 is numerically singular."""
    gen = torch.Generator().manual_seed(16)
    xy = (torch.rand(256, 5, 2, generator=gen, dtype=F64) - 0.5) * 2000.0
    z = 300.0 + 0.2 * (torch.rand(256, 5, 1, generator=gen, dtype=F64) - 0.5)
    uavs = torch.cat([xy, z], dim=-1)
    target = torch.zeros(256, 3, dtype=F64)
    r = _range_sums(target, uavs[:, 0], uavs[:, 1:])
    out = tswls(uavs[:, 0], uavs[:, 1:], r, torch.full_like(r, 1e-2))
    assert out.failed.all() and torch.isfinite(out.position).all()


def test_rejects_too_few_receivers():
    with pytest.raises(ValueError, match="n_passive"):
        tswls(torch.zeros(2, 3), torch.zeros(2, 3, 3), torch.ones(2, 3), torch.ones(2, 3))


# --- 5. dtypes, refinement, devices ----------------------------------------------------------


def test_float32_matches_float64(monte_carlo):
    args = tuple(a[:8000] for a in monte_carlo["args"])
    ref = tswls(*args)
    got = tswls(*(a.float() for a in args))
    assert got.position.dtype == torch.float32 and got.failed.dtype == torch.bool
    assert torch.equal(got.failed, ref.failed)
    # float32 rounds positions of ~1 km to ~0.1 mm; the estimate itself has ~0.1 m of noise
    err64 = (ref.position - monte_carlo["rep_target"][:8000]).norm(dim=-1)
    diff = (got.position.double() - ref.position).norm(dim=-1)
    assert diff.quantile(0.99).item() < 0.05 * err64.median().item()


def test_refinement_does_not_hurt(monte_carlo):
    args = monte_carlo["args"]
    base = tswls(*args)
    refined = tswls(*args, refine_steps=3)
    ok = ~(base.failed | refined.failed)

    def err(p):
        return (p - monte_carlo["rep_target"]).pow(2).sum(-1)

    def cost(p):  # weighted range residuals, the quantity Gauss-Newton minimises
        res = args[2] - _range_sums(p, args[0], args[1])
        return (res**2 / args[3]).sum(-1)

    assert (cost(refined.position)[ok] <= cost(base.position)[ok] * (1 + 1e-9) + 1e-12).all()
    assert err(refined.position)[ok].mean() <= err(base.position)[ok].mean() * 1.001
    ratio = _rmse_ratio(monte_carlo, refined.position)
    assert 0.97 <= ratio.median().item() <= 1.03 and ratio.quantile(0.9).item() <= 1.05


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu(monte_carlo):
    args = tuple(a[:8000] for a in monte_carlo["args"])
    ref = tswls(*args, refine_steps=1)
    got = tswls(*(a.cuda() for a in args), refine_steps=1)
    assert got.position.device.type == "cuda"
    torch.testing.assert_close(got.position.cpu(), ref.position, rtol=0, atol=1e-6)
    torch.testing.assert_close(
        crlb_rmse(monte_carlo["target"].cuda(), monte_carlo["tx"].cuda(), monte_carlo["rx"].cuda(),
                  monte_carlo["var"].cuda()).cpu(),
        monte_carlo["crlb"],
    )


@pytest.mark.parametrize("module", [estimator_module, crlb_module, theory_module])
def test_docstring_examples(module):
    assert doctest.testmod(module).failed == 0
