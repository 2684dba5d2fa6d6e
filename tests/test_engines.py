"""Engine SH formats: each engine's own evaluation formula against ours, native files, and the gate round trip.

The engine-side formulas here are transcribed from the engines' sources
(Babylon.js 9.37 ``Maths/sphericalPolynomial.js``; Unity ``UnityCG.cginc``
``ShadeSH9`` and ``Skybox-Panoramic.shader`` ``ToRadialCoords``; Filament
``cmgen.cpp`` ``outputSh``), not derived from harness.engines.
"""

from __future__ import annotations

import json
import math

import numpy as np
import OpenEXR
import pytest

from harness import conventions as cv
from harness.cli import main
from harness.engines import FORMAT_CHOICES, FORMATS, split
from harness.errors import UserError
from harness.sh.basis import sh_basis
from harness.sh.convolution import irradiance_coefficients


@pytest.fixture
def coefficients(rng):
    c = rng.normal(size=(9, 3))
    c[0] += 3.0
    return c


def _directions(rng, n=300):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _irradiance_over_pi(normals, c):
    return sh_basis(normals, cv.degree_of(len(c))) @ irradiance_coefficients(c) / math.pi


@pytest.mark.parametrize("spec", FORMAT_CHOICES)
def test_every_format_round_trips_through_its_own_file(spec, coefficients):
    fmt, variant = split(spec)
    text = fmt.write(coefficients, variant, "city")
    parsed = fmt.read(text, "test")
    assert parsed.variant == variant
    np.testing.assert_allclose(fmt.to_ours(parsed.values, parsed.variant), coefficients, atol=1e-12)


# ------------------------------------------------------------------ Babylon.js

BABYLON_CONSTANTS = [math.sqrt(1 / (4 * math.pi)), -math.sqrt(3 / (4 * math.pi)), math.sqrt(3 / (4 * math.pi)),
                     -math.sqrt(3 / (4 * math.pi)), math.sqrt(15 / (4 * math.pi)), -math.sqrt(15 / (4 * math.pi)),
                     math.sqrt(5 / (16 * math.pi)), -math.sqrt(15 / (4 * math.pi)), math.sqrt(15 / (16 * math.pi))]


def _babylon_terms(d):
    x, y, z = d.T
    return np.stack([np.ones_like(x), y, z, x, x * y, y * z, 3 * z * z - 1, x * z, x * x - y * y], axis=1)


def test_babylon_harmonics_evaluate_to_lambertian_radiance(rng, coefficients):
    """preScaleForRendering then sum(constant * term * h) at Babylon's direction = E / pi at ours."""
    fmt = FORMATS["babylon"]
    h = fmt.from_ours(coefficients, "harmonics")
    n = _directions(rng)
    babylon = (_babylon_terms(n @ fmt.frame.T) * BABYLON_CONSTANTS) @ h
    np.testing.assert_allclose(babylon, _irradiance_over_pi(n, coefficients), atol=1e-12)
    assert np.linalg.det(fmt.frame) == pytest.approx(-1.0)  # left-handed world: a mirror


def test_babylon_polynomial_is_babylons_own_map(coefficients):
    """updateFromHarmonics, written out as Babylon writes it (including its 0.886277)."""
    h = FORMATS["babylon"].from_ours(coefficients, "harmonics")
    p = dict(zip(("x", "y", "z", "xx", "yy", "zz", "xy", "yz", "zx"), FORMATS["babylon"].from_ours(coefficients, "polynomial")))
    l00, l1_1, l10, l11, l2_2, l2_1, l20, l21, l22 = h
    np.testing.assert_allclose(p["x"], -1.02333 * l11 / math.pi)
    np.testing.assert_allclose(p["xx"], (0.886277 * l00 - 0.247708 * l20 + 0.429043 * l22) / math.pi)
    np.testing.assert_allclose(p["zz"], (0.886277 * l00 + 0.495417 * l20) / math.pi)
    np.testing.assert_allclose(p["zx"], -0.858086 * l21 / math.pi)


def test_babylon_reads_env_irradiance_objects(tmp_path, coefficients):
    fmt = FORMATS["babylon"]
    poly = json.loads(fmt.write(coefficients, "polynomial", "x"))
    parsed = fmt.read(json.dumps({"irradiance": poly}), "t")
    np.testing.assert_allclose(fmt.to_ours(parsed.values, parsed.variant), coefficients, atol=1e-12)
    named = {k: v for k, v in zip(("l00", "l1_1", "l10", "l11", "l2_2", "l2_1", "l20", "l21", "l22"),
                                  fmt.from_ours(coefficients, "harmonics").tolist())}
    parsed = fmt.read(json.dumps(named), "t")
    assert parsed.variant == "harmonics"
    with pytest.raises(UserError, match="l22 missing"):
        fmt.read(json.dumps({k: v for k, v in named.items() if k != "l22"}), "t")


# ------------------------------------------------------------------ Unity


