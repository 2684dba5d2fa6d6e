"""SH projection: exact quadrature, MC samplers, cubemaps, rotation."""

import numpy as np
import pytest
from reference import brute_force_projection

from harness.conventions import n_coefficients, sh_index
from harness.envmap import Environment, load_environment, synthetic
from harness.envmap.cubemap import CubeMap, face_directions, from_cross, from_function, to_cross
from harness.envmap.io import environment_from_cubemap
from harness.projection import SAMPLERS, project, project_cubemap, project_mc_nested
from harness.sh.basis import sh_basis
from harness.sh.rotation import band_matrices, rotate_coefficients, rotation_matrix

QUADRATURE_ROUNDING = 1e-12  # relative; both sides are float64 sums of ~1e5 terms


def relative_error(estimate, reference):
    return np.linalg.norm(estimate - reference) / np.linalg.norm(reference)


# ---------------------------------------------------------------- quadrature
@pytest.mark.parametrize("rotated", [False, True])
def test_quadrature_is_the_exact_integral_of_mitsubas_function(rng, rotated):
    env = Environment(rng.uniform(0, 1, (17, 34, 3)))
    if rotated:
        env = env.with_rotation(rotation_matrix([0.3, -1, 2], 70))
    fast = project(env, 8).values
    slow = brute_force_projection(env, 8, gauss_points=8)
    assert relative_error(fast, slow) < QUADRATURE_ROUNDING


def test_constant_map_gives_sqrt_4pi_value():
    """User mistake: a missing 4 pi or sqrt(4 pi). L00 = sqrt(4 pi) * radiance."""
    c = project(synthetic.constant([2.0, 1.0, 0.5], height=16), 6).values
    np.testing.assert_allclose(c[0], np.sqrt(4 * np.pi) * np.array([2.0, 1.0, 0.5]), rtol=1e-13)
    assert np.abs(c[1:]).max() < 1e-13


@pytest.mark.parametrize("l,m", [(1, -1), (1, 0), (1, 1), (2, -2), (3, 1), (4, 0), (5, -3)])
def test_single_sh_function_recovers_its_coefficient(l, m):
    """Bilinear interpolation of Y_lm samples differs from Y_lm by O(h^2): halving h divides the error by ~4."""
    errors = []
    for height in (64, 128):
        c = project(synthetic.sh_function(l, m, height=height), 6).values[:, 0]
        target = np.zeros_like(c)
        target[sh_index(l, m)] = 1.0
        errors.append(np.abs(c - target).max())
    assert errors[1] < 0.35 * errors[0]  # second-order convergence (ratio 1/4)
    h = np.pi / 127
    assert errors[1] < (l * (l + 1)) * h * h  # |f''| <= l(l+1) |f|, interpolation error <= h^2 |f''| / 8 (x ~8 for sin^-1 near poles)


def test_band_limited_map_is_recovered_by_quadrature():
    errors = []
    for height in (64, 128, 256):
        env, c = synthetic.band_limited(4, seed=1, height=height)
        errors.append(relative_error(project(env, 4).values, c))
        # and nothing leaks above the band limit beyond the interpolation error
        assert np.abs(project(env, 6).values[n_coefficients(4):]).max() < 4 * errors[-1] * np.abs(c).max()
    assert errors[2] < 0.35 * errors[1] < 0.35**2 * errors[0]
    assert errors[2] < 1e-4


# Row transforms: the FFT path against the direct DFT product, both float64 sums of W terms of
# unit size (relative rounding ~ sqrt(W) eps ~ 1e-14; 1e-12 leaves room, a wrong phase or
# weight is O(1)).
ROW_ROUNDING = 1e-12


