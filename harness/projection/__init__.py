"""Projection of an Environment onto SH: exact quadrature and Monte Carlo."""

from __future__ import annotations

import warnings

import numpy as np

from ..envmap.cubemap import CubeMap, face_directions, texel_solid_angles
from ..envmap.environment import Environment
from ..errors import InputValueError
from ..sh.basis import MAX_DEGREE, sh_basis
from .coefficients import SHCoefficients
from .montecarlo import SAMPLERS, project_mc
from .quadrature import project_latlong

METHODS = ("quadrature", "mc")
MAX_SAMPLES = 10**8


def validate_degree(degree) -> int:
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)):
        raise InputValueError(f"degree must be an integer, got {degree!r}")
    if degree < 0 or degree > MAX_DEGREE:
        raise InputValueError(f"degree must be in [0, {MAX_DEGREE}], got {degree}")
    return int(degree)


def validate_samples(n_samples) -> list[int]:
    counts = [n for n in np.atleast_1d(n_samples)]
    for n in counts:
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 1 or n > MAX_SAMPLES:
            shown = n.item() if isinstance(n, np.generic) else n
            raise InputValueError(f"samples must be integers in [1, {MAX_SAMPLES}], got {shown!r}")
    return [int(n) for n in counts]


def project(env: Environment, degree: int, *, method: str = "quadrature", sampler: str = "uniform",
            n_samples: int = 10_000, seed: int = 0) -> SHCoefficients:
    """Project ``env`` onto SH up to ``degree``.

    Parameters
    ----------
    env : Environment
    degree : int, l_max >= 0
    method : {"quadrature", "mc"}
        ``quadrature``: exact integral of Mitsuba's bilinear radiance function
        (float64 rounding); ``mc``: the seed's Monte Carlo estimator.
    sampler : {"uniform", "stratified", "sobol", "importance"}, MC only
    n_samples : int, MC only
    seed : int, MC only

    Returns
    -------
    SHCoefficients with values ((degree+1)^2, 3).
    """
    degree = validate_degree(degree)
    warn_if_aliased(env, degree)
    if method == "quadrature":
        return SHCoefficients(project_latlong(env.bitmap, degree, env.to_world), "quadrature")
    if method == "mc":
        if sampler not in SAMPLERS:
            raise InputValueError(f"unknown sampler {sampler!r}; choose one of {', '.join(SAMPLERS)}")
        (n,) = validate_samples(n_samples)
        values = project_mc(env, degree, sampler, [n], int(seed))[n]
        return SHCoefficients(values, "mc", sampler, n, int(seed))
    raise InputValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")


def band_limit(env: Environment) -> int:
    """Highest degree the lat-long grid resolves: min(H - 1, W / 2) (Nyquist in theta and phi)."""
    return min(env.height - 1, env.width // 2)


def warn_if_aliased(env: Environment, degree: int) -> None:
    limit = band_limit(env)
    if degree > limit:
        warnings.warn(f"degree {degree} exceeds the {env.width}x{env.height} map's band limit ({limit}): "
                      "coefficients above it only describe the interpolation (aliasing)", stacklevel=3)


def project_mc_nested(env: Environment, degree: int, *, sampler: str, n_samples, seed: int = 0) -> dict[int, SHCoefficients]:
    """MC coefficients for every N in ``n_samples`` from one pass (nested samples)."""
    degree = validate_degree(degree)
    warn_if_aliased(env, degree)
    counts = validate_samples(n_samples)
    if sampler not in SAMPLERS:
        raise InputValueError(f"unknown sampler {sampler!r}; choose one of {', '.join(SAMPLERS)}")
    values = project_mc(env, degree, sampler, counts, int(seed))
    return {n: SHCoefficients(v, "mc", sampler, n, int(seed)) for n, v in values.items()}


def project_cubemap(cubemap: CubeMap, degree: int, to_world=None) -> SHCoefficients:
    """Texel quadrature of a cubemap with exact texel solid angles (the anchors' method)."""
    degree = validate_degree(degree)
    dirs = face_directions(cubemap.size).reshape(-1, 3)
    if to_world is not None:
        dirs = dirs @ np.asarray(to_world, dtype=np.float64).T
    weights = np.tile(texel_solid_angles(cubemap.size).ravel(), 6)
    values = cubemap.faces.reshape(-1, 3).astype(np.float64) * weights[:, None]
    return SHCoefficients(sh_basis(dirs, degree).T @ values, "cubemap")


__all__ = ["METHODS", "SAMPLERS", "SHCoefficients", "project", "project_cubemap", "project_mc_nested",
           "validate_degree", "validate_samples"]
