"""Exact quadrature of Mitsuba's envmap radiance function onto SH.

The lat-long radiance is bilinear in (u, v) between samples at
``u_i = (i + 0.5) / W`` and ``v_j = j / (H - 1)`` (``harness.conventions``).
The integral  int L(w) Y_lm(R w_local) dw  separates in the map's own frame:

* along each row (phi), the periodic piecewise-linear interpolant integrates
  against e^{-i m phi} exactly as  h sinc^2(m h / 2) sum_i row_i e^{-i m phi_i},
  h = 2 pi / W, phi_i = (i + 1/2) h: a Fourier transform per row, of which
  only the L + 1 lowest frequencies are needed;
* down the columns (theta), each row's hat function times the normalised
  associated Legendre function times sin(theta) is integrated by Gauss-Legendre
  on every interval [theta_j, theta_j+1] (converged to float64 rounding);
* this yields coefficients in the map's +Y-polar basis, ``Y(P d)`` with
  ``P d = (-d_z, d_x, d_y)``; one fixed SH rotation per band,
  ``A^l(R P^T)``, takes them to our +Z-polar world basis (and applies the
  environment's ``to_world``).

How it is computed, and why (measured on a 2-core AVX-512 machine, 1024 x 512
map at degree 8: 3-5 ms against 26 ms for a full-map FFT):

* The row transform is a direct DFT against a (W, 2 (L + 1)) table of
  ``h sinc^2 cos(m phi_i)`` / ``... sin`` (cached per (W, L)) as one float64
  matrix product: for L << W it does fewer operations than a full FFT of every
  row and runs as BLAS. Rows go through in chunks of about
  :data:`CHUNK_ELEMENTS` values, so the float64, channel-major copy the product
  needs is a small reused buffer (a 4096 x 2048 map never exists in float64);
  small transforms run BLAS single-threaded (:data:`SINGLE_THREAD_FLOPS`).
* The column weights are cached per (H, L), one (L + 1 - m, H) table per m,
  so the Legendre sum is L + 1 small products.
* The band rotations are cached per (rotation, L).

Everything stays float64: the result is the exact integral to float64
rounding (tests compare against an independent Gauss product rule at 1e-12).
"""

from __future__ import annotations

import contextlib
import functools
import math

import numpy as np

from ..conventions import n_coefficients, sh_index
from ..sh.basis import recurrence_coefficients
from ..sh.rotation import apply_band_matrices, band_matrices

# Local envmap frame -> the frame in which the map's (theta, phi) are the
# usual spherical angles about +Z: P d = (-d_z, d_x, d_y).  det(P) = -1.
ENVMAP_TO_POLAR = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

# Values (texels x channels) per chunk of the row transform: 1 Mi float64
# (8 MB). Few, large products matter more than cache residency: with several
# BLAS threads on a busy machine every product pays a thread hand-off
# (measured on 2 cores under load: 4096 x 2048 at degree 32 took 4.4 s in
# 64 Ki chunks, 0.36 s in 1 Mi chunks).
CHUNK_ELEMENTS = 1 << 20
# Legendre-table entries per chunk when building the column weights (8 MB).
TABLE_ELEMENTS = 1 << 20
# Row transforms below this many flops run BLAS on one thread (if threadpoolctl
# is installed): on a busy 2-core machine a multi-threaded product waits for a
# descheduled helper thread - measured 16 ms for 1024 x 512 at degree 8
# against 5 ms on one thread - while the gain from a second thread is < 1 ms.
SINGLE_THREAD_FLOPS = 3e8


@functools.lru_cache(maxsize=1)
def _blas_controller():
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # optional (the bench extra): then BLAS keeps its own threading
        return None
    return ThreadpoolController()


def _blas_threads(flops: float):
    """Context: one BLAS thread for small products (see SINGLE_THREAD_FLOPS)."""
    controller = _blas_controller() if flops < SINGLE_THREAD_FLOPS else None
    if controller is None:
        return contextlib.nullcontext()
    return controller.limit(limits=1, user_api="blas")