def _unity_radial(d):
    """Skybox-Panoramic.shader ToRadialCoords: texture (u, v), v = 1 the image's top row."""
    u = 0.5 - np.arctan2(d[:, 2], d[:, 0]) / (2 * np.pi)
    v = 1.0 - np.arccos(np.clip(d[:, 1], -1, 1)) / np.pi
    return u, v


def _shade_sh9(vectors, n):
    """UnityCG.cginc ShadeSH9 (SHEvalLinearL0L1 + SHEvalLinearL2), per channel."""
    a, b, c = vectors[0:3], vectors[3:6], vectors[6]
    n1 = np.concatenate([n, np.ones((len(n), 1))], axis=1)
    vb = n[:, [0, 1, 2, 2]] * n[:, [1, 2, 2, 0]]
    vc = n[:, 0] ** 2 - n[:, 1] ** 2
    return n1 @ a.T + vb @ b.T + vc[:, None] * c[None, :3]


def test_unity_frame_maps_every_texel(rng):
    u, v = rng.random(500), rng.uniform(0.01, 0.99, 500)
    unity = cv.uv_to_direction(u, v) @ FORMATS["unity"].frame.T
    uu, vv = _unity_radial(unity)
    np.testing.assert_allclose(np.mod(uu - u + 0.5, 1.0) - 0.5, 0, atol=1e-12)
    np.testing.assert_allclose(vv, 1.0 - v, atol=1e-12)


def test_unity_shade_sh9_is_irradiance_over_pi(rng, coefficients):
    fmt = FORMATS["unity"]
    vectors = fmt.from_ours(coefficients, "shader")
    n = _directions(rng)
    np.testing.assert_allclose(_shade_sh9(vectors, n @ fmt.frame.T), _irradiance_over_pi(n, coefficients), atol=1e-12)
    # and SRP's ks: the stored L2 numbers are ks_i times the Condon-Shortley radiance coefficients
    ks = np.array([0.282095, -0.325735, 0.325735, -0.325735, 0.273137, -0.273137, 0.078848, -0.273137, 0.136569])
    from harness.engines.base import cs_signs, transform

    cs_unity = transform(coefficients, fmt.frame) * cs_signs(9)[:, None]
    np.testing.assert_allclose(fmt.from_ours(coefficients, "l2"), ks[:, None] * cs_unity, rtol=1e-5)  # ks printed to 6 digits


def test_unity_reads_serialized_asset_lines(coefficients):
    fmt = FORMATS["unity"]
    flat = json.loads(fmt.write(coefficients, "l2", "x"))
    text = "m_BakedCoefficients:\n" + "".join(f"  - sh[{i:2d}]: {v!r}\n" for i, v in enumerate(flat))
    parsed = fmt.read(text, "asset")
    assert parsed.variant == "l2"
    np.testing.assert_allclose(fmt.to_ours(parsed.values, "l2"), coefficients, atol=1e-12)
    with pytest.raises(UserError, match="sh\\[ 0\\] ... sh\\[26\\]"):
        fmt.read("sh[ 0]: 1\nsh[ 1]: 2\n", "asset")


# ------------------------------------------------------------------ Filament


def test_filament_sh_txt_is_cmgens_output_form(coefficients):
    """outputSh: '(' r ', ' g ', ' b '); // L' l m tag, fixed with 15 decimals, width 18."""
    fmt = FORMATS["filament"]
    lines = fmt.write(coefficients, "shader", "x").splitlines()
    assert len(lines) == 9 and lines[1].endswith("); // L1-1, irradiance, pre-scaled base")
    r = fmt.from_ours(coefficients, "shader")[4, 0]
    assert lines[4].startswith(f"({r:18.15f}, ")
    raw = fmt.write(coefficients, "raw", "x").splitlines()
    assert raw[8].endswith("); // L22")
    with pytest.raises(UserError, match="different kinds"):
        fmt.read(lines[0] + "\n" + raw[1] + "\n", "mixed")


def test_filament_raw_any_degree(rng):
    c = rng.normal(size=(25, 3))
    fmt = FORMATS["filament"]
    parsed = fmt.read(fmt.write(c, "raw", "x"), "t")
    np.testing.assert_allclose(fmt.to_ours(parsed.values, "raw"), c, atol=1e-12)


# ------------------------------------------------------------------ project --format F -> gate --convention F


@pytest.fixture(scope="module")
def small_map(tmp_path_factory):
    """city block-averaged to 64 x 32, as a file (the gate labels it by its stem)."""
    from harness.gate.config import parse_lighting
    from harness.gate.measure import load_lighting

    env = load_lighting(parse_lighting("city@64x32", "t"))
    path = tmp_path_factory.mktemp("maps") / "smallcity.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"RGB": np.asarray(env.bitmap, np.float32)}).write(str(path))
    return path


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, variant):
    from gate_tiny import make_tiny

    return make_tiny(tmp_path_factory.mktemp("gate-engines"))


