"""The material plugin kind: parsing, canonical names, the registry and the Mitsuba BSDFs."""

import math

import numpy as np
import pytest

from harness.errors import InputTypeError, UserError
from harness.materials import (MATERIALS, Material, alpha_from_roughness, parse_material, register_material,
                               roughness_from_alpha)
from harness.materials.base import reflectance_dict

FORMS = {
    "diffuse": Material("diffuse", "diffuse", None),
    "ggx:0.1": Material("ggx:0.1", "ggx", 0.1),
    "ggx:1": Material("ggx:1.0", "ggx", 1.0),
    "ggx:5e-2": Material("ggx:0.05", "ggx", 0.05),
    "mirror": Material("mirror", "mirror", None),
    "plastic:0.2": Material("plastic:0.2", "plastic", 0.2),
    "roughness:0.5": Material("ggx:0.25", "ggx", 0.25),
    "roughness:0.3": Material("ggx:0.09", "ggx", 0.09),  # 0.3**2 = 0.08999999999999999, kept to 12 digits
    "  GGX : 0.3 ": Material("ggx:0.3", "ggx", 0.3),  # case and blanks are ignored
}


@pytest.mark.parametrize("text", sorted(FORMS))
def test_parse_every_form(text):
    assert parse_material(text) == FORMS[text]


@pytest.mark.parametrize("text", sorted(FORMS))
def test_canonical_name_round_trips(text):
    material = parse_material(text)
    again = parse_material(material.name)
    assert again == material and again.name == material.name
    assert parse_material(material) is material


def test_roughness_alias_is_ggx_of_the_square():
    for r in (0.05, 0.2, 0.364, 0.7, 1.0):
        m = parse_material(f"roughness:{r}")
        assert m.kind == "ggx" and m.alpha == pytest.approx(r * r, rel=1e-11)
        assert m == parse_material(f"ggx:{r * r!r}")


def test_material_checks_its_fields():
    with pytest.raises(ValueError, match=r"alpha must be None or a number in \(0, 1\]"):
        Material("ggx:2", "ggx", 2.0)
    with pytest.raises(TypeError, match="must be strings"):
        Material("ggx", None)


def test_is_glossy():
    assert not parse_material("diffuse").is_glossy
    assert all(parse_material(t).is_glossy for t in ("ggx:0.1", "mirror", "plastic:0.3", "roughness:0.5"))


BAD = [
    ("ggx", r"--material: expected 'ggx:ALPHA' with ALPHA a number in \(0, 1\], got 'ggx'"),
    ("ggx:", "expected 'ggx:ALPHA'"),
    ("ggx:0", r"ALPHA a number in \(0, 1\], got 'ggx:0'"),
    ("ggx:1.5", "got 'ggx:1.5'"),
    ("ggx:-0.1", "got 'ggx:-0.1'"),
    ("ggx:nan", "got 'ggx:nan'"),
    ("ggx:inf", "got 'ggx:inf'"),
    ("ggx:abc", "got 'ggx:abc'"),
    ("plastic", "expected 'plastic:ALPHA'"),
    ("roughness:2", r"expected 'roughness:R' with R a number in \(0, 1\], got 'roughness:2'"),
    ("mirror:0.1", "expected 'mirror' with no ':' argument, got 'mirror:0.1'"),
    ("diffuse:1", "expected 'diffuse' with no ':' argument"),
    ("glass", r"--material: expected a material \('diffuse', 'ggx:ALPHA', .*\), got 'glass'"),
    ("", "expected a material .*got ''"),
]


@pytest.mark.parametrize("text, message", BAD)
def test_bad_strings_are_one_line_user_errors(text, message):
    with pytest.raises(UserError, match=message) as info:
        parse_material(text, source="--material")
    assert "\n" not in str(info.value)


def test_wrong_type():
    with pytest.raises(InputTypeError, match="material: expected a material name .* got float 0.1"):
        parse_material(0.1)


