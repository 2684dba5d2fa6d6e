"""Precomputed radiance transfer (harness.render.prt) against exact SH and against Mitsuba.

Statistics: a PRT estimate carries its own Monte Carlo noise, measured from the
two independent halves of its rays (``Transfer.noise_variance``, unbiased for
the variance of a shaded pixel). Against a reference r,
``E mean (x - r)^2 = bias^2 + var_PRT (+ var_GT, removed by the GT's own
debiasing)``, so an unbiased estimator leaves ``excess = mse - var_PRT``
consistent with zero; tests use its z-score with the standard errors of both
terms (pixels independent: each has its own random shifts).
"""

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

from harness.conventions import n_coefficients, rotation_matrix
from harness.envmap import load_environment, synthetic
from harness.errors import UserError
from harness.projection import project
from harness.render import GroundTruthSettings, build_gbuffer, render_ground_truth
from harness.render.prt import (
    PRTSettings,
    TransferCache,
    cache_key,
    interreflected_transfer,
    matching_max_depth,
    prt_transfer,
    shadowed_transfer,
    transfer_inputs,
)
from harness.render.transfer import Transfer, unshadowed_transfer
from harness.scene import build_assets, load_scene
from harness.sh.rotation import rotate_coefficients

Z_LIMIT = 4.0  # two-sided, ~6e-5 false alarms per check: no flaky failures over the suite's few dozen z-tests
RAYS = 64  # paths per G-buffer sample in the quick tests: PRT noise ~2-4 % of the signal at 32^2
GT_SPP = 1024


def excess_z(reference, estimate, reference_variance, prt_variance) -> tuple[float, float]:
    """(z, excess) of mean((x - r)^2 - var_r - var_PRT) over pixels; channels averaged per pixel."""
    per_pixel = ((estimate - reference) ** 2 - reference_variance - prt_variance).mean(axis=1)
    n = per_pixel.shape[0]
    return float(per_pixel.mean() / (per_pixel.std(ddof=1) / math.sqrt(n))), float(per_pixel.mean())


def judged(gt, gbuffer):
    mask = gt.mask & gbuffer.mask
    return mask, np.flatnonzero(mask.ravel()[gbuffer.pixel_index])


def debiased(gt, gbuffer, image_pixels) -> tuple[float, float]:
    """(rel_rmse_debiased, stderr of the debiased MSE relative to mean y^2) of shaded pixels (M, 3)."""
    from harness.metrics import error_statistics

    mask, index = judged(gt, gbuffer)
    s = error_statistics(gt.image[mask], image_pixels[index], gt.variance[mask])
    return s.rel_rmse_debiased, s.mse_debiased_stderr


# ----------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def sphere(variant):
    assets = build_assets(load_scene("sphere").with_resolution(32))
    return assets, build_gbuffer(assets, subpixel=2)


@pytest.fixture(scope="module")
def knot(variant):
    """torus-knot at 32^2 with 3 x 3 sub-samples (the GT's box filter resolved), transfers at degree 8."""
    assets = build_assets(load_scene("torus-knot").with_resolution(32))
    gbuffer = build_gbuffer(assets, subpixel=3)
    return {"assets": assets, "gbuffer": gbuffer,
            "unshadowed": unshadowed_transfer(gbuffer, 8),
            "shadowed": shadowed_transfer(assets, gbuffer, 8, rays=RAYS, cache=False),
            "interreflected": interreflected_transfer(assets, gbuffer, 8, rays=RAYS, cache=False)}


@pytest.fixture(scope="module")
def band_limited_light():
    """Lighting exactly of degree 4, so SH truncation is no error: PRT must equal path tracing."""
    env, _ = synthetic.band_limited(4, seed=3, height=64)
    return env, project(env, 4).values


