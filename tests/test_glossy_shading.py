"""Glossy SH shading (zonal, dominant directions) and the engines' split-sum, harness.render.glossy_shading."""

import math

import numpy as np
import pytest
from conftest import random_directions

from harness.envmap.environment import Environment
from harness.materials.dfg import dfg_table
from harness.materials.lobes import ggx_lobe, ggx_zonal_coefficients
from harness.render import glossy_shading as gs
from harness.sh.basis import sh_basis
from harness.sh.convolution import clamped_cosine_coefficient

EPS32 = float(np.finfo(np.float32).eps)


def _shade(normals, outgoing, **kwargs) -> np.ndarray:
    from harness.sh.evaluate import eval_wide

    out = gs.shade_glossy_dr(normals, outgoing, **kwargs)
    eval_wide(out.x, out.y, out.z)
    return np.stack([np.asarray(out.x), np.asarray(out.y), np.asarray(out.z)], axis=-1).astype(np.float64)


def _geometry(rng, n):
    """Unit normals and outgoing directions in the upper hemisphere of each normal (float64, (n, 3))."""
    normals = random_directions(rng, n)
    outgoing = random_directions(rng, n)
    outgoing *= np.sign(np.einsum("nk,nk->n", normals, outgoing))[:, None]
    return normals, outgoing


def _reflect(normals, outgoing):
    return 2.0 * np.einsum("nk,nk->n", normals, outgoing)[:, None] * normals - outgoing


def _numpy_direction(method, alpha, normals, outgoing):
    """The lookup directions of the SH methods, written out from their published formulas."""
    r = _reflect(normals, outgoing)
    if method == "zonal":
        return r
    if method == "zonal-frostbite":  # lerp(N, R, (1 - a)(sqrt(1 - a) + a))
        s = (1 - alpha) * (math.sqrt(1 - alpha) + alpha)
        d = normals + s * (r - normals)
    else:  # mix(r, n, a^2)
        d = r + alpha**2 * (normals - r)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _numpy_zonal(method, alpha, normals, outgoing, coefficients):
    degree = int(math.isqrt(coefficients.shape[0])) - 1
    lam = ggx_zonal_coefficients(alpha, degree) if alpha > 0 else np.ones(degree + 1)
    scale = np.repeat(lam, 2 * np.arange(degree + 1) + 1)
    d = _numpy_direction(method, alpha, normals, outgoing)
    mu = np.einsum("nk,nk->n", normals, outgoing)
    albedo = dfg_table().albedo(mu, alpha) if alpha > 0 else np.ones_like(mu)
    return (sh_basis(d, degree) @ (coefficients * scale[:, None])) * albedo[:, None]


# ------------------------------------------------------------------ registry


def test_registry_names_and_errors():
    assert list(gs.GLOSSY_METHODS) == ["zonal", "zonal-frostbite", "zonal-filament", "split-sum"]
    assert {m.lighting for m in gs.GLOSSY_METHODS.values()} == {"sh", "prefiltered"}
    with pytest.raises(ValueError, match="unknown glossy method 'phong'.*zonal, zonal-frostbite"):
        gs.glossy_method("phong")
    with pytest.raises(TypeError, match="glossy method must be a string"):
        gs.glossy_method(3)


def test_inputs_are_validated(variant, rng):
    n, wo = _geometry(rng, 4)
    with pytest.raises(ValueError, match=r"alpha .* must be in \[0, 1\], got 1.5"):
        gs.shade_glossy_dr(n, wo, method="zonal", alpha=1.5, coefficients=np.zeros((4, 3)))
    with pytest.raises(ValueError, match="needs radiance SH coefficients"):
        gs.shade_glossy_dr(n, wo, method="zonal", alpha=0.3)
    with pytest.raises(ValueError, match="needs a PrefilteredEnvironment"):
        gs.shade_glossy_dr(n, wo, method="split-sum", alpha=0.3)
    env = Environment(np.ones((5, 8, 3), np.float32))
    with pytest.raises(ValueError, match="prefiltered map is for alpha 0.5"):
        gs.shade_glossy_dr(n, wo, method="split-sum", alpha=0.3, prefiltered=gs.prefilter_environment(env, 0.5))


