"""Facts about the pure physics in ``uavtrack_rl.sim`` (docs/model.md §2-§8, paper eqs. 1-12)."""

from __future__ import annotations

import math

import pytest
import torch

from uavtrack_rl.sim import (
    bistatic_calibration,
    bs_link,
    c_curve_trajectory,
    capped_speed,
    direction_vector,
    elevation_deg,
    flight_energy,
    flight_power,
    free_space_loss_db,
    line_trajectory,
    los_probability,
    make_trajectory,
    outage_snr_threshold_db,
    random_trajectory,
    range_variance,
    s_curve_trajectory,
    sensing_snr,
    step_uavs,
    toa_constant_m2,
    transmission_time,
    transmit_energy,
    wrap_angle,
)

DTYPES = (torch.float32, torch.float64)
# Absolute tolerance on a step length (m): float32 positions near 500 m carry ~3e-5 m rounding.
STEP_ATOL = {torch.float32: 2e-3, torch.float64: 1e-9}


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _step_lengths(path: torch.Tensor) -> torch.Tensor:
    return torch.linalg.vector_norm(path[:, 1:] - path[:, :-1], dim=-1)


# ------------------------------------------------------------------ trajectories (docs/model.md §3)
@pytest.mark.parametrize("dtype", DTYPES)
def test_line_runs_from_paper_start_to_paper_end_in_30_slots(dtype):
    path = line_trajectory(4, 30, dtype=dtype)
    assert path.shape == (4, 31, 3) and path.dtype == dtype
    torch.testing.assert_close(path[:, 0], torch.tensor([500.0, 500.0, 100.0], dtype=dtype).expand(4, 3))
    torch.testing.assert_close(path[:, -1], torch.tensor([789.0, 500.0, 116.0], dtype=dtype).expand(4, 3))
    speed = math.dist((500, 500, 100), (789, 500, 116)) / 30  # 9.648 m/s, "about 9.65"
    assert speed == pytest.approx(9.65, abs=0.005)
    torch.testing.assert_close(_step_lengths(path), torch.full((4, 30), speed, dtype=dtype),
                               atol=STEP_ATOL[dtype], rtol=0)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("speed", [10.0, 16.0, 22.0])
@pytest.mark.parametrize("name", ["line", "c_curve", "s_curve", "random"])
def test_every_trajectory_step_is_speed_times_dt(name, speed, dtype):
    dt_s = 0.5 if name == "s_curve" else 1.0
    phase = torch.linspace(-1.0, 1.0, 6, dtype=dtype) if name != "line" else None
    extra = {"climb_mps": 1.5} if name == "c_curve" else {}
    path = make_trajectory(name, 6, 30, generator=_gen(3), dtype=dtype, speed_mps=speed, dt_s=dt_s,
                           phase=phase, **extra)
    assert path.shape == (6, 31, 3) and path.dtype == dtype
    torch.testing.assert_close(_step_lengths(path), torch.full((6, 30), speed * dt_s, dtype=dtype),
                               atol=STEP_ATOL[dtype], rtol=0)


def test_c_curve_vertices_lie_on_a_circle_and_sweep_180_deg():
    speed, slots = 10.0, 30
    path = c_curve_trajectory(1, slots, speed_mps=speed, sweep_deg=180.0, dtype=torch.float64)[0]
    rate = math.pi / slots
    radius = speed / (2 * math.sin(rate / 2))  # chord v dt of a circle with turn `rate` per slot
    centre = torch.tensor([500.0, 500.0 + radius, 100.0], dtype=torch.float64)  # left of heading +x
    torch.testing.assert_close(torch.linalg.vector_norm(path - centre, dim=-1),
                               torch.full((slots + 1,), radius, dtype=torch.float64))
    # 180 deg later the target is diametrically opposite the start.
    opposite = torch.tensor([500.0, 500.0 + 2 * radius, 100.0], dtype=torch.float64)
    torch.testing.assert_close(path[-1], opposite)


def _turn_cross(path: torch.Tensor) -> torch.Tensor:
    """z cross product of consecutive horizontal steps: > 0 left turn, < 0 right turn."""
    step = path[:, 1:, :2] - path[:, :-1, :2]
    return step[:, :-1, 0] * step[:, 1:, 1] - step[:, :-1, 1] * step[:, 1:, 0]


