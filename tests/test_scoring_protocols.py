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
    for fact in ("64 × 64", "2 × 2 sub-samples", "albedo 0.8", "ggx:0.107", "no tone mapping", "origin (0, 0, 4)"):
        assert fact in text, fact
    assert p.tonemap is None and p.psnr_peak is None and p.envmap_size is None


def test_stylelight_protocol_materials_and_differences():
    p = get_protocol("stylelight")
    diffuse, silver, mirror = (p.sphere(n).mitsuba_bsdf() for n in ("diffuse", "ggx", "mirror"))
    assert diffuse["type"] == "principled" and (diffuse["metallic"], diffuse["specular"], diffuse["roughness"]) == \
        (0.0, 0.5, 0.364)
    assert (silver["metallic"], silver["roughness"]) == (1.0, 0.3271)
    assert (mirror["metallic"], mirror["roughness"]) == (1.0, 0.0)
    assert p.envmap_size == (256, 128) and p.psnr_peak == 1.0
    text = p.describe()
    assert "gamma 2.4" in text and "256 × 128" in text and "Differences that remain" in text
    assert "Cycles" in text and "denoiser" in text


def test_stylelight_tone_mapping_and_metrics_on_a_case_computed_by_hand():
    # pixel values a^2.4 so that the gamma step gives a back: a = 0.5, 1, 2, 4 (one grey pixel each)
    a = np.array([0.5, 1.0, 2.0, 4.0])
    truth = np.repeat((a ** 2.4)[:, None], 3, axis=1)
    mapped = Tonemap().apply(truth)
    # median of the positive gamma-corrected values: (1 + 2) / 2 = 1.5 -> exposure 0.5 / 1.5 = 1/3;
    # values 1/6, 1/3, 2/3 and 4/3 clipped to 1
    expected = np.array([1 / 6, 1 / 3, 2 / 3, 1.0])
    # (TonemapHDR's exposure is 0.5 / (median + 1e-10): relative 1e-10 from the hand values, 1e-7 in squared terms)
    np.testing.assert_allclose(mapped[:, 0], expected, rtol=1e-9)
    # an estimate twice as bright everywhere: its own exposure cancels the factor exactly
    np.testing.assert_allclose(Tonemap().apply(2 * truth), mapped, rtol=1e-9)
    # an estimate with its brightest pixel halved: gamma-corrected 0.5, 1, 2, 4 / 2^(1/2.4); median 1.5 again
    estimate = truth.copy()
    estimate[3] /= 2.0
    e = Tonemap().apply(estimate)[:, 0]
    top = min(1.0, 4.0 / 2 ** (1 / 2.4) / 3.0)
    np.testing.assert_allclose(e, [1 / 6, 1 / 3, 2 / 3, top], rtol=1e-9)
    # metrics on the tone-mapped values, by hand: only the last pixel differs, by 1 - top in each channel
    out = image_metrics_batch(mapped, Tonemap().apply(estimate)[None], peak=1.0)
    mse = (1.0 - top) ** 2 / 4.0
    assert out["rmse"][0] == pytest.approx(math.sqrt(mse), rel=1e-6)
    assert out["psnr"][0] == pytest.approx(10 * math.log10(1.0 / mse), rel=1e-6)
    assert out["angular_error"][0] == pytest.approx(0.0, abs=1e-6)  # grey stays grey
    s = float(np.sum(mapped * Tonemap().apply(estimate))) / float(np.sum(Tonemap().apply(estimate) ** 2))
    residual = s * Tonemap().apply(estimate) - mapped
    assert out["scale"][0] == pytest.approx(s) and out["si_rmse"][0] == pytest.approx(math.sqrt(np.mean(residual ** 2)))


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