@pytest.mark.parametrize("alpha, expected", [(0.0, 1.0), (1.0, 0.0), (0.36, 0.64 * 1.16)])
def test_frostbite_weight(alpha, expected):
    assert gs.GLOSSY_METHODS["zonal-frostbite"].direction_weight(alpha) == pytest.approx(expected)
    assert gs.GLOSSY_METHODS["zonal-filament"].direction_weight(alpha) == pytest.approx(1 - alpha**2)


# ------------------------------------------------------------------ SH methods


@pytest.mark.parametrize("method", ["zonal-frostbite", "zonal-filament"])
def test_alpha_one_is_lambertian_times_albedo(variant, rng, method):
    """At alpha = 1, D = 1/pi: the lobe D(h)(n.l) is the clamped cosine / pi, so Lambda_l = Ahat_l / pi, and
    both dominant directions are n. Hence glossy(n, wo) = A(n.wo, 1) * E(n) / pi = A(n.wo, 1) times the
    Lambertian shading of albedo 1, whatever the coefficients."""
    from harness.sh.evaluate import shade_lambertian

    np.testing.assert_allclose(ggx_zonal_coefficients(1.0, 8) * math.pi,
                               [clamped_cosine_coefficient(l) for l in range(9)], rtol=0, atol=1e-12)
    n, wo = _geometry(rng, 500)
    c = rng.normal(size=(81, 3))
    glossy = _shade(n, wo, method=method, alpha=1.0, coefficients=c)
    lambertian = np.asarray(shade_lambertian(n, c, np.ones(3)), dtype=np.float64)
    albedo = dfg_table().albedo(np.einsum("nk,nk->n", n, wo), 1.0)
    # float32 sums of 81 terms: a few eps of sum |c| (|Y| < 1)
    np.testing.assert_allclose(glossy, albedo[:, None] * lambertian, rtol=0, atol=16 * EPS32 * np.abs(c).sum(0).max())


@pytest.mark.parametrize("method", ["zonal", "zonal-frostbite", "zonal-filament"])
@pytest.mark.parametrize("alpha", [0.0, 0.05, 0.3, 0.8])
def test_sh_methods_against_numpy(variant, rng, method, alpha):
    n, wo = _geometry(rng, 300)
    c = rng.normal(size=(49, 3))
    expected = _numpy_zonal(method, alpha, n, wo, c)
    got = _shade(n, wo, method=method, alpha=alpha, coefficients=c)
    # float32 directions and sums: tens of eps of sum |c|; the DFG column's float32 rounding is below that
    np.testing.assert_allclose(got, expected, rtol=0, atol=64 * EPS32 * np.abs(c).sum(0).max())


def _lobe_average(radiance, r, alpha, n_theta=400, n_phi=256):
    """int L(l) K(r.l) dl / int K over the hemisphere about r, by product Gauss-Legendre (in theta, graded
    towards r) x uniform azimuth, for a smooth L (a band-limited map)."""
    x, w = np.polynomial.legendre.leggauss(n_theta)
    s = 0.5 * (x + 1)
    theta = 0.5 * math.pi * s**3  # clusters the nodes where the lobe peaks
    w_theta = 0.5 * w * 1.5 * math.pi * s**2 * np.sin(theta)
    phi = (np.arange(n_phi) + 0.5) * 2 * math.pi / n_phi
    r = r / np.linalg.norm(r)
    a = np.array([1.0, 0, 0]) if abs(r[0]) < 0.9 else np.array([0, 1.0, 0])
    t1 = np.cross(r, a)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(r, t1)
    st, ct = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    d = ct * r + st * (np.cos(phi)[None, :, None] * t1 + np.sin(phi)[None, :, None] * t2)
    k = ggx_lobe(theta, alpha)[:, None] * w_theta[:, None] * np.ones(n_phi)
    values = radiance(d.reshape(-1, 3)).reshape(n_theta, n_phi, -1)
    return np.einsum("tp,tpc->c", k, values) / k.sum()