def test_s_curve_turns_one_way_then_the_other():
    path = s_curve_trajectory(1, 30, dtype=torch.float64)
    cross = _turn_cross(path)[0]
    # 29 turns between 30 steps: 14 left inside the first arc, a straight junction, 14 right.
    assert bool((cross[:14] > 1.0).all()) and bool((cross[15:] < -1.0).all())
    assert abs(float(cross[14])) < 1e-9  # the two chords at the junction share one heading
    # Each arc sweeps 180 deg: the heading runs 0 -> 180 -> 0 deg.
    step = path[0, 1:] - path[0, :-1]
    heading = torch.rad2deg(torch.atan2(step[:, 1], step[:, 0]))
    assert float(heading[0]) == pytest.approx(6.0) and float(heading[14]) == pytest.approx(174.0)
    assert float(heading[-1]) == pytest.approx(6.0)
    torch.testing.assert_close(_step_lengths(path), torch.full((1, 30), 10.0, dtype=torch.float64))


def test_random_trajectory_is_reproducible_and_within_the_bounds():
    a = random_trajectory(64, 30, generator=_gen(7), dtype=torch.float64)
    b = random_trajectory(64, 30, generator=_gen(7), dtype=torch.float64)
    c = random_trajectory(64, 30, generator=_gen(8), dtype=torch.float64)
    assert torch.equal(a, b) and not torch.equal(a, c)
    torch.testing.assert_close(a[:, 0], torch.tensor([0.0, 0.0, 333.0], dtype=torch.float64).expand(64, 3))
    step = a[:, 1:] - a[:, :-1]
    pitch = torch.asin(step[..., 2] / 10.0)
    assert float(pitch.abs().max()) <= math.radians(15.0) + 1e-9
    heading = torch.atan2(step[..., 1], step[..., 0])
    turn = wrap_angle(heading[:, 1:] - heading[:, :-1])
    assert float(turn.abs().max()) <= math.radians(15.0) + 1e-9
    assert float(turn.abs().max()) > math.radians(14.0)  # the draws do use the whole range


def test_random_trajectory_keeps_the_altitude_floor_and_step_length():
    path = random_trajectory(256, 30, start_m=(0.0, 0.0, 15.0), min_altitude_m=10.0, generator=_gen(1),
                             dtype=torch.float64)
    assert float(path[..., 2].min()) >= 10.0
    torch.testing.assert_close(_step_lengths(path), torch.full((256, 30), 10.0, dtype=torch.float64))


def test_trajectory_offsets_shift_the_whole_path():
    offset = torch.tensor([[1.0, 2.0, 3.0], [-5.0, 0.0, 0.0]], dtype=torch.float64)
    plain = c_curve_trajectory(2, 30, dtype=torch.float64)
    torch.testing.assert_close(c_curve_trajectory(2, 30, offset=offset, dtype=torch.float64),
                               plain + offset.unsqueeze(1))


def test_make_trajectory_rejects_unknown_names_and_parameters():
    with pytest.raises(ValueError, match="line.*c_curve.*s_curve.*random"):
        make_trajectory("zigzag", 2, 30)
    with pytest.raises(ValueError, match="max_turn_deg"):
        make_trajectory("line", 2, 30, max_turn_deg=10.0)


# ------------------------------------------------------------------ kinematics (eq. 1, docs/model.md §2)
@pytest.mark.parametrize("dtype", DTYPES)
def test_uav_moves_exactly_v_dt_per_slot(dtype):
    gen = _gen(2)
    pos = 500.0 + 100.0 * torch.rand(8, 5, 3, generator=gen, dtype=dtype)
    heading = 2 * math.pi * torch.rand(8, 5, generator=gen, dtype=dtype) - math.pi
    yaw = math.radians(15.0) * (2 * torch.rand(8, 5, generator=gen, dtype=dtype) - 1)
    pitch = math.radians(15.0) * (2 * torch.rand(8, 5, generator=gen, dtype=dtype) - 1)
    speed = 5.0 + 20.0 * torch.rand(8, 5, generator=gen, dtype=dtype)
    new_pos, new_heading, clipped = step_uavs(pos, heading, yaw, pitch, speed, 2.0)
    assert new_pos.dtype == dtype and not bool(clipped.any())
    torch.testing.assert_close(torch.linalg.vector_norm(new_pos - pos, dim=-1), speed * 2.0,
                               atol=STEP_ATOL[dtype], rtol=0)
    # Relative yaw: the motion follows the *new* heading (eq. 1 with the heading after the turn).
    torch.testing.assert_close(new_heading, wrap_angle(heading + yaw))
    expected = (speed * 2.0).unsqueeze(-1) * direction_vector(new_heading, pitch)
    torch.testing.assert_close(new_pos - pos, expected, atol=STEP_ATOL[dtype], rtol=0)


