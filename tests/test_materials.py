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
