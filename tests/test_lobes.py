"""Zonal coefficients of the GGX and Phong lobes (harness.materials.lobes).

Independent references: scipy.integrate.quad of the lobe written from
vectors (h = normalize(n + l), D from n.h) with scipy's Legendre
polynomials; the closed forms of the clamped cosine (Ramamoorthi & Hanrahan
2001) and DESIGN.md section 8's figures.
"""

import math

import numpy as np
import pytest
from scipy import integrate, special

from harness.materials.lobes import (bakinglab_fit, ggx_lobe, ggx_zonal_coefficients, legendre_table,
                                     phong_zonal_coefficients)

QUAD_TOLERANCE = 1e-12  # quad asked for 1e-12 relative; measured agreement 5e-15 (GGX, l <= 16) and 1e-15 (Phong)
ALPHAS = (0.05, 0.1, 0.3, 0.5, 0.7, 1.0)


def ggx_lobe_from_vectors(theta, alpha):
    """D(h) (n.l) at angle theta from n = v = +Z, from the vectors (not lobes.py's sin^2 form)."""
    n = np.array([0.0, 0.0, 1.0])
    l = np.array([math.sin(theta), 0.0, math.cos(theta)])
    h = (n + l) / np.linalg.norm(n + l)
    c = h @ n
    d = alpha ** 2 / (math.pi * (c * c * (alpha ** 2 - 1.0) + 1.0) ** 2)
    return d * max(l @ n, 0.0)


def brute_force_zonal(lobe, l_max, breakpoints=()):
    """int_0^{pi/2} k(theta) P_l(cos theta) sin theta dtheta / (the l = 0 one), by adaptive quadrature."""
    def band(l):
        f = lambda t: lobe(t) * special.eval_legendre(l, math.cos(t)) * math.sin(t)
        value, _ = integrate.quad(f, 0.0, 0.5 * math.pi, points=breakpoints or None, limit=500,
                                  epsabs=1e-13, epsrel=1e-12)
        return value
    values = np.array([band(l) for l in range(l_max + 1)])
    return values / values[0]


@pytest.mark.parametrize("alpha", ALPHAS)
def test_ggx_against_adaptive_quadrature(alpha):
    l_max = 16
    expected = brute_force_zonal(lambda t: ggx_lobe_from_vectors(t, alpha), l_max,
                                 breakpoints=tuple(alpha * f for f in (0.5, 1, 2, 4, 8) if alpha * f < 1.5))
    got = ggx_zonal_coefficients(alpha, l_max)
    np.testing.assert_allclose(got, expected, rtol=0, atol=QUAD_TOLERANCE)


def test_ggx_lobe_matches_vector_form():
    for alpha in ALPHAS:
        theta = np.linspace(0.0, 0.5 * math.pi, 41)
        expected = [ggx_lobe_from_vectors(t, alpha) for t in theta]
        np.testing.assert_allclose(ggx_lobe(theta, alpha), expected, rtol=1e-12, atol=1e-14)


def test_ggx_converged_in_the_points(monkeypatch):
    """Doubling the Gauss points and halving the panels changes nothing (to rounding)."""
    import harness.materials.lobes as lobes

    alphas = (0.001, 0.01, 0.05, 0.3, 1.0)
    base = {a: lobes._ggx_zonal.__wrapped__(a, 64) for a in alphas}
    monkeypatch.setattr(lobes, "GAUSS_POINTS", 2 * lobes.GAUSS_POINTS)
    monkeypatch.setattr(lobes, "PANELS_PER_ALPHA", lobes.PANELS_PER_ALPHA + 2)
    for a in alphas:
        np.testing.assert_allclose(base[a], lobes._ggx_zonal.__wrapped__(a, 64), rtol=0, atol=1e-13)


# DESIGN.md section 8 (computed numerically, three decimals)
DESIGN_FIGURES = {0.1: (0.954, 0.876), 0.3: (0.842, 0.605), 0.5: (0.764, 0.436)}


@pytest.mark.parametrize("alpha", sorted(DESIGN_FIGURES))
def test_ggx_design_figures(alpha):
    lam = ggx_zonal_coefficients(alpha, 2)
    np.testing.assert_allclose(lam[1:], DESIGN_FIGURES[alpha], atol=0.5e-3)


def test_ggx_alpha_one_is_the_clamped_cosine():
    # D = 1/pi at alpha = 1, so k = max(t, 0) / pi: Ahat_l / pi of Ramamoorthi & Hanrahan
    expected = [1.0, 2 / 3, 1 / 4, 0.0, -1 / 24, 0.0, 1 / 64]
    np.testing.assert_allclose(ggx_zonal_coefficients(1.0, 6), expected, rtol=0, atol=1e-14)