@pytest.mark.parametrize("alpha", [0.2, 0.5, 1.0])
def test_zonal_is_the_lobe_average_of_a_band_limited_map(variant, rng, alpha):
    """On a band-limited map (degree 6) the zonal method at r is exact: Sum Lambda_l L_lm Y_lm(r) is the
    lobe average int L K / int K (Funk-Hecke), times A; checked against direct quadrature of the lobe."""
    from harness.envmap.synthetic import band_limited_coefficients

    c = band_limited_coefficients(6, seed=3)
    n, wo = _geometry(rng, 6)
    got = _shade(n, wo, method="zonal", alpha=alpha, coefficients=c)
    mu = np.einsum("nk,nk->n", n, wo)
    radiance = lambda d: sh_basis(d, 6) @ c  # noqa: E731
    expected = np.array([_lobe_average(radiance, r, alpha) for r in _reflect(n, wo)])
    expected *= dfg_table().albedo(mu, alpha)[:, None]
    # float32 kernel against a float64 quadrature converged to 1e-9 on this smooth integrand
    np.testing.assert_allclose(got, expected, rtol=0, atol=64 * EPS32 * np.abs(c).sum(0).max())


def test_normal_instead_of_reflection_vector_is_caught(variant, rng, monkeypatch):
    """The mutation 'look up at n instead of r' changes the zonal result far beyond the numpy check's
    tolerance (on a lighting with a dominant direction, alpha 0.3)."""
    n, wo = _geometry(rng, 400)
    c = np.zeros((16, 3))
    c[0] = 1.0
    c[2] = 0.8  # Y_1,0: brighter towards +Z
    expected = _numpy_zonal("zonal", 0.3, n, wo, c)
    tolerance = 64 * EPS32 * np.abs(c).sum(0).max()
    np.testing.assert_allclose(_shade(n, wo, method="zonal", alpha=0.3, coefficients=c), expected,
                               rtol=0, atol=tolerance)
    mutated = gs.GlossyMethod("zonal", "sh", lambda alpha: 0.0, "mutation: at n")
    monkeypatch.setitem(gs.GLOSSY_METHODS, "zonal", mutated)
    wrong = _shade(n, wo, method="zonal", alpha=0.3, coefficients=c)
    assert np.abs(wrong - expected).max() > 1e4 * tolerance


# ------------------------------------------------------------------ split-sum


def _brute_force_prefilter(env, alpha, directions, n=16):
    """Direct summation of L(l) K(r.l) over n x n Gauss points in every texel cell (L by Environment.eval)."""
    x, w = np.polynomial.legendre.leggauss(n)
    f, w = 0.5 * (x + 1), 0.5 * w
    dt, dp = math.pi / (env.height - 1), 2 * math.pi / env.width
    cells_t = (np.arange(env.height - 1)[:, None] + f) * dt
    theta, w_theta = cells_t.ravel(), ((dt * w)[None, :] * np.sin(cells_t)).ravel()
    phi, w_phi = ((np.arange(env.width)[:, None] + 0.5 + f) * dp).ravel(), np.tile(dp * w, env.width)
    from harness import conventions as cv

    t, p = np.meshgrid(theta, phi, indexing="ij")
    local = cv.uv_to_direction(p / (2 * math.pi), t / math.pi).reshape(-1, 3)
    radiance = env.eval(local @ env.to_world.T)
    weight = (w_theta[:, None] * w_phi[None, :]).ravel()
    out = []
    for r in directions:
        k = ggx_lobe(np.arccos(np.clip(local @ r, -1.0, 1.0)), alpha) * weight
        out.append(k @ radiance / k.sum())
    return np.array(out)


