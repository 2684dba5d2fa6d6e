"""Metrics: known answers, noise debiasing calibrated by simulation, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness.metrics import (
    LUMINANCE,
    Metrics,
    compute_metrics,
    error_maps,
    error_statistics,
    tone_map,
)

H, W = 24, 32


@pytest.fixture
def scene_like(rng):
    """A smooth positive 'reference' image and a disc mask."""
    y, x = np.mgrid[0:H, 0:W]
    base = 1.0 + 0.5 * np.sin(x / 5.0)[..., None] * np.array([1.0, 0.8, 0.6]) + 0.2 * (y / H)[..., None]
    mask = (x - W / 2) ** 2 + (y - H / 2) ** 2 < (0.45 * H) ** 2
    return base.astype(np.float64), mask


def test_identical_images(scene_like):
    ref, mask = scene_like
    m = compute_metrics(ref, ref, mask, np.zeros_like(ref))
    assert m.rmse == 0 and m.rel_rmse == 0 and m.mae == 0 and m.max_error == 0
    assert m.psnr == math.inf
    assert m.ssim == pytest.approx(1.0)
    assert m.flip == pytest.approx(0.0, abs=1e-6)
    assert m.negative_fraction == 0
    assert m.n_pixels == int(mask.sum())


def test_known_offset(scene_like):
    ref, mask = scene_like
    est = ref + 0.1
    m = compute_metrics(ref, est, mask, perceptual=False)
    ym = ref[mask]
    assert m.rmse == pytest.approx(0.1)
    assert m.mae == pytest.approx(0.1)
    assert m.max_error == pytest.approx(0.1)
    assert m.rel_rmse == pytest.approx(0.1 / np.sqrt(np.mean(ym ** 2)))
    assert m.psnr == pytest.approx(10 * np.log10(ym.max() ** 2 / 0.01))
    assert m.channels["luminance"].rmse == pytest.approx(0.1 * LUMINANCE.sum())
    # without a variance there is no debiased figure
    assert math.isnan(m.rel_rmse_debiased)
    assert m.to_dict()["rel_rmse_debiased"] is None


def test_pixels_outside_the_mask_do_not_count(scene_like):
    ref, mask = scene_like
    est = ref.copy()
    est[~mask] = 1e6
    assert compute_metrics(ref, est, mask, perceptual=False).rmse == 0


def test_negative_fraction(scene_like):
    ref, mask = scene_like
    est = ref.copy()
    idx = np.argwhere(mask)[:10]
    est[idx[:, 0], idx[:, 1], 2] = -0.5
    assert compute_metrics(ref, est, mask, perceptual=False).negative_fraction == pytest.approx(10 / mask.sum())


def _noisy_reference(rng, truth, sigma):
    """Two half renders A, B (independent, variance 2 sigma^2 each) so (A+B)/2 has variance sigma^2."""
    a = truth + rng.normal(size=truth.shape) * sigma * math.sqrt(2)
    b = truth + rng.normal(size=truth.shape) * sigma * math.sqrt(2)
    return 0.5 * (a + b), 0.25 * (a - b) ** 2


def test_debiased_mse_recovers_the_true_error(rng, scene_like):
    truth, mask = scene_like
    sigma = 0.05 * truth  # heteroscedastic, like path tracing
    ref, var = _noisy_reference(rng, truth, sigma)
    bias = 0.02 * np.sin(np.arange(W) / 3.0)[None, :, None] * truth
    est = truth + bias
    m = compute_metrics(ref, est, mask, var, perceptual=False)
    true_mse = float(np.mean(bias[mask] ** 2))
    # within 3 standard errors of the truth ...
    assert abs(m.mse_debiased - true_mse) < 3 * m.mse_debiased_stderr
    # ... while the raw MSE is off by the noise
    assert m.mse - true_mse > 3 * m.mse_debiased_stderr
    assert m.noise_variance == pytest.approx(np.mean(sigma[mask] ** 2), rel=0.15)
    assert m.gt_noise_rel_rmse == pytest.approx(math.sqrt(m.noise_variance) / math.sqrt(np.mean(ref[mask] ** 2)))
    assert m.rel_rmse_debiased == pytest.approx(math.sqrt(m.mse_debiased) / math.sqrt(np.mean(ref[mask] ** 2)))


def test_debiased_z_is_standard_normal_for_an_exact_estimate(rng, scene_like):
    """Over many noise draws, z of the exact answer has mean ~0 and sd ~1."""
    truth, mask = scene_like
    sigma = 0.05 * truth
    zs = []
    for _ in range(300):
        ref, var = _noisy_reference(rng, truth, sigma)
        zs.append(compute_metrics(ref, truth, mask, var, perceptual=False).debiased_z)
    zs = np.array(zs)
    n = len(zs)
    # sampling error of the mean is 1/sqrt(n), of the sd ~ 1/sqrt(2n): 4 of each
    assert abs(zs.mean()) < 4 / math.sqrt(n)
    assert abs(zs.std(ddof=1) - 1.0) < 4 / math.sqrt(2 * n)


def test_luminance_variance_defaults_to_correlated_channels(rng, scene_like):
    truth, mask = scene_like
    var = np.full_like(truth, 0.01)
    m = compute_metrics(truth, truth, mask, var, perceptual=False)
    assert m.channels["luminance"].noise_variance == pytest.approx((LUMINANCE.sum() * 0.1) ** 2)
    lum_var = np.full(truth.shape[:2], 0.002)
    m = compute_metrics(truth, truth, mask, var, luminance_noise_variance=lum_var, perceptual=False)
    assert m.channels["luminance"].noise_variance == pytest.approx(0.002)


def test_perceptual_metrics_rank_errors(scene_like):
    ref, mask = scene_like
    small = compute_metrics(ref, ref * 1.02, mask)
    large = compute_metrics(ref, ref * 1.3, mask)
    assert 0 < small.flip < large.flip
    assert 1 >= small.ssim > large.ssim


def test_to_dict_has_the_headline_keys(scene_like):
    ref, mask = scene_like
    d = compute_metrics(ref, ref * 1.1, mask, np.full_like(ref, 1e-4)).to_dict()
    for key in ("rmse", "rel_rmse", "rel_rmse_debiased", "gt_noise_rel_rmse", "psnr", "ssim", "flip",
                "negative_fraction", "rel_mse", "mae", "max_error", "mse_debiased", "mse_debiased_stderr"):
        assert key in d and d[key] is not None, key
    assert set(d["channels"]) == {"r", "g", "b", "luminance"}
    import json

    json.dumps(d)  # finite numbers or None only


def test_error_maps(scene_like):
    ref, mask = scene_like
    est = ref * 1.1
    maps = error_maps(ref, est, mask)
    assert maps.signed.shape == (H, W, 3) and maps.absolute.shape == (H, W)
    assert np.all(maps.signed[~mask] == 0) and np.all(maps.absolute[~mask] == 0)
    np.testing.assert_allclose(maps.relative[mask], 0.1 * (ref[mask] @ LUMINANCE)
                               / (ref[mask] @ LUMINANCE + 1e-2 * (ref[mask] @ LUMINANCE).mean()), rtol=1e-5)


def test_tone_map_is_monotone_and_bounded():
    x = np.linspace(-1, 100, 200)[:, None].repeat(3, 1)
    t = tone_map(x, 1.0)
    assert np.all(np.diff(t[:, 0]) >= 0) and t.min() == 0 and t.max() < 1


@pytest.mark.parametrize("kwargs, message", [
    ({"reference": np.zeros((4, 4)), "estimate": np.zeros((4, 4))}, "reference must be an"),
    ({"reference": np.zeros((4, 4, 3)), "estimate": np.zeros((4, 5, 3))}, "estimate shape"),
    ({"reference": np.zeros((4, 4, 3)), "estimate": np.zeros((4, 4, 3)), "mask": np.zeros((4, 4), bool)},
     "the shape covers no pixel"),
    ({"reference": np.zeros((4, 4, 3)), "estimate": np.zeros((4, 4, 3)), "noise_variance": np.zeros((4, 4))},
     "noise_variance must have shape"),
])
def test_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        compute_metrics(**kwargs)


def test_error_statistics_on_vectors():
    s = error_statistics(np.array([1.0, 2.0]), np.array([1.0, 4.0]))
    assert s.mse == pytest.approx(2.0) and s.max_error == pytest.approx(2.0)
    assert isinstance(compute_metrics(np.ones((8, 8, 3)), np.ones((8, 8, 3)), perceptual=False), Metrics)


# ------------------------------------------------------------ resolution and display
from harness.metrics import RESOLVED_Z, format_error, is_resolved  # noqa: E402


@pytest.mark.parametrize("value, text", [(0.513, "51.3 %"), (0.0284, "2.84 %"), (0.00125, "0.12 %"),
                                         (0.0000423, "0.0042 %"), (0.00000123, "1.2e-04 %"), (0.0000123, "0.0012 %"), (0.0, "0 %"),
                                         (None, "–"), (float("nan"), "–")])
def test_format_error_never_rounds_to_zero(value, text):
    assert format_error(value) == text


def test_unresolved_error_is_formatted_as_its_bound():
    assert format_error(0.0, 0.0031, False) == "< 0.31 %"
    assert format_error(0.002, 0.0000311, False) == "< 0.0031 %"
    assert format_error(None, None, False) == "unresolved"
    assert is_resolved(RESOLVED_Z) and not is_resolved(RESOLVED_Z - 1e-9) and is_resolved(float("nan"))


def test_upper_bound_covers_95_percent_of_noise_only_points(rng):
    """Estimate = truth: the 95 % one-sided bound of the (zero) error ... and the debiased MSE under the
    null is unbiased, so about 5 % of bounds of mse fall below 0 (bound = 0 then)."""
    t = rng.uniform(1.0, 2.0, (4000, 3))
    sigma = 0.05
    below, zs = 0, []
    for _ in range(200):
        a = t + rng.normal(0, sigma * np.sqrt(2), t.shape)
        b = t + rng.normal(0, sigma * np.sqrt(2), t.shape)
        s = error_statistics((a + b) / 2, t, (a - b) ** 2 / 4)
        zs.append(s.debiased_z)
        below += s.mse_debiased + 1.6448536269514722 * s.mse_debiased_stderr < 0
        assert s.rel_rmse_upper >= s.rel_rmse_debiased
    # P(bound < 0) = 5 %: binomial(200, 0.05) has sd 3.1
    assert 0 <= below <= 22
    assert np.mean(np.asarray(zs) >= RESOLVED_Z) < 0.03  # z >= 3 by chance: 0.13 % expected


@pytest.mark.parametrize("correlated", [True, False])
def test_rel_sq_noise_stderr_predicts_the_rerender_spread(rng, correlated):
    """The GT-noise standard error of rel_sq_debiased against its spread over re-rendered GTs.

    Fully correlated channels are the formula's assumption (it is then unbiased); with independent
    channels it is an upper bound (at most sqrt(3) high)."""
    t = rng.uniform(1.0, 2.0, (3000, 1)) * np.array([1.0, 0.9, 0.7])
    # a structured error of one sign across channels (as SH ringing is), well above the noise
    x = t * (1.0 + 0.3 * (rng.uniform(size=(3000, 1)) - 0.5))
    sigma = 0.02
    qs, ses, spread = [], [], []
    for _ in range(300):
        shape = (t.shape[0], 1) if correlated else t.shape
        na = rng.normal(0, sigma * np.sqrt(2), shape) * np.ones(t.shape)
        nb = rng.normal(0, sigma * np.sqrt(2), shape) * np.ones(t.shape)
        a, b = t + na, t + nb
        s = error_statistics((a + b) / 2, x, (a - b) ** 2 / 4)
        qs.append(s.rel_sq_debiased)
        ses.append(s.rel_sq_noise_stderr)
        spread.append(s.mse_debiased_stderr / np.mean(((a + b) / 2) ** 2))
    ratio = np.mean(ses) / np.std(qs, ddof=1)  # the std of 300 draws is known to ~4 %
    if correlated:
        assert 0.88 < ratio < 1.12
    else:
        assert 1.0 < ratio < 1.8
    assert np.mean(spread) > 2 * np.std(qs)  # the pixel spread overstates it for structured errors


@pytest.mark.parametrize("points", [1, 5])
def test_batch_statistics_leave_their_inputs_alone_and_equal_the_one_point_form(points):
    """The point-major copy is a copy even when P = 1 (then the (P, M, C) view is already contiguous)."""
    from harness.metrics import error_statistics_batch

    rng = np.random.default_rng(3)
    y, var = rng.uniform(0.5, 1.5, (400, 3)), rng.uniform(1e-4, 2e-4, (400, 3))
    x = y[..., None] * (1 + 0.05 * rng.standard_normal((400, 3, points)))
    before = x.copy()
    batch = error_statistics_batch(y, x, var)
    np.testing.assert_array_equal(x, before)
    for p in range(points):
        one = error_statistics(y, x[..., p], var)
        diff = x[..., p] - y
        assert one.mse == pytest.approx(float(np.mean(diff ** 2)), rel=1e-12)
        assert one.max_error == pytest.approx(float(np.abs(diff).max()), rel=1e-12)
        per_pixel = (diff ** 2).mean(axis=1) - var.mean(axis=1)
        assert one.mse_debiased_stderr == pytest.approx(float(per_pixel.std(ddof=1) / np.sqrt(400)), rel=1e-12)
        assert batch["mse_debiased"][p] == pytest.approx(float(per_pixel.mean()), rel=1e-12)


def test_preview_lookup_equals_tone_map_then_rounding():
    """The preview's step lookup gives the bytes of rounding tone_map itself, over 12 decades and negatives."""
    from harness.report.images import preview, to_uint8

    rng = np.random.default_rng(5)
    image = 10.0 ** rng.uniform(-6, 6, (64, 64, 3)) * rng.choice([-1.0, 1.0], (64, 64, 3), p=[0.1, 0.9])
    image[0, :4] = np.array([0.0, 1.0, 1e30, -1e30])[:, None]
    for exposure in (0.3, 1.0, 7.5):
        expected = to_uint8(tone_map(image, exposure))
        np.testing.assert_array_equal(preview(image, exposure), expected)
    ramp = np.linspace(0.0, 4.0, 200_001)[:, None, None] * np.ones((1, 1, 3))  # every step, both sides of it
    np.testing.assert_array_equal(preview(ramp, 1.0), to_uint8(tone_map(ramp, 1.0)))
