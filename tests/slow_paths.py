"""Slow, simple implementations the fast paths are tested against (float64 numpy).

``project_latlong_fft`` is the exact quadrature as first written (a full FFT
of every row, a dense (H, (L+1)^2) column-weight matrix from the float64
basis, per-call band rotations); ``project_mc_numpy`` is the seed's estimator
over the very samples ``harness.projection.montecarlo.sample_directions``
draws, with numpy's bilinear lookup and the float64 basis.
"""

from __future__ import annotations

import math

import numpy as np

from harness.conventions import n_coefficients, sh_index
from harness.projection.montecarlo import sample_directions
from harness.projection.quadrature import ENVMAP_TO_POLAR, _gauss_points
from harness.sh.basis import sh_basis
from harness.sh.rotation import apply_band_matrices, band_matrices


def column_weights_dense(height: int, degree: int) -> np.ndarray:
    """G (H, (L+1)^2) from the float64 basis at Gauss points (m < 0 columns repeat |m|)."""
    delta = math.pi / (height - 1)
    n = _gauss_points(height, degree)
    t, w = np.polynomial.legendre.leggauss(n)
    frac = 0.5 * (t + 1.0)
    theta = (np.arange(height - 1)[:, None] + frac[None, :]) * delta
    dirs = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1).reshape(-1, 3)
    legendre = sh_basis(dirs, degree).reshape(height - 1, n, -1)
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


def row_fourier_fft(bitmap: np.ndarray, degree: int):
    """Exact row integrals against cos/sin(m phi) via a full float64 FFT: (H, L+1, C) twice."""
    height, width = bitmap.shape[:2]
    h = 2.0 * math.pi / width
    spectrum = np.fft.fft(bitmap.astype(np.float64), axis=1)
    m = np.arange(degree + 1)
    factor = h * np.sinc(m / width) ** 2 * np.exp(-1j * m * h / 2)
    F = spectrum[:, m % width, :] * factor[None, :, None]
    return F.real, -F.imag


def project_latlong_fft(bitmap: np.ndarray, degree: int, to_world=None) -> np.ndarray:
    bitmap = np.asarray(bitmap)
    cos_part, sin_part = row_fourier_fft(bitmap, degree)
    G = column_weights_dense(bitmap.shape[0], degree)
    m = np.array([mm for l in range(degree + 1) for mm in range(-l, l + 1)])
    abs_m, is_sine = np.abs(m), m < 0
    F = np.where(is_sine[None, :, None], sin_part[:, abs_m, :], cos_part[:, abs_m, :])
    polar = np.einsum("jk,jkc->kc", G, F)
    rot = np.eye(3) if to_world is None else np.asarray(to_world, dtype=np.float64)
    return apply_band_matrices(band_matrices(rot @ ENVMAP_TO_POLAR.T, degree), polar)


def mc_terms(env, degree: int, sampler: str, n: int, seed: int) -> np.ndarray:
    """Per-sample terms L(w) Y(w) / p(w): (n, (L+1)^2, 3) float64, the samples of ``seed``."""
    d, p = sample_directions(env, sampler, n, seed)
    return sh_basis(d, degree)[:, :, None] * (env.eval(d) / p[:, None])[:, None, :]


def mc_rounding_scale(env, degree: int, sampler: str, n: int, seed: int) -> np.ndarray:
    """Mean over samples of (|Y| + (L+1) Y_max) |L / p|: ((L+1)^2, 3).

    The size float32 rounding works on per term: |Y| for relative roundings,
    plus (L+1) Y_max |L/p| for the direction's rounding (|grad Y| <= (L+1) Y_max
    with Y_max = sqrt((2L+1) / (2 pi)) bounding every real Y_lm), which
    matters where Y itself is near zero.
    """
    d, p = sample_directions(env, sampler, n, seed)
    weight = np.abs(env.eval(d) / p[:, None])  # (n, 3)
    y_max = math.sqrt((2 * degree + 1) / (2 * math.pi))
    size = np.abs(sh_basis(d, degree)) + (degree + 1) * y_max
    return (size[:, :, None] * weight[:, None, :]).mean(axis=0)


def project_mc_numpy(env, degree: int, sampler: str, n: int, seed: int):
    """(estimate ((L+1)^2, 3) in float64, :func:`mc_rounding_scale`)."""
    return mc_terms(env, degree, sampler, n, seed).mean(axis=0), mc_rounding_scale(env, degree, sampler, n, seed)


def project_mc_scatter(env, degree: int, sampler: str, n: int, seed: int) -> np.ndarray:
    """The MC projection as first written: numpy directions, one Dr.Jit kernel over the
    samples with a float64 ``scatter_reduce`` per coefficient and channel into
    256-sample segments (same float32 lookup and basis as the fast path)."""
    import drjit as dr

    from harness import backend
    from harness.projection.montecarlo import environment_lookup_dr
    from harness.sh.basis import sh_basis_dr

    m = backend.array_types()
    directions, pdf = sample_directions(env, sampler, n, seed)
    d = m.Array3f(*(m.Float(np.ascontiguousarray(directions[:, k], dtype=np.float32)) for k in range(3)))
    inv_pdf = m.Float(np.ascontiguousarray((1.0 / pdf).astype(np.float32)))
    seg = m.UInt32(np.ascontiguousarray((np.arange(n) // 256).astype(np.uint32)))
    n_seg = (n + 255) // 256
    radiance = environment_lookup_dr(m, env, d)
    basis = sh_basis_dr(d, degree)
    k = len(basis)
    out = dr.zeros(m.Float64, n_seg * k * 3)
    for i, y in enumerate(basis):
        weight = y * inv_pdf
        for ch in range(3):
            dr.scatter_reduce(dr.ReduceOp.Add, out, m.Float64(weight * radiance[ch]),
                              seg * (k * 3) + (i * 3 + ch), mode=dr.ReduceMode.Local)
    dr.eval(out)
    dr.sync_thread()
    return np.asarray(out).reshape(n_seg, k, 3).sum(axis=0) / n