def test_ggx_small_alpha_tends_to_the_mirror():
    alpha = 1e-4
    lam = ggx_zonal_coefficients(alpha, 8)
    # 1 - Lambda_l ~ l (l + 1) alpha^2 (a log(1/alpha) + b): the GGX tail (D ~ alpha^2 / theta^4)
    # adds the logarithm; at alpha = 1e-4, l = 8 that is 1e-5, not the 7e-7 of a Gaussian lobe
    l = np.arange(9)
    bound = l * (l + 1) * alpha ** 2 * 2 * math.log(1 / alpha)
    assert np.all(1.0 - lam <= bound + 1e-15)
    assert np.all(np.diff(lam) < 0)


def test_ggx_bands_needed_scale_like_one_over_alpha():
    # DESIGN.md section 8: |Lambda_l| first falls below 0.1 after about 31, 16, 8, 5, 3, 2 bands
    expected = {0.05: 32, 0.1: 17, 0.2: 9, 0.3: 6, 0.5: 4, 0.7: 3}
    for alpha, first in expected.items():
        lam = ggx_zonal_coefficients(alpha, 64)
        assert int(np.argmax(np.abs(lam) < 0.1)) == first, alpha


def test_ggx_prefix_and_cache():
    a = ggx_zonal_coefficients(0.2, 40)
    b = ggx_zonal_coefficients(0.2, 10)
    np.testing.assert_allclose(a[:11], b, rtol=0, atol=1e-13)
    assert ggx_zonal_coefficients(0.2, 40) is a
    assert a.dtype == np.float64 and a.shape == (41,) and not a.flags.writeable


@pytest.mark.parametrize("alpha", [0.0, -0.1, 1.5, float("nan")])
def test_ggx_bad_alpha(alpha):
    with pytest.raises(ValueError, match="alpha must be in"):
        ggx_zonal_coefficients(alpha, 4)


@pytest.mark.parametrize("l_max", [-1, 2.5, True])
def test_bad_l_max(l_max):
    with pytest.raises(ValueError, match="l_max must be an integer"):
        ggx_zonal_coefficients(0.5, l_max)
    with pytest.raises(ValueError, match="l_max must be an integer"):
        phong_zonal_coefficients(2.0, l_max)


@pytest.mark.parametrize("s", [0.0, 0.5, 1.0, 2.0, 7.3, 20.0, 100.0])
def test_phong_against_quadrature(s):
    l_max = 12
    expected = brute_force_zonal(lambda t: max(math.cos(t), 0.0) ** s, l_max)
    np.testing.assert_allclose(phong_zonal_coefficients(s, l_max), expected, rtol=0, atol=QUAD_TOLERANCE)


def test_phong_design_forms():
    for s in (1.0, 3.0, 10.5):
        lam = phong_zonal_coefficients(s, 3)
        expected = [1.0, (s + 1) / (s + 2), s / (s + 3), (s * s - 1) / ((s + 2) * (s + 4))]
        np.testing.assert_allclose(lam, expected, rtol=1e-15)
    np.testing.assert_allclose(phong_zonal_coefficients(1.0, 4), [1, 2 / 3, 1 / 4, 0, -1 / 24], atol=1e-16)


def test_phong_large_exponent_is_gaussian():
    s = 1e4
    l = np.arange(0, 30)
    approx = np.exp(-l * (l + 1) / (2 * s))
    np.testing.assert_allclose(phong_zonal_coefficients(s, 29), approx, rtol=2e-4)


def test_phong_bad_exponent():
    with pytest.raises(ValueError, match="exponent must be"):
        phong_zonal_coefficients(-0.5, 4)


def test_bakinglab_fit():
    # the published formulas, and DESIGN.md section 8's "within about 0.03 for alpha <= 0.7"
    l1, l2 = bakinglab_fit(0.0)
    assert l1 == pytest.approx(1.66711 / 1.65715) and l2 == pytest.approx(1.56128 / 0.96990 - 0.59997)
    alphas = np.linspace(0.05, 0.7, 14)
    f1, f2 = bakinglab_fit(alphas)
    lam = np.array([ggx_zonal_coefficients(a, 2) for a in alphas])
    assert np.max(np.abs(f1 - lam[:, 1])) < 0.03
    # measured on this grid: L2 at most 0.0302 off (alpha 0.4), L1 at most 0.0116 (alpha 0.4)
    assert np.max(np.abs(f2 - lam[:, 2])) < 0.031


def test_legendre_table_against_scipy():
    t = np.linspace(-1, 1, 33)
    p = legendre_table(20, t)
    for l in range(21):
        np.testing.assert_allclose(p[l], special.eval_legendre(l, t), atol=1e-13)
