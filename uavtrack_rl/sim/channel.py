"""Passive-UAV -> ground-BS air-to-ground link (paper eqs. 7-12, docs/model.md §7).

Shapes: ``passive_positions (E, M, 3)`` (m), BS position ``(3,)`` or ``(E, 3)`` (m); results
``(E, M)``. Angles in degrees here only where the name says ``_deg`` (eq. 9 is written in degrees).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from uavtrack_rl.sim.ranging import noise_power_w, transmission_time

__all__ = ["BSLink", "bs_link", "elevation_deg", "free_space_loss_db", "los_probability",
           "outage_snr_threshold_db"]


class BSLink(NamedTuple):
    """Per-passive BS link quantities, all ``(E, M)``."""

    path_loss_db: Tensor  # eq. 10 mean path loss (dB)
    snr_db: Tensor  # eq. 11 SNR at the BS (dB)
    delay_s: Tensor  # eq. 12 transmission delay (s)
    outage: Tensor  # bool, delay > deadline xi (the report misses the BS, dropped) [D]
    los_probability: Tensor  # eq. 9
    distance_m: Tensor  # passive-BS distance k_m (m)


def los_probability(elevation_deg: Tensor, X: float = 11.9, Y: float = 0.13) -> Tensor:
    """LoS probability (eq. 9): ``1 / (1 + X exp(-Y (chi - X)))``, ``chi`` in degrees.

    Written as ``sigmoid(Y chi - (Y X + ln X))`` (the same function, one fused op). With the paper's
    ``X = 11.9, Y = 0.13``: 0.469 at 30 deg, 0.861 at 45 deg.
    """
    return torch.sigmoid(Y * elevation_deg - (Y * X + math.log(X)))


def elevation_deg(passive_positions: Tensor, bs_position: Tensor) -> tuple[Tensor, Tensor]:
    """Elevation angle of each passive UAV seen from the BS, and the passive-BS distance.

    ``chi = asin(dz / k)`` in degrees (docs/model.md §7), ``dz`` the height above the BS (the paper's ``z_m`` for
    a BS at ground level), ``k = ||u_m - s_B||``.

    Args:
        passive_positions: ``(E, M, 3)`` (m).
        bs_position: ``(3,)`` or ``(E, 3)`` (m).

    Returns:
        ``(elevation_deg (E, M), distance_m (E, M))``.
    """
    bs = torch.as_tensor(bs_position, dtype=passive_positions.dtype, device=passive_positions.device)
    if bs.dim() == 2:
        offset = passive_positions - bs.unsqueeze(-2)
    else:  # one BS: over the flattened (M x 3) row, a contiguous inner dim (4x faster at E = 4096 than a size-3 one)
        n_uavs = passive_positions.shape[-2]
        offset = (passive_positions.flatten(-2) - bs.repeat(n_uavs)).view(passive_positions.shape)
    height = offset[..., 2]
    # Component-wise norm: cheaper on CPU than a reduction over a size-3 dimension.
    distance = torch.addcmul(torch.addcmul(height * height, offset[..., 0], offset[..., 0]),
                             offset[..., 1], offset[..., 1]).sqrt()
    sin_chi = (height / distance.clamp_min(torch.finfo(distance.dtype).tiny)).clamp(-1.0, 1.0)
    return torch.rad2deg(torch.asin(sin_chi)), distance


def free_space_loss_db(carrier_hz: float = 2e9, reference_m: float = 1.0, c_mps: float = 3e8) -> float:
    """``L_FS(k0) = 20 log10(4 pi f_c k0 / c)`` (dB), below eq. 8: 38.46 dB at 2 GHz, 1 m."""
    return 20.0 * math.log10(4.0 * math.pi * carrier_hz * reference_m / c_mps)


def outage_snr_threshold_db(*, payload_bits: float = 5.0, bandwidth_hz: float = 1e6,
                            deadline_s: float = 1.0) -> float:
    """SNR (dB) below which eq. 12 gives ``D_B / (W log2(1 + SNR)) > xi``: -54.6 dB for 5 bit."""
    return 10.0 * math.log10(math.expm1(payload_bits * math.log(2.0) / (bandwidth_hz * deadline_s)))


def bs_link(
    passive_positions: Tensor,
    bs_position: Tensor,
    *,
    generator: torch.Generator | None,
    noise: Tensor | None = None,
    X: float = 11.9,
    Y: float = 0.13,
    eta_los_db: float = 1.0,
    eta_nlos_db: float = 20.0,
    mu_los: float = 2.0,
    mu_nlos: float = 2.4,
    carrier_hz: float = 2e9,
    shadow_var_los_db2: float = 8.41,
    shadow_var_nlos_db2: float = 33.78,
    tx_power_w: float = 5.0,
    noise_dbm: float = -95.0,
    bandwidth_hz: float = 1e6,
    payload_bits: float = 5.0,
    deadline_s: float = 1.0,
    c_mps: float = 3e8,
) -> BSLink:
    """Path loss, SNR, delay and outage of every passive-to-BS report (eqs. 7-12, docs/model.md §7).

    - eq. 7/8: ``l = L_FS(1 m) + 10 mu log10(k) + eta + shadow`` for LoS / NLoS; ``eta`` are the
      Al-Hourani excess losses (dB), ``shadow ~ N(0, var)`` (dB) independent, drawn from ``generator``
      as their exact combination in eq. 10 (one normal per report, see the code);
    - eq. 9: ``P_LoS`` from the elevation in degrees; eq. 10: ``l = P_LoS l_LoS + (1 - P_LoS) l_NLoS``;
    - eq. 11: ``SNR_B = p 10^(-l/10) / eps^2``; eq. 12: ``T_B = D_B / (W log2(1 + SNR_B))``;
    - outage **[D]**: ``T_B > deadline`` (the ``T_B <= xi`` constraint), i.e. ``SNR_B`` below
      :func:`outage_snr_threshold_db`.

    Args:
        passive_positions: ``(E, M, 3)`` (m).
        bs_position: ``(3,)`` or ``(E, 3)`` (m).
        generator: random source of the shadowing (``None`` = torch's global generator).
        noise: ``(E, M)`` the shadowing's standard normals, instead of drawing them from ``generator``.
        X, Y: LoS-probability constants of eq. 9.
        eta_los_db, eta_nlos_db: excess losses (dB).
        mu_los, mu_nlos: path-loss exponents.
        carrier_hz: carrier ``f_c`` (Hz) **[D]** 2 GHz.
        shadow_var_los_db2, shadow_var_nlos_db2: shadowing variances (dB^2).
        tx_power_w: passive transmit power ``p_m`` (W).
        noise_dbm: ``eps^2`` (dBm).
        bandwidth_hz: ``W`` (Hz).
        payload_bits: ``D_B`` (bit).
        deadline_s: ``xi`` (s).
        c_mps: speed of light (m/s).

    Returns:
        :class:`BSLink` of ``(E, M)`` tensors.
    """
    chi_deg, distance = elevation_deg(passive_positions, bs_position)
    p_los = los_probability(chi_deg, X, Y)  # eq. 9
    log_k = torch.log10(distance)
    base = free_space_loss_db(carrier_hz, 1.0, c_mps)
    # eqs. 7, 8, 10 without shadowing: l_NLoS + P_LoS (l_LoS - l_NLoS).
    mean_loss = torch.addcmul((base + eta_nlos_db) + (10.0 * mu_nlos) * log_k, p_los,
                              (eta_los_db - eta_nlos_db) + (10.0 * (mu_los - mu_nlos)) * log_k)
    # Shadowing: P_LoS s_LoS + (1 - P_LoS) s_NLoS with independent zero-mean Gaussians (dB) is exactly
    # N(0, P^2 var_LoS + (1 - P)^2 var_NLoS): one normal draw per report instead of two.
    shadow_std = torch.sqrt(p_los.square() * shadow_var_los_db2
                            + (1.0 - p_los).square() * shadow_var_nlos_db2)
    if noise is None:
        noise = torch.randn(distance.shape, generator=generator, dtype=distance.dtype, device=distance.device)
    path_loss_db = torch.addcmul(mean_loss, shadow_std, noise)  # eq. 10
    snr_db = 10.0 * math.log10(tx_power_w / noise_power_w(noise_dbm)) - path_loss_db  # eq. 11
    snr_linear = torch.exp(snr_db * (math.log(10.0) / 10.0))
    delay_s = transmission_time(snr_linear, payload_bits=payload_bits, bandwidth_hz=bandwidth_hz)  # eq. 12
    return BSLink(path_loss_db, snr_db, delay_s, delay_s > deadline_s, p_los, distance)