@pytest.mark.parametrize("width,degree", [(64, 32), (64, 31), (65, 32), (256, 128), (512, 40), (7, 3), (4096, 130)])
def test_fft_rows_equal_the_dft_rows(rng, width, degree):
    from harness.projection import quadrature

    bitmap = rng.uniform(0, 1, (5, width, 3)).astype(np.float32)
    fft = quadrature._row_transform(bitmap, degree, "fft")
    dft = quadrature._row_transform(bitmap, degree, "dft")
    assert np.abs(fft - dft).max() < ROW_ROUNDING * np.abs(dft).max()


def test_fft_rows_refuse_a_degree_above_half_the_width(rng):
    from harness.projection import quadrature

    with pytest.raises(ValueError, match="degree <= W/2"):
        quadrature._row_transform(rng.uniform(0, 1, (3, 16, 1)), 9, "fft")
    assert not quadrature._use_fft(16, 9)  # auto falls back to the DFT, which aliases correctly


@pytest.mark.parametrize("rows", ["fft", "dft"])
def test_projection_at_degree_128_is_the_exact_integral_of_a_band_limited_map(monkeypatch, rows):
    """Degree 128 on a 129 x 256 band-limited map: either row transform, the folded column weights, all (l, m) regimes.

    Reference: an independent 8 x 8-point Gauss product rule on every cell of
    Mitsuba's bilinear function (``env.eval``) against scipy's Y_lm, in the
    map's own +Y-polar frame, where Y_lm(theta, phi) = N P_l^m(cos pi v) trig(m 2 pi u)
    separates, so scipy evaluates P_l^m at the 1024 theta nodes only. The
    cell integrand is linear times Y_lm, whose phase moves by < 129 pi / 128
    ~ 3.2 rad across a cell: 8 nodes integrate it to ~1e-15 relative. The
    world-frame result is this one rotated by the (reflecting) frame change,
    checked at high degree in test_rotation.py.
    """
    from scipy.special import sph_harm_y

    from harness.conventions import uv_to_direction
    from harness.projection import quadrature

    env, _ = synthetic.band_limited(24, seed=3, height=129, width=256)
    H, W = env.height, env.width
    monkeypatch.setattr(quadrature, "FFT_MIN_DEGREE", 0 if rows == "fft" else 1 << 30)
    assert quadrature._use_fft(W, 128) == (rows == "fft")
    fast = quadrature.project_latlong_polar(env.bitmap, 128)
    t, w = np.polynomial.legendre.leggauss(8)
    f, w = (t + 1) / 2, w / 2
    u = ((np.arange(W) + 0.5)[:, None] + f[None, :]).ravel() / W
    v = (np.arange(H - 1)[:, None] + f[None, :]).ravel() / (H - 1)
    wu, wv = np.tile(w, W) / W, np.tile(w, H - 1) / (H - 1)
    U, V = np.meshgrid(u, v)
    radiance = env.eval(uv_to_direction(U, V) @ env.to_world.T)  # (v, u, 3)
    theta, phi = np.pi * v, 2 * np.pi * u
    weight_v = wv * np.pi * np.sin(theta)  # d theta sin theta
    weight_u = wu * 2 * np.pi  # d phi
    scale = np.linalg.norm(fast)
    for l, m in [(0, 0), (1, -1), (7, 3), (24, -24), (25, 2), (64, 0), (64, -33), (100, 99), (127, -5),
                 (128, 128), (128, -128), (128, 1)]:
        legendre = sph_harm_y(l, abs(m), theta, 0.0).real * (-1.0) ** abs(m)  # N P_l^|m|, no CS phase
        if m == 0:
            trig = np.ones_like(phi)
        else:
            legendre = legendre * np.sqrt(2.0)
            trig = np.cos(m * phi) if m > 0 else np.sin(-m * phi)
        reference = np.einsum("v,u,vuc->c", legendre * weight_v, trig * weight_u, radiance)
        assert np.abs(fast[l * (l + 1) + m] - reference).max() < 1e-10 * scale, (l, m)


