"""The real SH basis against SciPy, literal formulas and orthonormality."""

import numpy as np
import pytest
from conftest import random_directions
from reference import real_sh_scipy

from harness.conventions import n_coefficients, sh_index, sh_lm
from harness.sh.basis import sh_basis

FLOAT64_ROUNDING = 1e-10  # accumulated rounding of a degree-16 recurrence


def test_orthonormal_to_1e10_at_degree_16():
    degree = 16
    # Gauss-Legendre in z (degree+1 nodes) x uniform phi (2 degree+2): exact for degree 2L
    z, wz = np.polynomial.legendre.leggauss(degree + 1)
    phi = np.arange(2 * degree + 2) * (2 * np.pi / (2 * degree + 2))
    Z, P = np.meshgrid(z, phi, indexing="ij")
    r = np.sqrt(1 - Z**2)
    d = np.stack([r * np.cos(P), r * np.sin(P), Z], -1).reshape(-1, 3)
    w = np.repeat(wz, phi.size) * (2 * np.pi / phi.size)
    B = sh_basis(d, degree)
    gram = (B * w[:, None]).T @ B
    assert np.abs(gram - np.eye(n_coefficients(degree))).max() < FLOAT64_ROUNDING


@pytest.mark.parametrize("degree", [0, 1, 2, 5, 16, 32])
def test_matches_scipy_with_condon_shortley_removed(rng, degree):
    d = random_directions(rng, 200)
    B = sh_basis(d, degree)
    for index in range(n_coefficients(degree)):
        l, m = sh_lm(index)
        np.testing.assert_allclose(B[:, index], real_sh_scipy(l, m, d), atol=1e-9, err_msg=f"l={l} m={m}")


def test_seed_formulas_literally(rng):
    d = random_directions(rng, 50)
    x, y, z = d.T
    B = sh_basis(d, 2)
    c1 = 0.5 * np.sqrt(3 / np.pi)
    expected = {
        (0, 0): np.full_like(x, 0.5 / np.sqrt(np.pi)),
        (1, -1): c1 * y, (1, 0): c1 * z, (1, 1): c1 * x,
        (2, -2): 0.5 * np.sqrt(15 / np.pi) * x * y,
        (2, -1): 0.5 * np.sqrt(15 / np.pi) * y * z,
        (2, 0): 0.25 * np.sqrt(5 / np.pi) * (3 * z * z - 1),
        (2, 1): 0.5 * np.sqrt(15 / np.pi) * x * z,
        (2, 2): 0.25 * np.sqrt(15 / np.pi) * (x * x - y * y),
    }
    for (l, m), value in expected.items():
        np.testing.assert_allclose(B[:, sh_index(l, m)], value, atol=1e-14, err_msg=f"l={l} m={m}")


def test_no_condon_shortley_phase_on_odd_m():
    """User mistake: a Condon-Shortley sign makes Y_1,1 negative towards +X."""
    B = sh_basis([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], 3)
    assert B[0, sh_index(1, 1)] > 0
    assert B[1, sh_index(1, -1)] > 0
    assert B[0, sh_index(3, 1)] < 0 < B[0, sh_index(3, 3)]  # both positive-phase, P_3^1(0) < 0


def test_polar_axis_is_world_z():
    """Zonal harmonics (m = 0) depend only on z."""
    B = sh_basis([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], 4)
    zonal = [sh_index(l, 0) for l in range(5)]
    np.testing.assert_allclose(B[0, zonal], B[1, zonal], atol=1e-15)
    assert B[2, sh_index(1, 0)] == pytest.approx(0.5 * np.sqrt(3 / np.pi))


def test_lower_degree_is_prefix_of_higher(rng):
    d = random_directions(rng, 30)
    np.testing.assert_array_equal(sh_basis(d, 16)[:, : n_coefficients(7)], sh_basis(d, 7))


def test_zero_points_and_degree_zero():
    assert sh_basis(np.zeros((0, 3)), 3).shape == (0, 16)
    np.testing.assert_allclose(sh_basis([[0, 0, 1.0]], 0), [[0.5 / np.sqrt(np.pi)]])


@pytest.mark.parametrize("degree", [2, 8, 16])
def test_drjit_basis_equals_numpy_to_float32(variant, rng, degree):
    import drjit as dr
    from harness import backend
    from harness.sh.basis import sh_basis_dr

    m = backend.array_types()
    d = random_directions(rng, 500)
    terms = sh_basis_dr(m.Array3f(np.ascontiguousarray(d.T.astype(np.float32))), degree)
    dr.eval(*terms)
    got = np.stack([np.asarray(t) for t in terms], -1)
    np.testing.assert_allclose(got, sh_basis(d.astype(np.float32).astype(np.float64), degree), atol=2e-5)


def test_index_round_trip():
    for i in range(n_coefficients(10)):
        assert sh_index(*sh_lm(i)) == i
