"""Directional albedo (the "DFG" / environment-BRDF table) of the white GGX conductor.

For a BRDF f_r with Fresnel factor F = 1 (Mitsuba ``roughconductor``,
``material = "none"``, see :mod:`.ggx`), the directional albedo at
mu = n.v is

    A(mu, alpha) = int_{H^2} f_r(v, l) (n.l) dl,
    f_r = D(h) G(v, l) / (4 (n.v) (n.l)),   h = normalize(v + l),

the fraction of a constant environment a surface point returns (the white
furnace). Split-sum engines store it as the two channels of a 2-D texture:
with Schlick's F = F0 + (1 - F0)(1 - v.h)^5,

    int f_r F (n.l) dl = F0 * scale + bias,
    scale = int f_r (1 - (1 - v.h)^5) (n.l) dl,   bias = int f_r (1 - v.h)^5 (n.l) dl,

so for F = 1 (F0 = 1), A = scale + bias.

Shadowing
---------
``"separable"``: G = G1(v) G1(l), the uncorrelated Smith form Mitsuba 3
uses (``MicrofacetDistribution::G``), with
G1(w) = 2 / (1 + sqrt(1 + alpha^2 tan^2 theta_w)) and 0 where the side tests
fail. ``"height-correlated"``: G = 1 / (1 + Lambda(v) + Lambda(l)),
Lambda(w) = (sqrt(1 + alpha^2 tan^2 theta_w) - 1) / 2 (Heitz 2014; Filament,
UE4); it is always larger than the separable form, so its table is brighter
than Mitsuba where mu < 1 (A 0.745 against 0.714 at alpha 0.5, mu 0.3, +4.4 %;
identical at mu = 1, where Lambda(v) = 0). That is the accuracy gate's mutation.

Quadrature (deterministic)
--------------------------
Half vectors h are parametrised by xi = tan^2 theta_h / (alpha^2 + tan^2
theta_h), the GGX CDF, so that D(h) (n.h) dw_h = dxi dphi / (2 pi) and the
peak of D is flat in xi, and by the azimuth phi from v's plane (the integrand
is even in phi). Then

    A = (1/pi) int dxi int_0^{phi_max(xi)} dphi  G(v, l) (v.h) / (mu (n.h)).

l = reflect(-v, h) is above the horizon for all phi when theta_h <
(pi/2 - theta_v)/2, for none when theta_h > (pi/2 + theta_v)/2, and in
between for cos phi > -mu cos(2 theta_h) / (sin theta_v sin(2 theta_h)): the
inner range phi_max is that bound, so no integrand is cut by the horizon,
and the outer integral is split at the two theta_h. Both variables use
tanh-sinh quadrature (:func:`tanh_sinh`), which absorbs the square-root
ends of the second panel and the width-alpha shadowing features next to the
horizon. With the defaults
(:data:`XI_POINTS`, :data:`PHI_POINTS`) the albedo differs from a run with
four times the points in each variable by at most 5e-8 over mu in
[0.005, 1], alpha in [0.001, 1] (128 and 256 points agree to 4e-13); it
agrees with a brute-force sum over outgoing directions to 1e-7 and with
Monte Carlo of Mitsuba's own ``roughconductor`` within its noise
(tests/test_dfg.py).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

SHADOWING = ("separable", "height-correlated")
XI_POINTS = 64  # tanh-sinh points in xi on each of the two panels
PHI_POINTS = 64  # tanh-sinh points in phi over [0, phi_max]
TANH_SINH_REACH = 3.2  # the nodes' parameter runs over [-3.2, 3.2]: the end nodes lie 1e-16 from the ends
_CHUNK = 64  # (mu, alpha) pairs evaluated at once (memory: _CHUNK * 2 * XI * PHI doubles a temporary)


@functools.lru_cache(maxsize=8)
def tanh_sinh(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights (n,) of tanh-sinh (double exponential) quadrature on [0, 1].

    x = logistic(pi sinh(t)) at n equally spaced t in [-3.2, 3.2]: the nodes
    crowd doubly exponentially at both ends, which resolves the integrand's
    square-root ends and its features of width alpha next to the horizon,
    where Gauss-Legendre converges only algebraically (measured: 64 points a
    variable, alpha 0.05, grazing mu: error 7e-5 with Gauss-Legendre, 2e-8
    with tanh-sinh).
    """
    t = np.linspace(-TANH_SINH_REACH, TANH_SINH_REACH, n)
    z = 0.5 * math.pi * np.sinh(t)
    x = 1.0 / (1.0 + np.exp(-2.0 * z))
    w = (t[1] - t[0]) * 0.25 * math.pi * np.cosh(t) / np.cosh(z) ** 2
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