@pytest.mark.parametrize("dtype", DTYPES)
def test_relative_yaw_wraps_into_minus_pi_pi(dtype):
    heading = torch.tensor([[3.1, -3.1, math.pi - 1e-3, 0.0]], dtype=dtype)
    yaw = torch.tensor([[0.2, -0.2, 1e-3, 0.1]], dtype=dtype)
    _, new_heading, _ = step_uavs(torch.full((1, 4, 3), 100.0, dtype=dtype), heading, yaw,
                                  torch.zeros_like(yaw), 10.0, 1.0)
    expected = torch.tensor([[3.3 - 2 * math.pi, -3.3 + 2 * math.pi, -math.pi, 0.1]], dtype=dtype)
    # Compare as angles: at exactly +-pi float32 rounding may land on either end of the interval.
    assert float(wrap_angle(new_heading - expected).abs().max()) < 1e-5
    assert bool((new_heading >= -math.pi).all()) and bool((new_heading < math.pi).all())
    many = torch.linspace(-50.0, 50.0, 100_001, dtype=dtype)
    edges = torch.tensor([-math.pi, math.pi, 3 * math.pi, -3 * math.pi, 1e-30, -1e-30], dtype=dtype)
    wrapped = wrap_angle(torch.cat((many, edges)))
    assert bool((wrapped >= -math.pi).all()) and bool((wrapped < math.pi).all())
    torch.testing.assert_close(torch.cos(wrapped), torch.cos(torch.cat((many, edges))), atol=1e-4, rtol=0)


def test_absolute_yaw_mode_sets_the_heading():
    yaw = torch.tensor([[0.1, -0.2]], dtype=torch.float64)
    pos, heading, _ = step_uavs(torch.full((1, 2, 3), 100.0, dtype=torch.float64),
                                torch.tensor([[2.0, -2.0]], dtype=torch.float64), yaw,
                                torch.zeros_like(yaw), 10.0, 1.0, yaw_mode="absolute")
    torch.testing.assert_close(heading, yaw)
    torch.testing.assert_close(pos[..., 0], 100.0 + 10.0 * torch.cos(yaw))
    with pytest.raises(ValueError, match="relative"):
        step_uavs(pos, heading, yaw, yaw, 10.0, 1.0, yaw_mode="sideways")


def test_altitude_floor_clips_and_flags():
    pos = torch.tensor([[[0.0, 0.0, 12.0], [0.0, 0.0, 12.0], [0.0, 0.0, 50.0]]], dtype=torch.float64)
    pitch = torch.tensor([[-math.radians(15.0), math.radians(5.0), -math.radians(15.0)]], dtype=torch.float64)
    zeros = torch.zeros_like(pitch)
    new_pos, _, clipped = step_uavs(pos, zeros, zeros, pitch, 10.0, 1.0, z_min_m=10.0)
    assert clipped.tolist() == [[True, False, False]]
    assert float(new_pos[0, 0, 2]) == 10.0  # 12 - 10 sin(15 deg) = 9.41 m, clipped to the floor
    assert float(new_pos[0, 1, 2]) == pytest.approx(12.0 + 10.0 * math.sin(math.radians(5.0)))
    assert float(new_pos[0, 2, 2]) == pytest.approx(50.0 - 10.0 * math.sin(math.radians(15.0)))


# ------------------------------------------------------------------ BS link (eqs. 7-12, docs/model.md §7)
@pytest.mark.parametrize("dtype", DTYPES)
def test_los_probability_matches_the_paper_constants(dtype):
    p = los_probability(torch.tensor([30.0, 45.0, 90.0], dtype=dtype))
    assert p.dtype == dtype
    assert float(p[0]) == pytest.approx(0.469, abs=5e-4)
    assert float(p[1]) == pytest.approx(0.861, abs=5e-4)
    direct = 1.0 / (1.0 + 11.9 * math.exp(-0.13 * (90.0 - 11.9)))  # eq. 9 written out
    assert float(p[2]) == pytest.approx(direct, rel=1e-6)


