"""Work a sweep shares between groups: MC coefficients of the same lighting are projected once per process."""

import types

import numpy as np

from harness.envmap import synthetic
from harness.projection import project, project_mc_nested
from harness.sweep import points as sweep_points


def _ctx(env):
    return types.SimpleNamespace(env=env, memo={})


def test_groups_with_the_same_lighting_share_mc_coefficients_and_rotated_lighting_does_not():
    env, _ = synthetic.band_limited(3, seed=1, height=32)
    rotated = env.with_rotation(np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]) @ env.to_world)
    sweep_points._MC_SETS.clear()
    a = sweep_points._mc_sets(_ctx(env), "uniform", 3, (100, 1000), 2)
    b = sweep_points._mc_sets(_ctx(env), "uniform", 3, (100, 1000), 2)
    assert b is a and len(sweep_points._MC_SETS) == 1  # the second group of the same lighting projects nothing
    c = sweep_points._mc_sets(_ctx(rotated), "uniform", 3, (100, 1000), 2)
    assert c is not a and len(sweep_points._MC_SETS) == 2
    direct = project_mc_nested(rotated, 2, sampler="uniform", n_samples=[100, 1000], seed=3)
    for n in (100, 1000):
        np.testing.assert_array_equal(c[n], direct[n].values)  # what the group would have computed itself
    assert not np.allclose(c[1000], a[1000])
    assert sweep_points._mc_sets(_ctx(env), "uniform", 4, (100, 1000), 2) is not a  # another seed is another set


def test_scenes_with_the_same_lighting_share_its_windowed_points_and_they_equal_a_direct_computation():
    from harness.conventions import n_coefficients
    from harness.sh.windows import apply_window, sphere_irradiance_batch
    from harness.sweep.plan import Group, Unit

    env, _ = synthetic.band_limited(3, seed=2, height=32)
    exact = project(env, 4).values
    config = types.SimpleNamespace(max_degree=4, samples=[100])
    unit = Unit(Group("sphere", "x"), "quadrature", "auto")
    ctx_a = types.SimpleNamespace(env=env, memo={}, exact=exact)
    ctx_b = types.SimpleNamespace(env=env, memo={}, exact=exact)  # another scene, the same lighting
    sweep_points._LIGHTING_POINTS.clear()
    a = sweep_points._lighting_points(ctx_a, unit, config, (0, 1, 2, 4))
    assert sweep_points._lighting_points(ctx_b, Unit(Group("cube", "x"), "quadrature", "auto"), config,
                                      (0, 1, 2, 4)) is a
    assert sweep_points._lighting_points(ctx_b, Unit(Group("cube", "x"), "quadrature", "hann"), config,
                                      (0, 1, 2, 4)) is not a  # another window is another batch
    for p, degree in enumerate((0, 1, 2, 4)):
        k = n_coefficients(degree)
        direct, strength = apply_window(exact[:k], "auto")
        np.testing.assert_array_equal(a.coefficients[:k, :, p], direct)
        assert not a.coefficients[k:, :, p].any()
        assert a.points[p] == (None, degree, float(strength), 0.0)
    sphere = sphere_irradiance_batch(a.coefficients)
    np.testing.assert_array_equal(a.sphere_negative, (sphere < 0).any(axis=1).mean(axis=0))


def test_the_fibonacci_basis_of_a_lower_degree_is_a_prefix_of_the_held_one():
    from harness.sh import windows
    from harness.sh.basis import sh_basis

    windows._FIBONACCI_BASES.clear()
    for degree in (3, 0, 17, 5):  # 17 > the held minimum degree: recomputed at 17, then sliced
        got = windows._fibonacci_basis_n(512, degree)
        np.testing.assert_array_equal(got, sh_basis(windows.fibonacci_sphere(512), degree))