def _texel_directions(height, width):
    from harness import conventions as cv

    j, i = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    return cv.uv_to_direction((i + 0.5) / width, j / (height - 1)).reshape(-1, 3)


@pytest.mark.parametrize("alpha", [0.15, 0.4, 1.0])
def test_prefilter_against_brute_force(rng, alpha):
    """The FFT prefilter's texels against direct summation, on a 17 x 32 map with a texel 200x the rest (a sun).

    Both integrate the bilinear radiance against the lobe with Gauss points per texel cell: the
    prefilter with 8 (its FFT only reorders the sum), the brute force with 24. What is left is the Gauss
    rule's error at the lobe's kink at the horizon (r.l = 0) on texels of 0.2 rad, measured 3e-6 here."""
    bitmap = rng.uniform(0.0, 1.0, (17, 32, 3)).astype(np.float32)
    bitmap[5, 7] = 200.0
    env = Environment(bitmap)
    pre = gs.prefilter_bitmap(bitmap, alpha, sub_samples=8)
    directions = _texel_directions(*pre.shape[:2])
    pick = rng.choice(len(directions), 24, replace=False)
    expected = _brute_force_prefilter(env, alpha, directions[pick], n=24)
    np.testing.assert_allclose(pre.reshape(-1, 3)[pick], expected, rtol=2e-5)


def test_prefilter_default_sampling_error_is_small(rng):
    """With the default Gauss points (a 65 x 128 map: 2 a texel side) against the brute force, alpha 1
    and 0.2 (kink-dominated and lobe-dominated); measured 4e-6 and 2e-6 with 6 brute-force points, whose own
    error at the kink is of that size."""
    bitmap = rng.uniform(0.0, 1.0, (65, 128, 3)).astype(np.float32)
    bitmap[20, 7] = 200.0
    env = Environment(bitmap)
    for alpha, tolerance in ((1.0, 2e-4), (0.2, 1e-5)):
        pre = gs.prefilter_bitmap(bitmap, alpha)
        directions = _texel_directions(*pre.shape[:2])
        pick = rng.choice(len(directions), 8, replace=False)
        expected = _brute_force_prefilter(env, alpha, directions[pick], n=6)
        np.testing.assert_allclose(pre.reshape(-1, 3)[pick], expected, rtol=tolerance)


@pytest.mark.slow
@pytest.mark.parametrize("alpha", [0.05, 0.01])
def test_prefilter_of_narrow_lobes(rng, alpha):
    """Lobes a few texels wide (129 x 256 map, a texel 300x the rest): the near-field rule's points
    (2 and 6 a texel side here) keep the texels within 1e-4 of the brute force (measured 1.3e-5, 8.5e-5)."""
    bitmap = rng.uniform(0.0, 1.0, (129, 256, 3)).astype(np.float32)
    bitmap[40, 77] = 300.0
    pre = gs.prefilter_bitmap(bitmap, alpha)
    directions = _texel_directions(*pre.shape[:2])
    pick = rng.choice(len(directions), 12, replace=False)
    expected = _brute_force_prefilter(Environment(bitmap), alpha, directions[pick], n=12)
    np.testing.assert_allclose(pre.reshape(-1, 3)[pick], expected, rtol=2e-4)


def test_material_alpha():
    from harness.materials import parse_material

    assert gs.material_alpha(parse_material("ggx:0.2")) == 0.2
    assert gs.material_alpha(parse_material("roughness:0.5")) == 0.25
    assert gs.material_alpha(parse_material("mirror")) == 0.0
    for text in ("diffuse", "plastic:0.1"):
        with pytest.raises(ValueError, match="not a single GGX lobe"):
            gs.material_alpha(parse_material(text))