def _lambda(cos2, alpha2):
    """Smith's Lambda of GGX for directions with cos^2(theta) = ``cos2``."""
    tan2 = np.maximum(1.0 - cos2, 0.0) / np.maximum(cos2, 1e-300)
    return 0.5 * (np.sqrt(1.0 + alpha2 * tan2) - 1.0)


def _albedo_chunk(mu, alpha, shadowing, n_xi, n_phi):
    """(scale, bias) (P,) at pairs (mu, alpha) (P,)."""
    mu = mu[:, None, None]
    a2 = (alpha * alpha)[:, None, None]
    sin_v = np.sqrt(np.maximum(1.0 - mu * mu, 0.0))
    theta_v = np.arccos(mu)

    def xi_of(theta):
        s2, c2 = np.sin(theta) ** 2, np.cos(theta) ** 2
        return s2 / (a2 * c2 + s2)

    xi1 = xi_of(0.25 * math.pi - 0.5 * theta_v)
    xi2 = xi_of(0.25 * math.pi + 0.5 * theta_v)
    u, wu = tanh_sinh(n_xi)
    # panel 1: xi in [0, xi1], all azimuths; panel 2: xi in [xi1, xi2], the azimuths up to phi_max
    xi_a = xi1 * u
    wa = xi1 * wu
    xi_b = xi1 + (xi2 - xi1) * u
    wb = (xi2 - xi1) * wu
    xi = np.concatenate([np.broadcast_to(xi_a, xi_a.shape[:2] + (n_xi,)),
                         np.broadcast_to(xi_b, xi_b.shape[:2] + (n_xi,))], axis=2)  # (P, 1, 2 n_xi)
    wxi = np.concatenate([np.broadcast_to(wa, xi_a.shape[:2] + (n_xi,)),
                          np.broadcast_to(wb, xi_b.shape[:2] + (n_xi,))], axis=2)
    xi = np.swapaxes(xi, 1, 2)  # (P, 2 n_xi, 1)
    wxi = np.swapaxes(wxi, 1, 2)
    cos2_h = (1.0 - xi) / (1.0 - xi + a2 * xi)
    cos_h = np.sqrt(cos2_h)
    sin_h = np.sqrt(np.maximum(1.0 - cos2_h, 0.0))
    cos_2h = 2.0 * cos2_h - 1.0
    sin_2h = 2.0 * sin_h * cos_h
    denom = sin_v * sin_2h
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = np.where(denom > 0, -mu * cos_2h / denom, np.where(cos_2h > 0, -np.inf, np.inf))
    phi_max = np.arccos(np.clip(bound, -1.0, 1.0))  # (P, 2 n_xi, 1)
    y, wy = tanh_sinh(n_phi)
    phi = phi_max * y  # (P, 2 n_xi, n_phi)
    wphi = phi_max * wy
    v_dot_h = sin_v * sin_h * np.cos(phi) + mu * cos_h
    l_z = 2.0 * v_dot_h * cos_h - mu
    valid = (l_z > 0.0) & (v_dot_h > 0.0)
    l_z = np.where(valid, l_z, 1.0)
    lam_v = _lambda(mu * mu, a2)
    lam_l = _lambda(l_z * l_z, a2)
    if shadowing == "separable":
        g = 1.0 / ((1.0 + lam_v) * (1.0 + lam_l))
    else:
        g = 1.0 / (1.0 + lam_v + lam_l)
    integrand = np.where(valid, g * v_dot_h / (mu * cos_h), 0.0) * (wxi * wphi / math.pi)
    fresnel = (1.0 - np.clip(v_dot_h, 0.0, 1.0)) ** 5
    bias = (integrand * fresnel).sum(axis=(1, 2))
    scale = integrand.sum(axis=(1, 2)) - bias
    return scale, bias


