"""Scoring protocols: the registry, the stated text, StyleLight's tone mapping and metrics by hand."""

import math

import numpy as np
import pytest

from harness.errors import UserError
from harness.materials import alpha_from_roughness
from harness.scoring.metrics import image_metrics_batch
from harness.scoring.protocols import PROTOCOLS, Tonemap, get_protocol, resize_environment


def test_registry_and_unknown_names():
    assert {"shbench", "stylelight"} <= set(PROTOCOLS)
    with pytest.raises(UserError, match="unknown --protocol 'cycles'; choose one of shbench, stylelight"):
        get_protocol("cycles")


def test_shbench_protocol_states_its_spheres_camera_and_values():
    p = get_protocol("shbench")
    assert [s.name for s in p.spheres] == ["diffuse", "ggx", "mirror"]
    # StyleLight's matte silver: roughness 0.3271, alpha = roughness^2 (the engines' mapping)
    assert p.sphere("ggx").material == f"ggx:{round(float(alpha_from_roughness(0.3271)), 3):g}" == "ggx:0.107"
    assert p.sphere("ggx").mitsuba_bsdf() == {"type": "roughconductor", "distribution": "ggx", "alpha": 0.107,
                                            "material": "none"}
    assert p.sphere("mirror").kind == "mirror" and p.sphere("diffuse").kind == "diffuse"
    assert get_protocol("stylelight").sphere("mirror").kind == "mirror"
    text = p.describe()
    for fact in ("64 × 64", "2 × 2 sub-samples", "albedo 0.8", "ggx:0.107", "no tone mapping", "camera at (0, 0, 4)"):
        assert fact in text, fact
    assert p.tonemap is None and p.envmap_size is None and p.camera is None and p.metric_convention == "shbench"


def test_stylelight_protocol_materials_camera_and_differences():
    p = get_protocol("stylelight")
    diffuse, silver, mirror = (p.sphere(n).mitsuba_bsdf() for n in ("diffuse", "ggx", "mirror"))
    assert diffuse["type"] == "principled" and (diffuse["metallic"], diffuse["specular"], diffuse["roughness"]) == \
        (0.0, 0.5, 0.364)
    assert (silver["metallic"], silver["roughness"]) == (1.0, 0.3271)
    assert (mirror["metallic"], mirror["specular"], mirror["roughness"]) == (1.0, 0.2, 0.0)
    assert p.envmap_size == (256, 128) and p.tonemap == Tonemap(2.4, 50.0, 0.5, clip=False)
    assert p.metric_convention == "stylelight" and p.sh_as_map
    # their Blender camera (0, -16, 2) in Mitsuba's frame (n_m = (n_b.y, n_b.z, n_b.x)), looking at the sphere
    cam = p.scene_spec().camera
    assert cam.origin == (-16.0, 2.0, 0.0) and cam.target == (0.0, 0.0, 0.0) and cam.up == (0.0, 1.0, 0.0)
    text = p.describe()
    for fact in ("gamma", "x^(1/2.4)", "256 × 128", "not clipped", "Matched to the origin's code", "9dcd569",
                 "fast_rmse.py", "Differences that remain", "Cycles", "denoiser", "alpha > 0", "scipy.ndimage.zoom",
                 "camera at (-16, 2, 0)"):
        assert fact in text, fact


# --- StyleLight's own code, reimplemented in numpy as read in github.com/Wanggcong/StyleLight (commit 9dcd569):
# evaluation/util.py class TonemapHDR (lines 31-64), called by evaluation/tonemap.py as
# TonemapHDR(gamma=2.4, percentile=50, max_mapping=0.5)(exr, clip=False) (lines 24 and 34), and
# evaluation/fast_rmse.py rmse (17-36), si_rmse (39-79) and angular (84-97) with all_pixels = False, the mask
# being the prediction render's alpha > 0.

def _their_tonemap(numpy_img, gamma=2.4, percentile=50, max_mapping=0.5, clip=False):
    with np.errstate(invalid="ignore"):
        power_numpy_img = np.power(numpy_img, 1 / gamma)
    non_zero = power_numpy_img > 0
    if non_zero.any():
        r_percentile = np.percentile(power_numpy_img[non_zero], percentile)
    else:
        r_percentile = np.percentile(power_numpy_img, percentile)
    alpha = max_mapping / (r_percentile + 1e-10)
    tonemapped_img = np.multiply(alpha, power_numpy_img)
    if clip:
        tonemapped_img = np.clip(tonemapped_img, 0, 1)
    return tonemapped_img.astype("float32"), alpha


def _their_mask(pred):
    mask = np.zeros(pred.shape[:2])
    mask[pred[:, :, 3] > 0] = 1
    return mask


def _their_rmse(pred, gt):
    mask = _their_mask(pred)
    num_pixel = mask.sum()
    error_ = (pred[:, :, :3] - gt[:, :, :3]) ** 2
    mask_error = np.multiply(error_, np.repeat(mask[:, :, np.newaxis], 3, axis=2))
    return np.sqrt(mask_error.sum() / num_pixel)


def _their_si_rmse(pred, gt):
    mask = _their_mask(pred)
    num_pixel = mask.sum()
    m3 = np.repeat(mask[:, :, np.newaxis], 3, axis=2)
    a = np.multiply(pred[:, :, :3] ** 2, m3).sum()
    b = np.multiply(-(2 * pred[:, :, :3] * gt[:, :, :3]), m3).sum()
    c = np.multiply(gt[:, :, :3] ** 2, m3).sum()
    return np.sqrt((4 * a * c - b ** 2) / (4 * a) / num_pixel)


