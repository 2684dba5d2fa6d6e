"""Zonal (band) coefficients Lambda_l of rotationally symmetric lobes.

A lobe k(t), t = cos(angle to the lobe axis), filters lighting in SH as
``L_lm -> Lambda_l L_lm`` (Funk-Hecke), with

    Lambda_l = int_{-1}^{1} k(t) P_l(t) dt / int_{-1}^{1} k(t) dt,

normalised so Lambda_0 = 1 (P_l: Legendre polynomials). For the clamped
cosine this is Ahat_l / pi of :mod:`harness.sh` (1, 2/3, 1/4, 0, -1/24, ...).

Lobes here
----------
* :func:`ggx_zonal_coefficients`: the GGX lobe seen along the normal
  (n = v): k(l) = D(h) (n.l), h = normalize(n + l), D of Walter et al. 2007
  with Mitsuba's alpha. At alpha = 1, D = 1/pi and the lobe is the clamped
  cosine. Computed by Gauss-Legendre quadrature.
* :func:`phong_zonal_coefficients`: the normalised Phong lobe max(t, 0)^s in
  closed form.
* :func:`bakinglab_fit`: BakingLab's published fit of the GGX L1/L2
  coefficients (MJP, "SG Series" / BakingLab ``SH.hlsl``).
"""

from __future__ import annotations

import functools
import math

import numpy as np

GAUSS_POINTS = 32  # Gauss-Legendre points a panel; the integrand is analytic on each panel
PANELS_PER_ALPHA = 4  # geometric panels a factor 2 apart reach down to alpha / 2**PANELS_PER_ALPHA


def legendre_table(l_max: int, t: np.ndarray) -> np.ndarray:
    """Legendre polynomials P_0..P_lmax at ``t``: (l_max + 1, N) float64 (Bonnet's recurrence)."""
    t = np.asarray(t, dtype=np.float64).ravel()
    p = np.empty((l_max + 1, t.size))
    p[0] = 1.0
    if l_max >= 1:
        p[1] = t
    for l in range(1, l_max):
        p[l + 1] = ((2 * l + 1) * t * p[l] - l * p[l - 1]) / (l + 1)
    return p


def _check(l_max) -> int:
    if isinstance(l_max, bool) or not isinstance(l_max, (int, np.integer)) or l_max < 0:
        raise ValueError(f"l_max must be an integer >= 0, got {l_max!r}")
    return int(l_max)