def test_prefiltered_size_follows_alpha():
    sizes = {a: gs.prefiltered_size(a, 512, 1024) for a in (1.0, 0.3, 0.1, 0.01)}
    assert sizes[1.0][0] < sizes[0.3][0] < sizes[0.1][0] <= sizes[0.01][0] == 512
    for alpha, (h, w) in sizes.items():
        assert 1024 % w == 0
        step = min(gs.ggx_lobe_half_width(alpha) / gs.SAMPLES_PER_HALF_WIDTH, gs.MAX_TEXEL_ANGLE)
        assert h == 512 or math.pi / (h - 1) <= step
        assert w == 1024 or 2 * math.pi / w <= step


@pytest.mark.parametrize("alpha", [0.1, 0.5])
def test_split_sum_on_a_constant_map_is_the_dfg_albedo(variant, rng, alpha):
    """A constant map prefilters to itself (the weights are normalised by their own sum), so split-sum
    gives value * A(n.wo, alpha), the DFG table's own bilinear lookup."""
    value = np.array([0.5, 1.0, 2.0], np.float32)
    env = Environment(np.broadcast_to(value, (9, 16, 3)))
    n, wo = _geometry(rng, 400)
    got = _shade(n, wo, method="split-sum", alpha=alpha, prefiltered=gs.prefilter_environment(env, alpha))
    expected = dfg_table().albedo(np.einsum("nk,nk->n", n, wo), alpha)[:, None] * value
    np.testing.assert_allclose(got, expected, rtol=8 * EPS32, atol=0)


def test_split_sum_lookup_is_mitsubas_bilinear_mapping(variant, rng):
    """The kernel's lookup at r equals the numpy Environment/PrefilteredEnvironment lookup, rotation included;
    alpha = 0 is the bitmap itself at r times A = 1 (the mirror)."""
    from harness.conventions import rotation_matrix

    bitmap = rng.uniform(0.0, 4.0, (9, 16, 3)).astype(np.float32)
    env = Environment(bitmap, rotation_matrix([0.3, 1.0, 0.2], 40.0))
    n, wo = _geometry(rng, 500)
    r = _reflect(n, wo)
    mirror = _shade(n, wo, method="split-sum", alpha=0.0, prefiltered=gs.prefilter_environment(env, 0.0))
    np.testing.assert_allclose(mirror, env.eval(r), rtol=1e-5, atol=1e-5 * bitmap.max())
    pre = gs.prefilter_environment(env, 0.4)
    got = _shade(n, wo, method="split-sum", alpha=0.4, prefiltered=pre)
    expected = pre.eval(r) * dfg_table().albedo(np.einsum("nk,nk->n", n, wo), 0.4)[:, None]
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-5 * bitmap.max())


def test_mirror_zonal_is_the_sh_reconstruction_at_r(variant, rng):
    from harness.sh.evaluate import radiance

    n, wo = _geometry(rng, 200)
    c = rng.normal(size=(25, 3))
    got = _shade(n, wo, method="zonal", alpha=0.0, coefficients=c)
    expected = np.asarray(radiance(_reflect(n, wo), c), dtype=np.float64)
    np.testing.assert_allclose(got, expected, rtol=0, atol=32 * EPS32 * np.abs(c).sum(0).max())


def test_back_facing_points_are_black(variant, rng):
    n, wo = _geometry(rng, 50)
    got = _shade(n, -wo, method="zonal", alpha=0.3, coefficients=rng.normal(size=(9, 3)))
    assert np.all(got == 0.0)


