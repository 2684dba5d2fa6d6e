"""Helpers shared by the representations: exact irradiance on direction sets, Dr.Jit data."""

from __future__ import annotations

import functools

import numpy as np

from ..conventions import degree_of
from ..sh.convolution import clamped_cosine_per_coefficient

FIT_POINTS = 4096  # Fibonacci directions the least-squares fits are made on (spacing ~3.2 deg)
CHUNK = 2048


@functools.lru_cache(maxsize=4)
def fibonacci_directions(n: int = FIT_POINTS) -> np.ndarray:
    """Nearly uniform unit directions (n, 3) float64 (spherical Fibonacci; equal-area cells)."""
    from ..sh.windows import fibonacci_sphere

    d = fibonacci_sphere(n)
    d.setflags(write=False)
    return d


_BASIS_MEMO: dict = {}


def fixed_point_basis(points, degree: int) -> np.ndarray:
    """SH basis (n, (degree+1)^2) of a small fixed direction set (lobe axes, cube faces, dice vertices), memoised.

    Evaluating degree 64 at a handful of points costs ~0.2 s (the recurrence is a Python loop over the
    4225 terms); representations evaluate the same few sets for every lighting.
    """
    from ..sh.basis import sh_basis

    p = np.ascontiguousarray(points, dtype=np.float64)
    key = (p.shape, p.tobytes(), int(degree))
    if key not in _BASIS_MEMO:
        if len(_BASIS_MEMO) >= 64:
            _BASIS_MEMO.pop(next(iter(_BASIS_MEMO)))
        basis = sh_basis(p, degree)
        basis.setflags(write=False)
        _BASIS_MEMO[key] = basis
    return _BASIS_MEMO[key]


def exact_irradiance(coefficients, normals) -> np.ndarray:
    """E(n) = sum_l Ahat_l sum_m L_lm Y_lm(n) (N, C) float64 from radiance SH (K, C), in float64.

    Only the bands with Ahat_l != 0 (l <= 1 and even l) enter; the basis is
    evaluated in chunks of normals so degree 64 needs ~70 MB at a time.
    """
    from ..sh.basis import sh_basis

    c = np.asarray(coefficients, dtype=np.float64)
    c = c[:, None] if c.ndim == 1 else c
    degree = degree_of(c.shape[0])
    e_coeffs = c * clamped_cosine_per_coefficient(degree)[:, None]
    used = np.flatnonzero(clamped_cosine_per_coefficient(degree) != 0)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    if n.shape[0] <= 64:  # a fixed set (cube faces, dice vertices): memoised basis
        return fixed_point_basis(n, degree)[:, used] @ e_coeffs[used]
    out = np.empty((n.shape[0], c.shape[1]))
    for start in range(0, n.shape[0], CHUNK):
        basis = sh_basis(n[start:start + CHUNK], degree)
        out[start:start + CHUNK] = basis[:, used] @ e_coeffs[used]
    return out


_FIT_MEMO: dict = {}


def exact_irradiance_on_fit_set(coefficients) -> tuple[np.ndarray, np.ndarray]:
    """(the FIT_POINTS Fibonacci normals, their exact irradiance), memoised per coefficient set.

    Several fits (ambient cube / dice NNLS) of the same lighting share it.
    """
    c = np.ascontiguousarray(coefficients, dtype=np.float64)
    key = (c.shape, c.tobytes())
    if key not in _FIT_MEMO:
        if len(_FIT_MEMO) >= 8:
            _FIT_MEMO.pop(next(iter(_FIT_MEMO)))
        degree = degree_of(c.shape[0])
        used, basis = _fit_set_basis(degree)
        e_coeffs = c * clamped_cosine_per_coefficient(degree)[:, None]
        _FIT_MEMO[key] = basis @ e_coeffs[used]
    return fibonacci_directions(), _FIT_MEMO[key]


@functools.lru_cache(maxsize=2)
def _fit_set_basis(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """(indices of the SH terms with Ahat_l != 0, their basis (FIT_POINTS, n) at the fit set), kept per process.

    Degree 64: 2145 of 4225 terms, 70 MB; it makes every later fit-set irradiance one small GEMM
    instead of a 1 s basis evaluation.
    """
    from ..sh.basis import sh_basis

    used = np.flatnonzero(clamped_cosine_per_coefficient(degree) != 0)
    d = fibonacci_directions()
    basis = np.concatenate([sh_basis(d[s:s + CHUNK], degree)[:, used] for s in range(0, d.shape[0], CHUNK)])
    return used, basis


def float_buffer(values) -> object:
    """A Dr.Jit Float holding ``values`` (flattened, float32): data for kernels, never literals."""
    from .. import backend

    m = backend.array_types()
    return m.Float(backend.aligned(np.asarray(values).ravel(), np.float32))


def gather(buffer, index: int):
    """Element ``index`` of a Dr.Jit Float buffer, broadcast inside the kernel (an opaque value)."""
    import drjit as dr

    from .. import backend

    m = backend.array_types()
    return dr.gather(m.Float, buffer, index)


def nnls_fit(basis: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Per channel non-negative least squares: argmin_{w >= 0} ||basis w - target_c|| (F, C)."""
    from scipy.optimize import nnls

    return np.stack([nnls(basis, target[:, c], maxiter=50 * basis.shape[1])[0] for c in range(target.shape[1])],
                    axis=1)


class NodalFit:
    """Fits of a representation that stores irradiance values at fixed nodes (ambient cube, ambient dice).

    ``projection``: each stored value is the exact irradiance at its node's
    normal; ``nnls``: non-negative least squares of the model's basis to the
    exact irradiance on the Fibonacci fit set. Subclasses (also
    :class:`~harness.representations.base.Representation`) give
    ``node_normals()`` (K, 3) and ``basis(normals (N, 3)) -> (N, K)``.
    """

    def __init__(self, solver: str = "projection"):
        if solver not in ("projection", "nnls"):
            raise ValueError(f"solver must be 'projection' or 'nnls', got {solver!r}")
        self.solver = solver

    def fit_coefficients(self, coefficients: np.ndarray):
        if self.solver == "projection":
            return self.fit_irradiance(lambda normals: exact_irradiance(coefficients, normals))
        d, target = exact_irradiance_on_fit_set(coefficients)
        return self.fit_irradiance(lambda normals: target if normals is d else exact_irradiance(coefficients, normals))

    def fit_irradiance(self, irradiance):
        """Encode an irradiance function: ``irradiance(normals (N, 3)) -> (N, 3)`` [W m^-2], world frame."""
        from .base import Encoding

        if self.solver == "projection":
            return Encoding(self.name, np.asarray(irradiance(self.node_normals()), dtype=np.float64))
        d = fibonacci_directions()
        return Encoding(self.name, nnls_fit(self.basis(d), np.asarray(irradiance(d), dtype=np.float64)))
