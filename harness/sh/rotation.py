"""Rotation of SH coefficient vectors, any degree.

For an orthogonal 3x3 matrix Q (rotation or reflection) each band transforms
by a (2l+1)^2 matrix A^l(Q) with ``Y_l(Q x) = A^l(Q) Y_l(x)``. It is computed
by projection, ``A^l_{mm'} = int Y_lm(Q x) Y_lm'(x) dx``, on a Gauss-Legendre
(z) x uniform (phi) product grid that integrates every polynomial of degree
<= 2L exactly, so A is exact to float64 rounding.

If a lighting function f has coefficients c, the rotated lighting
``f_R(w) = f(R^-1 w)`` has coefficients ``rotate_coefficients(c, R)``: the
environment rotated by an emitter ``to_world`` R. Because the transfer of
diffuse PRT lives in the world frame, rotating the lighting is this one
block-diagonal product on the coefficients; the transfer is never recomputed
(``Transfer.shade(c, rotation=R)``).

Why projection rather than a recurrence (Ivanic-Ruedenberg) or Wigner-D
angles: it is exact for any degree by construction (the product of two band-l
functions is a polynomial of degree 2l, integrated exactly by (L+1)
Gauss-Legendre nodes in z times 2L+2 uniform angles in phi), needs no Euler
angles (no gimbal cases), handles reflections, and costs two basis
evaluations on (L+1)(2L+2) points: ~1 ms at degree 8. ``rotation_matrix``
is the one of :mod:`harness.conventions`.
"""

from __future__ import annotations

import functools

import numpy as np

from ..conventions import degree_of, n_coefficients, rotation_matrix
from .basis import sh_basis

__all__ = ["apply_band_matrices", "band_matrices", "full_matrix", "rotate_coefficients", "rotation_matrix"]


@functools.lru_cache(maxsize=8)
def _exact_grid(degree: int):
    n_z = degree + 1
    n_phi = 2 * degree + 2
    z, wz = np.polynomial.legendre.leggauss(n_z)
    phi = (np.arange(n_phi) + 0.5) * (2.0 * np.pi / n_phi)
    Z, PHI = np.meshgrid(z, phi, indexing="ij")
    r = np.sqrt(1.0 - Z**2)
    points = np.stack([r * np.cos(PHI), r * np.sin(PHI), Z], axis=-1).reshape(-1, 3)
    weights = np.repeat(wz, n_phi) * (2.0 * np.pi / n_phi)
    return points, weights, sh_basis(points, degree)


def band_matrices(matrix, degree: int) -> list[np.ndarray]:
    """[A^0, ..., A^L]: A^l (2l+1, 2l+1) with Y_l(Q x) = A^l Y_l(x)."""
    q = np.asarray(matrix, dtype=np.float64)
    if q.shape != (3, 3) or not np.allclose(q @ q.T, np.eye(3), atol=1e-9):
        raise ValueError("matrix must be a 3x3 orthogonal matrix")
    points, weights, basis = _exact_grid(degree)
    rotated = sh_basis(points @ q.T, degree)
    out = []
    for l in range(degree + 1):
        s = slice(l * l, (l + 1) ** 2)
        out.append((rotated[:, s] * weights[:, None]).T @ basis[:, s])
    return out


def apply_band_matrices(blocks, coefficients) -> np.ndarray:
    c = np.asarray(coefficients, dtype=np.float64)
    out = np.empty_like(c)
    for l, block in enumerate(blocks):
        s = slice(l * l, (l + 1) ** 2)
        out[s] = block @ c[s]
    return out


def rotate_coefficients(coefficients, rotation) -> np.ndarray:
    """Coefficients (K,) or (K, C) of the lighting rotated by ``rotation``.

    ``rotation`` (3, 3) maps old directions to new ones (like an emitter's
    ``to_world``): the result represents ``f(R^-1 w)``.
    """
    c = np.asarray(coefficients, dtype=np.float64)
    degree = degree_of(c.shape[0])
    return apply_band_matrices(band_matrices(rotation, degree), c)


def full_matrix(rotation, degree: int) -> np.ndarray:
    """Block-diagonal ((L+1)^2, (L+1)^2) rotation matrix."""
    out = np.zeros((n_coefficients(degree),) * 2)
    for l, block in enumerate(band_matrices(rotation, degree)):
        s = slice(l * l, (l + 1) ** 2)
        out[s, s] = block
    return out