def _ggx_nodes(alpha: float, l_max: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights in theta in [0, pi/2] for the GGX lobe of ``alpha``.

    The lobe varies on the angular scale 2 alpha near the axis (the half
    vector's angle is theta / 2) and falls as alpha^2 / sin^4(theta/2) beyond,
    so the panels are geometric (factor 2) from alpha / 16 up, and no panel
    is wider than 2 pi / (l_max + 1), a period of P_l's oscillation.
    """
    top = 0.5 * math.pi
    edges = [0.0]
    e = 2.0 * alpha / 2.0 ** PANELS_PER_ALPHA
    while e < top:
        edges.append(e)
        e *= 2.0
    edges.append(top)
    width = 2.0 * math.pi / (l_max + 1)
    fine = [edges[0]]
    for a, b in zip(edges[:-1], edges[1:]):
        n = max(1, math.ceil((b - a) / width))
        fine.extend(np.linspace(a, b, n + 1)[1:])
    edges = np.asarray(fine)
    x, w = np.polynomial.legendre.leggauss(GAUSS_POINTS)
    half = 0.5 * np.diff(edges)[:, None]
    theta = (0.5 * (edges[1:] + edges[:-1]))[:, None] + half * x
    return theta.ravel(), (half * w).ravel()


def ggx_lobe(theta, alpha: float) -> np.ndarray:
    """The GGX lobe D(h) (n.l) at angle ``theta`` [rad] from n (= v), h = normalize(n + l).

    Written with sin^2(theta/2) (the half vector's angle is theta/2), which
    keeps full precision near the axis for small alpha:
    D = alpha^2 / (pi (alpha^2 + (1 - alpha^2) sin^2(theta/2))^2). Zero
    below the horizon (theta > pi/2). Units sr^-1.
    """
    theta = np.asarray(theta, dtype=np.float64)
    a2 = alpha * alpha
    s2 = np.sin(0.5 * theta) ** 2
    d = a2 / (math.pi * (a2 + (1.0 - a2) * s2) ** 2)
    return np.where(theta <= 0.5 * math.pi, d * np.maximum(np.cos(theta), 0.0), 0.0)


@functools.lru_cache(maxsize=256)
def _ggx_zonal(alpha: float, l_max: int) -> np.ndarray:
    theta, w = _ggx_nodes(alpha, l_max)
    k = ggx_lobe(theta, alpha) * np.sin(theta) * w
    lam = legendre_table(l_max, np.cos(theta)) @ k
    out = lam / lam[0]
    out.setflags(write=False)
    return out


def ggx_zonal_coefficients(alpha: float, l_max: int) -> np.ndarray:
    """Zonal coefficients Lambda_0..Lambda_lmax of the GGX lobe viewed along the normal.

    Parameters
    ----------
    alpha : float
        Microfacet alpha in (0, 1], Mitsuba's (engines' roughness R gives
        alpha = R**2, :mod:`.roughness`).
    l_max : int
        Highest SH degree, >= 0.

    Returns
    -------
    ndarray (l_max + 1,) float64, read-only
        Lambda_l = int k P_l dt / int k dt with k(t) = D(h) max(t, 0),
        h = normalize(n + l), t = n.l, n = v; Lambda_0 = 1. Gauss-Legendre
        quadrature in theta on graded panels (:func:`_ggx_nodes`): doubling the
        points changes no value by more than 1e-13 (tests/test_lobes.py).
        Cached on (alpha, l_max).

    Notes
    -----
    The lobe is not rotationally symmetric about n for v != n; these
    coefficients are the n = v case the SH glossy approximation uses
    (split-sum's "n = v = r" assumption). At alpha = 1 the lobe is the
    clamped cosine: 1, 2/3, 1/4, 0, -1/24.

    Examples
    --------
    >>> ggx_zonal_coefficients(1.0, 4).round(6).tolist()
    [1.0, 0.666667, 0.25, 0.0, -0.041667]
    """
    l_max = _check(l_max)
    a = float(alpha)
    if not (math.isfinite(a) and 0.0 < a <= 1.0):
        raise ValueError(f"alpha must be in (0, 1], got {alpha!r}")
    return _ggx_zonal(a, l_max)


@functools.lru_cache(maxsize=256)
def _phong_zonal(s: float, l_max: int) -> np.ndarray:
    lam = np.empty(l_max + 1)
    lam[0] = 1.0
    if l_max >= 1:
        lam[1] = (s + 1.0) / (s + 2.0)
    l = np.arange(2, l_max + 1, dtype=np.float64)
    ratio = (s - l + 2.0) / (s + l + 1.0)
    for i, r in enumerate(ratio, start=2):
        lam[i] = lam[i - 2] * r
    lam.setflags(write=False)
    return lam


def phong_zonal_coefficients(exponent: float, l_max: int) -> np.ndarray:
    """Zonal coefficients of the normalised Phong lobe k(t) = max(t, 0)^s, in closed form.

    Parameters
    ----------
    exponent : float
        s >= 0 (s = 0: the hemisphere's indicator, s = 1: the clamped cosine).
    l_max : int
        Highest SH degree, >= 0.

    Returns
    -------
    ndarray (l_max + 1,) float64, read-only
        Lambda_0 = 1, Lambda_1 = (s + 1)/(s + 2), and for l >= 2

            Lambda_l = Lambda_{l-2} (s - l + 2) / (s + l + 1).

    Notes
    -----
    The recurrence follows from I_l = int_0^1 t^s P_l(t) dt. Integrating
    Legendre's equation ((1 - t^2) P_l')' = -l (l + 1) P_l against t^s twice
    by parts (the boundary terms vanish at t = 0 for s > 1 by continuation
    and at t = 1 by the factor 1 - t^2) gives

        (s (s + 1) - l (l + 1)) I_l = s (s - 1) I'_l,   I'_l = int_0^1 t^(s-2) P_l dt,

    and with Bonnet's recurrence between I_l and I_{l-2} this gives the ratio
    I_l / I_{l-2} = (s - l + 2) / (s + l + 1) (Gradshteyn & Ryzhik 7.126.2
    in the form of the Mellin transform of P_l on [0, 1]). Lambda_l = I_l /
    I_0 with I_0 = 1/(s + 1), I_1 = 1/(s + 2). Checked against numerical
    integration for integer and non-integer s (tests/test_lobes.py). For large
    s, Lambda_l ~ exp(-l (l + 1) / (2 s)).

    Examples
    --------
    >>> phong_zonal_coefficients(1.0, 4).tolist() == [1.0, 2 / 3, 0.25, 0.0, -1 / 24]
    True
    """
    l_max = _check(l_max)
    s = float(exponent)
    if not (math.isfinite(s) and s >= 0.0):
        raise ValueError(f"exponent must be a finite number >= 0, got {exponent!r}")
    return _phong_zonal(s, l_max)


def bakinglab_fit(alpha):
    """BakingLab's fit of the GGX lobe's (Lambda_1, Lambda_2) at ``alpha``.

    l1 = 1.66711 / (1.65715 + alpha), l2 = 1.56128 / (0.96990 + alpha) - 0.59997
    (MJP's BakingLab, ``SH.hlsl``, fitted for its own GGX lobe; it agrees with
    :func:`ggx_zonal_coefficients` to about 0.03 for alpha <= 0.7).

    Parameters
    ----------
    alpha : float or array_like
        Microfacet alpha (Mitsuba's).

    Returns
    -------
    (l1, l2) : floats or ndarrays shaped like ``alpha``
    """
    a = np.asarray(alpha, dtype=np.float64)
    l1 = 1.66711 / (1.65715 + a)
    l2 = 1.56128 / (0.96990 + a) - 0.59997
    if a.ndim == 0:
        return float(l1), float(l2)
    return l1, l2
