"""The exact unshadowed-irradiance reference (harness.render.reference) and the convexity proof.

Mitsuba is the judge: the reference must agree with the path-traced GT of
the analytic sphere (and of the convex cube, on pixels that one smooth piece
of surface covers) within the GT's own measured noise (debiased z, from the
two halves, as everywhere in the harness). Independently it must equal the
SH irradiance of the exact projection as the degree grows, give pi L for a
constant map, and agree with a fine Gauss-Legendre brute force; its stated
accuracy must be honest (at least the error it really has).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness.conventions import rotation_matrix
from harness.envmap import load_environment, synthetic
from harness.metrics import compare_to_ground_truth
from harness.projection import project
from harness.render import GroundTruthSettings, build_gbuffer, render_ground_truth
from harness.render.bruteforce import bruteforce_irradiance, texel_quadrature
from harness.render.reference import (
    TARGET_ACCURACY,
    band_subdivisions,
    continuous_pixels,
    exact_irradiance,
    locality_order,
    reference_image,
    reference_irradiance,
)
from harness.scene import build_assets, convex_reason, load_scene, meshes
from harness.sh.basis import sh_basis
from harness.sh.convolution import clamped_cosine_per_coefficient

# two-sided z-test at 3 standard errors, as tests/test_groundtruth.py
Z_LIMIT = 3.0
RES = 32
SPP = 1024
SUBPIXEL = 2


def _normals(n: int, seed: int = 0) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _rel_rmse(a, b) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


# ------------------------------------------------------------ Mitsuba is the judge


def _skew():
    return rotation_matrix((1.0, 2.0, 0.5), 70.0)


@pytest.mark.parametrize("scene, envmap, rotated", [
    ("sphere", "city", False),  # small sun, peak 3.4e4
    ("sphere", "studio", False),  # soft area lights
    ("sphere", "city", True),  # to_world about a skew axis
    ("sphere", "sun", False),  # synthetic 3-degree disc on a 64 x 128 map
    ("cube", "sunset", False),  # proven-convex mesh, flat normals
])
def test_reference_agrees_with_mitsuba(variant, scene, envmap, rotated):
    spec = load_scene(scene).with_resolution(RES)
    assets = build_assets(spec)
    gbuffer = build_gbuffer(assets, subpixel=SUBPIXEL)
    env = synthetic.sun_disc(height=64) if envmap == "sun" else load_environment(envmap)
    if rotated:
        env = env.with_rotation(_skew())
    env = spec.light(env)
    gt = render_ground_truth(assets, env, GroundTruthSettings(spp=SPP, variant="llvm_ad_rgb"), cache=False)
    ref = reference_image(gbuffer, env)
    continuous = gbuffer.scatter(ref.continuous[:, None].astype(np.float32))[..., 0] > 0
    mask = gt.mask & gbuffer.mask & continuous
    assert mask.sum() > 0.6 * (gt.mask & gbuffer.mask).sum()
    m = compare_to_ground_truth(gt, ref.image.astype(np.float32), mask, perceptual=False)
    assert abs(m.debiased_z) < Z_LIMIT, (f"z={m.debiased_z:.2f}, rel_rmse_debiased={m.rel_rmse_debiased:.2e}, "
                                         f"floor={m.gt_noise_rel_rmse:.2e}")
    # its own accuracy is far below anything Mitsuba could resolve here
    assert ref.accuracy_rel_rmse < 1e-6 < 0.01 * m.gt_noise_rel_rmse


def test_sphere_pixels_are_all_continuous_and_cube_edges_are_not(variant):
    sphere = build_gbuffer(build_assets(load_scene("sphere").with_resolution(RES)), subpixel=SUBPIXEL)
    assert continuous_pixels(sphere).all()
    cube = build_gbuffer(build_assets(load_scene("cube").with_resolution(RES)), subpixel=SUBPIXEL)
    c = continuous_pixels(cube)
    assert 0.5 < c.mean() < 1.0  # the three faces' interiors, not the two visible edges


# ------------------------------------------------------------ independent checks


def test_constant_map_gives_pi_times_the_radiance():
    """E = pi L for every normal: the theta rule's only error is at the horizon latitudes."""
    env = synthetic.constant((0.5, 1.0, 2.0), height=64)
    n = _normals(1000)
    ref = reference_irradiance(env, n)
    expected = math.pi * np.array([0.5, 1.0, 2.0])
    error = _rel_rmse(ref.irradiance, np.broadcast_to(expected, ref.irradiance.shape))
    assert error <= max(2 * ref.accuracy_rel_rmse, 1e-14)  # the stated accuracy is honest
    assert error < 1e-7  # measured 4.6e-8 with the default 2 points
    fine = exact_irradiance(env, n[:500], nodes=8)
    assert np.abs(fine / expected - 1).max() < 1e-10  # measured 3e-11 (8 nodes), 1e-15 at 12