@pytest.mark.slow
@pytest.mark.parametrize("alpha", [0.1, 0.3, 1.0])
def test_split_sum_lookup_against_brute_force_on_a_sun(variant, rng, alpha):
    """End to end on a 257 x 512 map with a 4 degree sun 1000x the sky: prefilter at the default size, the
    kernel's bilinear lookup at r (48 r near the sun, 48 anywhere), against direct summation of the lobe at r.

    What remains is the lookup's bilinear interpolation of the prefiltered map (its texels agree with the
    brute force to 1e-4): measured 0.30 % (alpha 0.3), 0.32 % (0.1) and 0.20 % (1.0) of the largest value;
    the bound is 0.5 %, under the ground truth's own noise (DESIGN.md section 3)."""
    from harness.envmap.synthetic import sun_disc

    sun = np.array([0.3, 0.8, 0.5]) / np.linalg.norm([0.3, 0.8, 0.5])
    env = sun_disc(direction=sun, height=257, width=512, angular_radius_deg=4.0, sun_radiance=500.0)
    near = sun + 0.15 * rng.normal(size=(48, 3))
    r = np.vstack([near / np.linalg.norm(near, axis=1, keepdims=True), random_directions(rng, 48)])
    n = r  # at n = r the outgoing direction is r too (mu = 1)
    got = _shade(n, r, method="split-sum", alpha=alpha, prefiltered=gs.prefilter_environment(env, alpha))
    got /= dfg_table().albedo(1.0, alpha)
    expected = _brute_force_prefilter(env, alpha, r, n=3)
    error = np.abs(got - expected).max() / np.abs(expected).max()
    assert error < 5e-3, error


@pytest.mark.parametrize("alpha", [0.1, 0.3, 1.0])
def test_split_sum_and_zonal_agree_on_a_band_limited_map(variant, rng, alpha):
    """Both filter with the same lobe: on a degree-6 map the zonal method at r is exact, so split-sum of the
    map's 129 x 256 bitmap differs from it only by the bitmap's bilinear sampling of the smooth function and
    the lookup's interpolation (measured 0.14 %, 0.06 %, 0.02 % of the largest value for alpha 0.1, 0.3, 1).
    A lobe normalised differently on one side (Lambda_l of another kernel) would differ by far more."""
    from harness.envmap.synthetic import band_limited

    env, c = band_limited(6, seed=3, height=129)
    n, wo = _geometry(rng, 400)
    zonal = _shade(n, wo, method="zonal", alpha=alpha, coefficients=c)
    split = _shade(n, wo, method="split-sum", alpha=alpha, prefiltered=gs.prefilter_environment(env, alpha))
    assert np.abs(zonal - split).max() < 3e-3 * np.abs(zonal).max()


# ------------------------------------------------------------------ kernel reuse


