"""``diffuse``: the Lambertian surface of the scene's albedo (Mitsuba 3 ``diffuse`` BSDF).

f_r = albedo / pi, one-sided, as every result before glossy materials used:
the BSDF dict is exactly the one :mod:`harness.scene.build` has always built
(``{"type": "diffuse", "reflectance": <albedo texture>}``), so existing ground
truths and their cache keys do not change. Its SH shading is the irradiance of
Ramamoorthi & Hanrahan 2001 (Ahat_l of the clamped cosine).
"""

from __future__ import annotations

from .base import Material, no_argument, reflectance_dict, register_material

DIFFUSE = Material("diffuse", "diffuse", None)


def diffuse(argument=None, *, text="diffuse", source="material") -> Material:
    """The Lambertian material (takes no argument)."""
    no_argument("diffuse", argument, text=text, source=source)
    return DIFFUSE


def _mitsuba_bsdf(material: Material, albedo) -> dict:
    return {"type": "diffuse", "reflectance": reflectance_dict(albedo)}


diffuse.syntax = "diffuse"
diffuse.mitsuba_bsdf = _mitsuba_bsdf
register_material("diffuse", diffuse)
