"""The white GGX conductor's directional albedo and split-sum table (harness.materials.dfg).

References: Monte Carlo of Mitsuba 3's own ``roughconductor`` (its
``sample`` weight f cos / pdf averaged; tolerance from the sample variance,
Sidak-corrected over the points), an independent brute-force sum over
outgoing directions written from the BRDF's definition, and the
quadrature's own convergence.
"""

import math

import numpy as np
import pytest
from scipy import stats

from harness.materials.dfg import (DFGTable, dfg_table, directional_albedo, scale_bias, tanh_sinh)

FAMILY_ALPHA = 1e-3  # chance that a correct implementation fails one of a test's points
QUADRATURE_ERROR = 1e-7  # the default quadrature's measured error (test_converged_in_the_points: 5e-8)


def sidak_k(points: int) -> float:
    """Two-sided z bound keeping the family-wise false-failure rate at FAMILY_ALPHA over ``points`` tests."""
    return float(stats.norm.isf(0.5 * (1.0 - (1.0 - FAMILY_ALPHA) ** (1.0 / points))))


def test_converged_in_the_points():
    # 128 points against 256 points agree to 4e-13; the default (64) is 5e-8 off at worst
    mu = np.concatenate([np.linspace(0.005, 0.1, 8), np.linspace(0.15, 1.0, 8)])
    for alpha in (0.001, 0.005, 0.02, 0.05, 0.1, 0.3, 0.7, 1.0):
        default = directional_albedo(mu, alpha)
        fine = directional_albedo(mu, alpha, n_xi=128, n_phi=128)
        assert np.max(np.abs(default - fine)) < QUADRATURE_ERROR, alpha


def brute_force_albedo(mu, alpha, n=800):
    """Midpoint sum of f_r (n.l) over outgoing directions l (theta_l, phi_l), from the BRDF's definition."""
    th = (np.arange(n) + 0.5) / n * 0.5 * math.pi
    ph = (np.arange(2 * n) + 0.5) / (2 * n) * 2 * math.pi
    t, p = np.meshgrid(th, ph, indexing="ij")
    l = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)
    v = np.array([math.sqrt(1 - mu * mu), 0.0, mu])
    h = (l + v) / np.linalg.norm(l + v, axis=-1, keepdims=True)
    c = h[..., 2]
    d = alpha ** 2 / (math.pi * (c * c * (alpha ** 2 - 1) + 1) ** 2)

    def g1(cos):
        return 2.0 / (1.0 + np.sqrt(1.0 + alpha ** 2 * (1 - cos ** 2) / cos ** 2))

    f = d * g1(mu) * g1(l[..., 2]) / (4 * mu * l[..., 2])
    dw = (0.5 * math.pi / n) * (math.pi / n) * np.sin(t)
    return float((f * l[..., 2] * dw).sum())


@pytest.mark.parametrize("alpha", [0.3, 0.5, 1.0])
@pytest.mark.parametrize("mu", [0.2, 0.6, 1.0])
def test_against_brute_force_over_directions(mu, alpha):
    # midpoint rule on a smooth lobe; measured 1e-7 at 2000 x 4000 cells, 1.2e-6 at 800 x 1600
    assert abs(brute_force_albedo(mu, alpha) - directional_albedo(mu, alpha)) < 3e-6


def test_limits_and_split():
    mu = np.linspace(0.05, 1.0, 20)
    scale, bias = scale_bias(mu, 1e-4)
    # alpha -> 0 is the mirror: h = n, v.h = mu, G = 1
    np.testing.assert_allclose(bias, (1 - mu) ** 5, atol=2e-4)
    np.testing.assert_allclose(scale + bias, 1.0, atol=2e-4)
    s, b = scale_bias(mu, 0.4)
    np.testing.assert_allclose(s + b, directional_albedo(mu, 0.4), rtol=0, atol=1e-15)
    assert np.all(b > 0) and np.all(s > 0)
    # at mu = 1 the two shadowings coincide: Lambda(v) = 0, so G1(v) G1(l) = 1 / (1 + Lambda(l))
    np.testing.assert_allclose(directional_albedo(1.0, [0.1, 0.5, 1.0], shadowing="height-correlated"),
                               directional_albedo(1.0, [0.1, 0.5, 1.0]), rtol=0, atol=1e-12)


def test_height_correlated_is_brighter():
    mu = np.linspace(0.05, 0.95, 10)[:, None]
    alpha = np.array([0.1, 0.3, 0.6, 1.0])[None, :]
    diff = directional_albedo(mu, alpha, shadowing="height-correlated") - directional_albedo(mu, alpha)
    assert np.all(diff > 0)


def test_broadcast_and_validation():
    assert directional_albedo(np.ones((3, 1)) * 0.5, np.array([0.1, 0.2])).shape == (3, 2)
    assert directional_albedo(0.5, 0.1).shape == ()
    with pytest.raises(ValueError, match="mu and alpha must lie in"):
        directional_albedo(0.0, 0.1)
    with pytest.raises(ValueError, match="mu and alpha must lie in"):
        directional_albedo(0.5, 1.5)
    with pytest.raises(ValueError, match="shadowing must be one of"):
        dfg_table(shadowing="correlated")
    with pytest.raises(ValueError, match="n_mu must be an integer >= 2"):
        dfg_table(1, 8)


