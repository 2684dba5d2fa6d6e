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
    with pytest.raises(ValueError, match="orthogonal"):
        band_matrices(np.full((3, 3), np.nan), 2)


# ------------------------------------------------- recurrence vs projection, high degree
EPS = float(np.finfo(np.float64).eps)
# Awkward rotations: generic, axis-aligned quarter/half turns (Euler-angle edge cases beta = 0, pi),
# near-gimbal ones, and reflections (det -1; the quadrature's frame change is one).
EDGE_ROTATIONS = [
    rotation_matrix([1, -2, 0.5], 33), rotation_matrix([0, 0, 1], 90), rotation_matrix([1, 0, 0], 180),
    rotation_matrix([0, 1, 0], 90), rotation_matrix([1, 1e-9, 0], 180), rotation_matrix([0.3, 0.2, 1], 1e-7),
    rotation_matrix([1e-9, 0, 1], 70), np.eye(3), -np.eye(3), np.diag([1.0, 1.0, -1.0]),
    np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),  # ENVMAP_TO_POLAR
    rotation_matrix([2, -1, 3], 251) @ np.diag([-1.0, 1.0, 1.0]),
]


def band_matrices_by_projection(matrix, degree):
    """The former construction: A^l_mm' = int Y_lm(Q x) Y_lm'(x) dx on a grid exact for degree 2L.

    (L+1) Gauss-Legendre nodes in z times 2L+2 uniform angles in phi integrate the
    product of two band-l functions (a polynomial of degree 2l) exactly.
    """
    z, wz = np.polynomial.legendre.leggauss(degree + 1)
    n_phi = 2 * degree + 2
    phi = (np.arange(n_phi) + 0.5) * (2.0 * np.pi / n_phi)
    Z, PHI = np.meshgrid(z, phi, indexing="ij")
    r = np.sqrt(1.0 - Z**2)
    points = np.stack([r * np.cos(PHI), r * np.sin(PHI), Z], axis=-1).reshape(-1, 3)
    weights = np.repeat(wz, n_phi) * (2.0 * np.pi / n_phi)
    basis, rotated = sh_basis(points, degree), sh_basis(points @ np.asarray(matrix).T, degree)
    return [(rotated[:, l * l:(l + 1) ** 2] * weights[:, None]).T @ basis[:, l * l:(l + 1) ** 2]
            for l in range(degree + 1)]


def recurrence_rounding(degree: int) -> float:
    """Both constructions sum O(l) products of O(1) entries per entry; measured <= 250 eps at L = 32."""
    return 16 * (degree + 1) * EPS


@pytest.mark.parametrize("index", range(len(EDGE_ROTATIONS)))
def test_recurrence_equals_the_projection_to_rounding_up_to_degree_32(index):
    Q = EDGE_ROTATIONS[index]
    new, old = band_matrices(Q, 32), band_matrices_by_projection(Q, 32)
    for l, (a, b) in enumerate(zip(new, old)):
        assert a.shape == (2 * l + 1, 2 * l + 1)
        np.testing.assert_allclose(a, b, rtol=0, atol=recurrence_rounding(32), err_msg=f"band {l}")


def _orthogonality_and_composition(degree: int, bands):
    A, B = rotation_matrix([0.3, 0.2, 1], -97), rotation_matrix([1, -2, 0.5], 33)
    blocks_a, blocks_b, blocks_ab = band_matrices(A, degree), band_matrices(B, degree), band_matrices(A @ B, degree)
    for l in bands:
        a = blocks_a[l]
        assert np.abs(a @ a.T - np.eye(2 * l + 1)).max() < 1e-12, l
        assert np.abs(blocks_a[l] @ blocks_b[l] - blocks_ab[l]).max() < 1e-12, l
    # a degree-l block is not a permutation of an identity: the test has teeth
    assert np.abs(blocks_a[degree]).max() < 0.9


def test_orthogonal_and_a_representation_at_degree_96():
    _orthogonality_and_composition(96, range(97))


@pytest.mark.slow
def test_orthogonal_and_a_representation_at_degree_256():
    """Ivanic-Ruedenberg's recurrence fails this (|A A^T - I| ~ 1e-6 at l = 128, garbage at 256)."""
    _orthogonality_and_composition(256, [2, 64, 128, 200, 255, 256])


def test_factored_application_equals_the_blocks(rng):
    from harness.sh.rotation import SHRotation, apply_band_matrices

    for Q in EDGE_ROTATIONS[:4] + EDGE_ROTATIONS[-2:]:
        c = rng.normal(size=(n_coefficients(40), 2))
        np.testing.assert_allclose(SHRotation.of(Q).apply(c), apply_band_matrices(band_matrices(Q, 40), c),
                                   rtol=0, atol=recurrence_rounding(40) * np.abs(c).sum(0).max())