@pytest.mark.parametrize("degree", [128, pytest.param(256, marks=pytest.mark.slow)])
def test_rotation_at_high_degree_satisfies_its_definition(rng, degree):
    """Y_l(Q x) = A^l Y_l(x) at l <= 256 for the quadrature's (reflecting) frame change and a rotation."""
    from conftest import random_directions

    from harness.projection.quadrature import ENVMAP_TO_POLAR
    from harness.sh.rotation import SHRotation

    x = random_directions(rng, 12)
    for Q in (ENVMAP_TO_POLAR, rotation_matrix([3, 1, 2], 123)):
        lhs = sh_basis(x @ Q.T, degree)
        rhs = SHRotation.of(Q).apply(sh_basis(x, degree).T).T
        # |Y_l| <= sqrt((2l+1)/4pi) ~ 4.5; the recurrence's rounding grows ~ l eps
        assert np.abs(lhs - rhs).max() < 1e-11


@pytest.mark.slow
@pytest.mark.parametrize("name", ["city", "courtyard", "forest", "studio", "sunset"])
def test_bundled_maps_agree_with_independent_high_order_quadrature(name):
    env = load_environment(name)
    fast = project(env, 8).values
    slow = brute_force_projection(env, 8, gauss_points=3)
    assert relative_error(fast, slow) < 1e-4


# --------------------------------------------------------------------- MC
def smooth_env():
    return synthetic.gradient_sky(height=64)


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_mc_sampler_is_unbiased(variant, sampler):
    env = smooth_env()
    exact = project(env, 2).values
    seeds = 48
    estimates = np.stack([project(env, 2, method="mc", sampler=sampler, n_samples=512, seed=s).values
                          for s in range(seeds)])
    mean = estimates.mean(0)
    stderr = estimates.std(0, ddof=1) / np.sqrt(seeds)
    # 27 coefficients: k = 4 keeps the family-wise false-alarm rate < 0.2 %
    assert np.all(np.abs(mean - exact) <= 4 * stderr + 1e-12)


def test_mc_uses_4pi_over_n(variant):
    """User mistake: a missing 4 pi in the MC estimator. Constant radiance 1 -> L00 = sqrt(4 pi) exactly."""
    env = synthetic.constant(1.0, height=16)
    for sampler in SAMPLERS:
        c = project(env, 0, method="mc", sampler=sampler, n_samples=1000, seed=0).values
        np.testing.assert_allclose(c[0], np.sqrt(4 * np.pi), rtol=2e-6 if sampler != "importance" else 1e-2)


def test_uniform_mc_converges_as_inverse_sqrt_n(variant):
    env = smooth_env()
    exact = project(env, 4).values
    counts = [100, 1000, 10_000, 100_000]
    errors = np.zeros((8, len(counts)))
    for seed in range(8):
        nested = project_mc_nested(env, 4, sampler="uniform", n_samples=counts, seed=seed)
        errors[seed] = [relative_error(nested[n].values, exact) for n in counts]
    rms = np.sqrt((errors**2).mean(0))
    slope = np.polyfit(np.log(counts), np.log(rms), 1)[0]
    assert -0.6 <= slope <= -0.4


def test_variance_reduction_beats_uniform_on_smooth_map(variant):
    env = smooth_env()
    exact = project(env, 2).values
    def rms(sampler):
        return np.sqrt(np.mean([relative_error(project(env, 2, method="mc", sampler=sampler, n_samples=4096, seed=s).values, exact) ** 2 for s in range(8)]))
    base = rms("uniform")
    for sampler in ("stratified", "sobol"):
        assert rms(sampler) < base


@pytest.mark.parametrize("sampler", ["uniform", "sobol", "importance"])
def test_nested_counts_equal_separate_runs(variant, sampler):
    env = load_environment("sunset")
    counts = [100, 1000, 5000]
    nested = project_mc_nested(env, 3, sampler=sampler, n_samples=counts, seed=7)
    for n in counts:
        separate = project(env, 3, method="mc", sampler=sampler, n_samples=n, seed=7).values
        np.testing.assert_allclose(nested[n].values, separate, rtol=1e-12, atol=1e-12)