def _gauss_points(height: int, degree: int) -> int:
    delta = math.pi / (height - 1)
    return 4 + int(math.ceil(degree * delta))


def _legendre_by_m(theta: np.ndarray, degree: int) -> list[np.ndarray]:
    """[(L+1-m, *theta.shape) for m = 0..L]: q_l^m(cos theta) sin^m(theta), rows l = m..L.

    The normalised associated Legendre part of Y_lm (sqrt 2 included for m > 0),
    by the same recurrence as :func:`harness.sh.basis.sh_basis` at phi = 0.
    """
    diag, sub, a, b = recurrence_coefficients(degree)
    z, s = np.cos(theta), np.sin(theta)
    out = []
    q_mm = np.full_like(theta, diag[0])
    power = np.ones_like(theta)  # sin^m
    for m in range(degree + 1):
        if m > 0:
            q_mm = diag[m] * q_mm
            power = s * power
        rows = np.empty((degree + 1 - m,) + theta.shape)
        rows[0] = q_mm * power
        if m < degree:
            prev2, prev = q_mm, sub[m] * z * q_mm
            rows[1] = prev * power
            for l in range(m + 2, degree + 1):
                prev2, prev = prev, float(a[l, m]) * z * prev - float(b[l, m]) * prev2
                rows[l - m] = prev * power
        out.append(rows)
    return out


