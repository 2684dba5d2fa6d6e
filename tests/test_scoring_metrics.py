"""The scoring metrics against independent computations, and how they print a zero."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from scipy.spatial.distance import cosine

from harness.scoring.metrics import (METRICS, angular_error, format_metric, image_metrics_batch, psnr, relative_rmse,
                                     rmse, scale_invariant_scale, si_rmse, summarize)


@pytest.fixture
def pair():
    rng = np.random.default_rng(3)
    truth = rng.uniform(0.1, 2.0, size=(12, 10, 3))
    estimate = 0.7 * truth + rng.normal(0, 0.05, size=truth.shape)
    mask = rng.random((12, 10)) > 0.3
    return truth, estimate, mask


def test_si_rmse_closed_form_is_the_minimum_over_the_scale(pair):
    truth, estimate, mask = pair
    y, x = truth[mask], estimate[mask]
    # brute force: the rmse of s x over a fine grid of s, then refined by a bounded scalar search
    grid = np.linspace(0.5, 2.5, 20001)
    errors = [math.sqrt(np.mean((s * x - y) ** 2)) for s in grid]
    s_grid = grid[int(np.argmin(errors))]
    search = minimize_scalar(lambda s: np.mean((s * x - y) ** 2), bounds=(s_grid - 1e-3, s_grid + 1e-3),
                             method="bounded", options={"xatol": 1e-12})
    assert scale_invariant_scale(truth, estimate, mask) == pytest.approx(search.x, abs=1e-7)
    assert si_rmse(truth, estimate, mask) == pytest.approx(math.sqrt(search.fun), rel=1e-9)
    assert si_rmse(truth, estimate, mask) <= min(errors) + 1e-12
    assert si_rmse(truth, estimate, mask) < rmse(truth, estimate, mask)


def test_angular_error_against_scipy_cosine_distance(pair):
    truth, estimate, mask = pair
    y, x = truth[mask], estimate[mask]
    # independent: scipy's cosine distance per pixel, angle = arccos(1 - d)
    expected = np.mean([math.degrees(math.acos(min(1.0, 1.0 - cosine(a, b)))) for a, b in zip(x, y)])
    assert angular_error(truth, estimate, mask) == pytest.approx(expected, rel=1e-6)


def test_angular_error_of_a_known_rotation_and_of_zero_pixels():
    y = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    x = np.array([[1.0, 1.0, 0.0], [0.0, 2.0, 0.0], [1.0, 1.0, 1.0]])
    # 45 degrees and 0 degrees; the black truth pixel has no direction and is left out
    assert angular_error(y, x) == pytest.approx(22.5, abs=1e-12)
    assert math.isnan(angular_error(np.zeros((2, 3)), np.ones((2, 3))))


def test_rmse_psnr_relative_rmse_by_hand():
    y = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    x = y + np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    mse = 2.0 / 6.0
    assert rmse(y, x) == pytest.approx(math.sqrt(mse))
    assert relative_rmse(y, x) == pytest.approx(math.sqrt(mse) / math.sqrt(91.0 / 6.0))
    assert psnr(y, x) == pytest.approx(10 * math.log10(36.0 / mse))  # peak: the truth's largest value
    assert psnr(y, x, peak=1.0) == pytest.approx(10 * math.log10(1.0 / mse))
    assert psnr(y, y) == math.inf


def test_batch_agrees_with_the_single_image_functions(pair):
    truth, estimate, mask = pair
    y = truth[mask]
    xs = np.stack([estimate[mask], 1.3 * estimate[mask], y])
    out = image_metrics_batch(y, xs)
    for p in range(2):
        assert out["rmse"][p] == pytest.approx(rmse(y, xs[p]))
        assert out["rel_rmse"][p] == pytest.approx(relative_rmse(y, xs[p]))
        assert out["si_rmse"][p] == pytest.approx(si_rmse(y, xs[p]))
        assert out["angular_error"][p] == pytest.approx(angular_error(y, xs[p]))
        assert out["psnr"][p] == pytest.approx(psnr(y, xs[p]))
    # the truth against itself: every error exactly zero, PSNR infinite
    assert out["rmse"][2] == 0 and out["si_rmse"][2] == 0 and out["angular_error"][2] == 0
    assert out["psnr"][2] == math.inf and out["scale"][2] == 1.0


def test_the_truth_against_itself_prints_as_a_bound_never_zero():
    floor = 1.2e-7
    for metric in ("rmse", "si_rmse", "angular_error", "rel_rmse"):
        text = format_metric(0.0, metric, floor=floor)
        assert text.startswith("< ") and "0.00" not in text, text
    assert format_metric(0.0, "rmse", floor=floor) == "< 1.2e-07"
    assert format_metric(0.0, "rel_rmse", floor=floor) == "< 1.2e-05%"
    assert format_metric(math.inf, "psnr", floor=140.0) == "> 140.0 dB"
    assert format_metric(0.0123, "rel_rmse", floor=floor) == "1.23%"


def test_summary_mean_median_and_a_reproducible_bootstrap_interval():
    values = np.random.default_rng(0).lognormal(size=200)
    a, b = summarize(values), summarize(values)
    assert a == b  # fixed seed
    assert a.mean == pytest.approx(values.mean()) and a.median == pytest.approx(np.median(values))
    assert a.low < a.mean < a.high
    # the interval's width is about 2 x 1.96 standard errors of the mean
    se = values.std(ddof=1) / math.sqrt(values.size)
    assert (a.high - a.low) == pytest.approx(2 * 1.96 * se, rel=0.2)
    assert summarize([1.0]).low is None and summarize([2.0, 2.0]).low is None
    assert summarize([math.nan, 1.0, 3.0]).n == 2


def test_every_metric_has_a_label_in_the_reports():
    from harness.scoring.report import LABELS

    assert set(METRICS) == set(LABELS)
