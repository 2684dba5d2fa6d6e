"""SH windows and automatic deringing (harness.sh.windows)."""

import numpy as np
import pytest

from harness.conventions import n_coefficients
from harness.envmap import load_environment, synthetic
from harness.projection import project
from harness.sh.basis import sh_basis
from harness.sh.convolution import irradiance_coefficients
from harness.sh.windows import (
    WINDOW_NAMES,
    apply_window,
    auto_deringing_strength,
    fibonacci_sphere,
    minimum_irradiance,
    per_coefficient,
    window_weights,
)

# The bound for "non-negative": float64 sums of ~100 terms of size ~1e3
# (the sun's coefficients) are exact to ~1e-12 relative; 1e-6 absolute leaves
# room only for a real (if tiny) negative lobe, which is what must not remain.
NON_NEGATIVE = -1e-6
# Independent check of the minimum: this many Fibonacci directions (spacing
# ~6 mrad, 7x finer than the 8192 the implementation starts from).
DENSE_POINTS = 400_000


def dense_minimum(coefficients) -> float:
    """Brute-force minimum irradiance over DENSE_POINTS directions, every channel."""
    c = np.asarray(coefficients, dtype=np.float64)
    degree = int(round(np.sqrt(c.shape[0]))) - 1
    return float((sh_basis(fibonacci_sphere(DENSE_POINTS), degree) @ irradiance_coefficients(c)).min())


@pytest.fixture(scope="module")
def city():
    return project(load_environment("city"), 8).values


@pytest.fixture(scope="module")
def bare_sun():
    """A 3 degree disc sun on a black sky: rings at every degree (no sky to lift the lobes)."""
    return project(synthetic.sun_disc(sky_radiance=0.0, height=256), 8).values


# ------------------------------------------------------------------ weights
@pytest.mark.parametrize("name", [w for w in WINDOW_NAMES if w != "auto"])
@pytest.mark.parametrize("degree", [0, 1, 2, 4, 8, 20])
def test_window_is_one_at_l0_and_non_increasing(name, degree):
    for strength in (1e-4, 1e-3, 0.2):
        w = window_weights(name, degree, strength)
        assert w.shape == (degree + 1,)
        assert w[0] == 1.0
        assert np.all(np.diff(w) <= 0.0), w
        assert np.all(w >= 0.0) and np.all(w <= 1.0)


@pytest.mark.parametrize("degree", [1, 2, 4, 8])
def test_auto_window_is_one_at_l0_and_non_increasing(bare_sun, degree):
    c = bare_sun[: n_coefficients(degree)]
    windowed, lam = apply_window(c, "auto")
    ratio = windowed[:, 1] / c[:, 1]  # per coefficient: w_l
    per_band = np.array([ratio[l * l] for l in range(degree + 1)])
    np.testing.assert_allclose(ratio, per_coefficient(per_band), rtol=1e-12)
    assert per_band[0] == 1.0 and np.all(np.diff(per_band) <= 0.0)
    np.testing.assert_allclose(per_band, window_weights("laplacian", degree, lam), rtol=1e-12)


def test_window_formulas():
    """Hann (1 + cos(pi l/(L+1)))/2, Lanczos sinc(l/(L+1)), Laplacian 1/(1 + lambda l^2 (l+1)^2)."""
    np.testing.assert_allclose(window_weights("hann", 2), [1.0, 0.75, 0.25])
    np.testing.assert_allclose(window_weights("lanczos", 1), [1.0, 2 / np.pi])
    np.testing.assert_allclose(window_weights("laplacian", 2, 0.5), [1.0, 1 / 3, 1 / 19])
    np.testing.assert_array_equal(window_weights("none", 3), np.ones(4))


def test_window_argument_errors():
    with pytest.raises(ValueError, match="apply_window"):
        window_weights("auto", 4)
    with pytest.raises(ValueError, match="unknown window 'box'"):
        window_weights("box", 4)
    with pytest.raises(ValueError, match="strength"):
        window_weights("laplacian", 4, -1.0)


# ---------------------------------------------------------------- deringing
def test_auto_deringing_on_city_at_degree_8(city):
    """The issue's check: min irradiance >= -1e-6 on the city (sun) map at degree 8."""
    windowed, lam = apply_window(city, "auto")
    assert dense_minimum(windowed) >= NON_NEGATIVE
    assert minimum_irradiance(windowed)[0] >= NON_NEGATIVE
    # measured: city's irradiance does not ring at degree 8 (the sky lifts the sun's lobes), so the
    # weakest window is no window at all
    assert lam == 0.0
    np.testing.assert_array_equal(windowed, city)


@pytest.mark.parametrize("source,degree", [("city", 1), ("bare_sun", 1), ("bare_sun", 2), ("bare_sun", 4),
                                           ("bare_sun", 8)])
def test_auto_deringing_removes_real_ringing_with_the_weakest_window(request, source, degree):
    c = request.getfixturevalue(source)[: n_coefficients(degree)]
    before = dense_minimum(c)
    assert before < -0.01 * np.pi * c[0].min() / np.sqrt(4 * np.pi)  # it really rings: > 1 % of mean E below 0
    windowed, lam = apply_window(c, "auto")
    assert lam > 0.0
    assert dense_minimum(windowed) >= NON_NEGATIVE
    # the weakest such window: 1 % less smoothing rings again
    weaker = c * per_coefficient(window_weights("laplacian", degree, 0.99 * lam))[:, None]
    assert minimum_irradiance(weaker)[0] < 0.0


def test_minimum_irradiance_finds_the_dip_between_grid_points(bare_sun):
    c = bare_sun[: n_coefficients(8)]
    grid = float((sh_basis(fibonacci_sphere(), 8) @ irradiance_coefficients(c)).min())
    refined, where = minimum_irradiance(c)
    assert refined <= grid
    assert refined <= dense_minimum(c) + 1e-9
    assert np.linalg.norm(where) == pytest.approx(1.0)
    e = sh_basis(where[None], 8) @ irradiance_coefficients(c)
    assert e.min() == pytest.approx(refined, abs=1e-12)


def test_auto_strength_of_a_nonnegative_map_is_zero():
    c = project(synthetic.constant([1.0, 2.0, 0.5], height=16), 6).values
    assert auto_deringing_strength(c) == 0.0
    assert auto_deringing_strength(c[:1]) == 0.0


def test_auto_strength_is_remembered_per_coefficient_values(bare_sun, monkeypatch):
    """A second ask for the same coefficient values (a copy too) returns the first answer without a bisection;
    other values and another tolerance are computed afresh."""
    import harness.sh.windows as w

    calls = []
    real = w._auto_deringing_strength
    monkeypatch.setattr(w, "_auto_deringing_strength", lambda *a: calls.append(a) or real(*a))
    w._remembered_strength.cache_clear()
    c = bare_sun[: n_coefficients(6)].copy()
    first = auto_deringing_strength(c)
    assert first > 0.0 and len(calls) == 1
    assert auto_deringing_strength(np.array(c)) == first and len(calls) == 1
    assert apply_window(c, "auto")[1] == first and len(calls) == 1
    auto_deringing_strength(c * 1.5)
    auto_deringing_strength(c, tolerance=1e-3)
    assert len(calls) == 3
    assert auto_deringing_strength(c) == real(c, 1e-4, 8)


def test_apply_window_returns_the_strength():
    c = project(synthetic.gradient_sky(height=32), 4).values
    assert apply_window(c, "laplacian", 0.01)[1] == 0.01
    assert apply_window(c, "hann")[1] == 0.0
    np.testing.assert_array_equal(apply_window(c, "none")[0], c)
