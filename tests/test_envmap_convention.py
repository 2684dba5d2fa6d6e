"""Our envmap mapping against Mitsuba's own envmap emitter."""

import numpy as np
import pytest
from conftest import random_directions

from harness import conventions as cv
from harness.envmap import Environment, load_environment
from harness.sh.rotation import rotation_matrix


def mitsuba_eval(env: Environment, directions):
    import drjit as dr
    import mitsuba as mi

    emitter = mi.load_dict({"type": "envmap", "bitmap": env.mitsuba_bitmap(),
                            "to_world": env.mitsuba_to_world()})
    d = np.asarray(directions, dtype=np.float32)
    si = dr.zeros(mi.SurfaceInteraction3f, d.shape[0])
    si.wi = mi.Vector3f(np.ascontiguousarray(-d.T))  # Mitsuba looks up -wi
    return np.asarray(emitter.eval(si)).T.astype(np.float64)


@pytest.fixture
def unique_env(rng):
    H, W = 9, 16
    values = (np.arange(H * W * 3, dtype=np.float32).reshape(H, W, 3) + 1.0) / (H * W * 3)
    return Environment(values)


def test_texel_centres_read_back_through_mitsuba(variant, unique_env):
    """Column i at u=(i+0.5)/W, row j at v=j/(H-1): every interior texel reads back exactly."""
    H, W = unique_env.height, unique_env.width
    U, V = np.meshgrid(cv.column_u(W), cv.row_v(H)[1:-1])
    d = cv.uv_to_direction(U, V).reshape(-1, 3)
    np.testing.assert_allclose(mitsuba_eval(unique_env, d).reshape(H - 2, W, 3),
                               unique_env.bitmap[1:-1], rtol=2e-5)


def test_pole_rows_are_the_poles(variant, unique_env):
    """Row 0 sits at v = 0 (+Y), row H-1 at v = 1 (-Y): directions 1e-4 rad from a pole read them."""
    W = unique_env.width
    u = cv.column_u(W)
    near_top = cv.uv_to_direction(u, np.full(W, 1e-4 / np.pi))
    near_bottom = cv.uv_to_direction(u, np.full(W, 1 - 1e-4 / np.pi))
    np.testing.assert_allclose(mitsuba_eval(unique_env, near_top), unique_env.bitmap[0], rtol=1e-3)
    np.testing.assert_allclose(mitsuba_eval(unique_env, near_bottom), unique_env.bitmap[-1], rtol=1e-3)


@pytest.mark.parametrize("rotated", [False, True])
def test_bilinear_lookup_matches_mitsuba_everywhere(variant, unique_env, rng, rotated):
    env = unique_env.with_rotation(rotation_matrix([1, 2, 3], 40)) if rotated else unique_env
    d = random_directions(rng, 4000)
    np.testing.assert_allclose(env.eval(d), mitsuba_eval(env, d), atol=2e-5)


def test_u_quarter_is_plus_x_and_u_zero_is_minus_z(variant):
    """User mistake: panorama orientation. A bright column at u=0.25 lights +X."""
    H, W = 33, 64
    bitmap = np.zeros((H, W, 3), np.float32)
    bitmap[:, W // 4 - 1 : W // 4 + 1] = 1.0  # straddles u = 0.25
    env = Environment(bitmap)
    assert mitsuba_eval(env, [[1, 0, 0]])[0, 0] == pytest.approx(1.0)
    assert mitsuba_eval(env, [[-1, 0, 0]])[0, 0] == 0.0
    np.testing.assert_allclose(cv.uv_to_direction(0.0, 0.5), [0, 1e-17 * 0 + np.cos(np.pi / 2), -1], atol=1e-12)


def mitsuba_mc_integral(env, n, seed):
    import mitsuba as mi

    sampler = np.random.default_rng(seed)
    u = sampler.random((n, 2))
    d = np.asarray(mi.warp.square_to_uniform_sphere(mi.Point2f(np.ascontiguousarray(u.T.astype(np.float32))))).T
    values = mitsuba_eval(env, d) * 4 * np.pi
    return values.mean(0), values.std(0, ddof=1) / np.sqrt(n)


def test_integral_weights_equal_mitsubas_monte_carlo(variant):
    env = load_environment("courtyard")
    mean, stderr = mitsuba_mc_integral(env, 400_000, seed=3)
    assert np.all(np.abs(env.integral() - mean) < 4 * stderr)


def test_half_texel_rows_are_wrong(variant):
    """User mistake: rows at (j+0.5)/H. On a map with a bright cap the integral is off by many sigma."""
    H, W = 32, 64
    U, V = np.meshgrid(cv.column_u(W), cv.row_v(H))
    bitmap = np.repeat((1.0 + 10 * np.cos(np.pi * V) ** 8)[..., None], 3, -1).astype(np.float32)
    env = Environment(bitmap)
    wrong = (np.sin(np.pi * (np.arange(H) + 0.5) / H) * (np.pi / H) * (2 * np.pi / W))
    wrong_integral = np.einsum("j,jwc->c", wrong, bitmap)
    mean, stderr = mitsuba_mc_integral(env, 400_000, seed=5)
    assert np.all(np.abs(env.integral() - mean) < 4 * stderr)
    assert np.all(np.abs(wrong_integral - mean) > 10 * stderr)


def test_weights_sum_to_4pi():
    for H, W in [(2, 1), (9, 16), (512, 1024)]:
        assert cv.texel_solid_angles(H, W).sum() * W == pytest.approx(4 * np.pi, rel=1e-14)


def test_uv_direction_round_trip(rng):
    d = random_directions(rng, 100)
    u, v = cv.direction_to_uv(d)
    np.testing.assert_allclose(cv.uv_to_direction(u, v), d, atol=1e-12)
