"""SH windowing and automatic deringing (Sloan 2008; Filament cmgen).

A window scales band l of the lighting by w_l (w_0 = 1, non-increasing), which
trades blur for less ringing. With ``L`` the degree of the coefficients:

* ``none``      w_l = 1
* ``hann``      w_l = (1 + cos(pi l / (L + 1))) / 2
* ``lanczos``   w_l = sinc(l / (L + 1))  (sin(pi x) / (pi x))
* ``laplacian`` w_l = 1 / (1 + lambda l^2 (l + 1)^2)  (Sloan's, lambda = ``strength``)
* ``auto``      the Laplacian window with the smallest lambda for which the
  irradiance is non-negative everywhere, in every channel (Sloan 2008,
  "Deringing Spherical Harmonics"; Filament's cmgen); lambda = 0 when the
  unwindowed irradiance is already non-negative.

Every window has w_0 = 1 (the mean irradiance is kept) and is non-increasing
in l. How ``auto`` finds lambda, and what it costs: the irradiance is a
matrix product on a fixed set of directions (8192 Fibonacci points, then
the dips found so far), so lambda is bisected on those in ~1 ms a step; the
minimum over the whole sphere is then refined by a nested patch search from
the lowest separate local minima of the grid (vectorised; it replaced a
Nelder-Mead refinement inside every bisection step, ~1 s per coefficient set),
and a dip below zero that the grid missed joins the set and the bisection runs
again. About 10-50 ms per coefficient set at degree 8; the sweep computes it
once per (source, degree) of a group, whatever the number of transports.

Degrees 2 and up of a *real* map rarely ring in irradiance (the clamped
cosine's Ahat_l fall as l^-5/2): measured on the bundled maps the
unwindowed irradiance is non-negative from degree 2 on, and ``auto`` acts at
degree 1 (city: lambda = 0.072). A bare sun (a small disc on a black sky,
:func:`harness.envmap.synthetic.sun_disc` with ``sky_radiance=0``) rings at
every degree.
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
    """Per-band weights w_l, shape (degree + 1,). ``auto`` needs coefficients: see :func:`apply_window`.

    >>> window_weights("hann", 2)
    array([1.  , 0.75, 0.25])
    """
    if name == "auto":
        raise ValueError("the auto window depends on the coefficients: use apply_window(coefficients, 'auto'), "
                         "or window_weights('laplacian', degree, auto_deringing_strength(coefficients))")
    if isinstance(strength, bool) or not np.isfinite(strength) or strength < 0:
        raise ValueError(f"strength (the Laplacian lambda) must be a finite number >= 0, got {strength!r}")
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


def _fibonacci_basis(degree: int):
    return _fibonacci_basis_n(FIBONACCI_POINTS, degree)


def irradiance_on_sphere(coefficients) -> np.ndarray:
    """Irradiance (n, C) at the Fibonacci directions, from radiance coefficients (K, C)."""
    c = np.asarray(coefficients, dtype=np.float64)
    return _fibonacci_basis(degree_of(c.shape[0])) @ irradiance_coefficients(c)


# Refinement of a grid minimum: nested tangent-plane patches of PATCH x PATCH
# points, the first spanning twice the grid's covering radius (measured 0.029
# rad for 8192 Fibonacci points), each next one centred on the best point so
# far and PATCH_SHRINK times smaller; after PATCH_LEVELS levels the patch spacing is
# ~1e-6 rad, far below where the irradiance can change.
PATCH, PATCH_LEVELS, PATCH_RADIUS, PATCH_SHRINK = 9, 12, 0.06, 0.35


def _refine(e_coeffs: np.ndarray, starts, degree: int) -> tuple[float, np.ndarray]:
    """Lowest irradiance near each (direction, channel) start, by nested patch search; (value, direction).

    All starts are refined together, so each level is one basis evaluation
    of ``len(starts) * PATCH^2`` directions (vectorised, unlike a
    per-point optimiser's hundreds of single-direction evaluations).
    """
    centres = np.array([d for d, _ in starts], dtype=np.float64)
    channels = np.array([ch for _, ch in starts])
    columns = e_coeffs[:, channels]  # (K, S)
    offsets = np.linspace(-1.0, 1.0, PATCH)
    a, b = (x.ravel() for x in np.meshgrid(offsets, offsets, indexing="ij"))
    best = np.einsum("sk,ks->s", sh_basis(centres, degree), columns)
    radius = PATCH_RADIUS
    for _ in range(PATCH_LEVELS):
        helper = np.where(np.abs(centres[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
        t1 = np.cross(centres, helper)
        t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
        t2 = np.cross(centres, t1)
        points = centres[:, None] + radius * (a[None, :, None] * t1[:, None] + b[None, :, None] * t2[:, None])
        points /= np.linalg.norm(points, axis=2, keepdims=True)  # (S, P, 3)
        values = np.einsum("spk,ks->sp", sh_basis(points.reshape(-1, 3), degree).reshape(len(starts), -1,
                                                                                      columns.shape[0]), columns)
        index = np.argmin(values, axis=1)
        better = values[np.arange(len(starts)), index] < best
        best = np.where(better, values[np.arange(len(starts)), index], best)
        centres = np.where(better[:, None], points[np.arange(len(starts)), index], centres)
        radius *= PATCH_SHRINK
    k = int(np.argmin(best))
    return float(best[k]), centres[k]


def _grid_minima(points: np.ndarray, values: np.ndarray, count: int, separation: float = 0.95) -> list:
    """Up to ``count`` (direction, channel) of the lowest ``values`` (N, C) at ``points`` (N, 3), >= ~18 deg apart."""
    lowest = values.min(axis=1)
    starts = []
    for index in np.argsort(lowest)[: 64 * count]:
        d = points[index]
        if all(float(d @ other) < separation for other, _ in starts):
            starts.append((d, int(np.argmin(values[index]))))
            if len(starts) == count:
                break
    return starts


def minimum_irradiance(coefficients, *, starts: int = 4) -> tuple[float, np.ndarray]:
    """Minimum over the sphere, over channels, of the irradiance of radiance coefficients (K, C), and where.

    The minimum on the Fibonacci grid is refined by a nested patch search
    from the ``starts`` lowest separate grid minima, so a dip between grid
    points, or a second dip elsewhere, is found.
    """
    c = np.asarray(coefficients, dtype=np.float64)
    if c.ndim == 1:
        c = c[:, None]
    degree = degree_of(c.shape[0])
    e_coeffs = irradiance_coefficients(c)
    values = _fibonacci_basis(degree) @ e_coeffs
    return _refine(e_coeffs, _grid_minima(fibonacci_sphere(), values, starts), degree)


AUTO_STRENGTHS_KEPT = 1024


def auto_deringing_strength(coefficients, *, tolerance: float = 1e-4, max_rounds: int = 8) -> float:
    """Smallest Laplacian lambda with non-negative irradiance everywhere (0 if none is needed).

    ``tolerance``: relative width of the final bisection bracket; the returned
    lambda is its upper (non-negative) end. Remembered per coefficient values
    in this process (a sweep's seed figures ask again for the sets its
    quadrature points windowed: 1.0 s of bisections at the default sweep).
    """
    c = np.asarray(coefficients, dtype=np.float64)
    if c.ndim == 1:
        c = c[:, None]
    return _remembered_strength(c.shape, np.ascontiguousarray(c).tobytes(), float(tolerance), int(max_rounds))


@functools.lru_cache(maxsize=AUTO_STRENGTHS_KEPT)
def _remembered_strength(shape: tuple, values: bytes, tolerance: float, max_rounds: int) -> float:
    return _auto_deringing_strength(np.frombuffer(values, dtype=np.float64).reshape(shape), tolerance, max_rounds)


def _auto_deringing_strength(c: np.ndarray, tolerance: float, max_rounds: int) -> float:
    degree = degree_of(c.shape[0])
    if degree == 0 or minimum_irradiance(c)[0] >= 0.0:
        return 0.0
    e_coeffs = irradiance_coefficients(c)
    l = np.concatenate([np.full(2 * j + 1, float(j)) for j in range(degree + 1)])
    roughness = (l * (l + 1)) ** 2  # w_l = 1 / (1 + lambda roughness_l)
    basis, points = _fibonacci_basis(degree), fibonacci_sphere()

    def lowest(lam, rows):
        return float((rows @ (e_coeffs / (1.0 + lam * roughness)[:, None])).min())

    lam = 0.0
    for _ in range(max_rounds):
        hi = max(lam, 1e-6)
        while lowest(hi, basis) < 0.0:
            hi *= 4.0
            if hi > 1e8:  # only the DC term is left: E = Ahat_0 L00 Y00, negative only if the mean is
                return hi
        lo = hi / 4.0 if hi > 1e-6 else 0.0
        while hi - lo > tolerance * hi:
            mid = 0.5 * (lo + hi)
            if lowest(mid, basis) >= 0.0:
                hi = mid
            else:
                lo = mid
        lam = hi
        windowed = e_coeffs / (1.0 + lam * roughness)[:, None]
        value, where = _refine(windowed, _grid_minima(points, basis @ windowed, 4), degree)
        if value >= 0.0:
            return lam
        basis = np.vstack([basis, sh_basis(where[None], degree)])  # a dip the grid missed: keep it
        points = np.vstack([points, where[None]])
    return lam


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


def _fibonacci_basis_n(n: int, degree: int) -> np.ndarray:
    """SH basis (n, (degree+1)^2) at ``n`` Fibonacci directions: a column prefix of the cached highest degree.

    The basis is ordered by band, and a band's values do not depend on the
    degree it was computed to (tested), so every lower degree is a view.
    """
    held = _FIBONACCI_BASES.get(n)
    if held is None or degree_of(held.shape[1]) < degree:
        held = sh_basis(fibonacci_sphere(n), max(degree, FIBONACCI_MIN_DEGREE))
        held.flags.writeable = False
        _FIBONACCI_BASES[n] = held
    return held[:, : (degree + 1) ** 2]


FIBONACCI_MIN_DEGREE = 16  # the basis is computed at least to this degree (8192 x 289 doubles: 19 MB)
_FIBONACCI_BASES: dict = {}


def negative_irradiance(coefficients) -> tuple[float, float]:
    """(fraction of sphere directions with negative irradiance in any channel, minimum irradiance)."""
    values = irradiance_on_sphere(coefficients)
    return float((values < 0).any(axis=1).mean()), float(minimum_irradiance(coefficients)[0])