def test_registry_accepts_a_users_material():
    def velvet(argument, *, text, source):
        return Material("velvet", "velvet", None)

    velvet.mitsuba_bsdf = lambda material, albedo: {"type": "diffuse", "reflectance": reflectance_dict(albedo)}
    register_material("velvet", velvet)
    try:
        m = parse_material("velvet")
        assert m.is_glossy and m.mitsuba_bsdf()["type"] == "diffuse"
        assert "velvet" in str(pytest.raises(UserError, parse_material, "nope").value)
    finally:
        del MATERIALS["velvet"]
    with pytest.raises(ValueError, match="material kind must be"):
        register_material("Bad Kind", velvet)


def test_mitsuba_dicts():
    assert parse_material("ggx:0.3").mitsuba_bsdf() == {
        "type": "roughconductor", "distribution": "ggx", "alpha": 0.3, "material": "none"}
    assert parse_material("mirror").mitsuba_bsdf() == {"type": "conductor", "material": "none"}
    plastic = parse_material("plastic:0.1").mitsuba_bsdf((0.5, 0.2, 0.1))
    assert plastic["type"] == "roughplastic" and plastic["distribution"] == "ggx" and plastic["alpha"] == 0.1
    assert plastic["diffuse_reflectance"] == {"type": "rgb", "value": [0.5, 0.2, 0.1]}
    texture = {"type": "bitmap", "filename": "x.exr"}
    assert parse_material("diffuse").mitsuba_bsdf(texture) == {"type": "diffuse", "reflectance": texture}


def test_diffuse_dict_is_what_scene_build_made_before_materials():
    # harness.scene.build built {"type": "diffuse", "reflectance": albedo.mitsuba_dict()} for every scene
    from harness.scene.albedo import Albedo

    albedo = Albedo(value=np.array([0.8, 0.7, 0.6]), description="constant")
    assert parse_material("diffuse").mitsuba_bsdf(albedo.mitsuba_dict()) == {
        "type": "diffuse", "reflectance": {"type": "rgb", "value": [0.8, 0.7, 0.6]}}


@pytest.mark.parametrize("text", sorted(FORMS))
def test_every_material_loads_in_mitsuba(variant, text):
    import mitsuba as mi

    bsdf = mi.load_dict(parse_material(text).mitsuba_bsdf())
    assert bsdf is not None


def test_roughness_conventions():
    r = np.array([0.0, 0.01, 0.3, 1.0])
    np.testing.assert_allclose(alpha_from_roughness(r), r ** 2)
    np.testing.assert_allclose(alpha_from_roughness(r, convention="mitsuba-principled"),
                               np.maximum(0.001, r ** 2))
    assert alpha_from_roughness(0.5) == 0.25 and isinstance(alpha_from_roughness(0.5), float)
    np.testing.assert_allclose(roughness_from_alpha(alpha_from_roughness(r)), r)
    assert math.isclose(roughness_from_alpha(0.09), 0.3)
    with pytest.raises(ValueError, match="convention must be one of"):
        alpha_from_roughness(0.5, convention="unity")


# --------------------------------------------------------------------------- wiring: scenes and render


def test_scene_material_key(tmp_path):
    from harness.scene.spec import load_scene, parse_scene

    assert load_scene("sphere").material == parse_material("diffuse")
    data = {"mesh": {"type": "sphere"}, "material": "roughness:0.5"}
    assert parse_scene(data).material == Material("ggx:0.25", "ggx", 0.25)
    with pytest.raises(UserError, match=r"scene file x.toml: material: expected 'ggx:ALPHA' .* got 'ggx:3'"):
        parse_scene({"mesh": {"type": "sphere"}, "material": "ggx:3"}, source="x.toml")
    with pytest.raises(UserError, match="scene file x.toml: material must be a string, got 0.1"):
        parse_scene({"mesh": {"type": "sphere"}, "material": 0.1}, source="x.toml")
    assert load_scene("sphere").with_material("mirror").material.kind == "mirror"


