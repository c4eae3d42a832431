"""Active-UAV -> target -> passive-UAV sensing link and ranging noise (paper eqs. 2-6, docs/model.md §5).

Shapes: ``p0_w (E,)`` transmit power (W), ``d0 (E,)`` active-target distance (m), ``dm (E, M)``
target-passive distances (m). Results are ``(E, M)`` unless stated. dtype and device follow ``dm``.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = [
    "NOISE_MODELS",
    "bistatic_calibration",
    "noise_power_w",
    "range_variance",
    "sensing_snr",
    "toa_constant_m2",
    "transmission_time",
    "transmit_energy",
]

NOISE_MODELS = ("range_sum", "bistatic", "fixed_snr")
_LN2 = math.log(2.0)


def noise_power_w(noise_dbm: float = -95.0) -> float:
    """Receiver noise power ``eps^2`` (W) from dBm: ``10^(dBm/10) mW``."""
    return 10.0 ** (noise_dbm / 10.0) * 1e-3


def toa_constant_m2(bandwidth_hz: float = 1e6, c_mps: float = 3e8) -> float:
    """Time-of-arrival ranging constant ``C = c^2 / (8 pi^2 B_rms^2)`` (m^2), docs/model.md §5.

    ``B_rms = W / sqrt(12)`` (flat spectrum of width ``W``), so ``C = 1.5 c^2 / (pi^2 W^2)``:
    13678 m^2 at 1 MHz. Range variance is ``C / SNR_eff``.
    """
    b_rms_sq = bandwidth_hz**2 / 12.0
    return c_mps**2 / (8.0 * math.pi**2 * b_rms_sq)


def _per_scenario(x: Tensor | float, like: Tensor) -> Tensor:
    """``(E,)`` (or a float) -> ``(E, 1)``, broadcastable against ``like (E, M)``."""
    x = torch.as_tensor(x, dtype=like.dtype, device=like.device)
    return x.unsqueeze(-1) if x.dim() == like.dim() - 1 else x


def sensing_snr(
    p0_w: Tensor | float,
    d0: Tensor,
    dm: Tensor,
    *,
    beta0_x2: float,
    noise_dbm: float = -95.0,
) -> Tensor:
    """Echo SNR at each passive UAV (eq. 4, LoS, ``h = sqrt(beta0) / d``).

    ``gamma_m = p0 beta0^2 |x|^2 / (eps^2 d0^2 dm^2)``.

    Args:
        p0_w: ``(E,)`` active transmit power (W).
        d0: ``(E,)`` active-target distance (m).
        dm: ``(E, M)`` target-passive distances (m).
        beta0_x2: ``beta0^2 |x|^2`` (m^4), the reference gain times target reflectivity; see
            :func:`bistatic_calibration`.
        noise_dbm: ``eps^2`` (dBm).

    Returns:
        ``(E, M)`` linear SNR.
    """
    d0 = _per_scenario(d0, dm)
    return _per_scenario(p0_w, dm) * (beta0_x2 / noise_power_w(noise_dbm)) / (d0 * dm).square()


def bistatic_calibration(
    *,
    k_ref: float = 1.547e-5,
    p_ref_w: float = 1.0,
    bandwidth_hz: float = 1e6,
    processing_gain: float = 1000.0,
    noise_dbm: float = -95.0,
    calib_distance_m: float = 100.0,
    c_mps: float = 3e8,
) -> float:
    """``beta0^2 |x|^2`` (m^4) that makes ``bistatic`` equal ``range_sum`` at the calibration point.

    docs/model.md §5: at ``d0 = dm = d``, ``p0 = p_ref``: ``C eps^2 d^4 / (G_p p_ref beta) = k_ref (2 d)^2``, so
    ``beta = C eps^2 d^2 / (4 G_p p_ref k_ref)`` (about 6.99e-4 m^4 for the defaults; the echo SNR at
    the calibration point is then about 13.4 dB).
    """
    c_toa = toa_constant_m2(bandwidth_hz, c_mps)
    return (c_toa * noise_power_w(noise_dbm) * calib_distance_m**2
            / (4.0 * processing_gain * p_ref_w * k_ref))


def range_variance(
    model: str,
    p0_w: Tensor | float,
    d0: Tensor,
    dm: Tensor,
    *,
    k_ref: float = 1.547e-5,
    p_ref_w: float = 1.0,
    bandwidth_hz: float = 1e6,
    processing_gain: float = 1000.0,
    fixed_snr_db: float = 0.0,
    noise_dbm: float = -95.0,
    calib_distance_m: float = 100.0,
    c_mps: float = 3e8,
    with_snr: bool = True,
) -> tuple[Tensor, Tensor | None]:
    """Range-sum noise variance ``sigma_m^2`` (m^2) and the per-passive SNR (dB), docs/model.md §5 [D].

    Models (config ``noise.model``):

    - ``range_sum`` (default, the paper's appendix): ``sigma^2 = k_ref p_ref / p0 (d0 + dm)^2``
      (1.18 m Lemma 2 error at full power; 0.787 m on a 200 m path).
    - ``bistatic``: ``sigma^2 = C / (G_p gamma_m)`` with the eq. 4 SNR ``gamma_m`` and
      ``beta0^2 |x|^2`` from :func:`bistatic_calibration`.
    - ``fixed_snr`` (Fig. 7): ``sigma^2 = C / (G_p 10^(snr_db / 10))`` (3.70 m at 0 dB, 0.117 m at 30 dB).

    ``snr_db`` is ``10 log10(gamma_m)`` for ``bistatic`` and the equivalent
    ``10 log10(C / (G_p sigma^2))`` otherwise.

    Args:
        model: ``"range_sum" | "bistatic" | "fixed_snr"``.
        p0_w: ``(E,)`` active transmit power (W).
        d0: ``(E,)`` active-target distance (m).
        dm: ``(E, M)`` target-passive distances (m).
        k_ref: noise coefficient at ``p_ref_w`` (dimensionless, ``sigma^2 / r^2``).
        p_ref_w: reference power (W).
        bandwidth_hz: signal bandwidth ``W`` (Hz).
        processing_gain: ``G_p`` (coherent integration gain).
        fixed_snr_db: SNR of ``fixed_snr`` (dB).
        noise_dbm: receiver noise ``eps^2`` (dBm).
        calib_distance_m: calibration distance of ``bistatic`` (m).
        c_mps: speed of light (m/s).
        with_snr: ``False`` skips the SNR (returned as ``None``), for callers that need the variance only.

    Returns:
        ``(variance (E, M) m^2, snr_db (E, M))``.
    """
    c_toa = toa_constant_m2(bandwidth_hz, c_mps)
    if model == "range_sum":
        range_sum = _per_scenario(d0, dm) + dm  # eq. 2
        variance = (k_ref * p_ref_w) / _per_scenario(p0_w, dm) * range_sum.square()
        snr_db = 10.0 * torch.log10((c_toa / processing_gain) / variance) if with_snr else None
    elif model == "bistatic":
        beta0_x2 = bistatic_calibration(k_ref=k_ref, p_ref_w=p_ref_w, bandwidth_hz=bandwidth_hz,
                                        processing_gain=processing_gain, noise_dbm=noise_dbm,
                                        calib_distance_m=calib_distance_m, c_mps=c_mps)
        snr = sensing_snr(p0_w, d0, dm, beta0_x2=beta0_x2, noise_dbm=noise_dbm)  # eq. 4
        variance = (c_toa / processing_gain) / snr
        snr_db = 10.0 * torch.log10(snr) if with_snr else None
    elif model == "fixed_snr":
        variance = torch.full_like(dm, c_toa / (processing_gain * 10.0 ** (fixed_snr_db / 10.0)))
        snr_db = torch.full_like(dm, fixed_snr_db) if with_snr else None
    else:
        raise ValueError(f"noise.model={model!r} is not allowed; choose one of {NOISE_MODELS}")
    return variance, snr_db


def transmission_time(snr_linear: Tensor, *, payload_bits: float, bandwidth_hz: float = 1e6) -> Tensor:
    """Shannon-rate transmission time ``T = D / (W log2(1 + SNR))`` (s), eqs. 5 and 12.

    ``log2(1 + SNR)`` is evaluated as ``log1p(SNR) / ln 2`` (accurate at tiny SNR) and floored at the
    dtype's smallest normal number, so ``SNR = 0`` gives a huge but finite time.
    """
    rate = torch.log1p(snr_linear).clamp_min(torch.finfo(snr_linear.dtype).tiny)
    return (payload_bits * _LN2 / bandwidth_hz) / rate


def transmit_energy(
    p0_w: Tensor | float,
    snr_linear: Tensor,
    *,
    payload_bits: float = 1000.0,
    bandwidth_hz: float = 1e6,
) -> tuple[Tensor, Tensor]:
    """Active-UAV transmission time and energy per slot (eqs. 5-6).

    ``T_m = D_A / (W log2(1 + gamma_m))``; **[D]** the slot lasts until the *worst* passive has the
    echo, so ``E = p0 max_m T_m`` (the paper's ``E_m = p0 T_m`` per passive, reduced by the max).

    Args:
        p0_w: ``(E,)`` transmit power (W).
        snr_linear: ``(E, M)`` linear echo SNR ``gamma_m``.
        payload_bits: ``D_A`` (bit) **[D]** 1 kbit.
        bandwidth_hz: ``W`` (Hz).

    Returns:
        ``(time_s (E, M), energy_j (E,))``.
    """
    time_s = transmission_time(snr_linear, payload_bits=payload_bits, bandwidth_hz=bandwidth_hz)  # eq. 5
    p0 = torch.as_tensor(p0_w, dtype=time_s.dtype, device=time_s.device)
    return time_s, p0 * time_s.amax(dim=-1)  # eq. 6