def test_elevation_angle_and_distance():
    pos = torch.tensor([[[100.0, 0.0, 100.0], [0.0, 300.0, 0.0], [0.0, 0.0, 50.0]]], dtype=torch.float64)
    chi, k = elevation_deg(pos, torch.zeros(3, dtype=torch.float64))
    torch.testing.assert_close(chi, torch.tensor([[45.0, 0.0, 90.0]], dtype=torch.float64))
    torch.testing.assert_close(k, torch.tensor([[100 * math.sqrt(2), 300.0, 50.0]], dtype=torch.float64))
    per_scenario_bs = torch.tensor([[0.0, 0.0, 100.0]], dtype=torch.float64)  # (E, 3) BS
    chi2, _ = elevation_deg(pos, per_scenario_bs)
    assert float(chi2[0, 0]) == pytest.approx(0.0, abs=1e-9)


def test_bs_link_without_shadowing_matches_eqs_7_to_12():
    pos = torch.tensor([[[300.0, 400.0, 500.0]]], dtype=torch.float64)
    link = bs_link(pos, torch.zeros(3, dtype=torch.float64), generator=_gen(), shadow_var_los_db2=0.0,
                   shadow_var_nlos_db2=0.0)
    k = math.sqrt(300**2 + 400**2 + 500**2)
    chi = math.degrees(math.asin(500 / k))
    p_los = 1.0 / (1.0 + 11.9 * math.exp(-0.13 * (chi - 11.9)))
    lfs = 20 * math.log10(4 * math.pi * 2e9 / 3e8)
    assert free_space_loss_db() == pytest.approx(lfs) and lfs == pytest.approx(38.46, abs=0.01)
    l_los, l_nlos = lfs + 20 * math.log10(k) + 1.0, lfs + 24 * math.log10(k) + 20.0
    loss = p_los * l_los + (1 - p_los) * l_nlos
    snr = 5.0 * 10 ** (-loss / 10) / (10 ** (-95 / 10) * 1e-3)
    assert float(link.path_loss_db) == pytest.approx(loss, rel=1e-12)
    assert float(link.snr_db) == pytest.approx(10 * math.log10(snr), rel=1e-12)
    assert float(link.delay_s) == pytest.approx(5.0 / (1e6 * math.log2(1 + snr)), rel=1e-9)
    assert not bool(link.outage)


def test_outage_needs_snr_below_minus_54_6_db():
    threshold = outage_snr_threshold_db(payload_bits=5.0, bandwidth_hz=1e6, deadline_s=1.0)
    assert threshold == pytest.approx(-54.6, abs=0.01)
    # Numerically: sweep the distance of a ground-level passive (NLoS, no shadowing) until delay > 1 s.
    distance = torch.logspace(3.0, 7.0, 40_001, dtype=torch.float64)
    pos = torch.stack((distance, torch.zeros_like(distance), torch.zeros_like(distance)), dim=-1).unsqueeze(0)
    link = bs_link(pos, torch.zeros(3, dtype=torch.float64), generator=_gen(), shadow_var_los_db2=0.0,
                   shadow_var_nlos_db2=0.0, payload_bits=5.0)
    assert bool(link.outage.any()) and not bool(link.outage.all())
    worst_delivered = float(link.snr_db[~link.outage].min())
    best_dropped = float(link.snr_db[link.outage].max())
    assert best_dropped < threshold < worst_delivered
    assert worst_delivered - best_dropped < 0.01
    assert threshold == pytest.approx(0.5 * (worst_delivered + best_dropped), abs=0.01)


