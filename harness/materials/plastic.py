"""``plastic:ALPHA``: a rough dielectric GGX coat over the scene's diffuse albedo.

Mitsuba 3 ``roughplastic`` (Weidlich & Wilkie 2007 layering as Mitsuba
implements it): a GGX interface of microfacet alpha = ALPHA between air
(``ext_ior`` 1.000277) and a dielectric of ``int_ior`` 1.49 (Mitsuba's own
default, polypropylene / acrylic) above a Lambertian base whose reflectance is
the scene's albedo, with the base's internal scattering (``nonlinear`` false,
Mitsuba's default) and a white specular coat. This is the seed paper's
Poke ball: coloured diffuse under a clear varnish. It is *not* a pure lobe:
its specular part carries the dielectric Fresnel term (about 4 % at normal
incidence), so neither the GGX zonal coefficients nor the F = 1 DFG table
describe it alone.
"""

from __future__ import annotations

from .base import Material, alpha_argument, canonical_number, format_number, reflectance_dict, register_material

INT_IOR = 1.49  # Mitsuba roughplastic's default ("polypropylene")
EXT_IOR = 1.000277  # air, Mitsuba's default


def plastic_material(alpha: float) -> Material:
    """The coated plastic of coat alpha in (0, 1] (Mitsuba's alpha)."""
    a = canonical_number(alpha)
    if not 0.0 < a <= 1.0:
        raise ValueError(f"alpha must be in (0, 1], got {alpha!r}")
    return Material(f"plastic:{format_number(a)}", "plastic", a)


def plastic(argument, *, text, source="material") -> Material:
    """``plastic:ALPHA``."""
    return plastic_material(alpha_argument("plastic:ALPHA", argument, text=text, source=source))


def _mitsuba_bsdf(material: Material, albedo) -> dict:
    return {"type": "roughplastic", "distribution": "ggx", "alpha": float(material.alpha),
            "int_ior": INT_IOR, "ext_ior": EXT_IOR, "nonlinear": False,
            "diffuse_reflectance": reflectance_dict(albedo)}


plastic.syntax = "plastic:ALPHA"
plastic.mitsuba_bsdf = _mitsuba_bsdf
register_material("plastic", plastic)
