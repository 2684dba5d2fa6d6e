"""``ggx:ALPHA`` and its alias ``roughness:R``: a white GGX microfacet conductor.

Mitsuba 3 ``roughconductor`` with ``distribution = "ggx"``, ``alpha = ALPHA``
(Mitsuba's alpha *is* the microfacet alpha: no squaring) and
``material = "none"``, which sets eta = 0, k = 1: the Fresnel factor is 1
exactly, a perfect white reflector, so the image is the lighting filtered by
the lobe alone and the scene's albedo is not used.

    f_r(v, l) = D(h) G(v, l) / (4 (n.v) (n.l)),  h = normalize(v + l),
    D(h) = alpha^2 / (pi ((n.h)^2 (alpha^2 - 1) + 1)^2)    (Walter et al. 2007)

with Mitsuba's separable Smith shadowing G = G1(v) G1(l) and no
multiple-scattering compensation (rough lobes lose energy; see
:mod:`harness.materials.dfg`). One-sided. ``sample_visible`` (Mitsuba's
default, visible-normal sampling) changes only the variance.

``roughness:R`` is the engines' perceptual roughness (Filament, UE4, three.js,
Babylon.js): alpha = R**2 (:func:`harness.materials.roughness.alpha_from_roughness`);
it parses to the same material as ``ggx:R**2``, whose name it takes.
"""

from __future__ import annotations

from .base import Material, alpha_argument, canonical_number, format_number, register_material
from .roughness import alpha_from_roughness


def ggx_material(alpha: float) -> Material:
    """The white GGX conductor of microfacet ``alpha`` in (0, 1] (Mitsuba's alpha)."""
    a = canonical_number(alpha)
    if not 0.0 < a <= 1.0:
        raise ValueError(f"alpha must be in (0, 1], got {alpha!r}")
    return Material(f"ggx:{format_number(a)}", "ggx", a)


def ggx(argument, *, text, source="material") -> Material:
    """``ggx:ALPHA``."""
    return ggx_material(alpha_argument("ggx:ALPHA", argument, text=text, source=source))


def roughness(argument, *, text, source="material") -> Material:
    """``roughness:R`` = ``ggx:R**2``."""
    r = alpha_argument("roughness:R", argument, text=text, source=source, what="R")
    return ggx_material(float(alpha_from_roughness(r)))


def _mitsuba_bsdf(material: Material, albedo=None) -> dict:
    return {"type": "roughconductor", "distribution": "ggx", "alpha": float(material.alpha), "material": "none"}


ggx.syntax = "ggx:ALPHA"
ggx.mitsuba_bsdf = _mitsuba_bsdf
roughness.syntax = "roughness:R"
roughness.mitsuba_bsdf = _mitsuba_bsdf
register_material("ggx", ggx)
register_material("roughness", roughness)