def test_mc_is_reproducible_and_seed_dependent(variant):
    env = smooth_env()
    a = project(env, 2, method="mc", n_samples=1000, seed=1).values
    b = project(env, 2, method="mc", n_samples=1000, seed=1).values
    c = project(env, 2, method="mc", n_samples=1000, seed=2).values
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("n", [1, 2, 3, 17, 1_000_000])
def test_mc_any_sample_count(variant, n):
    c = project(smooth_env(), 2, method="mc", sampler="stratified", n_samples=n, seed=0).values
    assert c.shape == (9, 3) and np.all(np.isfinite(c))


def test_importance_sampling_wins_on_a_sun(variant):
    env = synthetic.sun_disc(height=128, angular_radius_deg=4.0)
    exact = project(env, 4).values
    def rms(sampler):
        return np.sqrt(np.mean([relative_error(project(env, 4, method="mc", sampler=sampler, n_samples=2000, seed=s).values, exact) ** 2 for s in range(6)]))
    assert rms("importance") < 0.5 * rms("uniform")


# ---------------------------------------------------------------- cubemaps
def band_limited_function(degree=3, seed=2):
    from harness.envmap.synthetic import band_limited_coefficients

    c = band_limited_coefficients(degree, seed)
    return (lambda d: (sh_basis(d.reshape(-1, 3), degree) @ c).reshape(d.shape[:-1] + (3,))), c


def test_cubemap_and_latlong_project_to_the_same_coefficients():
    f, c = band_limited_function()
    cube_errors, latlong_errors = [], []
    for size in (16, 32):
        cube = from_function(f, size)
        cube_errors.append(relative_error(project_cubemap(cube, 3).values, c))
        latlong_errors.append(relative_error(project(environment_from_cubemap(cube), 3).values, c))
    # exact texel solid angles: texel-centre quadrature error O(h^2)
    assert cube_errors[1] < 0.35 * cube_errors[0] and cube_errors[1] < 1e-3
    # resampling to lat-long adds the cubemap's bilinear interpolation error, also O(h^2)
    assert latlong_errors[1] < 0.35 * latlong_errors[0] and latlong_errors[1] < 2e-3


def test_cubemap_texel_solid_angles_are_exact():
    from harness.envmap.cubemap import texel_solid_angles

    for n in (1, 2, 7, 64):
        assert texel_solid_angles(n).sum() * 6 == pytest.approx(4 * np.pi, rel=1e-13)
    # centre texel of a 1x1 face is the whole face: 4 pi / 6; a naive area/r^2 weight would not be
    d = face_directions(64)
    naive = (2 / 64) ** 2 * np.abs(d[..., 0]) ** 3  # cos^3 / r^2 at the centre, for +X
    assert abs(naive[0].sum() * 6 - 4 * np.pi) > 1e-4


def test_cubemap_faces_point_the_right_way():
    d = face_directions(4)
    np.testing.assert_allclose(d[:, 1:3, 1:3].mean(axis=(1, 2)) / np.linalg.norm(d[:, 1:3, 1:3].mean(axis=(1, 2)), axis=-1, keepdims=True),
                               [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], atol=1e-12)
    # +Z face: top row is +Y, right column is +X (OpenGL)
    assert d[4, 0, 2, 1] > 0 and d[4, 2, 3, 0] > 0


@pytest.mark.parametrize("layout", ["horizontal", "vertical"])
def test_cross_layout_round_trip(rng, layout):
    cube = CubeMap(rng.uniform(size=(6, 8, 8, 3)))
    np.testing.assert_array_equal(from_cross(to_cross(cube, layout)).faces, cube.faces)