def _check_shadowing(shadowing: str) -> str:
    if shadowing not in SHADOWING:
        raise ValueError(f"shadowing must be one of {SHADOWING}, got {shadowing!r}")
    return shadowing


def scale_bias(mu, alpha, *, shadowing: str = "separable", n_xi: int = XI_POINTS, n_phi: int = PHI_POINTS):
    """Split-sum (scale, bias) of the GGX BRDF at mu = n.v and microfacet ``alpha``, by quadrature.

    Parameters
    ----------
    mu : array_like
        n.v in (0, 1] (cosine of the view angle from the shading normal).
    alpha : array_like
        Microfacet alpha in (0, 1] (Mitsuba's); broadcast against ``mu``.
    shadowing : {"separable", "height-correlated"}
        Smith G1(v) G1(l) (Mitsuba), or 1 / (1 + Lambda(v) + Lambda(l)).
    n_xi, n_phi : int
        tanh-sinh points a panel (see the module docstring).

    Returns
    -------
    scale, bias : ndarrays float64, the broadcast shape
        ``F0 * scale + bias`` is the directional albedo under Schlick's
        Fresnel; ``scale + bias`` = :func:`directional_albedo` (F = 1).
    """
    _check_shadowing(shadowing)
    mu_b, alpha_b = np.broadcast_arrays(np.asarray(mu, np.float64), np.asarray(alpha, np.float64))
    shape = mu_b.shape
    m, a = mu_b.ravel(), alpha_b.ravel()
    if m.size and not (np.all((m > 0) & (m <= 1)) and np.all((a > 0) & (a <= 1))):
        raise ValueError("mu and alpha must lie in (0, 1]")
    scale, bias = np.empty(m.size), np.empty(m.size)
    for start in range(0, m.size, _CHUNK):
        sl = slice(start, start + _CHUNK)
        scale[sl], bias[sl] = _albedo_chunk(m[sl], a[sl], shadowing, n_xi, n_phi)
    return scale.reshape(shape), bias.reshape(shape)


def directional_albedo(mu, alpha, *, shadowing: str = "separable", n_xi: int = XI_POINTS,
                       n_phi: int = PHI_POINTS) -> np.ndarray:
    """A(mu, alpha) = int f_r (n.l) dl of the white (F = 1) GGX conductor, by quadrature.

    Exact to about 1e-7 (see the module docstring); for many lookups use
    :func:`dfg_table` and :meth:`DFGTable.albedo`. Arguments as
    :func:`scale_bias`; returns float64 of the broadcast shape.

    Examples
    --------
    >>> round(float(directional_albedo(1.0, 1e-3)), 5)  # nearly a mirror: A = 1 - 1.0e-6
    1.0
    >>> directional_albedo([0.2, 1.0], 0.5).round(4).tolist()
    [0.739, 0.6878]
    """
    scale, bias = scale_bias(mu, alpha, shadowing=shadowing, n_xi=n_xi, n_phi=n_phi)
    return scale + bias