def test_diffuse_fingerprint_is_unchanged_and_glossy_ones_differ():
    from harness.scene import build_assets, load_scene

    spec = load_scene("sphere").with_resolution(16)
    diffuse = build_assets(spec).fingerprint()
    # the four keys every ground truth cached before materials was keyed by, and nothing else
    assert sorted(diffuse) == ["albedo_hash", "camera", "geometry", "geometry_hash"]
    hashes = {build_assets(spec.with_material(m)).fingerprint_hash()
              for m in ("diffuse", "ggx:0.1", "ggx:0.2", "mirror", "plastic:0.1")}
    assert len(hashes) == 5
    assert build_assets(spec.with_material("ggx:0.1")).fingerprint()["material"] == "ggx:0.1"


def test_mitsuba_scene_uses_the_material(variant):
    import mitsuba as mi

    from harness.scene import build_assets, load_scene
    from harness.scene.build import mitsuba_scene

    for text, cls in (("diffuse", "SmoothDiffuse"), ("ggx:0.2", "RoughConductor"), ("mirror", "SmoothConductor"),
                      ("plastic:0.2", "RoughPlastic")):
        scene = mitsuba_scene(build_assets(load_scene("sphere").with_resolution(8).with_material(text)))
        assert cls in str(scene.shapes()[0].bsdf()), text
    mesh = mitsuba_scene(build_assets(load_scene("cube").with_resolution(8).with_material("ggx:0.3")))
    assert "RoughConductor" in str(mesh.shapes()[0].bsdf())
    assert isinstance(mesh, mi.Scene)


def _render(tmp_path, *extra, out="out"):
    from harness.cli import main

    argv = ["render", "--scene", "sphere", "--envmap", "city", "--degree", "4", "--resolution", "24",
            "--spp", "32", "--cache-dir", str(tmp_path / "cache"), "-o", str(tmp_path / out), *extra]
    return main(argv)


def test_render_glossy_material(tmp_path, variant, capsys):
    import json

    assert _render(tmp_path, "--material", "roughness:0.5", "--glossy-method", "zonal-filament") == 0
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert doc["parameters"]["material"] == "ggx:0.25" and doc["parameters"]["glossy_method"] == "zonal-filament"
    assert (tmp_path / "out" / "sh.exr").is_file() and doc["rel_rmse"] > 0
    assert "ggx:0.25 zonal-filament" in capsys.readouterr().out
    assert _render(tmp_path, out="diffuse") == 0
    diffuse = json.loads((tmp_path / "diffuse" / "metrics.json").read_text())
    assert diffuse["parameters"]["material"] == "diffuse"
    assert diffuse["provenance"]["gt_cache_key"] != doc["provenance"]["gt_cache_key"]


def test_render_plastic_writes_the_ground_truth_only(tmp_path, variant, capsys):
    import json

    assert _render(tmp_path, "--material", "plastic:0.2") == 0
    out = tmp_path / "out"
    assert sorted(p.name for p in out.iterdir()) == ["beauty.png", "gt.exr", "gt.png", "metrics.json"]
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["compared"] is False and "plastic:0.2 has no SH shading" in doc["reason"]
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "wrote the Mitsuba ground truth only" in err


def test_render_bad_material_is_a_one_line_error(tmp_path, capsys):
    assert _render(tmp_path, "--material", "glass") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--material: expected a material" in err
    assert _render(tmp_path, "--material", "ggx:0.2", "--glossy-method", "phong") == 2
    assert "--glossy-method must be one of" in capsys.readouterr().err


@pytest.mark.parametrize("kind", sorted(MATERIALS))
def test_every_registered_kind(kind, variant):
    """The template every material plugin passes: its syntax parses, round-trips and loads in Mitsuba."""
    import mitsuba as mi

    constructor = MATERIALS[kind]
    syntax = getattr(constructor, "syntax", kind)
    text = syntax.replace("ALPHA", "0.5").replace(":R", ":0.5")
    material = parse_material(text)
    assert parse_material(material.name) == material
    assert mi.load_dict(material.mitsuba_bsdf()) is not None
    assert constructor.__doc__
    module = __import__(constructor.__module__, fromlist=["_"])
    assert module.__doc__ and "Mitsuba" in module.__doc__  # its meaning and citation
