"""Clamped-cosine coefficients, R&H eq. 13 and the fused irradiance kernel."""

import math

import numpy as np
import pytest
from conftest import random_directions
from scipy.integrate import quad
from scipy.special import eval_legendre

from harness.sh.basis import sh_basis
from harness.sh.convolution import (
    clamped_cosine_coefficient,
    irradiance_coefficients,
    ramamoorthi_hanrahan_irradiance,
    truncation_bound,
)


@pytest.mark.parametrize("l", range(21))
def test_ahat_against_numerical_integration(l):
    # Ahat_l = 2 pi int_0^1 t P_l(t) dt  (Funk-Hecke with the clamped cosine)
    expected, _ = quad(lambda t: t * eval_legendre(l, t), 0, 1, epsabs=1e-14, limit=200)
    assert clamped_cosine_coefficient(l) == pytest.approx(2 * math.pi * expected, abs=1e-11)


def test_ahat_known_values():
    values = [clamped_cosine_coefficient(l) for l in (0, 1, 2, 3, 4, 6)]
    np.testing.assert_allclose(values, [math.pi, 2 * math.pi / 3, math.pi / 4, 0, -math.pi / 24, math.pi / 64])


def test_ramamoorthi_hanrahan_eq13_equals_general_path(rng):
    n = random_directions(rng, 400)
    L = rng.normal(size=(9, 3))
    general = sh_basis(n, 2) @ irradiance_coefficients(L)
    rh = ramamoorthi_hanrahan_irradiance(n, L)
    # R&H print c1..c5 to 6 digits: agreement to that precision
    np.testing.assert_allclose(rh, general, rtol=0, atol=2e-6 * np.abs(L).sum())


def test_constant_radiance_gives_pi_times_radiance(rng):
    """User mistake: missing or doubled pi. Radiance 1 everywhere -> E = pi."""
    L = np.zeros((9, 3))
    L[0] = np.sqrt(4 * np.pi) * np.array([1.0, 2.0, 0.5])
    E = sh_basis(random_directions(rng, 10), 2) @ irradiance_coefficients(L)
    np.testing.assert_allclose(E, np.pi * np.array([[1.0, 2.0, 0.5]] * 10), rtol=1e-12)


def test_fused_kernel_equals_numpy(variant, rng):
    from harness.sh import irradiance, radiance

    n = random_directions(rng, 1000)
    c = rng.normal(size=(81, 3))
    np.testing.assert_allclose(irradiance(n, c), sh_basis(n, 8) @ irradiance_coefficients(c), atol=2e-5 * np.abs(c).sum())
    np.testing.assert_allclose(radiance(n, c), sh_basis(n, 8) @ c, atol=2e-5 * np.abs(c).sum())


def test_fused_kernel_does_not_recompile_per_coefficient_set(variant, rng):
    """Coefficients are data, not literals: a new set reuses the compiled kernel."""
    import drjit as dr
    from harness.sh import irradiance

    n = random_directions(rng, 64)
    fresh = np.random.default_rng()  # unseeded: literal-baked values would never hit a cache
    irradiance(n, fresh.normal(size=(16, 3)))
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        irradiance(n, fresh.normal(size=(16, 3)))
        jit = [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert jit and all(k["cache_hit"] for k in jit)


def test_truncation_bound_decreases():
    bounds = [truncation_bound(l) for l in range(0, 12)]
    assert all(b1 <= b0 for b0, b1 in zip(bounds, bounds[1:]))
    assert truncation_bound(0) < 1