def test_tanh_sinh_integrates_end_singularities():
    x, w = tanh_sinh(64)
    assert abs(w.sum() - 1.0) < 1e-14
    assert abs((w * np.sqrt(x)).sum() - 2 / 3) < 1e-12
    assert abs((w / np.sqrt(x)).sum() - 2.0) < 1e-6


def test_table_nodes_and_lookup():
    table = dfg_table()
    assert isinstance(table, DFGTable) and table is dfg_table()
    assert table.scale.shape == table.bias.shape == (32, 32) and table.shadowing == "separable"
    np.testing.assert_allclose(table.mu, (np.arange(32) + 0.5) / 32)
    np.testing.assert_allclose(np.sqrt(table.alpha), (np.arange(32) + 0.5) / 32)
    i, j = np.meshgrid(np.arange(0, 32, 5), np.arange(0, 32, 7), indexing="ij")
    exact = directional_albedo(table.mu[i], table.alpha[j])
    np.testing.assert_allclose(table.albedo(table.mu[i], table.alpha[j]), exact, rtol=0, atol=1e-12)
    s, b = table.lookup(table.mu[i], table.alpha[j])
    np.testing.assert_allclose(s, table.scale[i, j], atol=1e-12)
    np.testing.assert_allclose(b, table.bias[i, j], atol=1e-12)
    assert table.albedo(np.full((4, 1), 0.5), np.full((1, 3), 0.2)).shape == (4, 3)
    # clamp to the edge texels outside the centres, as a GPU texture
    assert table.albedo(0.0, 0.5) == table.albedo(table.mu[0], 0.5)
    assert table.albedo(0.7, 1.0) == table.albedo(0.7, table.alpha[-1])


def test_table_interpolation_error():
    """Bilinear lookup between texel centres against the exact albedo (bounds measured on a dense grid)."""
    table = dfg_table()
    # points between the texel centres, where bilinear interpolation is worst
    mu = (0.5 * (table.mu[1:] + table.mu[:-1]))[:, None]
    alpha = ((0.5 * (np.sqrt(table.alpha[1:]) + np.sqrt(table.alpha[:-1]))) ** 2)[None, :]
    err = np.abs(table.albedo(mu, alpha) - directional_albedo(mu, alpha))
    # measured here: 1.4e-2 overall, 1.8e-3 for mu >= 0.1, 6.1e-4 for mu >= 0.3 (a 400 x 300 grid
    # between the first and last centres: 1.6e-2 at mu 0.03, alpha 0.007; 2.1e-3; 5.9e-4)
    assert err.max() < 2e-2
    assert err[mu[:, 0] >= 0.1].max() < 2.5e-3
    assert err[mu[:, 0] >= 0.3].max() < 7e-4


def mitsuba_albedo(mu, alpha, n_samples, seed):
    """Mean and standard error of Mitsuba's ``roughconductor`` sample weight (f cos / pdf) at n.v = mu."""
    import drjit as dr
    import mitsuba as mi

    bsdf = mi.load_dict({"type": "roughconductor", "distribution": "ggx", "alpha": float(alpha), "material": "none"})
    si = dr.zeros(mi.SurfaceInteraction3f, n_samples)
    si.wi = mi.Vector3f(float(math.sqrt(1 - mu * mu)), 0.0, float(mu))  # local frame: n = +Z
    u = np.random.default_rng(seed).random((3, n_samples), dtype=np.float32)
    _, weight = bsdf.sample(mi.BSDFContext(), si, mi.Float(u[0]), mi.Point2f(u[1], u[2]))
    x = np.asarray(weight[0], dtype=np.float64)
    return x.mean(), x.std(ddof=1) / math.sqrt(n_samples)


MC_POINTS = [(mu, alpha) for alpha in (0.05, 0.1, 0.3, 0.5, 1.0) for mu in (0.1, 0.3, 0.7, 1.0)]


def test_against_mitsuba_monte_carlo(variant):
    k = sidak_k(len(MC_POINTS))
    z_hc = []
    for index, (mu, alpha) in enumerate(MC_POINTS):
        mean, se = mitsuba_albedo(mu, alpha, 1 << 19, seed=index)
        exact = float(directional_albedo(mu, alpha))
        assert abs(mean - exact) < k * se + QUADRATURE_ERROR, (mu, alpha, mean, exact, se)
        z_hc.append((float(directional_albedo(mu, alpha, shadowing="height-correlated")) - mean) / se)
    # the height-correlated form is measurably brighter than Mitsuba wherever mu < 1 and alpha is not small
    z_hc = np.array(z_hc).reshape(5, 4)
    # alpha >= 0.3, mu <= 0.3: z 30 .. 460 at 2^19 samples (alpha 0.3, mu 0.7: only 0.9)
    assert np.all(z_hc[2:, :2] > k), z_hc
    assert np.all(np.abs(z_hc[:, 3]) < k)  # mu = 1: the two coincide


