"""Exact quadrature of Mitsuba's envmap radiance function onto SH.

The lat-long radiance is bilinear in (u, v) between samples at
``u_i = (i + 0.5) / W`` and ``v_j = j / (H - 1)`` (``harness.conventions``).
The integral  int L(w) Y_lm(R w_local) dw  separates in the map's own frame:

* along each row (phi), the periodic piecewise-linear interpolant integrates
  against e^{-i m phi} exactly as  h sinc^2(m h / 2) e^{-i m h / 2} DFT_m(row),
  h = 2 pi / W (a Fourier transform per row);
* down the columns (theta), each row's hat function times the normalised
  associated Legendre function times sin(theta) is integrated by Gauss-Legendre
  on every interval [theta_j, theta_j+1] (converged to float64 rounding);
* this yields coefficients in the map's +Y-polar basis, ``Y(P d)`` with
  ``P d = (-d_z, d_x, d_y)``; one fixed SH rotation per band,
  ``A^l(R P^T)``, takes them to our +Z-polar world basis (and applies the
  environment's ``to_world``).

Cost: one FFT of the map plus an (H x (L+1)^2) contraction.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..conventions import n_coefficients, sh_index
from ..sh.basis import sh_basis
from ..sh.rotation import apply_band_matrices, band_matrices

# Local envmap frame -> the frame in which the map's (theta, phi) are the
# usual spherical angles about +Z: P d = (-d_z, d_x, d_y).  det(P) = -1.
ENVMAP_TO_POLAR = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _gauss_points(height: int, degree: int) -> int:
    delta = math.pi / (height - 1)
    return 4 + int(math.ceil(degree * delta))


@functools.lru_cache(maxsize=16)
def column_weights(height: int, degree: int) -> np.ndarray:
    """G (H, (L+1)^2): int hat_j(theta) q_l^|m|(cos theta) sin^|m| theta sin theta dtheta.

    ``q`` is the normalised associated Legendre part of Y_lm (sqrt 2 included
    for m != 0); entries for m < 0 repeat those for |m|. Cached per map height.
    """
    delta = math.pi / (height - 1)
    n = _gauss_points(height, degree)
    t, w = np.polynomial.legendre.leggauss(n)
    frac = 0.5 * (t + 1.0)  # position inside each interval, in [0, 1]
    theta = (np.arange(height - 1)[:, None] + frac[None, :]) * delta  # (H-1, n)
    dirs = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1).reshape(-1, 3)
    legendre = sh_basis(dirs, degree).reshape(height - 1, n, -1)  # m>0 columns: q sin^m
    for l in range(1, degree + 1):
        for m in range(1, l + 1):
            legendre[..., sh_index(l, -m)] = legendre[..., sh_index(l, m)]
    base = legendre * (np.sin(theta) * (0.5 * delta) * w[None, :])[..., None]
    lower = np.einsum("kn,knc->kc", 1.0 - frac[None, :].repeat(height - 1, 0), base)
    upper = np.einsum("kn,knc->kc", frac[None, :].repeat(height - 1, 0), base)
    G = np.zeros((height, n_coefficients(degree)))
    G[:-1] += lower
    G[1:] += upper
    return G


@functools.lru_cache(maxsize=16)
def _harmonic_index(degree: int):
    """For each flat index: |m| and whether it is a sine (m < 0) term."""
    m = np.array([mm for l in range(degree + 1) for mm in range(-l, l + 1)])
    return np.abs(m), m < 0


def row_fourier(bitmap: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact  int row_j(phi) cos(m phi) dphi  and  ... sin(m phi) ...  for m <= L.

    Returns two arrays (H, L+1, C).
    """
    height, width = bitmap.shape[:2]
    h = 2.0 * math.pi / width
    spectrum = np.fft.fft(bitmap.astype(np.float64), axis=1)  # (H, W, C)
    m = np.arange(degree + 1)
    factor = h * np.sinc(m / width) ** 2 * np.exp(-1j * m * h / 2)  # np.sinc(x)=sin(pi x)/(pi x)
    F = spectrum[:, m % width, :] * factor[None, :, None]
    return F.real, -F.imag


def project_latlong(bitmap: np.ndarray, degree: int, to_world=None) -> np.ndarray:
    """Exact SH projection ((L+1)^2, C) float64 of a lat-long bitmap (H, W, C)."""
    bitmap = np.asarray(bitmap)
    height = bitmap.shape[0]
    cos_part, sin_part = row_fourier(bitmap, degree)
    G = column_weights(height, degree)
    abs_m, is_sine = _harmonic_index(degree)
    F = np.where(is_sine[None, :, None], sin_part[:, abs_m, :], cos_part[:, abs_m, :])
    polar = np.einsum("jk,jkc->kc", G, F)
    rot = np.eye(3) if to_world is None else np.asarray(to_world, dtype=np.float64)
    return apply_band_matrices(band_matrices(rot @ ENVMAP_TO_POLAR.T, degree), polar)