# --------------------------------------------------------------- convex case
def test_shadowed_transfer_on_a_convex_sphere_equals_unshadowed_sh(sphere):
    """No ray of a convex shape is blocked: the MC transfer is the exact Ahat_l Y(n) rho/pi up to its noise."""
    assets, gbuffer = sphere
    c = project(load_environment("city"), 8).values
    exact = unshadowed_transfer(gbuffer, 8)
    shadowed = shadowed_transfer(assets, gbuffer, 8, rays=RAYS, cache=False)
    var = shadowed.noise_variance(c)
    z, excess = excess_z(exact.shade(c), shadowed.shade(c), 0.0, var)
    assert abs(z) < Z_LIMIT, (z, excess)
    # the noise estimate is honest: the observed squared error is the estimated variance
    ratio = ((shadowed.shade(c) - exact.shade(c)) ** 2).mean() / var.mean()
    assert abs(ratio - 1) < Z_LIMIT * math.sqrt(2 / gbuffer.n_covered), ratio
    # cosine-weighted directions integrate the constant Y_00 exactly: T_00 = rho Y_00, no noise at all
    np.testing.assert_allclose(shadowed.matrix[:, :, 0], exact.matrix[:, :, 0], rtol=1e-5)
    assert np.abs(shadowed.difference[:, :, 0]).max() < 1e-6


def test_interreflection_on_a_convex_sphere_adds_nothing(sphere):
    assets, gbuffer = sphere
    shadowed = shadowed_transfer(assets, gbuffer, 4, rays=8, cache=False)
    inter = interreflected_transfer(assets, gbuffer, 4, rays=8, cache=False)
    # same first directions (same random streams), no hit: identical transfers
    np.testing.assert_array_equal(inter.matrix, shadowed.matrix)
    assert inter.kind == "interreflected" and shadowed.kind == "shadowed"


# ----------------------------------------------------------- against Mitsuba
@pytest.mark.parametrize("transport,max_depth", [("shadowed", 2), ("interreflected", -1)])
def test_prt_equals_path_tracing_under_band_limited_light(knot, band_limited_light, transport, max_depth):
    """With degree-4 light, PRT at degree 4 is exact: Mitsuba's max_depth GT differs only by noise.

    This is what makes the comparison mean something: the transfer (visibility, offsets, one-sided
    BSDF, bounces, Russian roulette) is Mitsuba's own light transport, SH-projected.
    """
    env, c = band_limited_light
    g = knot["gbuffer"]
    gt = render_ground_truth(knot["assets"], env, GroundTruthSettings(spp=GT_SPP, max_depth=max_depth))
    mask, index = judged(gt, g)
    prt = knot[transport]
    z, excess = excess_z(gt.image[mask], prt.shade(c)[index], gt.variance[mask], prt.noise_variance(c)[index])
    assert abs(z) < Z_LIMIT, (transport, z, excess)
    # while the other models are far off against this GT
    other = "unshadowed" if transport == "shadowed" else "shadowed"
    z_other, _ = excess_z(gt.image[mask], knot[other].shade(c)[index], gt.variance[mask], 0.0)
    assert z_other > 2 * Z_LIMIT


def test_shadowed_prt_beats_unshadowed_sh_against_max_depth_2(knot):
    env = load_environment("city")
    c = project(env, 8).values
    gt = render_ground_truth(knot["assets"], env, GroundTruthSettings(spp=GT_SPP, max_depth=2))
    for degree in (2, 4, 8):
        k = n_coefficients(degree)
        unshadowed, _ = debiased(gt, knot["gbuffer"], knot["unshadowed"].shade(c[:k]))
        shadowed, _ = debiased(gt, knot["gbuffer"], knot["shadowed"].shade(c[:k]))
        assert shadowed < 0.7 * unshadowed, (degree, shadowed, unshadowed)


def test_interreflected_prt_beats_shadowed_against_max_depth_unlimited(knot):
    env = load_environment("studio")
    c = project(env, 8).values
    gt = render_ground_truth(knot["assets"], env, GroundTruthSettings(spp=GT_SPP, max_depth=-1))
    for degree in (2, 4, 8):
        k = n_coefficients(degree)
        shadowed, _ = debiased(gt, knot["gbuffer"], knot["shadowed"].shade(c[:k]))
        inter, _ = debiased(gt, knot["gbuffer"], knot["interreflected"].shade(c[:k]))
        assert inter < 0.8 * shadowed, (degree, inter, shadowed)


