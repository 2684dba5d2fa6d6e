"""``mirror``: an ideal white mirror.

Mitsuba 3 ``conductor`` (smooth) with ``material = "none"`` (eta = 0, k = 1,
F = 1): the reflected radiance is L(reflect(v, n)) exactly, the alpha -> 0
limit of ``ggx:ALPHA`` (every zonal coefficient Lambda_l = 1). The scene's
albedo is not used. One-sided.
"""

from __future__ import annotations

from .base import Material, no_argument, register_material

MIRROR = Material("mirror", "mirror", None)


def mirror(argument=None, *, text="mirror", source="material") -> Material:
    """The ideal mirror (takes no argument)."""
    no_argument("mirror", argument, text=text, source=source)
    return MIRROR


def _mitsuba_bsdf(material: Material, albedo=None) -> dict:
    return {"type": "conductor", "material": "none"}


mirror.syntax = "mirror"
mirror.mitsuba_bsdf = _mitsuba_bsdf
register_material("mirror", mirror)