@dataclass(frozen=True, eq=False)
class DFGTable:
    """The split-sum table on a grid of (mu, alpha), as engines store it.

    Attributes
    ----------
    mu : ndarray (n_mu,) float64
        n.v at texel centres, (i + 0.5) / n_mu.
    alpha : ndarray (n_alpha,) float64
        Microfacet alpha at texel centres in roughness, ((j + 0.5) / n_alpha)**2
        (engines index the table by roughness R = sqrt(alpha)).
    scale, bias : ndarray (n_mu, n_alpha) float64
        F0 * scale + bias is the directional albedo under Schlick's Fresnel;
        for F = 1, scale + bias.
    shadowing : str
        {"separable", "height-correlated"}, see :mod:`.dfg`.
    """

    mu: np.ndarray
    alpha: np.ndarray
    scale: np.ndarray
    bias: np.ndarray
    shadowing: str

    def _bilinear(self, values, mu, alpha):
        """Bilinear in (mu, sqrt(alpha)) between texel centres, clamped at the edges (a GPU texture's
        clamp-to-edge)."""
        mu = np.asarray(mu, dtype=np.float64)
        r = np.sqrt(np.maximum(np.asarray(alpha, dtype=np.float64), 0.0))
        n_mu, n_a = values.shape
        fi = np.clip(mu * n_mu - 0.5, 0.0, n_mu - 1.0)
        fj = np.clip(r * n_a - 0.5, 0.0, n_a - 1.0)
        i0 = np.minimum(np.floor(fi).astype(np.intp), n_mu - 2) if n_mu > 1 else np.zeros_like(fi, np.intp)
        j0 = np.minimum(np.floor(fj).astype(np.intp), n_a - 2) if n_a > 1 else np.zeros_like(fj, np.intp)
        ti, tj = fi - i0, fj - j0
        i1, j1 = np.minimum(i0 + 1, n_mu - 1), np.minimum(j0 + 1, n_a - 1)
        return ((1 - ti) * (1 - tj) * values[i0, j0] + ti * (1 - tj) * values[i1, j0]
                + (1 - ti) * tj * values[i0, j1] + ti * tj * values[i1, j1])

    def albedo(self, mu, alpha) -> np.ndarray:
        """Directional albedo (F = 1) looked up bilinearly; ``mu``, ``alpha`` broadcast (numpy).

        Between texel centres the lookup's error is the interpolation's; at
        32 x 32 it is at most 1.6e-2 (mu 0.03, alpha 0.007), 2.1e-3 for
        mu >= 0.1 and 6e-4 for mu >= 0.3 (tests/test_dfg.py). Outside the
        centres the edge value is used. For exact values use
        :func:`directional_albedo`.
        """
        return self._bilinear(self.scale + self.bias, mu, alpha)

    def lookup(self, mu, alpha) -> tuple[np.ndarray, np.ndarray]:
        """(scale, bias) looked up bilinearly, as a shader samples its DFG texture."""
        return self._bilinear(self.scale, mu, alpha), self._bilinear(self.bias, mu, alpha)


@functools.lru_cache(maxsize=8)
def _table(n_mu: int, n_alpha: int, shadowing: str) -> DFGTable:
    mu = (np.arange(n_mu) + 0.5) / n_mu
    alpha = ((np.arange(n_alpha) + 0.5) / n_alpha) ** 2
    scale, bias = scale_bias(mu[:, None], alpha[None, :], shadowing=shadowing)
    for a in (mu, alpha, scale, bias):
        a.setflags(write=False)
    return DFGTable(mu, alpha, scale, bias, shadowing)


def dfg_table(n_mu: int = 32, n_alpha: int = 32, *, shadowing: str = "separable") -> DFGTable:
    """The (mu, alpha) split-sum table of the white GGX conductor (cached).

    Parameters
    ----------
    n_mu, n_alpha : int
        Texels along n.v and along roughness sqrt(alpha) (32 x 32: the
        common engine LUT size is 32-128 a side).
    shadowing : {"separable", "height-correlated"}
        "separable" matches Mitsuba; "height-correlated" is Filament's/UE4's.

    Returns
    -------
    DFGTable
    """
    for name, n in (("n_mu", n_mu), ("n_alpha", n_alpha)):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise ValueError(f"{name} must be an integer >= 2, got {n!r}")
    return _table(int(n_mu), int(n_alpha), _check_shadowing(shadowing))