def test_prt_lighting_rotates_without_recomputing_transfer(knot, band_limited_light):
    """GT of the envmap with to_world rotated vs the same transfer shaded with rotated coefficients."""
    env, c = band_limited_light
    R = rotation_matrix([0.4, 1.0, -0.3], 75)
    g = knot["gbuffer"]
    gt = render_ground_truth(knot["assets"], env.with_rotation(R @ env.to_world),
                             GroundTruthSettings(spp=GT_SPP, max_depth=2))
    mask, index = judged(gt, g)
    prt = knot["shadowed"]
    shaded = prt.shade(c, rotation=R)
    np.testing.assert_allclose(shaded, prt.shade(rotate_coefficients(c, R)), rtol=1e-5, atol=1e-6)
    z, excess = excess_z(gt.image[mask], shaded[index], gt.variance[mask], prt.noise_variance(c, rotation=R)[index])
    assert abs(z) < Z_LIMIT, (z, excess)
    z_unrotated, _ = excess_z(gt.image[mask], prt.shade(c)[index], gt.variance[mask], 0.0)
    assert z_unrotated > 2 * Z_LIMIT


# -------------------------------------------------------------------- cache
def test_transfer_cache_hit_is_identical(tmp_path, sphere):
    assets, gbuffer = sphere
    cache = TransferCache(tmp_path)
    first = shadowed_transfer(assets, gbuffer, 2, rays=4, cache=cache)
    second = shadowed_transfer(assets, gbuffer, 2, rays=4, cache=cache)
    assert not first.provenance["cache_hit"] and second.provenance["cache_hit"]
    np.testing.assert_array_equal(first.matrix, second.matrix)
    np.testing.assert_array_equal(first.difference, second.difference)
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert files == [cache.path(first.provenance["key"])]  # atomic: no temporary file left


def test_every_transfer_input_changes_the_key(sphere):
    from harness.scene import build_assets as build

    assets, gbuffer = sphere
    base = PRTSettings(rays=4)

    def key(assets=assets, subpixel=2, degree=2, settings=base, variant="llvm_ad_rgb"):
        return cache_key(transfer_inputs(assets, subpixel, degree, settings, variant))

    spec = assets.spec
    keys = {
        "base": key(),
        "rays": key(settings=replace(base, rays=6)),
        "seed": key(settings=replace(base, seed=1)),
        "bounces": key(settings=replace(base, bounces=-1)),
        "bounces 2": key(settings=replace(base, bounces=2)),
        "degree": key(degree=3),
        "subpixel": key(subpixel=1),
        "variant": key(variant="cuda_ad_rgb"),
        "resolution": key(assets=build(spec.with_resolution(33))),
        "scene": key(assets=build(load_scene("torus-knot").with_resolution(32))),
        "albedo": key(assets=build(replace(spec, albedo=replace(spec.albedo, value=(0.5, 0.5, 0.5))))),
    }
    assert len(set(keys.values())) == len(keys), keys
    assert key(assets=build(replace(spec, name="renamed", description="x"))) == keys["base"]


@pytest.mark.parametrize("damage", ["truncate", "empty"])
def test_damaged_transfer_file_is_recomputed(tmp_path, sphere, damage):
    assets, gbuffer = sphere
    cache = TransferCache(tmp_path)
    first = shadowed_transfer(assets, gbuffer, 2, rays=4, cache=cache)
    path = cache.path(first.provenance["key"])
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if damage == "truncate" else b"")
    with pytest.warns(RuntimeWarning, match="transfer cache file .* unreadable"):
        again = shadowed_transfer(assets, gbuffer, 2, rays=4, cache=cache)
    assert not again.provenance["cache_hit"]
    np.testing.assert_array_equal(again.matrix, first.matrix)  # deterministic
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert shadowed_transfer(assets, gbuffer, 2, rays=4, cache=cache).provenance["cache_hit"]