@pytest.mark.parametrize("spec", FORMAT_CHOICES)
def test_project_format_then_gate_convention(spec, small_map, tiny, tmp_path, capsys):
    out = tmp_path / "probe.txt"
    assert main(["project", str(small_map), "-L", "2", "--format", spec, "-o", str(out)]) == 0
    name = spec.split(":")[0]
    code = main(["gate", "--config", str(tiny), "-o", str(tmp_path / "g"), "--quiet", "--coefficients", str(out),
                 "--convention", name, "--envmap", str(small_map)])
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "sphere/smallcity L2" in printed and str(small_map) not in printed.split("wrote")[0]


# ------------------------------------------------------------------ PointAR and skylibs (conventions of the field)

def _pointar_basis(d):
    """PointAR's get_batched_basis_at, transcribed (cake-lab/PointAR pyreality/math/spherical_harmonics.py)."""
    x, y, z = d.T
    return np.stack([np.full_like(x, 0.282095), 0.488603 * y, 0.488603 * z, 0.488603 * x, 1.092548 * x * y,
                     1.092548 * y * z, 0.315392 * (3 * z * z - 1), 1.092548 * x * z, 0.546274 * (x * x - y * y)], 1)


def _pointar_canvas(height):
    """PointAR's canvas_equirectangular_panorama directions (H, 2H, 3), transcribed (pyreality/io/canvas.py)."""
    w = 2 * height
    i, j = np.meshgrid(np.arange(w), np.arange(height))
    p = (i / i.max() - 0.5) * 2 * math.pi
    t = j / j.max() * math.pi
    d = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1)

    def euler(v, rx, ry):
        c, s = math.cos(rx), math.sin(rx)
        r_x = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
        c, s = math.cos(ry), math.sin(ry)
        r_y = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        return v @ (r_y @ r_x).T

    return euler(euler(d, math.radians(-90), 0.0), 0.0, math.radians(90))


def test_pointar_frame_is_its_canvas_and_its_basis_is_ours(coefficients):
    """PointAR's canvas direction of pixel (i, j) is FRAME @ Mitsuba's direction at the same (u, v) of the
    canvas' own columns (u = i / (W - 1): column 0 and W - 1 on the seam, as Mitsuba's first and last texels
    nearly are; p = 2 pi u - pi); its basis evaluates our coefficients,
    written in its format, to our radiance (to its constants' 6 digits)."""
    fmt = FORMATS["pointar"]
    h = 16
    canvas = _pointar_canvas(h)
    i, j = np.meshgrid(np.arange(2 * h), np.arange(h))
    mitsuba = cv.uv_to_direction(i / (2 * h - 1), j / (h - 1))
    np.testing.assert_allclose(canvas, mitsuba @ fmt.frame.T, atol=1e-12)
    m = mitsuba.reshape(-1, 3)
    theirs = _pointar_basis(m @ fmt.frame.T) @ fmt.from_ours(coefficients, "channel-first")
    ours = sh_basis(m, 2) @ coefficients
    np.testing.assert_allclose(theirs, ours, rtol=0, atol=2e-6 * np.abs(coefficients).sum())


def test_pointar_file_is_channel_major(coefficients):
    fmt = FORMATS["pointar"]
    flat = json.loads(fmt.write(coefficients, "channel-first", None))
    assert len(flat) == 27
    native = fmt.from_ours(coefficients, "channel-first")
    np.testing.assert_array_equal(np.array(flat[:9]), native[:, 0])  # all of red first, as from_array reads it
    for doc in (flat, np.array(flat).reshape(3, 9).tolist(), {"sh": flat}):
        parsed = fmt.read(json.dumps(doc), "t")
        np.testing.assert_allclose(fmt.to_ours(parsed.values, parsed.variant), coefficients, atol=1e-12)


@pytest.mark.parametrize("degree", [0, 1, 2, 5, 8])
def test_skylibs_round_trips_any_degree_exactly(rng, degree):
    fmt = FORMATS["skylibs"]
    c = rng.normal(size=((degree + 1) ** 2, 3))
    parsed = fmt.read(fmt.write(c, "cilm", None), "t")
    assert parsed.variant == "cilm"
    np.testing.assert_allclose(fmt.to_ours(parsed.values, "cilm"), c, atol=1e-12)


def test_skylibs_band_one_is_the_design_notes_mapping(rng):
    """DESIGN.md 8: ours(y) = C10, ours(z) = -C11, ours(x) = S11 in Mitsuba's frame."""
    from harness.engines.skylibs import cilm_from_flat

    c = rng.normal(size=(4, 3))
    cilm = cilm_from_flat(FORMATS["skylibs"].from_ours(c, "cilm"))
    y, z, x = c[1], c[2], c[3]  # our Y_1,-1 ~ y, Y_1,0 ~ z, Y_1,1 ~ x
    np.testing.assert_allclose(cilm[:, 0, 1, 0], y, atol=1e-12)
    np.testing.assert_allclose(-cilm[:, 0, 1, 1], z, atol=1e-12)
    np.testing.assert_allclose(cilm[:, 1, 1, 1], x, atol=1e-12)
