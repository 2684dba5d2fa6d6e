"""Clamped-cosine (Lambertian) convolution in the SH domain.

E(n) = sum_l Ahat_l sum_m L_lm Y_lm(n), with Ahat_l = 2 pi int_0^1 max(0, t) P_l(t) dt
(Ramamoorthi & Hanrahan 2001, eq. 8-9): Ahat_0 = pi, Ahat_1 = 2 pi / 3,
odd l > 1 vanish, even l >= 2::

    Ahat_l = 2 pi (-1)^(l/2 - 1) / ((l + 2)(l - 1)) * l! / (2^l ((l/2)!)^2).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..conventions import degree_of

# Ramamoorthi & Hanrahan 2001, eq. 13.
RH_C1, RH_C2, RH_C3, RH_C4, RH_C5 = 0.429043, 0.511664, 0.743125, 0.886227, 0.247708


def clamped_cosine_coefficient(l: int) -> float:
    """Ahat_l for the clamped cosine max(0, cos theta)."""
    if l < 0:
        raise ValueError(f"l must be >= 0, got {l}")
    if l == 0:
        return math.pi
    if l == 1:
        return 2.0 * math.pi / 3.0
    if l % 2 == 1:
        return 0.0
    half = l // 2
    # l! / (2^l (l/2)!^2) via lgamma to stay finite at high l.
    ratio = math.exp(math.lgamma(l + 1) - l * math.log(2.0) - 2.0 * math.lgamma(half + 1))
    return 2.0 * math.pi * (-1) ** (half - 1) / ((l + 2) * (l - 1)) * ratio


def clamped_cosine_per_coefficient(degree: int) -> np.ndarray:
    """Ahat_l repeated for every (l, m): shape ((degree+1)^2,)."""
    return np.concatenate(
        [np.full(2 * l + 1, clamped_cosine_coefficient(l)) for l in range(degree + 1)]
    )


def irradiance_coefficients(radiance_coefficients) -> np.ndarray:
    """E_lm = Ahat_l L_lm for (K,) or (K, C) radiance coefficients."""
    coeffs = np.asarray(radiance_coefficients, dtype=np.float64)

    a = clamped_cosine_per_coefficient(degree_of(coeffs.shape[0]))
    return coeffs * (a[:, None] if coeffs.ndim == 2 else a)


def ramamoorthi_hanrahan_irradiance(normals, radiance_coefficients) -> np.ndarray:
    """Irradiance (N, C) by R&H eq. 13 from degree-2 coefficients (9, C)."""
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    L = np.asarray(radiance_coefficients, dtype=np.float64)[:9]
    x, y, z = n[:, 0:1], n[:, 1:2], n[:, 2:3]
    L00, L1m1, L10, L11, L2m2, L2m1, L20, L21, L22 = (L[i][None, ...] for i in range(9))
    return (
        RH_C1 * L22 * (x * x - y * y)
        + RH_C3 * L20 * z * z
        + RH_C4 * L00
        - RH_C5 * L20
        + 2 * RH_C1 * (L2m2 * x * y + L21 * x * z + L2m1 * y * z)
        + 2 * RH_C2 * (L11 * x + L1m1 * y + L10 * z)
    )


@functools.lru_cache(maxsize=None)
def truncation_bound(degree: int) -> float:
    """Fraction of the clamped-cosine kernel's energy beyond ``degree``.

    sum_{l > L} (2l+1)/(4 pi) Ahat_l^2 over the total (R&H 2001 §3): an upper
    bound, relative, on the RMS irradiance error of truncating at ``degree``
    for white-noise lighting; returned as a ratio of RMS (sqrt of the energy
    fraction).
    """
    # Parseval: sum_l (2l+1)/(4 pi) Ahat_l^2 = int max(0, cos)^2 dw = 2 pi / 3.
    energies = [(clamped_cosine_coefficient(l) ** 2) * (2 * l + 1) / (4 * math.pi) for l in range(4000)]
    total = 2.0 * math.pi / 3.0
    tail = sum(energies[degree + 1 :])
    return math.sqrt(tail / total)
