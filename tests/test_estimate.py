"""``shbench estimate``: least-squares SH lighting from images of the Lambertian sphere.

Noise-free images recover l <= 2 to 1e-6 when their irradiance is exactly of
degree 2: the SH shading of known coefficients, and the exact irradiance
reference of a band-limited map. (A real map's irradiance has l >= 4 content
that a single view -- half the sphere's normals -- cannot separate from
l <= 2; that is the estimator's bias, measured in the examples, not a bug.)
A Mitsuba ground truth is recovered to within its own noise, propagated from
its two independent halves.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from harness.cli import main
from harness.envmap import load_environment
from harness.envmap.synthetic import band_limited
from harness.projection import project
from harness.render.gbuffer import build_gbuffer
from harness.render.reference import reference_image
from harness.render.shading import shade_sh
from harness.scene.build import build_assets
from harness.scene.spec import load_scene
from harness.scoring.estimate import estimate_lighting

EXACT = 1e-6  # the requirement on noise-free renders (float32 shading rounds at ~1e-7)
BAND_LIMITED_ROWS = 512  # a degree-2 map sampled on 512 rows: its bilinear function leaks ~1e-7 into l > 2


@pytest.fixture(scope="module")
def sphere():
    spec = load_scene("sphere")
    assets = build_assets(spec)
    return spec, assets, build_gbuffer(assets)


def _relative(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


@pytest.mark.parametrize("envmap", ["city", "studio", "sunset"])
def test_sh_shading_of_known_coefficients_is_recovered_exactly(sphere, envmap):
    _, _, gbuffer = sphere
    truth = project(load_environment(envmap), 2).values
    estimate = estimate_lighting(shade_sh(gbuffer, truth), gbuffer, degree=2)
    assert _relative(estimate.coefficients, truth) < EXACT
    assert estimate.observable.all() and estimate.residual_rel_rmse < EXACT


def test_the_exact_irradiance_of_a_band_limited_map_is_recovered_exactly(sphere):
    _, _, gbuffer = sphere
    env, _ = band_limited(2, seed=1, height=BAND_LIMITED_ROWS)
    truth = project(env, 2).values
    image = reference_image(gbuffer, env).image
    assert _relative(estimate_lighting(image, gbuffer, degree=2).coefficients, truth) < EXACT


def test_odd_bands_above_one_are_unobservable(sphere):
    _, _, gbuffer = sphere
    truth = project(load_environment("sunset"), 4).values
    estimate = estimate_lighting(shade_sh(gbuffer, truth), gbuffer, degree=4)
    odd = np.array([l % 2 == 1 and l >= 3 for l in (int(math.isqrt(i)) for i in range(25))])
    assert not estimate.observable[odd].any() and estimate.observable[~odd].all()
    assert np.all(estimate.coefficients[odd] == 0) and np.all(np.isinf(estimate.amplification[odd]))
    # band 3 is invisible (Ahat_3 = 0): what is visible is recovered, band 4 included
    visible = ~odd
    assert _relative(estimate.coefficients[visible], truth[visible]) < EXACT
    doc = estimate.to_json(envmap="sunset")
    assert doc["unobservable"] == [f"L3,{m}" for m in range(-3, 4)]
    assert doc["amplification"][9] is None


def test_a_mitsuba_ground_truth_is_recovered_within_its_noise(sphere):
    """GT of the sphere under a band-limited map: each coefficient within k sigma of the truth, sigma
    propagated from the per-pixel variance of the two independent halves (Sidak over 27 coefficients)."""
    from scipy.stats import norm

    from harness.render.groundtruth import GroundTruthSettings, render_ground_truth

    spec, assets, gbuffer = sphere
    env, _ = band_limited(2, seed=2, height=256)
    truth = project(env, 2).values
    gt = render_ground_truth(assets, spec.light(env), GroundTruthSettings(spp=64, seed=3), cache=False)
    halves = gt.halves.astype(np.float64)
    image = halves[..., :3].mean(axis=0)
    variance = ((halves[0, ..., :3] - halves[1, ..., :3]) / 2) ** 2  # of the mean of two independent halves
    alpha = halves[..., 3].mean(axis=0)
    estimate = estimate_lighting(image, gbuffer, degree=2, alpha=alpha, variance=variance)
    k = norm.isf((1 - (1 - 1e-3) ** (1 / truth.size)) / 2)
    z = (estimate.coefficients - truth) / estimate.standard_error
    assert np.max(np.abs(z)) < k, f"max |z| = {np.max(np.abs(z)):.2f} (limit {k:.2f})"


@pytest.mark.slow
def test_a_mitsuba_ground_truth_of_a_real_map_gives_the_exact_images_estimate_within_its_noise(sphere):
    """sunset's GT against its exact irradiance image, both through the same estimator on the same pixels
    (alpha = 1, the G-buffer at 4 x 4 sub-samples as the render's box filter): they share the estimator's
    bias (the l >= 4 irradiance a half-view cannot separate), so what differs is the GT's noise."""
    from scipy.stats import norm

    from harness.render.groundtruth import GroundTruthSettings, render_ground_truth
    from harness.scoring.estimate import DEFAULT_SUBPIXEL

    spec, assets, _ = sphere
    gbuffer = build_gbuffer(assets, subpixel=DEFAULT_SUBPIXEL)
    env = spec.light(load_environment("sunset"))
    halves = render_ground_truth(assets, env, GroundTruthSettings(spp=256, seed=4), cache=False).halves
    halves = halves.astype(np.float64)
    covered = (halves[..., 3].mean(axis=0) >= 1.0).astype(np.float64)
    variance = ((halves[0, ..., :3] - halves[1, ..., :3]) / 2) ** 2
    exact = estimate_lighting(reference_image(gbuffer, env).image, gbuffer, degree=2, alpha=covered)
    rendered = estimate_lighting(halves[..., :3].mean(axis=0), gbuffer, degree=2, alpha=covered, variance=variance)
    k = norm.isf((1 - (1 - 1e-3) ** (1 / exact.coefficients.size)) / 2)
    z = (rendered.coefficients - exact.coefficients) / rendered.standard_error
    assert np.max(np.abs(z)) < k, f"max |z| = {np.max(np.abs(z)):.2f} (limit {k:.2f})"


def test_estimate_command_writes_coefficients_the_gate_reads(sphere, tmp_path, capsys):
    from harness.gate.external import read_coefficients_file
    from harness.render.output import write_exr

    _, _, gbuffer = sphere
    truth = project(load_environment("courtyard"), 2).values
    rgb = shade_sh(gbuffer, truth)
    rgba = np.concatenate([rgb, gbuffer.mask[..., None].astype(np.float32)], axis=-1)
    image = tmp_path / "courtyard.exr"
    write_exr(image, rgba)
    out = tmp_path / "courtyard.json"
    assert main(["estimate", str(image), "--scene", "sphere", "--envmap", "courtyard", "--subpixel", "1",
                 "-o", str(out)]) == 0
    assert "wrote" in capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert doc["method"] == "estimate" and doc["degree"] == 2 and doc["unobservable"] == []
    raw, convention, _, envmap = read_coefficients_file(out)
    assert convention == "ours" and envmap == "courtyard"
    assert _relative(raw, truth) < EXACT


def test_estimate_refuses_a_wrong_size_and_an_ldr_image(sphere, tmp_path):
    from harness.errors import UserError
    from harness.render.output import write_exr

    _, _, gbuffer = sphere
    with pytest.raises(UserError, match="the scene renders 128x128"):
        estimate_lighting(np.ones((64, 64, 3)), gbuffer)
    small = tmp_path / "x.png"
    small.write_bytes(b"\x89PNG")
    assert main(["estimate", str(small), "--scene", "sphere"]) == 2
    write_exr(tmp_path / "y.exr", np.ones((128, 128, 3), np.float32))
    assert main(["estimate", str(tmp_path / "y.exr"), "--scene", "sphere", "--degree", "-1"]) == 2