def test_bs_link_shadowing_is_seeded_with_the_right_spread():
    pos = torch.tensor([[500.0, 0.0, 500.0]], dtype=torch.float64).expand(1, 100_000, 3)  # chi = 45 deg
    a = bs_link(pos, torch.zeros(3, dtype=torch.float64), generator=_gen(5))
    b = bs_link(pos, torch.zeros(3, dtype=torch.float64), generator=_gen(5))
    assert torch.equal(a.path_loss_db, b.path_loss_db)
    p = float(a.los_probability[0, 0])
    # P s_LoS + (1 - P) s_NLoS with independent shadows of variance 8.41 and 33.78 dB^2.
    expected_std = math.sqrt(p**2 * 8.41 + (1 - p) ** 2 * 33.78)
    assert float(a.path_loss_db.std()) == pytest.approx(expected_std, rel=0.02)
    clean = bs_link(pos[:, :1], torch.zeros(3, dtype=torch.float64), generator=_gen(), shadow_var_los_db2=0.0,
                    shadow_var_nlos_db2=0.0)
    assert float(a.path_loss_db.mean()) == pytest.approx(float(clean.path_loss_db), abs=0.05)


def test_bs_link_float32():
    pos = torch.tensor([[[300.0, 400.0, 500.0], [10.0, 0.0, 100.0]]])
    link = bs_link(pos, torch.zeros(3), generator=_gen())
    assert all(t.dtype == torch.float32 for t in link[:3]) and link.outage.dtype == torch.bool
    assert bool(torch.isfinite(link.delay_s).all())


# ------------------------------------------------------------------ ranging (eqs. 2-6, docs/model.md §5)
def test_toa_constant():
    assert toa_constant_m2(1e6) == pytest.approx(13678, abs=1.0)
    assert toa_constant_m2(1e6) == pytest.approx(1.5 * 3e8**2 / (math.pi**2 * 1e12))


@pytest.mark.parametrize("dtype", DTYPES)
def test_range_sum_model_gives_0_787_m_on_a_200_m_path(dtype):
    p0 = torch.tensor([1.0, 0.5], dtype=dtype)
    d0 = torch.full((2,), 100.0, dtype=dtype)
    dm = torch.full((2, 4), 100.0, dtype=dtype)
    variance, snr_db = range_variance("range_sum", p0, d0, dm)
    assert variance.shape == (2, 4) and variance.dtype == dtype
    assert float(variance[0, 0].sqrt()) == pytest.approx(0.787, abs=5e-4)
    torch.testing.assert_close(variance[1], 2 * variance[0])  # k(p0) = k_ref p_ref / p0
    # Lemma 2 at L_min = d0 = 100 m: 1.5 (L_min + d0) sqrt(k_ref) = 1.18 m.
    assert 1.5 * 200.0 * math.sqrt(1.547e-5) == pytest.approx(1.18, abs=5e-3)
    torch.testing.assert_close(snr_db, 10 * torch.log10(toa_constant_m2() / (1000.0 * variance)))


@pytest.mark.parametrize("dtype", DTYPES)
def test_fixed_snr_model(dtype):
    d = torch.full((1,), 100.0, dtype=dtype)
    dm = torch.full((1, 4), 300.0, dtype=dtype)
    sigma0 = range_variance("fixed_snr", torch.ones(1, dtype=dtype), d, dm, fixed_snr_db=0.0)[0].sqrt()
    sigma30, snr30 = range_variance("fixed_snr", torch.ones(1, dtype=dtype), d, dm, fixed_snr_db=30.0)
    assert float(sigma0[0, 0]) == pytest.approx(3.70, abs=5e-3)
    assert float(sigma30.sqrt()[0, 0]) == pytest.approx(0.117, abs=5e-4)
    assert sigma0.shape == (1, 4) and float(snr30[0, 2]) == 30.0


def test_bistatic_equals_range_sum_at_the_calibration_point():
    p0 = torch.tensor([1.0], dtype=torch.float64)
    d0 = torch.tensor([100.0], dtype=torch.float64)
    dm = torch.tensor([[100.0, 200.0]], dtype=torch.float64)
    v_bi, snr_bi = range_variance("bistatic", p0, d0, dm)
    v_rs, snr_rs = range_variance("range_sum", p0, d0, dm)
    assert float(v_bi[0, 0]) == pytest.approx(float(v_rs[0, 0]), rel=1e-12)
    assert float(snr_bi[0, 0]) == pytest.approx(float(snr_rs[0, 0]), rel=1e-12)
    # Away from it the bistatic variance grows like d0^2 dm^2 (x4 for dm x2), range_sum like (d0+dm)^2.
    assert float(v_bi[0, 1] / v_bi[0, 0]) == pytest.approx(4.0)
    assert float(v_rs[0, 1] / v_rs[0, 0]) == pytest.approx(2.25)
    beta = bistatic_calibration()
    gamma = sensing_snr(p0, d0, dm, beta0_x2=beta)  # eq. 4
    torch.testing.assert_close(10 * torch.log10(gamma), snr_bi)
    assert float(gamma[0, 0]) == pytest.approx(1.0 * beta / (10 ** (-9.5) * 1e-3 * 100.0**4))