def test_quarter_turn_about_y_applies_with_one_j_product_per_band(rng):
    """beta = 90 deg exactly (the quadrature's map-frame change): A = Z(alpha) J Z(gamma), against the blocks.

    The blocks go through the general factorisation (two J products); the
    quadrature's fixed frame rotation (det -1) and quarter-turn composites with
    generic z angles all take the one-product path.
    """
    from harness.projection.quadrature import ENVMAP_TO_POLAR
    from harness.sh.rotation import SHRotation, apply_band_matrices

    quarter = rotation_matrix([0, 1, 0], 90)
    cases = [ENVMAP_TO_POLAR.T, -ENVMAP_TO_POLAR.T, quarter,
             rotation_matrix([0, 0, 1], 37) @ quarter @ rotation_matrix([0, 0, 1], -151)]
    for Q in cases:
        rotation = SHRotation.of(Q)
        assert rotation.angles[1] == 0.5 * math.pi
        c = rng.normal(size=(n_coefficients(40), 2))
        np.testing.assert_allclose(rotation.apply(c), apply_band_matrices(band_matrices(Q, 40), c),
                                   rtol=0, atol=recurrence_rounding(40) * np.abs(c).sum(0).max())


def test_axis_aligned_frame_changes_take_the_signed_permutation_path_and_equal_the_blocks(rng):
    """Every signed axis permutation with beta = 90 deg (the quadrature's frame change among them) has
    z angles that are multiples of 90 deg: Z is then an exact signed permutation composed into the J
    parts (:func:`harness.sh.rotation._j_batches_between`); the result equals the dense blocks, and
    each Z equals the general z rotation to float64 rounding of cos(|m| a)."""
    import itertools

    from harness.sh import rotation as r

    taken = 0
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            Q = np.zeros((3, 3))
            Q[range(3), perm] = signs
            rotation = r.SHRotation.of(Q)
            alpha, beta, gamma = rotation.angles
            if beta != 0.5 * math.pi:
                continue
            turns = (r._quarter_turns(gamma), r._quarter_turns(alpha))
            assert None not in turns
            taken += 1
            c = rng.normal(size=(n_coefficients(24), 3))
            np.testing.assert_allclose(rotation.apply(c), r.apply_band_matrices(band_matrices(Q, 24), c),
                                       rtol=0, atol=recurrence_rounding(24) * np.abs(c).sum(0).max())
    assert taken == 32  # the quadrature's ENVMAP_TO_POLAR.T is one of them
    c = rng.normal(size=(n_coefficients(30), 2))
    for k in range(4):
        source, sign = r._quarter_turn(30, k)
        np.testing.assert_allclose(sign[:, None] * c[source], r._z_all(c, 30, k * 0.5 * math.pi),
                                   rtol=0, atol=30 * 4e-16 * np.abs(c).max())
    assert r._quarter_turns(0.3) is None and r._quarter_turns(-0.5 * math.pi) == 3


def test_a_reflection_flips_odd_bands_of_its_rotation():
    Q = rotation_matrix([2, -1, 3], 251)
    for l, (a, b) in enumerate(zip(band_matrices(-Q, 9), band_matrices(Q, 9))):
        np.testing.assert_allclose(a, (-1) ** l * b, atol=recurrence_rounding(9))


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


def test_compact_j_parts_equal_the_dense_real_block_and_cover_its_non_zeros():
    """J_l's four parity parts, taken straight from d^l(pi/2), equal the dense real-basis block's entries
    there, and the block is zero everywhere else (so J x from the parts is the dense product)."""
    from harness.sh import rotation

    d = np.ones((1, 1))
    for l in range(1, 41):
        d = rotation._risbo_half_step_halfpi(rotation._risbo_half_step_halfpi(d, 2 * l - 1), 2 * l)
        dense = rotation._real_y_block(d, l)
        parts = rotation._real_y_parts(d, l)
        rebuilt = rotation._dense(parts, l)
        np.testing.assert_array_equal(rebuilt, np.where(rebuilt != 0, dense, rebuilt))
        np.testing.assert_allclose(dense, rebuilt, rtol=0, atol=1e-15)
        assert sum(m.size for _, _, m in parts) <= ((2 * l + 1) ** 2 + 3) // 4 + l + 1  # about a quarter


def test_batched_j_product_equals_the_band_by_band_dense_product(rng):
    """J (and J^T) on all bands as batched products of padded parts equals the dense J_l of every band."""
    from harness.sh.rotation import _j_blocks, _j_product

    degree = 37  # parts of sizes 1..19: several padded sizes, each batch with parts of unequal size
    x = rng.standard_normal((n_coefficients(degree), 3))
    dense = _j_blocks(degree)
    expected = np.concatenate([j @ x[l * l:(l + 1) ** 2] for l, j in enumerate(dense)])
    expected_t = np.concatenate([j.T @ x[l * l:(l + 1) ** 2] for l, j in enumerate(dense)])
    np.testing.assert_allclose(_j_product(x, degree), expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(_j_product(x, degree, transpose=True), expected_t, rtol=0, atol=1e-14)


def test_j_product_shared_among_threads_gives_the_bytes_of_one_thread(rng, monkeypatch):
    """From J_PARALLEL_MIN_DEGREE on the parts are split among the worker threads: same bits on 1, 2, 3."""
    from harness.sh import rotation

    monkeypatch.setattr(rotation, "J_PARALLEL_MIN_DEGREE", 1)
    degree = 37
    x = rng.standard_normal((n_coefficients(degree), 3))
    results = []
    for threads in ("1", "2", "3"):
        monkeypatch.setenv("SHBENCH_THREADS", threads)
        results.append((rotation._j_product(x, degree), rotation._j_product(x, degree, transpose=True)))
    for j, jt in results[1:]:
        assert np.array_equal(j, results[0][0]) and np.array_equal(jt, results[0][1])
