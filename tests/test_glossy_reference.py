"""The deterministic glossy and mirror references (harness.render.glossy_reference).

Mitsuba is the judge: on the analytic sphere the reference must agree with
Mitsuba's path-traced image of the same BSDF under the same bitmap within the
render's own measured noise (debiased z from two independent halves, as
everywhere in the harness). Independently: the bitmap lookup is the numpy
radiance function, the bright/smooth split is exact, the white furnace gives
the directional albedo, an SH radiance source reproduces the bitmap it was
made from, and the stated accuracy is at least the error the rule really has.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness.conventions import rotation_matrix, texel_solid_angles
from harness.envmap import load_environment, synthetic
from harness.metrics import compare_to_ground_truth
from harness.render import build_gbuffer
from harness.render import glossy_reference as gr
from harness.render.groundtruth import GroundTruth, GroundTruthSettings, render_half
from harness.scene import build_assets, load_scene

# two-sided z-test at 3 standard errors, as tests/test_reference.py
Z_LIMIT = 3.0
RES = 32
SPP = 1024
SUBPIXEL = 2
# a low alpha's sun highlight spans a few pixels at 32^2: in city's brightest pixel at alpha 0.1 the
# sub-sample mean was 28.60 with 2 x 2 sub-samples, 28.04 with 4 x 4 and 27.87 with 16 x 16 (GT 27.82)
GLOSSY_SUBPIXEL = 4
# a mirror's pixel is the mean of its sub-samples only when they resolve the reflected image inside the
# pixel: at 32^2 the sphere's reflection compresses the map most near the silhouette, and 32 x 32
# sub-samples brought courtyard's mirror image within Mitsuba's noise where 8 x 8 left 2.8 %
MIRROR_SUBPIXEL = 32

GGX = {"type": "roughconductor", "distribution": "ggx", "material": "none"}
MIRROR = {"type": "conductor", "material": "none"}


def ggx(alpha: float) -> dict:
    return dict(GGX, alpha=alpha)


def plastic(alpha: float) -> dict:
    return {"type": "roughplastic", "distribution": "ggx", "alpha": alpha}


def _directions(n: int, seed: int = 0) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _views(normals: np.ndarray, seed: int = 1) -> np.ndarray:
    v = _directions(normals.shape[0], seed)
    return np.where(np.sum(v * normals, axis=1, keepdims=True) < 0, -v, v)


def _rel_rmse(a, b) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


def _skew():
    return rotation_matrix((1.0, 2.0, 0.5), 70.0)


def render_glossy_sphere(spec, assets, env, material: dict, spp: int, seed: int = 0) -> GroundTruth:
    """Mitsuba's path-traced sphere with ``material`` under ``env``: two independent halves (their variance)."""
    import mitsuba as mi

    from harness.scene.build import environment_to_world, mitsuba_sensor

    scene = mi.load_dict({
        "type": "scene",
        "shape": {"type": "sphere", "to_world": mi.ScalarTransform4f(assets.geometry.to_world), "bsdf": material},
        "sensor": mitsuba_sensor(spec, sampler="multijitter", spp=spp // 2),
        "integrator": {"type": "path", "max_depth": 2, "hide_emitters": True},
        "emitter": {"type": "envmap", "bitmap": mi.Bitmap(np.array(env.bitmap)),
                    "to_world": mi.ScalarTransform4f(environment_to_world(env))},
    })
    pixels = spec.camera.width * spec.camera.height
    halves = np.stack([render_half(scene, spp // 2, 2 * seed + h, pixels)[0] for h in (0, 1)])
    return GroundTruth(halves, GroundTruthSettings(spp=spp, variant="llvm_ad_rgb"), "llvm_ad_rgb", "")


def _environment(name: str, rotated: bool):
    env = synthetic.constant(1.0) if name == "constant" else load_environment(name)
    return env.with_rotation(_skew()) if rotated else env


def _judge(envmap, rotated, material, spp, subpixel, res=RES):
    spec = load_scene("sphere").with_resolution(res)
    assets = build_assets(spec)
    env = spec.light(_environment(envmap, rotated))
    gt = render_glossy_sphere(spec, assets, env, material, spp)
    gbuffer = build_gbuffer(assets, subpixel=subpixel)
    ref = gr.glossy_reference_image(gbuffer, env, material, eye=gr.camera_origin(assets))
    mask = gt.mask & gbuffer.mask
    m = compare_to_ground_truth(gt, ref.image.astype(np.float32), mask, perceptual=False)
    return ref, m


# ------------------------------------------------------------ Mitsuba is the judge


@pytest.mark.parametrize("envmap, rotated, material, spp, subpixel", [
    ("city", False, ggx(0.5), SPP, SUBPIXEL),  # small sun, peak 3.4e4: the whole map in block points
    ("city", False, ggx(0.1), SPP, GLOSSY_SUBPIXEL),  # the lobe grid plus the sun's cells
    pytest.param("sunset", False, ggx(0.1), SPP, GLOSSY_SUBPIXEL, marks=pytest.mark.slow),
    pytest.param("studio", True, ggx(0.1), SPP, GLOSSY_SUBPIXEL, marks=pytest.mark.slow),  # area lights, skew to_world
    pytest.param("studio", True, ggx(0.5), SPP, SUBPIXEL, marks=pytest.mark.slow),
    pytest.param("city", False, plastic(0.1), SPP, GLOSSY_SUBPIXEL, marks=pytest.mark.slow),  # coat + diffuse base
    pytest.param("sunset", False, plastic(0.5), SPP, SUBPIXEL, marks=pytest.mark.slow),
    pytest.param("studio", True, plastic(0.3), SPP, GLOSSY_SUBPIXEL, marks=pytest.mark.slow),
    ("courtyard", False, MIRROR, SPP, MIRROR_SUBPIXEL),  # no sun: the footprint is resolved by the sub-samples
    pytest.param("studio", True, MIRROR, SPP, MIRROR_SUBPIXEL, marks=pytest.mark.slow),
])
def test_reference_agrees_with_mitsuba(variant, envmap, rotated, material, spp, subpixel):
    ref, m = _judge(envmap, rotated, material, spp, subpixel)
    detail = (f"z={m.debiased_z:.2f}, rel_rmse_debiased={m.rel_rmse_debiased:.2e}, floor={m.gt_noise_rel_rmse:.2e}, "
              f"stated={ref.accuracy_rel_rmse:.1e}")
    # (only z: in a small sun's highlight at low alpha the two halves' variance is heavy-tailed -- city at
    # alpha 0.1, 4096 spp: the brightest pixel's GT was 19.54 and 19.18 with two seeds, where the halves of
    # one said sigma 0.03 -- so the debiased error there is not the reference's; a brute-force sum over every
    # cell of the map agreed with the reference to 3e-4 in those pixels)
    assert abs(m.debiased_z) < Z_LIMIT, detail
    # the reference claims an accuracy finer than the test resolves: otherwise the test proves little
    assert ref.accuracy_rel_rmse < m.gt_noise_rel_rmse


@pytest.mark.parametrize("material", [ggx(0.1), ggx(0.5), plastic(0.3)])
def test_white_furnace_agrees_with_mitsuba(variant, material):
    """Under L = 1 the reference is the directional albedo (no Fresnel, Smith G: rough lobes lose energy)."""
    ref, m = _judge("constant", False, material, SPP, SUBPIXEL)
    assert abs(m.debiased_z) < Z_LIMIT, f"z={m.debiased_z:.2f}, rel_rmse_debiased={m.rel_rmse_debiased:.2e}"
    assert np.all(ref.pixels <= 1.0 + ref.accuracy_rel_rmse)  # a passive BSDF reflects at most what comes in


def test_white_furnace_is_the_albedo_of_a_fine_independent_rule(variant):
    """Albedo of GGX (F = 1) at fixed views: the reference's rule against a 512^2 midpoint rule in (phi_i, cos_i)."""
    import drjit as dr
    import mitsuba as mi

    cos_o = np.array([1.0, 0.8, 0.5, 0.2, 0.05])
    wo = np.stack([np.sqrt(1 - cos_o ** 2), np.zeros_like(cos_o), cos_o], axis=1)
    n = np.tile([0.0, 0.0, 1.0], (len(cos_o), 1))
    env = synthetic.constant(1.0)
    for alpha in (0.1, 0.5):
        material = ggx(alpha)
        albedo = gr.glossy_radiance(material, env, n, wo, refine=1)[:, 0]
        # independent: uniform grid over the hemisphere, Mitsuba's eval
        k = 512
        s, c = np.meshgrid((np.arange(k) + 0.5) / k, (np.arange(k) + 0.5) / k)
        sin_t = np.sqrt(1 - c.ravel() ** 2)
        wi = np.stack([sin_t * np.cos(2 * np.pi * s.ravel()), sin_t * np.sin(2 * np.pi * s.ravel()), c.ravel()])
        bsdf = mi.load_dict(material)
        fine = []
        for v in wo:
            si = dr.zeros(mi.SurfaceInteraction3f, wi.shape[1])
            si.wi = mi.Vector3f(*[float(x) for x in v])
            si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
            value = np.asarray(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(wi.astype(np.float32))))[0]
            fine.append(value.astype(np.float64).sum() * 2 * np.pi / (k * k))
        fine = np.array(fine)
        # a uniform grid resolves alpha = 0.1's lobe only roughly: its own error is the finer grid's difference
        assert np.allclose(albedo, fine, rtol=2e-3 if alpha == 0.5 else 2e-2), (alpha, albedo, fine)
        assert np.all(albedo < 1.0)  # single scattering, Smith G: rough lobes lose energy


def test_white_furnace_is_the_dfg_albedo_with_mitsubas_shadowing(variant):
    """The materials' DFG table (tanh-sinh quadrature, separable Smith G) is an independent judge of the rules."""
    dfg = pytest.importorskip("harness.materials.dfg")
    mu = np.array([1.0, 0.8, 0.5, 0.3, 0.1, 0.03])
    wo = np.stack([np.sqrt(1 - mu ** 2), np.zeros_like(mu), mu], axis=1)
    n = np.tile([0.0, 0.0, 1.0], (len(mu), 1))
    env = synthetic.constant(1.0)
    for alpha in (0.05, 0.1, 0.3, 0.5, 1.0):
        coarse, fine = (gr.glossy_radiance(ggx(alpha), env, n, wo, refine=r)[:, 0] for r in (0, 1))
        exact = dfg.directional_albedo(mu, alpha)
        # within what the reference would state for itself (its refinement's difference, ACCURACY_SAFETY)
        bound = gr.ACCURACY_SAFETY * np.max(np.abs(coarse - fine) / exact) + 1e-5
        assert np.max(np.abs(coarse / exact - 1)) < bound, alpha


def test_a_parsed_material_is_accepted(variant):
    materials = pytest.importorskip("harness.materials")
    n = _directions(64)
    wo = _views(n)
    env = load_environment("studio")
    for text in ("ggx:0.1", "plastic:0.3", "mirror"):
        material = materials.parse_material(text)
        assert np.array_equal(gr.glossy_radiance(material, env, n, wo),
                              gr.glossy_radiance(material.mitsuba_bsdf(), env, n, wo))


# ------------------------------------------------------------ independent checks


@pytest.mark.parametrize("rotated", [False, True])
def test_bitmap_radiance_is_the_numpy_radiance_function(variant, rotated):
    import mitsuba as mi

    env = _environment("city", rotated)
    d = _directions(4096)
    source = gr.BitmapRadiance(env)
    got = np.asarray(source.eval_dr(mi.Vector3f(np.ascontiguousarray(d.T, np.float32))), np.float64).T
    exact = env.eval(d)
    # float32 texel arithmetic: the lookup's own rounding, far below any error the harness judges
    assert _rel_rmse(got, exact) < 1e-5
    assert np.allclose(source(d), exact)


def test_sh_radiance_is_the_sh_basis_sum(variant):
    import mitsuba as mi

    from harness.sh.basis import sh_basis

    coefficients = synthetic.band_limited_coefficients(6)
    source = gr.SHRadiance(coefficients)
    d = _directions(2048)
    got = np.asarray(source.eval_dr(mi.Vector3f(np.ascontiguousarray(d.T, np.float32))), np.float64).T
    assert _rel_rmse(got, sh_basis(d, 6) @ coefficients) < 1e-5


def test_light_tree_keeps_the_maps_power_at_every_level_and_its_skips_are_subtree_sizes(variant):
    from harness.render.light_cuts import LightTree, _subtree_sizes

    env = _environment("studio", True)
    tree = LightTree(env.bitmap, env.to_world, gr.cell_nodes(env.height))
    a, b, _, skip, _, _ = tree._packed
    sizes = _subtree_sizes(tree.depth)
    span = skip.astype(np.int64) - np.arange(tree.nodes)
    assert set(np.unique(span)) <= set(sizes)
    exact = np.einsum("j,jwc->c", texel_solid_angles(env.height, env.width), env.bitmap.astype(np.float64))
    for level, size in enumerate(sizes):
        # the cells' midpoint rule against the texels' solid angles: O(texel^2)
        assert np.allclose(b[span == size, :3].astype(np.float64).sum(axis=0), exact, rtol=1e-4), level
    assert np.allclose(np.linalg.norm(a[:, :3], axis=1), 1.0, atol=1e-6)
    assert np.all(a[:, 3] >= 0)


def test_a_cut_with_no_threshold_is_every_cell_summed_one_by_one(variant):
    """Threshold 0 opens every block: the cut is then the sum over the cells, the brute force of tests/reference.py.

    The normals are the map's pole and its rows near the equator are black, so
    that no lit cell straddles the horizon (where the cut uses its ramp, not the
    cell's midpoint).
    """
    import mitsuba as mi

    from harness.envmap.environment import Environment
    from harness.render.light_cuts import LightTree, cut_sum
    from harness.render.lobe_rules import _surface, _to_numpy
    from reference import brute_force_bsdf_sum

    rng = np.random.default_rng(7)
    bitmap = rng.gamma(0.5, 1.0, size=(33, 64, 3)).astype(np.float32)
    bitmap[6, 20] = 500.0
    bitmap[13:21] = 0.0  # theta 73-112 degrees: the cells touching the equator are black
    env = Environment(bitmap, np.eye(3), "small", "test")
    n = np.tile([0.0, 1.0, 0.0], (64, 1))
    wo = _views(n, 4)
    material = ggx(0.3)
    tree = LightTree(env.bitmap, env.to_world, 1)
    frame, si = _surface(n, wo)
    axis = frame.to_world(mi.reflect(si.wi))
    got = _to_numpy(cut_sum(mi.load_dict(material), mi.BSDFContext(), frame, si, axis, 0.3, tree, 0.0), n.shape[0])
    exact = brute_force_bsdf_sum(env, material, n, wo, gauss_points=1)
    assert _rel_rmse(got, exact) < 1e-6


@pytest.mark.parametrize("envmap,material", [("forest", ggx(0.05)), ("courtyard", ggx(0.2)), ("city", ggx(0.7)),
                                             ("sunset", plastic(0.2))])
def test_the_cut_is_within_its_stated_accuracy_of_the_cells_summed_one_by_one(variant, envmap, material):
    """Sphere sub-samples (a grazing rim included): the rule against 3 x 3 Gauss nodes per cell, each a point."""
    from reference import brute_force_bsdf_sum

    spec = load_scene("sphere").with_resolution(16)
    assets = build_assets(spec)
    gbuffer = build_gbuffer(assets, subpixel=1)
    env = load_environment(envmap)
    ref = gr.glossy_reference_image(gbuffer, env, material, eye=gr.camera_origin(assets), check_samples=10 ** 6)
    n = gbuffer.normals.reshape(-1, 3).astype(np.float64)
    wo = gr.view_directions(gbuffer, gr.camera_origin(assets)).reshape(-1, 3)
    components = (0, 1) if material["type"] == "roughplastic" else (None,)
    exact = brute_force_bsdf_sum(env, material, n, wo, components=components)
    true_error = _rel_rmse(ref.pixels, exact)
    assert true_error <= ref.accuracy_rel_rmse <= 2e-3, (true_error, ref.accuracy_rel_rmse)


def test_sh_source_reproduces_the_bitmap_it_was_sampled_from(variant):
    """A band-limited map: the SH function and the bilinear bitmap of its samples differ by the bitmap's interpolation."""
    env, coefficients = synthetic.band_limited(4, height=256)
    n = _directions(512)
    wo = _views(n)
    for material in (ggx(0.2), plastic(0.5)):
        rules = {}
        for name, source in (("bitmap", env), ("sh", gr.SHRadiance(coefficients))):
            coarse, fine = (gr.glossy_radiance(material, source, n, wo, refine=r) for r in (1, 2))
            rules[name] = (fine, gr.ACCURACY_SAFETY * _rel_rmse(coarse, fine))
        # each rule's own error (stated as the reference states it) plus the bitmap's bilinear interpolation
        # of a degree-4 function at 256 rows (second order in the texel: ~1e-5)
        bound = rules["bitmap"][1] + rules["sh"][1] + 1e-5
        assert _rel_rmse(rules["sh"][0], rules["bitmap"][0]) < bound, (material, rules["bitmap"][1], rules["sh"][1])


def test_a_plain_callable_radiance_is_integrated_like_the_traced_one(variant):
    from harness.sh.basis import sh_basis

    coefficients = synthetic.band_limited_coefficients(4)
    n = _directions(300)
    wo = _views(n)
    for material in (ggx(0.2), plastic(0.4), MIRROR):
        traced = gr.glossy_radiance(material, gr.SHRadiance(coefficients), n, wo)
        called = gr.glossy_radiance(material, lambda d: sh_basis(d, 4) @ coefficients, n, wo)
        # the same rule; float32 SH sums in the kernel against float64 numpy ones
        assert _rel_rmse(called, traced) < 1e-5


def test_constant_sh_radiance_gives_the_constant_maps_furnace(variant):
    """L = 1 as SH (the lobe grid) and as a bitmap (the cut): both the DFG table's directional albedo."""
    dfg = pytest.importorskip("harness.materials.dfg")
    n = _directions(256)
    wo = _views(n)
    c = np.zeros((9, 3))
    c[0] = math.sqrt(4 * math.pi)  # L = 1
    exact = dfg.directional_albedo(np.sum(n * wo, axis=1), 0.3)
    a = gr.glossy_radiance(ggx(0.3), synthetic.constant(1.0), n, wo, refine=1)[:, 0]
    b = gr.glossy_radiance(ggx(0.3), gr.SHRadiance(c), n, wo, refine=1)[:, 0]
    # measured: the cut 3.4e-5 and the 32^2 grid 6.8e-5 RMS off (the grid's worst at grazing views)
    assert _rel_rmse(a, exact) < 2e-4
    assert _rel_rmse(b, exact) < 2e-4
    mirror = [gr.glossy_radiance(MIRROR, source, n, wo) for source in (synthetic.constant(1.0), gr.SHRadiance(c))]
    assert _rel_rmse(mirror[1], mirror[0]) < 1e-5


def test_stated_accuracy_bounds_the_true_error_of_a_sphere_image(variant):
    spec = load_scene("sphere").with_resolution(24)
    assets = build_assets(spec)
    gbuffer = build_gbuffer(assets, subpixel=SUBPIXEL)
    eye = gr.camera_origin(assets)
    for envmap, material in (("city", ggx(0.1)), ("studio", ggx(0.5)), ("sunset", plastic(0.2))):
        env = load_environment(envmap)
        ref = gr.glossy_reference_image(gbuffer, env, material, eye=eye, target_accuracy=1.0)  # no refinement
        assert ref.refine == 0
        truth = gr.glossy_radiance(material, env, gbuffer.normals.reshape(-1, 3),
                                   gr.view_directions(gbuffer, eye).reshape(-1, 3), refine=2)
        true_error = _rel_rmse(ref.pixels, truth.reshape(ref.samples.shape).mean(axis=1))
        assert true_error <= ref.accuracy_rel_rmse, (envmap, material, true_error, ref.accuracy_rel_rmse)


def test_mirror_is_the_lookup_of_the_reflected_direction(variant):
    env = _environment("city", True)
    n = _directions(1000)
    wo = _views(n)
    got = gr.glossy_radiance(MIRROR, env, n, wo)
    r = 2 * np.sum(n * wo, axis=1, keepdims=True) * n - wo
    assert _rel_rmse(got, env.eval(r)) < 1e-5


def test_same_bytes_on_every_call_and_chunking_changes_nothing(variant):
    env = load_environment("sunset")
    n = _directions(3000)
    wo = _views(n)
    a = gr.glossy_radiance(plastic(0.2), env, n, wo)
    b = gr.glossy_radiance(plastic(0.2), env, n, wo, sample_chunk=1024)
    assert np.array_equal(a, b)
    assert np.array_equal(a, gr.glossy_radiance(plastic(0.2), env, n, wo))


def test_cache_hit_gives_the_same_pixels_and_a_new_material_is_a_miss(variant, tmp_path, monkeypatch):
    monkeypatch.setenv("SHBENCH_CACHE_DIR", str(tmp_path))
    spec = load_scene("sphere").with_resolution(16)
    assets = build_assets(spec)
    gbuffer = build_gbuffer(assets, subpixel=SUBPIXEL)
    env = load_environment("courtyard")
    first = gr.cached_glossy_reference_image(gbuffer, env, ggx(0.3), assets)
    again = gr.cached_glossy_reference_image(gbuffer, env, ggx(0.3), assets)
    assert not first.cache_hit and again.cache_hit
    assert np.array_equal(first.pixels, again.pixels) and again.method == first.method
    assert again.accuracy_rel_rmse == first.accuracy_rel_rmse
    assert not gr.cached_glossy_reference_image(gbuffer, env, ggx(0.4), assets).cache_hit
    assert not gr.cached_glossy_reference_image(gbuffer, env.with_rotation(_skew()), ggx(0.3), assets).cache_hit


def test_a_material_object_is_read_through_its_mitsuba_bsdf(variant):
    class Material:
        def mitsuba_bsdf(self):
            return ggx(0.25)

    n = _directions(64)
    wo = _views(n)
    env = load_environment("studio")
    assert np.array_equal(gr.glossy_radiance(Material(), env, n, wo), gr.glossy_radiance(ggx(0.25), env, n, wo))


def test_unsupported_inputs_are_refused_with_the_fix(variant):
    n = _directions(4)
    env = synthetic.constant(1.0)
    with pytest.raises(ValueError, match="material type 'diffuse' has no glossy reference"):
        gr.glossy_radiance({"type": "diffuse"}, env, n, n)
    with pytest.raises(ValueError, match="anisotropic"):
        gr.glossy_radiance(dict(GGX, alpha_u=0.1, alpha_v=0.2), env, n, n)
    with pytest.raises(TypeError, match="material must be a Mitsuba BSDF dict"):
        gr.glossy_radiance("ggx:0.1", env, n, n)
    with pytest.raises(TypeError, match="radiance source"):
        gr.glossy_radiance(ggx(0.1), "city", n, n)
    with pytest.raises(ValueError, match="grid must be an integer >= 1"):
        gr.glossy_radiance(ggx(0.1), env, n, n, grid=0)