def test_unknown_noise_model_is_rejected():
    with pytest.raises(ValueError, match="range_sum.*bistatic.*fixed_snr"):
        range_variance("gaussian", torch.ones(1), torch.ones(1), torch.ones(1, 4))


@pytest.mark.parametrize("dtype", DTYPES)
def test_transmit_energy_uses_the_slowest_passive(dtype):
    p0 = torch.tensor([0.5, 1.0], dtype=dtype)
    snr = torch.tensor([[1.0, 3.0, 7.0, 15.0], [0.0, 1.0, 1.0, 1.0]], dtype=dtype)
    time_s, energy = transmit_energy(p0, snr, payload_bits=1000.0, bandwidth_hz=1e6)
    expected = 1000.0 / (1e6 * torch.log2(1 + snr[0]))  # eq. 5: 1, 1/2, 1/3, 1/4 ms
    torch.testing.assert_close(time_s[0], expected)
    assert float(energy[0]) == pytest.approx(0.5 * 1e-3, rel=1e-5)  # eq. 6 with the max over m
    assert bool(torch.isfinite(time_s).all()) and bool(torch.isfinite(energy).all())  # SNR 0 guarded
    assert float(time_s[1, 0]) > 1e20
    # Tiny SNR: log2(1 + g) ~ g / ln 2 without cancellation.
    tiny = transmission_time(torch.tensor([1e-9], dtype=dtype), payload_bits=1.0, bandwidth_hz=1.0)
    assert float(tiny[0]) == pytest.approx(math.log(2) / 1e-9, rel=1e-4)


# ------------------------------------------------------------------ flight energy (docs/model.md §8)
@pytest.mark.parametrize("dtype", DTYPES)
def test_flight_power_matches_the_zeng_numbers(dtype):
    speed = torch.linspace(0.0, 30.0, 30_001, dtype=dtype)
    level = torch.zeros_like(speed)
    full = flight_power(speed, level, include_blade_profile=True)
    paper = flight_power(speed, level)
    assert full.dtype == dtype
    assert float(full[0]) == pytest.approx(168.5, abs=0.05)  # P0 + P_i = 79.86 + 88.63
    assert float(paper[0]) == pytest.approx(88.63, abs=1e-3)  # C1 / (sqrt(2) vH) = P_i
    assert float(full.min()) == pytest.approx(126.0, abs=0.5)
    assert float(speed[full.argmin()]) == pytest.approx(10.2, abs=0.1)
    # The paper's induced term C1 / sqrt(vL^2 + sqrt(vL^4 + 4 vH^4)) is Zeng's form.
    v = speed.double()
    zeng = 88.63 * torch.sqrt(torch.sqrt(1 + v**4 / (4 * 4.03**4)) - v**2 / (2 * 4.03**2))
    zeng_full = 79.86 * (1 + 3 * v**2 / 120.0**2) + zeng + 9.243e-3 * v**3
    torch.testing.assert_close(full.double(), zeng_full, rtol=1e-5, atol=1e-3)
    assert math.sqrt(2) * 88.63 * 4.03 == pytest.approx(505.1, abs=0.05)  # C1


def test_descent_term_is_never_negative():
    speed = torch.linspace(0.0, 30.0, 301, dtype=torch.float64)
    for pitch_deg in (-15.0, -7.5, 7.5, 15.0):
        pitch = torch.full_like(speed, math.radians(pitch_deg))
        # Descending: only vL = v cos(pitch) counts, exactly level flight at vL.
        level_at_vl = flight_power(speed * math.cos(math.radians(pitch_deg)), torch.zeros_like(speed), True)
        got = flight_power(speed, pitch, True)
        if pitch_deg < 0:
            torch.testing.assert_close(got, level_at_vl)
        else:
            torch.testing.assert_close(got - level_at_vl, 20.0 * speed * math.sin(math.radians(pitch_deg)))
    e = flight_energy(speed, torch.full_like(speed, -0.26), 2.0)
    torch.testing.assert_close(e, 2.0 * flight_power(speed, torch.full_like(speed, -0.26)))