def test_transfer_is_cached_by_default_under_the_cache_dir(sphere, monkeypatch, tmp_path):
    from harness.render.prt import default_transfer_cache_dir

    monkeypatch.setenv("SHBENCH_CACHE_DIR", str(tmp_path))
    assert default_transfer_cache_dir() == tmp_path / "transfer"
    assets, gbuffer = sphere
    t = shadowed_transfer(assets, gbuffer, 1, rays=2)
    assert TransferCache().path(t.provenance["key"]).is_file()


# --------------------------------------------------------------- validation
@pytest.mark.parametrize("kwargs,message", [
    ({"rays": 3}, "rays must be an even integer"),
    ({"rays": 0}, "rays must be an even integer"),
    ({"bounces": -2}, "bounces must be -1"),
    ({"seed": -1}, "seed must be an integer"),
    ({"variant": "gpu"}, "variant must be one of"),
])
def test_prt_settings_are_validated(kwargs, message):
    with pytest.raises(UserError, match=message):
        PRTSettings(**kwargs)


def test_interreflected_needs_bounces(sphere):
    assets, gbuffer = sphere
    with pytest.raises(UserError, match="bounces >= 1 or -1"):
        interreflected_transfer(assets, gbuffer, 2, bounces=0)


def test_gbuffer_of_another_camera_is_refused(sphere):
    assets, _ = sphere
    other = build_gbuffer(build_assets(load_scene("sphere").with_resolution(16)))
    with pytest.raises(ValueError, match="16x16 but the scene's film is 32x32"):
        prt_transfer(assets, other, 2, PRTSettings(rays=2), cache=False)


def test_matching_max_depth():
    assert matching_max_depth(0) == 2 and matching_max_depth(3) == 5 and matching_max_depth(-1) == -1
    assert PRTSettings(bounces=0).kind == "shadowed" and PRTSettings(bounces=-1).kind == "interreflected"


def test_transfer_shades_batches_and_truncates(rng):
    m = rng.normal(size=(3, 5, 9)).astype(np.float32)
    t = Transfer(m, "shadowed", difference=np.zeros_like(m))
    c = rng.normal(size=(4, 3, 7))
    batch = t.shade(c)
    assert batch.shape == (5, 3, 7)
    np.testing.assert_allclose(batch[:, :, 2], t.shade(c[:, :, 2]), rtol=1e-6)
    np.testing.assert_allclose(t.shade(c[:, :, 0])[:, 1], m[1, :, :4] @ c[:, 1, 0], rtol=1e-5)
    assert t.noise_variance(c).shape == (5, 3, 7) and not t.noise_variance(c).any()
    assert Transfer(m).noise_variance(c) is None
    with pytest.raises(ValueError, match="degree 2, coefficients degree 3"):
        t.shade(np.zeros((16, 3)))
    with pytest.raises(ValueError, match="kind must be one of"):
        Transfer(m, "ambient")


def test_path_weights_sum_per_sample_like_a_dense_product():
    """The sparse (3n, E) path-to-sample matrix: its product with the escape basis is each sample's weighted sum."""
    from harness.render.prt import _owner_sums

    rng = np.random.default_rng(4)
    n, count, k = 7, 200, 9
    owner = np.sort(rng.integers(0, n, count))
    owner[owner == 3] = 2  # a sample without escaped paths
    weight = rng.random((count, 3)).astype(np.float32)
    basis = rng.standard_normal((k, count)).astype(np.float32)
    got = (_owner_sums(owner, weight, n) @ basis.T).reshape(3, n, k)
    want = np.zeros((3, n, k))
    for e in range(count):
        want[:, owner[e], :] += weight[e][:, None] * basis[:, e][None, :]
    assert np.allclose(got, want, rtol=1e-5, atol=1e-5)
    assert not got[:, 3].any()
    with pytest.raises(AssertionError):
        _owner_sums(owner[::-1].copy(), weight, n)