# ---------------------------------------------------------------- rotation
def test_rotating_coefficients_equals_projecting_with_rotated_directions():
    env = load_environment("forest")
    R = rotation_matrix([1, -2, 0.5], 33)
    rotated = rotate_coefficients(project(env, 8).values, R)
    direct = project(env.with_rotation(R), 8).values
    assert relative_error(rotated, direct) < 1e-5


def test_rotation_composition_and_band_energy(rng):
    A, B = rotation_matrix([1, 0, 0], 20), rotation_matrix([0.2, 1, 0.3], -65)
    c = rng.normal(size=(n_coefficients(10), 3))
    np.testing.assert_allclose(rotate_coefficients(rotate_coefficients(c, B), A), rotate_coefficients(c, A @ B), atol=1e-12)
    r = rotate_coefficients(c, A)
    for l in range(11):
        s = slice(l * l, (l + 1) ** 2)
        np.testing.assert_allclose(np.sum(r[s] ** 2, 0), np.sum(c[s] ** 2, 0), rtol=1e-12)


def test_band_matrices_satisfy_definition(rng):
    from conftest import random_directions

    Q = rotation_matrix([3, 1, 2], 123)
    x = random_directions(rng, 20)
    blocks = band_matrices(Q, 6)
    lhs = sh_basis(x @ Q.T, 6)
    for l, block in enumerate(blocks):
        s = slice(l * l, (l + 1) ** 2)
        np.testing.assert_allclose(lhs[:, s], sh_basis(x, 6)[:, s] @ block.T, atol=1e-12)


@pytest.mark.parametrize("degree", [0, 1, 7, 40])
def test_legendre_fourier_series_reproduce_the_basis(rng, degree):
    """sum_k E_lm,k {sin, cos}(k theta) = q_l^m(cos theta) sin^m theta sin theta, checked on the float64 basis."""
    from harness.projection import quadrature

    theta = rng.uniform(0, np.pi, 25)
    dirs = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1)
    basis = sh_basis(dirs, degree) * np.sin(theta)[:, None]  # phi = 0: the cos(m phi) = 1 columns
    checked = 0
    for (mpar, parity), (E, ks, ms, offsets) in quadrature._legendre_fourier(degree).items():
        trig = (np.cos if mpar else np.sin)(np.outer(theta, ks))
        for m, o in zip(ms, offsets):
            l = np.arange(m + parity, degree + 1, 2)
            series = trig @ E[o:o + len(l)].T
            np.testing.assert_allclose(series, basis[:, l * (l + 1) + m], rtol=0, atol=1e-13 * (degree + 1))
            checked += len(l)
    assert checked == (degree + 1) * (degree + 2) // 2


def test_theta_moments_equal_gauss_integrals_of_the_hats():
    """T[k, j] = int hat_j(theta) {cos, sin}(k theta) dtheta, against a Gauss rule per interval (H odd and even)."""
    from harness.projection import quadrature

    for height in (2, 7, 12):
        degree = 9
        t_cos, t_sin = quadrature._moments(height, degree, np.arange(height))
        delta = np.pi / (height - 1)
        x, w = np.polynomial.legendre.leggauss(80)
        frac = 0.5 * (x + 1)
        k = np.arange(degree + 2)[:, None]
        ref_cos, ref_sin = np.zeros_like(t_cos), np.zeros_like(t_sin)
        for j in range(height - 1):  # interval [j, j+1]: hat_j = 1 - frac, hat_{j+1} = frac
            theta = (j + frac) * delta
            for row, hat in ((j, 1 - frac), (j + 1, frac)):
                ref_cos[:, row] += (np.cos(k * theta) * hat * w).sum(1) * delta / 2
                ref_sin[:, row] += (np.sin(k * theta) * hat * w).sum(1) * delta / 2
        np.testing.assert_allclose(t_cos, ref_cos, rtol=0, atol=1e-14)
        np.testing.assert_allclose(t_sin, ref_sin, rtol=0, atol=1e-14)