SCAN_POINTS = 2001


def _check_capped(commanded, pitch, cap_j, blade, dt_s=1.0):
    """Assert capped_speed is feasible and the largest feasible speed (or the minimiser if none)."""
    got = capped_speed(commanded, pitch, dt_s, cap_j, include_blade_profile=blade)
    assert got.shape == commanded.shape and got.dtype == commanded.dtype
    assert bool((got <= commanded).all()) and bool((got >= 0).all())
    grid = commanded.unsqueeze(-1) * torch.linspace(0.0, 1.0, SCAN_POINTS, dtype=commanded.dtype)
    energy = flight_energy(grid, pitch.unsqueeze(-1).expand_as(grid), dt_s, blade)
    feasible = energy <= cap_j
    any_feasible = feasible.any(-1)
    mine = flight_energy(got, pitch, dt_s, blade)
    assert bool((mine[any_feasible] <= cap_j).all())  # meets the cap
    # Largest: nothing on the scan beyond the returned speed meets the cap (up to ~80 float32 ulps:
    # near the root the energy itself carries a few ulps of rounding).
    rel = 1e-5 if commanded.dtype == torch.float32 else 1e-9
    beyond = grid > (got * (1 + rel) + 1e-9).unsqueeze(-1)
    assert not bool((feasible & beyond)[any_feasible].any())
    # It is tight (within the scan step) unless it is the commanded speed itself.
    step = commanded / (SCAN_POINTS - 1)
    tight = (got >= commanded) | (flight_energy(got + 2 * step, pitch, dt_s, blade) > cap_j)
    assert bool(tight[any_feasible].all())
    # No feasible speed: the energy minimiser over [0, commanded].
    if bool((~any_feasible).any()):
        assert bool((mine[~any_feasible] <= energy[~any_feasible].min(-1).values * (1 + rel)).all())
    return got


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("blade", [False, True])
def test_capped_speed_meets_the_cap_and_is_the_largest(dtype, blade):
    gen = _gen(11)
    commanded = 40.0 * torch.rand(160, generator=gen, dtype=dtype)
    pitch = math.radians(20.0) * (2 * torch.rand(160, generator=gen, dtype=dtype) - 1)
    for cap_j in (45.0, 60.0, 100.0, 130.0, 170.0, 300.0, 500.0):
        _check_capped(commanded, pitch, cap_j, blade)


def test_capped_speed_fig11_case():
    # Full model, 500 J cap, 15 deg climb: 40 m/s commanded is too much; the answer is where E = 500 J.
    commanded = torch.tensor([40.0, 10.0], dtype=torch.float64)
    pitch = torch.full((2,), math.radians(15.0), dtype=torch.float64)
    got = _check_capped(commanded, pitch, 500.0, True)
    assert float(got[1]) == 10.0  # feasible commands are untouched
    assert float(flight_energy(got[:1], pitch[:1], 1.0, True)) == pytest.approx(500.0, rel=1e-9)
    assert capped_speed(commanded, pitch, 1.0, None) is commanded


def test_capped_speed_below_hover_returns_the_energy_minimiser():
    commanded = torch.tensor([30.0, 5.0], dtype=torch.float64)
    pitch = torch.zeros(2, dtype=torch.float64)
    got = capped_speed(commanded, pitch, 1.0, 100.0, include_blade_profile=True)  # min power is 126 W
    assert float(got[0]) == pytest.approx(10.21, abs=0.02)  # the minimum-power speed
    assert float(got[1]) == pytest.approx(5.0)  # power still falls up to the commanded speed
    _check_capped(commanded, pitch, 100.0, True)


def test_capped_speed_respects_dt_and_broadcasts():
    commanded = torch.full((3, 5), 35.0)
    pitch = torch.tensor(math.radians(7.5))
    got = capped_speed(commanded, pitch, 2.0, 800.0, include_blade_profile=True)
    assert got.shape == (3, 5)
    assert float(flight_energy(got, pitch, 2.0, True).max()) <= 800.0
    assert float(flight_energy(got, pitch, 2.0, True).min()) == pytest.approx(800.0, rel=1e-4)
