"""SH rotation of coefficient vectors (harness.sh.rotation), against re-projection and against Mitsuba.

The re-projection reference is ``tests/reference.brute_force_projection``: a
Gauss rule over Mitsuba's bilinear envmap function at *world* directions
``to_world @ d_local`` -- the rotation applied to the quadrature's directions,
the bitmap never resampled, and no code of harness.sh.rotation involved (the
fast quadrature of harness.projection rotates by band matrices itself, so it
cannot be the reference).
"""

import math

import numpy as np
import pytest
from reference import brute_force_projection

from harness.conventions import n_coefficients, rotation_matrix
from harness.envmap import load_environment, synthetic
from harness.projection import project
from harness.sh.basis import sh_basis
from harness.sh.rotation import band_matrices, full_matrix, rotate_coefficients

# Rotating coefficients and rotating the quadrature's directions agree to
# float64 rounding for *any* quadrature rule (Y_l(R d) = A^l(R) Y_l(d) holds
# pointwise); the issue asks for 1e-5 relative at degree 8.
REPROJECTION_TOLERANCE = 1e-5
ROUNDING = 1e-11  # float64 products of ~100 terms of unit size
ROTATIONS = [rotation_matrix([1, -2, 0.5], 33), rotation_matrix([0, 1, 0], 180), rotation_matrix([0.3, 0.2, 1], -97)]


def relative_error(estimate, reference):
    return float(np.linalg.norm(estimate - reference) / np.linalg.norm(reference))


@pytest.fixture(scope="module")
def city():
    return load_environment("city")


@pytest.fixture(scope="module")
def city_projection(city):
    return brute_force_projection(city, 8, gauss_points=1)


@pytest.mark.parametrize("index", range(len(ROTATIONS)))
def test_rotating_coefficients_equals_projecting_with_rotated_directions(city, city_projection, index):
    R = ROTATIONS[index]
    direct = brute_force_projection(city.with_rotation(R), 8, gauss_points=1)
    rotated = rotate_coefficients(city_projection, R)
    assert relative_error(rotated, direct) < REPROJECTION_TOLERANCE
    assert relative_error(rotated, direct) < ROUNDING * 1e3  # in fact rounding-exact
    # and the rotation matters: unrotated coefficients are far off
    assert relative_error(city_projection, direct) > 0.1


def test_fast_quadrature_of_a_rotated_map_agrees():
    env = synthetic.sun_disc(height=64)
    R = ROTATIONS[0]
    assert relative_error(rotate_coefficients(project(env, 8).values, R), project(env.with_rotation(R), 8).values) \
        < REPROJECTION_TOLERANCE


@pytest.mark.parametrize("degree", [1, 8, 20])
def test_composition_is_the_rotation_by_the_product(rng, degree):
    A, B = ROTATIONS[0], ROTATIONS[2]
    c = rng.normal(size=(n_coefficients(degree), 3))
    np.testing.assert_allclose(rotate_coefficients(rotate_coefficients(c, B), A), rotate_coefficients(c, A @ B),
                               atol=ROUNDING * math.sqrt(degree + 1))
    # the inverse undoes it; the identity does nothing
    np.testing.assert_allclose(rotate_coefficients(rotate_coefficients(c, A), A.T), c, atol=ROUNDING)
    np.testing.assert_allclose(rotate_coefficients(c, np.eye(3)), c, atol=ROUNDING)


@pytest.mark.parametrize("degree", [2, 8, 15])
def test_rotation_preserves_each_bands_energy(rng, degree):
    c = rng.normal(size=(n_coefficients(degree), 3))
    for R in ROTATIONS:
        r = rotate_coefficients(c, R)
        for l in range(degree + 1):
            s = slice(l * l, (l + 1) ** 2)
            np.testing.assert_allclose(np.sum(r[s] ** 2, 0), np.sum(c[s] ** 2, 0), rtol=1e-12)
        m = full_matrix(R, degree)
        np.testing.assert_allclose(m @ m.T, np.eye(n_coefficients(degree)), atol=ROUNDING)


def test_rotated_function_is_f_of_inverse_rotation(rng):
    """The convention: rotate_coefficients(c, R) represents f(R^-1 w) (an emitter's to_world)."""
    from conftest import random_directions

    c = rng.normal(size=n_coefficients(6))
    R = ROTATIONS[2]
    w = random_directions(rng, 50)
    np.testing.assert_allclose(sh_basis(w, 6) @ rotate_coefficients(c, R), sh_basis(w @ R, 6) @ c, atol=ROUNDING)


def test_band_one_is_the_rotation_matrix_in_yzx_order():
    """Y_1 = c (y, z, x): its band matrix is R with rows and columns in (y, z, x) order."""
    R = ROTATIONS[0]
    order = [1, 2, 0]
    np.testing.assert_allclose(band_matrices(R, 1)[1], R[np.ix_(order, order)], atol=ROUNDING)


def test_band_matrices_reject_a_non_orthogonal_matrix():
    with pytest.raises(ValueError, match="orthogonal"):
        band_matrices(np.diag([1.0, 2.0, 1.0]), 2)


# ------------------------------------------------------------- vs Mitsuba
def test_rotated_coefficients_match_mitsuba_with_the_envmap_rotated(variant):
    """GT of the envmap with ``to_world`` rotated vs SH shading with rotated coefficients, within the noise.

    The seed paper's "the light changes when we rotate the environment", measured: on the convex sphere
    the degree-8 SH irradiance of courtyard is exact to below the GT noise (measured, default sweep), so
    the rotated shading must be statistically indistinguishable from the rotated path tracing
    (|z| < 4 on the debiased MSE), while the unrotated coefficients are far off.
    """
    from harness.metrics import error_statistics
    from harness.render import GroundTruthSettings, build_gbuffer, render_ground_truth
    from harness.render.transfer import unshadowed_transfer
    from harness.scene import build_assets, load_scene

    spec = load_scene("sphere").with_resolution(32)
    assets = build_assets(spec)
    env = load_environment("courtyard")
    R = ROTATIONS[0]
    gt = render_ground_truth(assets, env.with_rotation(R @ env.to_world),
                             GroundTruthSettings(spp=256, variant="llvm_ad_rgb"))
    gbuffer = build_gbuffer(assets, subpixel=2)
    transfer = unshadowed_transfer(gbuffer, 8)
    mask = gt.mask & gbuffer.mask
    judged = np.flatnonzero(mask.ravel()[gbuffer.pixel_index])
    c = project(env, 8).values
    y, var = gt.image[mask], gt.variance[mask]
    rotated = error_statistics(y, transfer.shade(c, rotation=R)[judged], var)
    np.testing.assert_allclose(transfer.shade(c, rotation=R), transfer.shade(rotate_coefficients(c, R)), rtol=1e-6)
    unrotated = error_statistics(y, transfer.shade(c)[judged], var)
    assert abs(rotated.debiased_z) < 4.0, rotated
    assert rotated.rel_rmse_debiased < 2 * rotated.gt_noise_rel_rmse
    assert unrotated.debiased_z > 20.0 and unrotated.rel_rmse_debiased > 5 * rotated.gt_noise_rel_rmse