@functools.lru_cache(maxsize=8)
def _column_weights_by_m(height: int, degree: int) -> tuple[np.ndarray, ...]:
    """Column weights per m: ((L+1-m, H) for m = 0..L), rows l = m..L (read-only).

    Entry [m][l - m, j] = int hat_j(theta) q_l^m(cos theta) sin^m theta sin theta dtheta
    by an n-point Gauss-Legendre rule on every interval between rows, computed
    in chunks of intervals so the temporary tables stay small at any degree.
    """
    delta = math.pi / (height - 1)
    n = _gauss_points(height, degree)
    t, w = np.polynomial.legendre.leggauss(n)
    frac = 0.5 * (t + 1.0)  # position inside each interval, in [0, 1]
    hats = np.stack([1.0 - frac, frac], axis=1)  # (n, 2): weight on rows j and j+1
    out = [np.zeros((degree + 1 - m, height)) for m in range(degree + 1)]
    per_interval = n * (degree + 1) * (degree + 2) // 2
    chunk = max(1, TABLE_ELEMENTS // per_interval)
    for k0 in range(0, height - 1, chunk):
        k1 = min(height - 1, k0 + chunk)
        theta = (np.arange(k0, k1)[:, None] + frac[None, :]) * delta  # (k, n)
        jacobian = np.sin(theta) * (0.5 * delta) * w[None, :]
        for m, rows in enumerate(_legendre_by_m(theta, degree)):
            lower_upper = (rows * jacobian) @ hats  # (L+1-m, k, 2)
            out[m][:, k0:k1] += lower_upper[..., 0]
            out[m][:, k0 + 1:k1 + 1] += lower_upper[..., 1]
    for rows in out:
        rows.setflags(write=False)
    return tuple(out)


def column_weights(height: int, degree: int) -> np.ndarray:
    """G (H, (L+1)^2): int hat_j(theta) q_l^|m|(cos theta) sin^|m| theta sin theta dtheta.

    ``q`` is the normalised associated Legendre part of Y_lm (sqrt 2 included
    for m != 0); entries for m < 0 repeat those for |m|. Built from the
    per-m tables, which are cached per (H, L).
    """
    by_m = _column_weights_by_m(height, degree)
    G = np.zeros((height, n_coefficients(degree)))
    for m, rows in enumerate(by_m):
        for l in range(m, degree + 1):
            G[:, sh_index(l, m)] = rows[l - m]
            G[:, sh_index(l, -m)] = rows[l - m]
    return G


@functools.lru_cache(maxsize=16)
def _row_table(width: int, degree: int) -> np.ndarray:
    """(W, 2 (L+1)) float64: h sinc^2(m/W) cos(m phi_i) | h sinc^2(m/W) sin(m phi_i).

    ``m phi_i = pi m (2 i + 1) / W`` is reduced modulo 2 pi in integers
    before the cosine, so the table is exact to rounding for any m and W.
    """
    h = 2.0 * math.pi / width
    m = np.arange(degree + 1)
    i = np.arange(width)
    residue = np.mod(np.outer(2 * i + 1, m), 2 * width)  # (W, L+1) integers
    angle = residue * (math.pi / width)
    factor = h * np.sinc(m / width) ** 2  # np.sinc(x) = sin(pi x)/(pi x)
    table = np.concatenate([np.cos(angle) * factor, np.sin(angle) * factor], axis=1)
    table.setflags(write=False)
    return table


def _row_transform(bitmap: np.ndarray, degree: int) -> np.ndarray:
    """(H, C, 2 (L+1)) float64: exact  int row(phi) {cos, sin}(m phi) dphi."""
    height, width, channels = bitmap.shape
    table = _row_table(width, degree)
    k = table.shape[1]
    out = np.empty((height, channels, k))
    rows = max(1, min(height, CHUNK_ELEMENTS // max(1, width * channels)))
    buffer = np.empty((rows, channels, width))
    with _blas_threads(2.0 * height * channels * width * k):
        for r0 in range(0, height, rows):
            r1 = min(height, r0 + rows)
            chunk = buffer[: r1 - r0]
            chunk[...] = bitmap[r0:r1].transpose(0, 2, 1)  # channel-major, float64
            np.matmul(chunk.reshape(-1, width), table, out=out[r0:r1].reshape(-1, k))
    return out


def row_fourier(bitmap: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact  int row_j(phi) cos(m phi) dphi  and  ... sin(m phi) ...  for m <= L.

    Returns two arrays (H, L+1, C) float64.
    """
    bitmap = np.asarray(bitmap)
    spectrum = _row_transform(bitmap if bitmap.ndim == 3 else bitmap[..., None], degree)
    n = degree + 1
    return spectrum[:, :, :n].transpose(0, 2, 1), spectrum[:, :, n:].transpose(0, 2, 1)


@functools.lru_cache(maxsize=32)
def _world_rotation(matrix_bytes: bytes, degree: int) -> tuple[np.ndarray, ...]:
    matrix = np.frombuffer(matrix_bytes, dtype=np.float64).reshape(3, 3)
    return tuple(band_matrices(matrix @ ENVMAP_TO_POLAR.T, degree))


def project_latlong_polar(bitmap: np.ndarray, degree: int) -> np.ndarray:
    """Exact projection ((L+1)^2, C) float64 onto the map's own +Y-polar basis."""
    bitmap = np.asarray(bitmap)
    height, _, channels = bitmap.shape
    n = degree + 1
    spectrum = _row_transform(bitmap, degree)  # (H, C, 2n)
    by_m = np.ascontiguousarray(spectrum.transpose(2, 0, 1))  # (2n, H, C)
    polar = np.zeros((n_coefficients(degree), channels))
    for m, weights in enumerate(_column_weights_by_m(height, degree)):
        l = np.arange(m, degree + 1)
        polar[l * (l + 1) + m] = weights @ by_m[m]
        if m > 0:
            polar[l * (l + 1) - m] = weights @ by_m[n + m]
    return polar


def project_latlong(bitmap: np.ndarray, degree: int, to_world=None) -> np.ndarray:
    """Exact SH projection ((L+1)^2, C) float64 of a lat-long bitmap (H, W, C).

    Parameters
    ----------
    bitmap : ndarray (H, W, C), any float dtype
        Lat-long radiance in Mitsuba's convention (local envmap frame).
    degree : int
        l_max >= 0.
    to_world : ndarray (3, 3), optional
        The environment's local-to-world rotation (default identity).

    Returns
    -------
    ndarray ((L+1)^2, C) float64, world frame, ``harness.conventions`` basis.
    """
    polar = project_latlong_polar(bitmap, degree)
    rot = np.eye(3) if to_world is None else np.asarray(to_world, dtype=np.float64)
    blocks = _world_rotation(np.ascontiguousarray(rot).tobytes(), degree)
    return apply_band_matrices(blocks, polar)