def test_reference_equals_sh_irradiance_at_high_degree_on_band_limited_maps():
    """A band-limited map's bilinear radiance has SH content above its band limit only from the
    interpolation; the exact projection (float64) at degree 24 must equal the reference to 1e-6."""
    n = _normals(1000, seed=1)
    for degree, seed, rotation in ((2, 0, None), (4, 1, rotation_matrix((0.3, 1.0, 0.2), 33.0))):
        env, _ = synthetic.band_limited(degree, seed=seed, height=64)
        if rotation is not None:
            env = env.with_rotation(rotation)
        ref = reference_irradiance(env, n)
        L = 24
        coefficients = project(env, L).values
        sh = sh_basis(n, L) @ (clamped_cosine_per_coefficient(L)[:, None] * coefficients)
        assert _rel_rmse(sh, ref.irradiance) < 1e-6
        # and the truncation converges to it: degree 8 is further away than degree 24
        c8 = project(env, 8).values
        sh8 = sh_basis(n, 8) @ (clamped_cosine_per_coefficient(8)[:, None] * c8)
        assert _rel_rmse(sh8, ref.irradiance) > _rel_rmse(sh, ref.irradiance)


def test_reference_agrees_with_fine_gauss_legendre_brute_force_on_a_sun():
    """A tiny map with a sun: 40 x 40 Gauss-Legendre points per bilinear cell (whose own error,
    from the unresolved horizon kink, is estimated by 20 x 20 against 40 x 40)."""
    env = synthetic.sun_disc(height=12)
    n = _normals(400, seed=2)
    ref = reference_irradiance(env, n)
    g20 = bruteforce_irradiance(texel_quadrature(env, subdivisions=20), n).astype(np.float64)
    g40 = bruteforce_irradiance(texel_quadrature(env, subdivisions=40), n).astype(np.float64)
    assert _rel_rmse(ref.irradiance, g40) < 3 * _rel_rmse(g20, g40)
    assert ref.accuracy_rel_rmse <= TARGET_ACCURACY


def test_rotation_is_applied_to_the_normals():
    """E_R(n) with to_world R equals E_I(R^T n): the envmap's frame, not a copy of the bitmap."""
    env = synthetic.sun_disc(height=32)
    rot = _skew()
    n = _normals(500, seed=3)
    a = exact_irradiance(env.with_rotation(rot), n)
    b = exact_irradiance(env, n @ rot)
    assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


# ------------------------------------------------------------ convexity


@pytest.mark.parametrize("scene, eligible", [
    ("sphere", True), ("pokeball", True), ("cube", True),
    ("sphere-mesh", False),  # convex, but smooth normals 2 deg off its facets
    ("torus-knot", False), ("blob", False), ("donut", False),
])
def test_convexity_proof(scene, eligible):
    reason = convex_reason(load_scene(scene))
    assert (reason is not None) == eligible, reason


def test_a_dented_cube_is_not_convex_and_smooth_normals_are_refused():
    cube = meshes.cube(2.0)
    assert convex_reason(cube) is not None
    v = np.array(cube.vertices)
    corner = np.all(np.isclose(v, 1.0), axis=1)  # every copy of the (1, 1, 1) corner
    assert corner.sum() == 3
    v[corner] *= 0.8  # pushed in: a dent
    dented = meshes.TriangleMesh(v, cube.faces, cube.normals, cube.uv)
    assert meshes.convexity_margin(dented) > meshes.CONVEX_TOLERANCE
    assert convex_reason(dented) is None
    # same geometry, normals tilted 1 degree: the facet's horizon blocks shading-hemisphere rays
    tilt = rotation_matrix((1.0, 0.0, 0.0), 1.0)
    tilted = meshes.TriangleMesh(cube.vertices, cube.faces, np.asarray(cube.normals) @ tilt.T, cube.uv)
    assert convex_reason(tilted) is None


# ------------------------------------------------------------ speed paths and the stated accuracy


def test_result_does_not_depend_on_the_order_of_the_normals():
    """The kernel's lanes run in locality order (a permutation), scattered back to the caller's order."""
    env = synthetic.sun_disc(height=32)
    n = _normals(600, seed=5)
    perm = np.random.default_rng(0).permutation(len(n))
    a = exact_irradiance(env, n)
    b = exact_irradiance(env, n[perm])
    assert np.allclose(b, a[perm], rtol=1e-13, atol=1e-13 * np.abs(a).max())
    order = locality_order(n)
    assert np.array_equal(np.sort(order), np.arange(len(n)))