def test_height_correlated_table_fails_against_mitsuba(variant):
    """The gate's mutation: a table built with Filament's G is caught by Mitsuba's own BSDF."""
    hc = dfg_table(shadowing="height-correlated")
    mu, alpha = 0.3, 0.5
    mean, se = mitsuba_albedo(mu, alpha, 1 << 19, seed=99)
    lookup = float(hc.albedo(mu, alpha))
    exact = float(directional_albedo(mu, alpha, shadowing="height-correlated"))
    assert (exact - mean) / se > 20 and (lookup - mean) / se > 20
    assert abs(float(dfg_table().albedo(mu, alpha)) - float(directional_albedo(mu, alpha))) < 1e-3


# --------------------------------------------------------------------------- white furnace


def furnace(material: str, *, seeds: int, spp: int = 128, resolution: int = 32):
    """K = 2 seeds independent Mitsuba images (K, H, W) of the sphere under L = 1, and its G-buffer.

    Rendered by the project's ground-truth renderer (two halves a seed, each an independent image).
    """
    from harness.envmap import synthetic
    from harness.render import build_gbuffer
    from harness.render.groundtruth import GroundTruthSettings, render_ground_truth
    from harness.scene import build_assets, load_scene

    assets = build_assets(load_scene("sphere").with_resolution(resolution).with_material(material))
    env = synthetic.constant(1.0, height=16)
    images, masks = [], []
    for seed in range(seeds):
        gt = render_ground_truth(assets, env, GroundTruthSettings(spp=spp, seed=seed, variant="llvm_ad_rgb"),
                                 cache=False)
        images.append(gt.half_images[..., 0])
        masks.append(gt.mask)
    gbuffer = build_gbuffer(assets, subpixel=8)
    return np.concatenate(images).astype(np.float64), np.all(masks, axis=0) & gbuffer.mask, gbuffer


def expected_furnace_image(gbuffer, alpha: float, shadowing: str = "separable") -> np.ndarray:
    """The box filter's pixel mean of A(n.wo, alpha) over 8 x 8 sub-pixel camera rays (H, W).

    A on a dense mu grid (1000 points: linear interpolation error below 1e-6 on mu > 0.01), then
    interpolated at each sub-sample's n.wo.
    """
    mu = np.clip((gbuffer.normals * gbuffer.outgoing_directions()).sum(axis=-1), 1e-3, 1.0)
    grid = np.linspace(1e-3, 1.0, 1000)
    albedo = np.interp(mu, grid, directional_albedo(grid, alpha, shadowing=shadowing))
    return gbuffer.scatter(albedo.mean(axis=1)[:, None])[..., 0]


def furnace_statistics(images, mask, expected):
    """Per-pixel Student t of the image mean against ``expected`` and the whole image's z."""
    k = images.shape[0]
    mean = images.mean(axis=0)[mask]
    se = np.sqrt(images.var(axis=0, ddof=1)[mask] / k)
    d = mean - expected[mask]
    return d / se, float(d.sum() / np.sqrt((se * se).sum()))


@pytest.mark.parametrize("alpha", [0.3, 0.5, pytest.param(0.1, marks=pytest.mark.slow),
                                   pytest.param(1.0, marks=pytest.mark.slow)])
def test_white_furnace_of_mitsuba_is_the_albedo(variant, alpha, tmp_path):
    """Mitsuba's ggx sphere under L = 1 is A(n.v) in every covered pixel (Mitsuba's G), per pixel and overall."""
    seeds = 8
    images, mask, gbuffer = furnace(f"ggx:{alpha}", seeds=seeds)
    expected = expected_furnace_image(gbuffer, alpha)
    t, z = furnace_statistics(images, mask, expected)
    pixels = int(mask.sum())
    assert pixels > 400
    # per pixel: Student t with 2 seeds - 1 degrees of freedom, Sidak-corrected over the pixels
    t_limit = stats.t.isf(0.5 * (1.0 - (1.0 - FAMILY_ALPHA) ** (1.0 / pixels)), 2 * seeds - 1)
    if np.abs(t).max() >= t_limit or abs(z) >= sidak_k(1):
        error = np.zeros(mask.shape)
        error[mask] = t
        np.save(tmp_path / "furnace_t.npy", error)  # where a person can look at it
    assert np.abs(t).max() < t_limit, (np.abs(t).max(), t_limit)
    assert abs(z) < sidak_k(1), z  # measured z: -0.87 (alpha 0.5), -0.08 (alpha 0.1)
    if alpha >= 0.3:
        # the gate's mutation: Filament's height-correlated G is far off Mitsuba's image
        # (measured z -115 at alpha 0.5; at alpha 0.1 the two differ too little to see: z -0.9)
        _, z_hc = furnace_statistics(images, mask, expected_furnace_image(gbuffer, alpha, "height-correlated"))
        assert z_hc < -20


def test_white_furnace_of_the_mirror_is_one(variant):
    """``mirror`` (F = 1) under L = 1 returns exactly 1 wherever the pixel is covered: no noise at all."""
    images, mask, _ = furnace("mirror", seeds=1, spp=16)
    np.testing.assert_allclose(images[:, mask], 1.0, rtol=0, atol=1e-5)
