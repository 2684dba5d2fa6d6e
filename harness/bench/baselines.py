"""The implementations ``shbench bench`` compares ours against.

What a user would write without this harness, so the speed-ups in the table
are measured ratios, not claims:

* **numpy** - the SH basis by the textbook recurrence on numpy arrays (the
  same formulas as :func:`harness.sh.basis.sh_basis`), then dot products
  with ``@``; projection by summing basis x radiance x weight over texels or
  samples;
* **sphericart** - the basis from the ``sphericart`` library (its real SH
  equal ours: no Condon-Shortley phase, index ``l (l + 1) + m``, checked by
  the tests), then the same numpy dot products.

Dtypes follow what each task naturally uses: projections in float64 (an
integral of an HDR map), shading in float32 (image data). Work is chunked so
that no ((L+1)^2, N) basis larger than :data:`CHUNK` rows exists, which keeps
memory bounded (and is what a careful user would do); the chunking costs
nothing measurable at these sizes.
"""

from __future__ import annotations

import math

import numpy as np

from .. import conventions as cv
from ..sh.basis import _basis_terms
from ..sh.convolution import clamped_cosine_per_coefficient

CHUNK = 1 << 16  # directions per basis block


def numpy_basis(directions: np.ndarray, degree: int, dtype=np.float64) -> np.ndarray:
    """Real SH basis (N, (L+1)^2) by the recurrence, in ``dtype`` throughout."""
    d = np.asarray(directions, dtype=dtype).reshape(-1, 3)
    out = np.empty((d.shape[0], cv.n_coefficients(degree)), dtype=dtype)
    one = np.ones(d.shape[0], dtype=dtype)
    for index, value in _basis_terms(d[:, 0], d[:, 1], d[:, 2], degree, one):
        out[:, index] = value
    return out


def sphericart_available() -> bool:
    try:
        import sphericart  # noqa: F401
    except ImportError:
        return False
    return True


class SphericartBasis:
    """sphericart's calculator for one degree (constructed once, like a user would)."""

    def __init__(self, degree: int):
        import sphericart

        self.degree = degree
        self._calculator = sphericart.SphericalHarmonics(degree)

    def __call__(self, directions: np.ndarray, dtype=np.float64) -> np.ndarray:
        return self._calculator.compute(np.ascontiguousarray(directions, dtype=dtype))


def _chunks(n: int):
    for start in range(0, n, CHUNK):
        yield slice(start, min(n, start + CHUNK))


# ------------------------------------------------------------------ projection
def texel_rule(env):
    """World directions (H W, 3) and texel weights x radiance (H W, 3), float64.

    The texel rule with Mitsuba's exact weights (``harness.conventions``): what
    a user sums when projecting a lat-long map without this harness.
    """
    height, width = env.height, env.width
    U, V = np.meshgrid(cv.column_u(width), cv.row_v(height))
    directions = cv.uv_to_direction(U, V).reshape(-1, 3) @ env.to_world.T
    weights = cv.texel_solid_angles(height, width)
    weighted = (env.bitmap.astype(np.float64) * weights[:, None, None]).reshape(-1, 3)
    return directions, weighted


def project_texels(env, degree: int, basis=numpy_basis) -> np.ndarray:
    """((L+1)^2, 3) float64: sum over texels of Y(w) W L(w) (directions built every call)."""
    directions, weighted = texel_rule(env)
    out = np.zeros((cv.n_coefficients(degree), 3))
    for s in _chunks(directions.shape[0]):
        out += basis(directions[s], degree).T @ weighted[s]
    return out


def project_mc_uniform(env, degree: int, n_samples: int, seed: int, basis=numpy_basis) -> np.ndarray:
    """((L+1)^2, 3) float64: the seed's estimator  4 pi / N sum L(w) Y(w), uniform w.

    The same random numbers as :func:`harness.projection.montecarlo.project_mc`
    with ``sampler="uniform"`` (numpy PCG64), so the estimates agree.
    """
    rng = np.random.default_rng(np.random.PCG64(seed))
    u = rng.random((n_samples, 2))
    z = 1.0 - 2.0 * u[:, 0]
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = 2.0 * np.pi * u[:, 1]
    directions = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)
    out = np.zeros((cv.n_coefficients(degree), 3))
    for s in _chunks(n_samples):
        out += basis(directions[s], degree).T @ env.eval(directions[s])
    return out * (4.0 * np.pi / n_samples)


# --------------------------------------------------------------------- shading
def shade(normals: np.ndarray, coefficients: np.ndarray, albedo: np.ndarray, basis=numpy_basis) -> np.ndarray:
    """(N, 3) float32: albedo / pi * sum_i Ahat_l c_i Y_i(n), basis in float32."""
    degree = cv.degree_of(coefficients.shape[0])
    irr = (coefficients * clamped_cosine_per_coefficient(degree)[:, None]).astype(np.float32)
    n = np.asarray(normals, dtype=np.float32)
    out = np.empty((n.shape[0], 3), np.float32)
    for s in _chunks(n.shape[0]):
        out[s] = basis(n[s], degree, np.float32) @ irr
    out *= np.asarray(albedo, dtype=np.float32) * np.float32(1.0 / math.pi)
    return out