@pytest.mark.parametrize("envmap", ["city", "studio"])
def test_stated_accuracy_bounds_the_true_error_of_a_sphere_image(variant, envmap):
    """The adaptive rule's stated accuracy (4x the n vs 2n difference on a pixel subset) is at least
    its true error, measured against 8 Gauss points on every pixel, and meets the target."""
    spec = load_scene("sphere").with_resolution(RES)
    gbuffer = build_gbuffer(build_assets(spec), subpixel=SUBPIXEL)
    env = spec.light(load_environment(envmap))
    ref = reference_image(gbuffer, env)
    assert ref.accuracy_rel_rmse <= TARGET_ACCURACY
    fine = exact_irradiance(env, gbuffer.normals.reshape(-1, 3), nodes=8)
    pixels = (gbuffer.albedo.astype(np.float64) * fine.reshape(ref.irradiance.shape)).mean(axis=1) / math.pi
    true = _rel_rmse(ref.pixels, pixels)
    assert 0 < true <= ref.accuracy_rel_rmse, (true, ref.accuracy_rel_rmse, ref.method)


def test_bright_rows_get_more_theta_cells_and_the_stated_accuracy_holds_at_random_normals():
    """band_subdivisions refines only the bands of a sun's rows; the refined rule is more accurate
    than the uniform one at the same nodes (both against 12 points on the refined cells), and the
    stated accuracy (4x the 2 vs 4 difference on the check subset) bounds its true error."""
    from harness.render.reference import band_subdivisions

    env = load_environment("city")  # 1024 x 512, a small sun (peak ~3.4e4)
    sub = band_subdivisions(env.bitmap)
    assert sub.shape == (env.height - 1,) and sub.min() == 1 and sub.max() > 1
    assert (sub > 1).sum() < 0.05 * sub.size  # a few bands only
    n = _normals(4096, seed=7)
    fine = exact_irradiance(env, n, nodes=12, subdivisions=sub)
    uniform = _rel_rmse(exact_irradiance(env, n, nodes=2, subdivisions=1), fine)
    ref = reference_irradiance(env, n)
    true = _rel_rmse(ref.irradiance, fine)
    assert ref.nodes == 2 and true < 0.1 * uniform  # measured 1.6e-6 uniform, 2e-8 refined (16384 normals)
    assert 0 < true <= ref.accuracy_rel_rmse <= TARGET_ACCURACY, (true, ref.accuracy_rel_rmse)


def test_per_band_cells_equal_to_a_uniform_count_give_the_uniform_rule():
    env = synthetic.sun_disc(height=32)
    n = _normals(300, seed=8)
    a = exact_irradiance(env, n, subdivisions=3)
    b = exact_irradiance(env, n, subdivisions=np.full(env.height - 1, 3))
    assert np.allclose(a, b, rtol=1e-13, atol=1e-13 * np.abs(a).max())


def test_same_bytes_on_one_and_two_threads_with_the_segments_split_over_lanes():
    """Each normal's theta segments run on several lanes (reference._lane_parts), summed in fixed order."""
    import drjit as dr

    from harness.render import reference

    env = synthetic.sun_disc(height=64)
    n = _normals(2000, seed=9)
    assert reference._lane_parts(len(n)) > 1
    before = dr.thread_count()
    try:
        out = []
        for threads in (1, 2):
            dr.set_thread_count(threads)
            reference._IRRADIANCE.clear()
            out.append(exact_irradiance(env, n))
    finally:
        dr.set_thread_count(before)
    assert np.array_equal(out[0], out[1])
    whole = exact_irradiance(env, n[:1])  # 1 normal: 64 parts; the same value as in the batch
    assert np.allclose(whole, out[0][:1], rtol=1e-13)


def test_maps_of_one_size_share_one_compiled_kernel():
    """Another map of the same size (other theta cells, other tables) replays the compiled kernel.

    The cell count and the numpy inputs' alignment once entered the kernel:
    every bundled map compiled its own (0.3-0.8 s each, cold).
    """
    import drjit as dr

    sun = synthetic.sun_disc(height=32)
    sky = synthetic.gradient_sky(height=32)
    assert band_subdivisions(sun.bitmap).sum() != band_subdivisions(sky.bitmap).sum()
    n = _normals(50, seed=11)
    exact_irradiance(sun, n)
    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        exact_irradiance(sky, n)
        launched = [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)
    assert launched and all(k["cache_hit"] for k in launched)
