"""SH windowing and automatic deringing (Sloan 2008; Filament cmgen).

A window scales band l of the lighting by w_l (w_0 = 1, non-increasing), which
trades blur for less ringing. With ``L`` the degree of the coefficients:

* ``none``      w_l = 1
* ``hann``      w_l = (1 + cos(pi l / (L + 1))) / 2
* ``lanczos``   w_l = sinc(l / (L + 1))  (sin(pi x) / (pi x))
* ``laplacian`` w_l = 1 / (1 + lambda l^2 (l + 1)^2)  (Sloan's, lambda = ``strength``)
* ``auto``      the Laplacian window with the smallest lambda for which the
  irradiance is non-negative everywhere (bisection on lambda; the minimum is
  searched on a dense Fibonacci sphere and refined by local optimisation);
  lambda = 0 when the unwindowed irradiance is already non-negative.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..conventions import degree_of
from .basis import sh_basis
from .convolution import irradiance_coefficients

WINDOW_NAMES = ("none", "hann", "lanczos", "laplacian", "auto")
DEFAULT_LAPLACIAN_STRENGTH = 1e-3
FIBONACCI_POINTS = 8192


def window_weights(name: str, degree: int, strength: float = DEFAULT_LAPLACIAN_STRENGTH) -> np.ndarray:
    """Per-band weights w_l, shape (degree + 1,). ``auto`` needs coefficients: see :func:`apply_window`."""
    l = np.arange(degree + 1, dtype=np.float64)
    if name == "none":
        return np.ones_like(l)
    if name == "hann":
        return 0.5 * (1.0 + np.cos(np.pi * l / (degree + 1)))
    if name == "lanczos":
        return np.sinc(l / (degree + 1))
    if name == "laplacian":
        return 1.0 / (1.0 + strength * l * l * (l + 1) ** 2)
    raise ValueError(f"unknown window {name!r}; choose one of {', '.join(WINDOW_NAMES)}")


def per_coefficient(weights: np.ndarray) -> np.ndarray:
    return np.concatenate([np.full(2 * l + 1, w) for l, w in enumerate(weights)])


@functools.lru_cache(maxsize=4)
def fibonacci_sphere(n: int = FIBONACCI_POINTS) -> np.ndarray:
    """Nearly uniform unit directions (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = i * math.pi * (3 - math.sqrt(5))
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)


@functools.lru_cache(maxsize=8)
def _fibonacci_basis(degree: int):
    return sh_basis(fibonacci_sphere(), degree)


def irradiance_on_sphere(coefficients) -> np.ndarray:
    """Irradiance (n, C) at the Fibonacci directions, from radiance coefficients (K, C)."""
    c = np.asarray(coefficients, dtype=np.float64)
    return _fibonacci_basis(degree_of(c.shape[0])) @ irradiance_coefficients(c)


def minimum_irradiance(coefficients) -> tuple[float, np.ndarray]:
    """Minimum over the sphere of the luminance-free per-channel irradiance, and where.

    Starts from the Fibonacci grid minimum and refines it with Nelder-Mead on
    (theta, phi), so a dip between grid points is found.
    """
    from scipy.optimize import minimize

    c = np.asarray(coefficients, dtype=np.float64)
    degree = degree_of(c.shape[0])
    e_coeffs = irradiance_coefficients(c)
    values = irradiance_on_sphere(c)
    index, channel = np.unravel_index(np.argmin(values), values.shape)
    d0 = fibonacci_sphere()[index]

    def f(angles):
        t, p = angles
        d = np.array([[math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)]])
        return float((sh_basis(d, degree) @ e_coeffs[:, channel])[0])

    start = [math.acos(np.clip(d0[2], -1, 1)), math.atan2(d0[1], d0[0])]
    result = minimize(f, start, method="Nelder-Mead", options={"xatol": 1e-7, "fatol": 1e-12})
    best = min(result.fun, float(values[index, channel]))
    t, p = result.x
    return best, np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)])


def auto_deringing_strength(coefficients, *, iterations: int = 40) -> float:
    """Smallest Laplacian lambda with non-negative irradiance everywhere (0 if none needed)."""
    c = np.asarray(coefficients, dtype=np.float64)
    degree = degree_of(c.shape[0])

    def ok(lam):
        w = per_coefficient(window_weights("laplacian", degree, lam))
        return minimum_irradiance(c * w[:, None])[0] >= 0.0

    if degree == 0 or ok(0.0):
        return 0.0
    hi = 1e-6
    while not ok(hi):
        hi *= 4
        if hi > 1e6:  # only the DC term survives: irradiance = pi L00 Y00 >= 0 if L00 >= 0
            return hi
    lo = hi / 4 if hi > 1e-6 else 0.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi) if lo > 0 else hi / 2
        if ok(mid):
            hi = mid
        else:
            lo = mid
        if lo > 0 and hi / lo < 1 + 1e-4:
            break
    return hi


def apply_window(coefficients, name: str, strength: float | None = None) -> tuple[np.ndarray, float]:
    """Windowed coefficients (K, C) and the strength used (lambda for laplacian/auto, else 0)."""
    c = np.asarray(coefficients, dtype=np.float64)
    degree = degree_of(c.shape[0])
    if name == "auto":
        lam = auto_deringing_strength(c)
        return c * per_coefficient(window_weights("laplacian", degree, lam))[:, None], lam
    lam = DEFAULT_LAPLACIAN_STRENGTH if strength is None else strength
    w = window_weights(name, degree, lam)
    return c * per_coefficient(w)[:, None], lam if name == "laplacian" else 0.0


SPHERE_BATCH_POINTS = 4096


def sphere_irradiance_batch(coefficients) -> np.ndarray:
    """Irradiance (D, 3, P) at 4096 Fibonacci directions for a batch of coefficient sets (K, 3, P)."""
    c = np.asarray(coefficients, dtype=np.float64)
    k = c.shape[0]
    degree = degree_of(k)
    basis = _fibonacci_basis_n(SPHERE_BATCH_POINTS, degree)
    scaled = irradiance_coefficients(c.reshape(k, -1))
    return (basis @ scaled).reshape(basis.shape[0], *c.shape[1:])


@functools.lru_cache(maxsize=8)
def _fibonacci_basis_n(n: int, degree: int):
    return sh_basis(fibonacci_sphere(n), degree)


def negative_irradiance(coefficients) -> tuple[float, float]:
    """(fraction of sphere directions with negative irradiance in any channel, minimum irradiance)."""
    values = irradiance_on_sphere(coefficients)
    return float((values < 0).any(axis=1).mean()), float(minimum_irradiance(coefficients)[0])