def _their_angular(pred, gt):
    mask = _their_mask(pred)
    num_pixel = mask.sum()
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sum(gt[:, :, :3] * pred[:, :, :3], axis=2) / (np.linalg.norm(gt[:, :, :3], axis=2)
                                                               * np.linalg.norm(pred[:, :, :3], axis=2))
    cos = np.clip(cos, 0, 1)
    angular = np.nan_to_num(np.multiply(np.arccos(cos), mask))
    return np.degrees(angular.sum() / num_pixel)


def test_tone_mapping_equals_their_tonemaphdr_on_a_map_with_zeros_and_negative_texels():
    rng = np.random.default_rng(3)
    hdr = (rng.lognormal(0.0, 2.0, size=(16, 32, 3))).astype(np.float32)
    hdr[0, :5] = 0.0
    hdr[3, 4, 1] = -2e-3  # lossy EXRs carry small negative values (DESIGN.md section 7)
    theirs, alpha = _their_tonemap(hdr)
    ours = Tonemap().apply(hdr)
    assert Tonemap().exposure(hdr) == pytest.approx(alpha, rel=1e-6)  # theirs computes in float32 on a float32 map
    finite = np.isfinite(theirs)
    assert not finite[3, 4, 1] and finite.sum() == hdr.size - 1  # theirs: NaN at the negative texel
    np.testing.assert_allclose(ours[finite], theirs[finite], rtol=1e-6)
    assert ours[3, 4, 1] == 0.0
    assert ours.max() > 1.0  # clip=False: the bright texels stay above 1
    # the protocol's map is exactly that, per map (its own exposure), after the resize
    from harness.envmap.environment import Environment

    env = Environment(np.abs(hdr), name="x")
    lit = get_protocol("stylelight").lighting(env)
    small = resize_environment(env, 256, 128).bitmap
    np.testing.assert_allclose(lit.bitmap, _their_tonemap(small)[0], rtol=1e-6)
    # a prediction twice as bright everywhere gets the same map (its own exposure cancels the factor)
    twice = get_protocol("stylelight").lighting(Environment(2 * np.abs(hdr), name="y"))
    np.testing.assert_allclose(twice.bitmap, lit.bitmap, rtol=1e-6)


def test_stylelight_metrics_equal_their_fast_rmse_on_masked_rgba_renders():
    rng = np.random.default_rng(5)
    h, w = 12, 14
    yy, xx = np.mgrid[0:h, 0:w]
    alpha = ((yy - 5.5) ** 2 + (xx - 6.5) ** 2 < 25).astype(np.float64)  # a disk (the sphere's coverage)
    gt = np.concatenate([rng.uniform(0.0, 1.5, (h, w, 3)), alpha[..., None]], axis=2)
    pred = np.concatenate([gt[..., :3] * rng.uniform(0.5, 1.5, (h, w, 3)) + 0.05 * rng.standard_normal((h, w, 3)),
                           alpha[..., None]], axis=2)
    pred[5, 6, :3] = 0.0  # a black pixel: their angle is NaN -> 0, still counted
    pred[6, 7, :3] = -gt[6, 7, :3]  # pointing away: their cos is clipped to 0, 90 degrees
    mask = alpha > 0
    out = image_metrics_batch(gt[..., :3][mask], pred[..., :3][mask][None], convention="stylelight")
    assert out["rmse"][0] == pytest.approx(_their_rmse(pred, gt), rel=1e-12)
    assert out["si_rmse"][0] == pytest.approx(_their_si_rmse(pred, gt), rel=1e-9)
    assert out["angular_error"][0] == pytest.approx(_their_angular(pred, gt), rel=1e-9, abs=1e-9)
    # against the pooled convention: rmse sqrt(3) larger, relative RMSE the same, angles differ (0 and 90 degrees)
    pooled = image_metrics_batch(gt[..., :3][mask], pred[..., :3][mask][None])
    assert out["rmse"][0] == pytest.approx(math.sqrt(3) * pooled["rmse"][0], rel=1e-12)
    assert out["rel_rmse"][0] == pytest.approx(pooled["rel_rmse"][0], rel=1e-12)
    assert out["truth_rms"] == pytest.approx(math.sqrt(3) * pooled["truth_rms"], rel=1e-12)
    with pytest.raises(ValueError, match="convention"):
        image_metrics_batch(gt[..., :3][mask], pred[..., :3][mask][None], convention="cycles")


def test_sh_prediction_as_a_map_holds_its_radiance_at_the_texels():
    from harness.conventions import column_u, row_v, uv_to_direction
    from harness.render.radiance_sources import SHRadiance
    from harness.scoring.protocols import sh_environment

    c = np.random.default_rng(2).standard_normal((9, 3))
    env = sh_environment(c, 16, 8)
    u, v = np.meshgrid(column_u(16), row_v(8))
    d = uv_to_direction(u.ravel(), v.ravel())
    np.testing.assert_allclose(env.bitmap.reshape(-1, 3), SHRadiance(c)(d), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(env.eval(d), SHRadiance(c)(d), rtol=1e-5, atol=1e-6)  # at texels: no blending


def test_resize_block_average_and_bilinear():
    from harness.envmap import load_environment

    env = load_environment("sunset")
    small = resize_environment(env, 256, 128)
    assert small.bitmap.shape == (128, 256, 3)
    np.testing.assert_allclose(small.bitmap[5, 7], env.bitmap[20:24, 28:32].astype(np.float64).mean(axis=(0, 1)),
                               rtol=1e-5)
    odd = resize_environment(env, 100, 50)
    assert odd.bitmap.shape == (50, 100, 3)
    # the mean radiance survives resampling to within the smoothing of the map's own features
    assert odd.mean_radiance() == pytest.approx(env.mean_radiance(), rel=0.05)