def test_kernels_do_not_recompile_per_coefficient_set_alpha_or_map(variant):
    """Coefficients, alpha (t, Lambda, the DFG column) and the prefiltered texels and their size are data, not
    literals: shading again with new ones reuses the compiled kernels."""
    import drjit as dr

    fresh = np.random.default_rng()  # unseeded: literal-baked values would never hit a cache
    n, wo = _geometry(fresh, 64)

    def run():
        alpha = float(fresh.uniform(0.1, 0.9))
        height = int(fresh.integers(5, 12))
        env = Environment(fresh.uniform(size=(height, 16, 3)).astype(np.float32))
        pre = gs.PrefilteredEnvironment(env.bitmap, env.to_world, alpha)  # any texels will do
        for method in gs.GLOSSY_METHODS:
            _shade(n, wo, method=method, alpha=alpha, coefficients=fresh.normal(size=(16, 3)), prefiltered=pre)

    run()
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        run()
        jit = [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert jit and all(k["cache_hit"] for k in jit)


# ------------------------------------------------------------------ G-buffer


def test_gbuffer_outgoing_directions_and_shading(variant):
    """wo is minus each sub-sample's camera ray; the G-buffer entry point averages sub-samples like shade_sh."""
    from harness.render import build_gbuffer
    from harness.scene import build_assets, load_scene

    gb = build_gbuffer(build_assets(load_scene("sphere").with_resolution(16)), subpixel=2)
    wo = gb.outgoing_directions()
    assert wo.shape == gb.normals.shape
    np.testing.assert_allclose(np.linalg.norm(wo, axis=-1), 1.0, atol=1e-6)
    assert np.all(np.einsum("msk,msk->ms", gb.normals, wo) > 0)  # a sphere seen from outside
    centre = -gb.view_directions.reshape(-1, 3)[gb.pixel_index]
    np.testing.assert_allclose(wo.mean(axis=1), centre, atol=0.05)
    c = np.zeros((9, 3))
    c[0] = 2.0 * math.sqrt(math.pi)  # constant radiance 1
    image = gs.shade_glossy(gb, method="zonal", alpha=0.3, coefficients=c)
    per_sample = dfg_table().albedo(np.einsum("msk,msk->ms", gb.normals, wo), 0.3)
    np.testing.assert_allclose(image[gb.mask], per_sample.mean(axis=1)[:, None] * np.ones(3), rtol=1e-5)
    assert np.all(image[~gb.mask] == 0)
    # a G-buffer without per-sub-sample rays falls back to the pixel-centre view direction
    import dataclasses

    bare = dataclasses.replace(gb, sample_directions=None, _device={})
    np.testing.assert_array_equal(bare.outgoing_directions(), np.broadcast_to(centre[:, None], wo.shape))


@pytest.mark.slow
@pytest.mark.parametrize("alpha", [0.1, 0.5])
def test_white_furnace_against_mitsuba_roughconductor(variant, alpha):
    """Under a constant sky every method is exact: Lbar = 1, so the shading is A(n.wo, alpha), which is what
    Mitsuba's roughconductor (ggx, material none) returns; this checks wo, mu and the DFG's shadowing (Mitsuba's
    separable G) against the renderer itself. Tolerance: 4 sigma of the two-seed GT noise plus the DFG table's
    bilinear error (below 1e-3 for mu > 0.2, up to 1.2e-2 at grazing mu, a few pixels of the sphere's rim);
    measured 0.08 % relative RMS at 1024 spp."""
    import mitsuba as mi

    from harness.envmap.synthetic import constant
    from harness.render import build_gbuffer
    from harness.scene import build_assets, load_scene
    from harness.scene.build import environment_to_world, mitsuba_sensor, mitsuba_shape

    assets = build_assets(load_scene("sphere").with_resolution(32))
    gb = build_gbuffer(assets)
    env = constant(1.0, 16, 32)
    shape = mitsuba_shape(assets)
    shape["bsdf"] = {"type": "roughconductor", "distribution": "ggx", "alpha": alpha, "material": "none"}
    scene = mi.load_dict({
        "type": "scene", "shape": shape, "sensor": mitsuba_sensor(assets.spec, sampler="multijitter", spp=256),
        "integrator": {"type": "path", "max_depth": 2, "hide_emitters": True},
        "emitter": {"type": "envmap", "bitmap": mi.Bitmap(np.array(env.bitmap)),
                    "to_world": mi.ScalarTransform4f(environment_to_world(env))}})
    renders = [np.array(mi.render(scene, spp=256, seed=seed)) for seed in (1, 2)]
    mask = gb.mask & (renders[0][..., 3] > 0.999) & (renders[1][..., 3] > 0.999)
    truth = 0.5 * (renders[0][..., :3] + renders[1][..., :3])[mask]
    sigma = np.sqrt(np.mean((renders[0][..., :3] - renders[1][..., :3])[mask] ** 2) / 4)  # of the two-seed mean
    scale = np.sqrt(np.mean(truth**2))
    c = np.zeros((9, 3))
    c[0] = 2.0 * math.sqrt(math.pi)  # L = 1
    for method in gs.GLOSSY_METHODS:
        image = gs.shade_glossy(gb, method=method, alpha=alpha, coefficients=c, environment=env)
        error = np.sqrt(np.mean((image[mask] - truth) ** 2))
        assert error < 4 * sigma + 2e-3 * scale, (method, error / scale, sigma / scale)
