"""Ground truth end to end: conventions, SH accuracy, wrong conventions caught, the cache.

The accuracy checks compare an estimate with a Mitsuba reference rendered as
two independent halves; the per-pixel noise variance of the reference is
measured from them (``(A - B)^2 / 4``), and an estimate *agrees* when its
noise-debiased MSE is within ``Z_LIMIT`` standard errors of zero. No
tolerance here is a bare number of the error itself: every threshold is a
multiple of the measured standard error or of the measured noise floor.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from harness.envmap import load_environment
from harness.envmap.environment import Environment
from harness.envmap.synthetic import band_limited, constant
from harness.metrics import compare_to_ground_truth
from harness.projection import project
from harness.render import (
    GroundTruthCache,
    GroundTruthSettings,
    Quadrature,
    build_gbuffer,
    cache_key,
    ground_truth_inputs,
    render_bruteforce,
    render_ground_truth,
    shade_sh,
    texel_quadrature,
)
from harness.scene import build_assets, load_scene, rotation_matrix

# Two-sided z-test at 3 standard errors (false alarm ~0.3 % per check).
Z_LIMIT = 3.0
# 32^2 pixels x 1024 spp keeps each GT under a second on 2 cores; the GT noise
# floor is then ~0.4 % (city) to ~0.6 % (studio) relative RMS.
RES = 32
SPP = 1024
# The GT averages each pixel's square (box filter); a G-buffer at pixel centres
# misses the curvature of E over the pixel, measured as z ~ +1.4 at 64^2 and
# 1024 spp (4e-4 relative). A 2 x 2 grid removes it (z shifts by < 0.05 more
# with 3 x 3).
SUBPIXEL = 2


def _check(gt, estimate, mask, tmp_path=None, label="estimate"):
    """Metrics and whether ``estimate`` agrees with ``gt`` within its measured noise."""
    m = compare_to_ground_truth(gt, estimate, mask, perceptual=False)
    agrees = abs(m.debiased_z) < Z_LIMIT
    if not agrees and tmp_path is not None:
        from harness.render.output import write_exr

        write_exr(tmp_path / f"{label}_error.exr", np.where(mask[..., None], estimate - gt.image, 0))
    return agrees, m


def _describe(m) -> str:
    return (f"z={m.debiased_z:.2f}, rel_rmse_debiased={m.rel_rmse_debiased:.5f}, "
            f"noise floor={m.gt_noise_rel_rmse:.5f}")


@pytest.fixture(scope="module")
def sphere(variant):
    """(spec, assets, G-buffer) of the analytic sphere at RES^2."""
    spec = load_scene("sphere").with_resolution(RES)
    assets = build_assets(spec)
    return spec, assets, build_gbuffer(assets, subpixel=SUBPIXEL)


def _gt(assets, env, **settings):
    return render_ground_truth(assets, env, GroundTruthSettings(spp=SPP, variant="llvm_ad_rgb", **settings),
                               cache=False)


@pytest.fixture(scope="module")
def city():
    return load_environment("city")


def _downsampled(env: Environment, factor: int) -> Environment:
    """A coarser map (block means of the texels): a new, equally valid lighting."""
    b = env.bitmap.astype(np.float64)
    h, w = env.height // factor, env.width // factor
    small = b[: h * factor, : w * factor].reshape(h, factor, w, factor, 3).mean(axis=(1, 3))
    return Environment(small.astype(np.float32), env.to_world, f"{env.name}/{factor}", env.source)


# ------------------------------------------------------------ conventions end to end


@pytest.mark.parametrize("envmap, rotation", [
    ("city", None),  # small sun, peak 3.4e4
    ("studio", None),  # soft area lights
    ("city", ((1.0, 2.0, 0.5), 70.0)),  # rotated about a skew axis
])
def test_bruteforce_matches_path_tracing_on_convex_sphere(sphere, tmp_path, envmap, rotation):
    """Brute-force quadrature (no SH) = Mitsuba within the GT noise floor.

    Checks the envmap mapping, the texel solid angles, the rotation and the
    Lambert 1/pi end to end: Mitsuba's own emitter versus our quadrature.
    """
    spec, assets, gb = sphere
    if rotation is not None:
        spec = spec.with_environment_rotation(*rotation)
    env = spec.light(load_environment(envmap))
    gt = _gt(assets, env)
    agrees, m = _check(gt, render_bruteforce(gb, env), gt.mask & gb.mask, tmp_path, "bruteforce")
    assert agrees, f"brute force vs Mitsuba on {envmap} (rotation {rotation}): {_describe(m)}"
    assert m.rel_rmse < 2.0 * m.gt_noise_rel_rmse


def test_max_depth_does_not_matter_on_a_convex_sphere(sphere, city):
    """max_depth 2 and -1 agree on a convex shape: two independent renders (other seeds),
    compared with the sum of both measured variances."""
    from harness.metrics import compute_metrics

    _, assets, gb = sphere
    direct = _gt(assets, city, max_depth=2, seed=0)
    full = _gt(assets, city, max_depth=-1, seed=1)
    mask = direct.mask & full.mask
    m = compute_metrics(direct.image, full.image, mask, direct.variance + full.variance, perceptual=False)
    assert abs(m.debiased_z) < Z_LIMIT, _describe(m)


def test_sh_at_band_limit_matches_path_tracing(sphere, tmp_path):
    """A map that is a degree-L SH function is shaded exactly by SH of degree >= L.

    L = 4, because odd bands l > 1 vanish from irradiance (Ahat_3 = 0): a
    degree-3 map would make degree 2 exact too and the check would have no
    power. Dropping band 4 (degree 3) is detected (measured z ~ 22).
    """
    spec, assets, gb = sphere
    degree = 4
    env, _ = band_limited(degree, seed=7, height=64)
    gt = _gt(assets, env)
    mask = gt.mask & gb.mask
    coefficients = project(env, degree + 2)
    for d in (degree, degree + 2):
        agrees, m = _check(gt, shade_sh(gb, coefficients.truncated(d)), mask, tmp_path, f"sh{d}")
        assert agrees, f"SH degree {d} on a degree-{degree} map: {_describe(m)}"
    agrees, m = _check(gt, shade_sh(gb, coefficients.truncated(degree - 1)), mask)
    assert not agrees and m.debiased_z > Z_LIMIT, f"degree {degree - 1} not caught: {_describe(m)}"


@pytest.mark.parametrize("envmap", ["city", "forest"])
def test_sh_error_falls_from_degree_0_to_2(sphere, envmap):
    spec, assets, gb = sphere
    env = load_environment(envmap)
    gt = _gt(assets, env)
    mask = gt.mask & gb.mask
    c = project(env, 2)
    m0 = compare_to_ground_truth(gt, shade_sh(gb, c.truncated(0)), mask, perceptual=False)
    m2 = compare_to_ground_truth(gt, shade_sh(gb, c), mask, perceptual=False)
    # both errors are real, not noise ...
    assert m0.debiased_z > Z_LIMIT and m2.debiased_z > Z_LIMIT
    # ... and degree 2 is at least 3x better (debiased, so noise does not flatter it)
    assert m0.rel_rmse_debiased >= 3.0 * m2.rel_rmse_debiased, (m0.rel_rmse_debiased, m2.rel_rmse_debiased)


# ------------------------------------------------------------ wrong conventions are caught


def test_wrong_conventions_fail_the_same_check(sphere, city, tmp_path):
    """Mirrored phi, a missing 1/pi and (j + 0.5)/H rows each fail the check the right one passes."""
    spec, assets, gb = sphere
    gt = _gt(assets, city)
    mask = gt.mask & gb.mask
    q = texel_quadrature(city)
    right = render_bruteforce(gb, city, quadrature=q)
    assert _check(gt, right, mask)[0]

    # phi mirrored: u = atan2(-x, -z), i.e. local x negated (to_world is the identity here)
    assert np.allclose(city.to_world, np.eye(3))
    mirrored = Quadrature(q.directions * np.float32([-1, 1, 1]), q.weighted_radiance, "mirrored")
    agrees, m = _check(gt, render_bruteforce(gb, city, quadrature=mirrored), mask)
    assert not agrees, f"mirrored phi not caught: {_describe(m)}"

    # Lambert's 1/pi forgotten: radiance = albedo * E
    agrees, m = _check(gt, np.pi * right, mask)
    assert not agrees, f"missing 1/pi not caught: {_describe(m)}"


def test_texel_centre_rows_are_caught(sphere, city):
    """Rows at v = (j + 0.5)/H with sin-theta weights, the usual lat-long assumption.

    On a 1024 x 512 map the shift is a few arc-minutes; on a 64 x 32 map
    (which Mitsuba renders just as well) it is 1.4 % of the integral.
    """
    spec, assets, gb = sphere
    env = _downsampled(city, 16)
    gt = _gt(assets, env)
    mask = gt.mask & gb.mask
    assert _check(gt, render_bruteforce(gb, env), mask)[0]

    def centre_rows(height, width):
        v = (np.arange(height) + 0.5) / height
        return v, np.sin(np.pi * v) * (np.pi / height) * (2 * np.pi / width)

    wrong = texel_quadrature(env, rows=centre_rows)
    agrees, m = _check(gt, render_bruteforce(gb, env, quadrature=wrong), mask)
    assert not agrees, f"(j + 0.5)/H rows not caught: {_describe(m)}"


def test_condon_shortley_phase_is_caught(sphere):
    """SH coefficients with the Condon-Shortley sign (odd m negated) fail the band-limit check."""
    spec, assets, gb = sphere
    env, _ = band_limited(2, seed=3, height=64)
    gt = _gt(assets, env)
    c = project(env, 2).values.copy()
    odd_m = [l * (l + 1) + m for l in range(3) for m in range(-l, l + 1) if m % 2]
    c[odd_m] *= -1
    agrees, m = _check(gt, shade_sh(gb, c), gt.mask & gb.mask)
    assert not agrees, _describe(m)


def test_quadrature_rules_agree(city):
    """On a 256 x 128 map, 2 x 2 Gauss-Legendre points change the texel rule's irradiance by
    < 1e-3 relative (the O(Delta^2) rule error), and the Dr.Jit sum equals a float64 one."""
    from harness.render import bruteforce_irradiance

    small = _downsampled(city, 4)
    rng = np.random.default_rng(0)
    n = rng.normal(size=(64, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    e0 = bruteforce_irradiance(texel_quadrature(small, subdivisions=0), n)
    e2 = bruteforce_irradiance(texel_quadrature(small, subdivisions=2), n)
    np.testing.assert_allclose(texel_quadrature(small, subdivisions=2).integral(), small.integral(), rtol=1e-6)
    # float64 reference of the texel rule
    q = texel_quadrature(small, subdivisions=0)
    ref = np.maximum(n @ q.directions.T.astype(np.float64), 0) @ q.weighted_radiance.astype(np.float64)
    np.testing.assert_allclose(e0, ref, rtol=1e-5)
    assert np.sqrt(np.mean((e0 - e2) ** 2) / np.mean(e2 ** 2)) < 1e-3


# ------------------------------------------------------------ noise floor


def test_noise_floor_is_measured_and_scales_with_spp(sphere, city):
    """sigma^2 from the halves predicts the error of one half against the other GT."""
    _, assets, gb = sphere
    a = _gt(assets, city, seed=0)
    b = _gt(assets, city, seed=1)
    mask = a.mask & b.mask
    # b's image is an estimate independent of a's noise but with its own, equal variance:
    # E||b - a||^2 = sigma_a^2 + sigma_b^2, i.e. debiased MSE ~ mean sigma_b^2
    m = compare_to_ground_truth(a, b.image, mask, perceptual=False)
    expected = float(b.variance[mask].mean())
    assert abs(m.mse_debiased - expected) < Z_LIMIT * m.mse_debiased_stderr + 0.2 * expected
    # 4x the spp halves the floor (within 25 %: the floor itself is estimated)
    hi = render_ground_truth(assets, city, GroundTruthSettings(spp=4 * SPP, variant="llvm_ad_rgb"), cache=False)
    ratio = (compare_to_ground_truth(a, a.image, mask, perceptual=False).gt_noise_rel_rmse
             / compare_to_ground_truth(hi, hi.image, mask, perceptual=False).gt_noise_rel_rmse)
    assert 1.5 < ratio < 2.5


# ------------------------------------------------------------ cache


@pytest.fixture
def tiny(variant):
    spec = load_scene("sphere").with_resolution(16)
    return spec, build_assets(spec), constant((0.5, 1.0, 2.0), 16, 32)


def test_cache_hit_returns_identical_pixels(tmp_path, tiny):
    _, assets, env = tiny
    cache = GroundTruthCache(tmp_path)
    settings = GroundTruthSettings(spp=8, variant="llvm_ad_rgb")
    first = render_ground_truth(assets, env, settings, cache=cache)
    second = render_ground_truth(assets, env, settings, cache=cache)
    assert not first.cache_hit and second.cache_hit
    assert second.key == first.key
    assert np.array_equal(first.halves, second.halves)
    assert second.render_seconds == pytest.approx(first.render_seconds)
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert files == [cache.path(first.key)]  # no temporary files left behind


def test_every_input_changes_the_key(tiny):
    spec, assets, env = tiny
    base = GroundTruthSettings(spp=8, variant="llvm_ad_rgb")

    def key(assets=assets, env=env, settings=base, variant="llvm_ad_rgb"):
        return cache_key(ground_truth_inputs(assets, env, settings, variant))

    bitmap = np.array(env.bitmap)
    bitmap[3, 5, 1] += 1e-3
    keys = {
        "base": key(),
        "spp": key(settings=replace(base, spp=10)),
        "sampler": key(settings=replace(base, sampler="stratified")),
        "seed": key(settings=replace(base, seed=1)),
        "max_depth": key(settings=replace(base, max_depth=-1)),
        "variant": key(variant="cuda_ad_rgb"),
        "bitmap": key(env=Environment(bitmap, env.to_world, env.name)),
        "rotation": key(env=env.with_rotation(rotation_matrix([0, 1, 0], 1.0))),
        "albedo": key(assets=build_assets(replace(spec, albedo=replace(spec.albedo, value=(0.5, 0.5, 0.5))))),
        "resolution": key(assets=build_assets(spec.with_resolution(17))),
        "fov": key(assets=build_assets(replace(spec, camera=replace(spec.camera, fov=30.0)))),
        "camera": key(assets=build_assets(replace(spec, camera=replace(spec.camera, origin=(0.0, 0.1, 4.0))))),
        "geometry": key(assets=build_assets(replace(spec, mesh=replace(
            spec.mesh, parameters=(("center", (0.0, 0.0, 0.0)), ("radius", 0.9)))))),
        "mesh type": key(assets=build_assets(load_scene("sphere-mesh").with_resolution(16))),
    }
    assert len(set(keys.values())) == len(keys), keys
    # labels are not inputs: renaming the map or the scene keeps the key
    assert key(env=Environment(env.bitmap, env.to_world, "renamed")) == keys["base"]
    assert key(assets=build_assets(replace(spec, name="other", description="x"))) == keys["base"]


@pytest.mark.parametrize("damage", ["truncate", "flip", "empty"])
def test_damaged_cache_file_is_detected_and_rerendered(tmp_path, tiny, damage):
    _, assets, env = tiny
    cache = GroundTruthCache(tmp_path)
    settings = GroundTruthSettings(spp=8, variant="llvm_ad_rgb")
    first = render_ground_truth(assets, env, settings, cache=cache)
    path = cache.path(first.key)
    data = path.read_bytes()
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "flip":
        # a bit flip inside the pixel payload (npz stores it uncompressed)
        pos = data.index(first.halves[0].tobytes()[:64]) + 128
        data = data[:pos] + bytes([data[pos] ^ 0x40]) + data[pos + 1:]
    else:
        data = b""
    path.write_bytes(data)
    with pytest.warns(RuntimeWarning, match="unreadable"):
        again = render_ground_truth(assets, env, settings, cache=cache)
    assert not again.cache_hit
    assert np.array_equal(again.halves, first.halves)  # rendering is deterministic
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert render_ground_truth(assets, env, settings, cache=cache).cache_hit  # repaired


def test_default_cache_dir_honours_environment(monkeypatch, tmp_path):
    from harness.render import default_cache_dir

    monkeypatch.setenv("SHBENCH_CACHE_DIR", str(tmp_path / "gt"))
    assert default_cache_dir() == tmp_path / "gt"
    monkeypatch.delenv("SHBENCH_CACHE_DIR")
    assert default_cache_dir() == __import__("pathlib").Path.home() / ".cache" / "shbench" / "gt"


@pytest.mark.parametrize("field, value, message", [
    ("spp", 7, "spp must be an even integer"),
    ("spp", 0, "spp must be an even integer"),
    ("sampler", "sobol", "GT sampler must be one of"),
    ("max_depth", 0, "max_depth must be -1"),
    ("variant", "gpu", "variant must be one of"),
])
def test_settings_are_validated(field, value, message):
    from harness.errors import UserError

    with pytest.raises(UserError, match=message):
        GroundTruthSettings(**{field: value})


# ------------------------------------------------------------ thorough (slow)


@pytest.mark.slow
@pytest.mark.parametrize("envmap", ["city", "courtyard", "forest", "studio", "sunset"])
def test_bruteforce_matches_path_tracing_thoroughly(variant, envmap, tmp_path):
    """64^2, 4096 spp, 3 x 3 sub-pixel G-buffer: 4x the resolving power of the quick check."""
    spec = load_scene("sphere").with_resolution(64)
    assets = build_assets(spec)
    gb = build_gbuffer(assets, subpixel=3)
    env = load_environment(envmap)
    gt = render_ground_truth(assets, env, GroundTruthSettings(spp=4096, variant="llvm_ad_rgb"), cache=False)
    agrees, m = _check(gt, render_bruteforce(gb, env), gt.mask & gb.mask, tmp_path, envmap)
    assert agrees, f"{envmap}: {_describe(m)}"


# ------------------------------------------------------------ progressive ground truth


def _settings(**kw):
    return GroundTruthSettings(variant="llvm_ad_rgb", **kw)


def test_resumed_stream_gives_the_bytes_of_one_go(tmp_path, tiny):
    """64 -> 256 spp through the cache renders only the two new batches and equals 256 spp in one go."""
    from harness.render import refine_ground_truth

    _, assets, env = tiny
    cache = GroundTruthCache(tmp_path)
    first = render_ground_truth(assets, env, _settings(spp=64), cache=cache)
    assert (first.batches, first.rendered_batches, first.settings.base_spp) == (1, 1, 64)
    more = refine_ground_truth(first, assets, env, spp=256, cache=cache)
    assert (more.settings.spp, more.batches, more.rendered_batches) == (256, 3, 2)
    assert more.key == first.key  # one stream, one file
    one_go = render_ground_truth(assets, env, _settings(spp=256, base_spp=64), cache=False)
    assert one_go.rendered_batches == 3
    assert np.array_equal(one_go.halves, more.halves)
    # asking again, or for less, renders nothing; the 64-spp GT is the first batch pair again
    again = render_ground_truth(assets, env, more.settings, cache=cache)
    assert again.cache_hit and again.rendered_batches == 0 and np.array_equal(again.halves, more.halves)
    low = render_ground_truth(assets, env, _settings(spp=64), cache=cache)
    assert low.cache_hit and np.array_equal(low.halves, first.halves)
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == [cache.path(first.key)]


def test_stream_key_ignores_spp_but_not_the_stream(tiny):
    _, assets, env = tiny

    def key(settings):
        return cache_key(ground_truth_inputs(assets, env, settings, "llvm_ad_rgb"))

    base = key(_settings(spp=64))
    assert key(_settings(spp=256, base_spp=64)) == base
    assert key(_settings(spp=64, target_noise=0.01, max_spp=1024)) == base
    assert key(_settings(spp=128)) != base  # another base: another stream
    assert key(_settings(spp=128, base_spp=64, seed=1)) != base


@pytest.mark.parametrize("sampler, noise_ratio", [
    # independent samples: batches of any size are one render of their total
    ("independent", (0.85, 1.18)),
    # multijitter stratifies within a batch only: a stream of 1/8, 1/8, 1/4, 1/2 of the
    # samples is noisier than one stratified render (measured 1.10-1.28x at 32^2, city)
    ("multijitter", (0.95, 1.45)),
])
def test_accumulated_halves_have_the_statistics_of_one_render(sphere, city, sampler, noise_ratio):
    """Mean: the progressive image is an unbiased estimate of the one-go GT's truth (z-test on the
    difference against both variances). Variance: its measured floor is that of one render of
    the same spp (independent sampler: within the floor estimates' ~6 % sampling error at 32^2)."""
    _, assets, _ = sphere
    prog = render_ground_truth(assets, city, _settings(spp=SPP, base_spp=SPP // 8, sampler=sampler, seed=3),
                               cache=False)
    one = render_ground_truth(assets, city, _settings(spp=SPP, sampler=sampler, seed=4), cache=False)
    assert prog.batches == 4 and one.batches == 1
    mask = prog.mask & one.mask
    m = compare_to_ground_truth(one, prog.image, mask, perceptual=False)
    # E||prog - one||^2 = var(prog) + var(one); the debiased MSE removes var(one)
    expected = float(prog.variance[mask].mean())
    assert abs(m.mse_debiased - expected) < Z_LIMIT * m.mse_debiased_stderr + 0.25 * expected, (m.mse_debiased,
                                                                                                expected)
    lo, hi = noise_ratio
    assert lo < prog.noise_floor / one.noise_floor < hi


def test_target_noise_is_reached_or_the_budget_reported(tiny):
    _, assets, env = tiny
    coarse = render_ground_truth(assets, env, _settings(spp=16), cache=False)
    target = coarse.noise_floor / 3  # needs ~9x the spp: 16 -> 256 (floor ~ spp^-1/2, 10 % margin)
    reached = render_ground_truth(assets, env, _settings(spp=16, target_noise=target, max_spp=4096), cache=False)
    assert reached.noise_floor <= target and not reached.budget_exhausted
    assert 128 <= reached.settings.spp <= 1024
    short = render_ground_truth(assets, env, _settings(spp=16, target_noise=target, max_spp=100), cache=False)
    assert short.budget_exhausted and short.settings.spp == 64  # the largest schedule spp within 100
    assert short.noise_floor > target


@pytest.mark.parametrize("kw, message", [
    ({"target_noise": -0.1}, "target_noise must be"),
    ({"target_noise": 1.5}, "target_noise must be"),
    ({"max_spp": 7}, "max_spp must be an even integer"),
    ({"spp": 64, "max_spp": 32}, "must be >= spp"),
    ({"spp": 96, "base_spp": 64}, "not on the batch schedule"),
])
def test_progressive_settings_are_validated(kw, message):
    from harness.errors import UserError

    with pytest.raises(UserError, match=message):
        GroundTruthSettings(**kw)


@pytest.mark.parametrize("height", [2, 4, 8, 16, 32])
def test_default_brute_force_of_a_tiny_constant_map_is_pi(variant, height):
    """Irradiance of a constant map is pi for every normal; the default rule resolves the cosine's kink on
    maps of a few rows too (2 x 2 points per cell were 52 % off at 4 x 2, 3.9 % at 8 x 4)."""
    from harness.render import bruteforce_irradiance
    from harness.render.bruteforce import texel_quadrature

    rng = np.random.default_rng(0)
    n = rng.normal(size=(64, 3))
    n = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)
    e = np.asarray(bruteforce_irradiance(texel_quadrature(constant(1.0, height=height)), n))
    np.testing.assert_allclose(e, np.pi, rtol=1e-3)
