"""``skylibs``: ``tools3d.spharm.SphericalHarmonic`` of skylibs 0.7 (the Laval HDR datasets' envmap library).

Read in soravux/skylibs (tools3d/spharm.py) and pyshtools' ``SHExpandDH``:

Basis: pyshtools' real harmonics with ``norm=4`` (orthonormal over the sphere,
``int Y^2 dw = 1``) and its default ``csphase=1`` (no Condon-Shortley phase):
``C_lm`` multiplies ``N_lm P_lm(cos t) cos(m p)``, ``S_lm`` multiplies
``N_lm P_lm(cos t) sin(m p)`` -- our basis, with ``C_lm`` our ``m >= 0`` and
``S_lm`` our ``-m``, on skylibs' own polar axis.
Constants: none folded in (radiance coefficients of the map).
Any degree (``max_l``).
Frame: ``SphericalHarmonic`` hands the latlong array to ``SHExpandDH(...,
sampling=2)``, a Driscoll-Healy grid: row 0 is the north pole (t = 0) and
column i at longitude p = 2 pi i / W. For Mitsuba's bitmap (row 0 at +Y, column
i at phi = 2 pi (i + 1/2) / W from -Z towards +X) the pole is +Y and p = phi:
skylibs' Cartesian axes are ``(X, Y, Z) = (-m_z, m_x, m_y)``, so
``D = F m`` with F below (a mirror, det -1: Mitsuba's phi turns left-handed
about +Y, pyshtools' longitude right-handed about its pole). Band 1 then maps
as ``ours(y) = C10, ours(z) = -C11, ours(x) = S11``; every band follows from
the same F (:func:`harness.engines.base.transform`). The half-texel of the
columns and DH's rows at t = pi j / H (not pi j / (H - 1)) are skylibs'
quadrature of texel samples, not a convention: they leave 0.2-1.5 % on real
maps (DESIGN.md section 8).
File: ``np.asarray(sh.coeffs)``: per channel pyshtools' ``cilm`` array
(2, L + 1, L + 1), ``cilm[0, l, m] = C_lm``, ``cilm[1, l, m] = S_lm`` (``S_l0`` and
``m > l`` are 0), as a JSON nested list of shape (3, 2, L + 1, L + 1); also
``{"coeffs": [...]}``.
"""

from __future__ import annotations

import numpy as np

from ..conventions import degree_of, sh_index
from ..errors import UserError
from .base import EngineFormat, Parsed, dump_json, numbers, parse_json, transform

FRAME = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # skylibs direction = FRAME @ Mitsuba


def cilm_from_flat(c) -> np.ndarray:
    """Our flat index l(l+1)+m (K, C) -> pyshtools cilm (C, 2, L+1, L+1), same basis."""
    c = np.asarray(c, float)
    degree = degree_of(len(c))
    out = np.zeros((c.shape[1], 2, degree + 1, degree + 1))
    for l in range(degree + 1):
        for m in range(l + 1):
            out[:, 0, l, m] = c[sh_index(l, m)]
            if m > 0:
                out[:, 1, l, m] = c[sh_index(l, -m)]
    return out


def flat_from_cilm(cilm) -> np.ndarray:
    """pyshtools cilm (C, 2, L+1, L+1) -> our flat index (K, C), same basis (S_l0 is ignored: it is 0)."""
    cilm = np.asarray(cilm, float)
    degree = cilm.shape[-1] - 1
    out = np.zeros(((degree + 1) ** 2, cilm.shape[0]))
    for l in range(degree + 1):
        for m in range(l + 1):
            out[sh_index(l, m)] = cilm[:, 0, l, m]
            if m > 0:
                out[sh_index(l, -m)] = cilm[:, 1, l, m]
    return out


def _from_ours(c, variant):
    return transform(np.asarray(c, float), FRAME)


def _to_ours(c, variant):
    return transform(np.asarray(c, float), FRAME.T)


def _write(c, variant, envmap):
    return dump_json(cilm_from_flat(_from_ours(c, variant)).tolist())


def _cilm(data, where):
    array = numbers(data, where)
    if array.ndim != 4 or array.shape[1] != 2 or array.shape[2] != array.shape[3]:
        raise UserError(f"{where}: skylibs coefficients are per-channel pyshtools cilm arrays, shape "
                        f"(channels, 2, L + 1, L + 1), got shape {array.shape}")
    if array.shape[0] != 3:
        raise UserError(f"{where}: expected 3 channels (RGB), got {array.shape[0]}")
    return flat_from_cilm(array)


def _read(text, where):
    doc = parse_json(text, where)
    if isinstance(doc, dict):
        if "coeffs" in doc:
            return Parsed(_cilm(doc["coeffs"], where), "cilm", doc.get("envmap"))
        return None
    if isinstance(doc, list):
        try:
            nested = np.asarray(doc, dtype=np.float64).ndim == 4
        except (TypeError, ValueError):
            nested = False
        if nested:
            return Parsed(_cilm(doc, where), "cilm")
    return None


FORMAT = EngineFormat(
    name="skylibs",
    variants={"cilm": "SphericalHarmonic.coeffs: per channel pyshtools cilm (2, L+1, L+1), orthonormal, "
                      "Driscoll-Healy frame (JSON)"},
    frame=FRAME,
    to_ours=_to_ours,
    from_ours=_from_ours,
    write=_write,
    read=_read,
    source="soravux/skylibs 0.7.7: tools3d/spharm.py; pyshtools SHExpandDH (norm=4, csphase=1, sampling=2)",
    aliases=("skylib", "laval"),
)
