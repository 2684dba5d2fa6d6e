"""Glossy transfers (harness.render.glossy_transfer): one GEMM per degree sweep, the same numbers as the kernels."""

import math

import numpy as np
import pytest

from harness.render import build_gbuffer
from harness.render import glossy_shading as gs
from harness.render.glossy_transfer import lookup_directions, zonal_transfer
from harness.scene import build_assets, load_scene

EPS32 = float(np.finfo(np.float32).eps)


@pytest.fixture(scope="module")
def gbuffer():
    return build_gbuffer(build_assets(load_scene("sphere").with_resolution(24)), subpixel=2)


@pytest.mark.parametrize("method", ["zonal", "zonal-frostbite", "zonal-filament"])
@pytest.mark.parametrize("alpha", [0.0, 0.1, 0.5])
def test_zonal_transfer_matches_the_glossy_kernel(variant, gbuffer, method, alpha, rng):
    """Every degree truncated from one transfer equals glossy_radiance's fused kernel of that degree."""
    degree = 6
    coefficients = rng.normal(size=((degree + 1) ** 2, 3))
    transfer = zonal_transfer(gbuffer, method=method, alpha=alpha, degree=degree)
    assert transfer.matrix.shape == (3, gbuffer.n_covered, (degree + 1) ** 2) and transfer.kind == "glossy"
    for d in (0, 2, degree):
        k = (d + 1) ** 2
        kernel = gs.glossy_radiance(gbuffer, method=method, alpha=alpha, coefficients=coefficients[:k])
        mine = transfer.shade(coefficients[:k])
        scale = np.abs(kernel).max()
        np.testing.assert_allclose(mine, kernel, rtol=0, atol=64 * EPS32 * scale * k)


def test_lookup_directions_reflect_about_the_normal(variant, gbuffer):
    d, mu = lookup_directions(gbuffer, 1.0)
    n, wo = gbuffer.normals, gbuffer.outgoing_directions()
    np.testing.assert_allclose(np.einsum("msi,msi->ms", d, n), mu, atol=1e-5)  # the angle to n is wo's
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.einsum("msi,msi->ms", d, np.cross(n, wo)), 0.0, atol=1e-5)  # in the (n, wo) plane
    normal, _ = lookup_directions(gbuffer, 0.0)
    np.testing.assert_allclose(normal, n, atol=1e-6)  # t = 0 is the normal (the mutation the gate must catch)


def test_constant_light_gives_the_dfg_albedo(variant, gbuffer):
    from harness.materials.dfg import dfg_table

    c = np.zeros((9, 3))
    c[0] = 2.0 * math.sqrt(math.pi)  # L = 1
    shaded = zonal_transfer(gbuffer, method="zonal", alpha=0.3, degree=2).shade(c)
    mu = np.einsum("msi,msi->ms", gbuffer.normals, gbuffer.outgoing_directions())
    expected = dfg_table().albedo(mu, 0.3).mean(axis=1)
    np.testing.assert_allclose(shaded, expected[:, None] * np.ones(3), rtol=1e-5)


@pytest.mark.parametrize("material", ["ggx:0.05", "ggx:0.3", "ggx:0.7", "plastic:0.2", "mirror"])
def test_sh_exact_transfer_is_the_reference_of_sh_lighting(variant, material):
    """T @ c equals the glossy reference integrating the SH lighting itself (another rule, per coefficient
    set), to the accuracy sh_exact_rule states; and a textured plastic base follows the G-buffer's albedo."""
    from harness.envmap import load_environment
    from harness.materials import parse_material
    from harness.projection import project
    from harness.render import glossy_reference as ref
    from harness.render.glossy_transfer import sh_exact_transfer

    spec = load_scene("pokeball").with_resolution(16).with_material(material)
    assets = build_assets(spec)
    gb = build_gbuffer(assets, subpixel=2)
    eye = ref.camera_origin(assets)
    c = project(load_environment("city"), 8).values
    bsdf = parse_material(material).mitsuba_bsdf(assets.albedo.mitsuba_dict())
    mine = sh_exact_transfer(gb, bsdf, 8, eye=eye).shade(c).astype(np.float64)
    normals, wo = gb.normals.reshape(-1, 3), ref.view_directions(gb, eye).reshape(-1, 3)
    if material.startswith("plastic"):  # the reference's points have no texture coordinates: mix by albedo
        black = ref.glossy_radiance(parse_material(material).mitsuba_bsdf((0, 0, 0)), ref.SHRadiance(c), normals, wo,
                                    grid=64)
        white = ref.glossy_radiance(parse_material(material).mitsuba_bsdf((1, 1, 1)), ref.SHRadiance(c), normals, wo,
                                    grid=64)
        theirs = black + gb.albedo.reshape(-1, 3) * (white - black)
    else:
        theirs = ref.glossy_radiance(bsdf, ref.SHRadiance(c), normals, wo, grid=64)
    theirs = theirs.reshape(gb.n_covered, gb.samples_per_pixel, 3).mean(axis=1)
    error = np.sqrt(((mine - theirs) ** 2).mean()) / np.sqrt((theirs ** 2).mean())
    assert error < 1e-3, error
