"""Fused Dr.Jit evaluation of SH lighting at many directions.

Each function traces basis, convolution and the dot product with the
coefficients into one kernel: no ((L+1)^2, N) intermediate is stored.
Coefficients travel as a Dr.Jit array (gathered inside the kernel), never as
Python literals, so a new coefficient set reuses the compiled kernel.
"""

from __future__ import annotations

import numpy as np

from .. import backend
from ..conventions import degree_of
from .basis import sh_basis_dr
from .convolution import clamped_cosine_per_coefficient


def _as_array3f(m, directions):
    if isinstance(directions, m.Array3f):
        return directions
    d = np.asarray(directions, dtype=np.float32).reshape(-1, 3)
    return m.Array3f(np.ascontiguousarray(d.T))


def _coefficient_array(m, coefficients, scale):
    c = np.asarray(coefficients, dtype=np.float64)
    if c.ndim == 1:
        c = c[:, None]
    if c.ndim != 2:
        raise ValueError(f"coefficients must have shape (K,) or (K, C), got {c.shape}")
    degree = degree_of(c.shape[0])
    c = c * scale(degree)[:, None]
    return degree, c.shape[1], m.Float(np.ascontiguousarray(c.astype(np.float32).ravel()))


def _weighted_sum(m, direction, degree, n_channels, flat):
    import drjit as dr

    basis = sh_basis_dr(direction, degree)
    acc = [dr.zeros(m.Float, dr.width(direction)) for _ in range(n_channels)]
    for i, y in enumerate(basis):
        for c in range(n_channels):
            acc[c] = dr.fma(dr.gather(m.Float, flat, i * n_channels + c), y, acc[c])
    return acc


def evaluate_dr(directions, coefficients, *, convolve: bool):
    """Dr.Jit list of per-channel arrays: sum_i k_i c_i Y_i(d), k = Ahat or 1."""
    m = backend.array_types()
    d = _as_array3f(m, directions)
    scale = clamped_cosine_per_coefficient if convolve else (lambda L: np.ones((L + 1) ** 2))
    degree, n_channels, flat = _coefficient_array(m, coefficients, scale)
    return _weighted_sum(m, d, degree, n_channels, flat)


def _to_numpy(channels) -> np.ndarray:
    import drjit as dr

    dr.eval(*channels)
    return np.stack([np.asarray(c, dtype=np.float32) for c in channels], axis=-1)


def irradiance(normals, coefficients) -> np.ndarray:
    """Irradiance E(n) [W m^-2] (N, C) float32 from radiance coefficients (K, C).

    ``normals`` (N, 3) unit vectors, world frame (or a Dr.Jit Array3f).
    E(n) = sum_l Ahat_l sum_m L_lm Y_lm(n).
    """
    return _to_numpy(evaluate_dr(normals, coefficients, convolve=True))


def radiance(directions, coefficients) -> np.ndarray:
    """Reconstructed radiance L'(s) = sum_i L_i Y_i(s), (N, C) float32."""
    return _to_numpy(evaluate_dr(directions, coefficients, convolve=False))
