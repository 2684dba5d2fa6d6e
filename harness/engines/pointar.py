"""``pointar``: PointAR's 9 SH coefficients per channel (Zhao and Guo 2020, cake-lab/PointAR).

Read in cake-lab/PointAR (pyreality/math/spherical_harmonics.py, pyreality/io/canvas.py):

Basis: ``SphericalHarmonics.get_batched_basis_at``: ``0.282095; 0.488603 y, z, x;
1.092548 xy, yz; 0.315392 (3z^2 - 1); 1.092548 xz; 0.546274 (x^2 - y^2)`` -- index
for index our basis and order (the constants rounded to 6 digits, which is a
property of their estimates, not of the convention), no Condon-Shortley sign,
polar axis z of PointAR's frame.
Constants: none folded in: ``project_sphere_points`` stores radiance
coefficients, the Monte Carlo sum of basis x colour times 4 pi / N; its
``reconstruct`` applies Ramamoorthi-Hanrahan's irradiance constants itself.
Degree 2 only (9 coefficients; the class refuses higher degrees).
Frame: ``canvas_equirectangular_panorama`` draws an SH as a panorama: pixel
(i, j) of a 2H x H image has the direction (x, y, z) = (sin t cos p, sin t sin p,
cos t) with p = 2 pi i / (W - 1) - pi, t = pi j / (H - 1), then rotated -90 deg
about x and +90 deg about y, which gives (-sin t sin p, cos t, -sin t cos p):
+Y up (row 0 at +Y, as Mitsuba's rows), and with p = phi_mitsuba - pi the
direction of the texel Mitsuba sees at ``m`` is ``D = (m_x, m_y, -m_z)``: a
mirror of Mitsuba's frame in z. (Its columns span [-pi, pi] with both ends
on the seam, a stretch of 1/(W-1) against Mitsuba's texel centres, which is
a resampling detail of its canvas, not of the convention.)
File: ``SphericalHarmonics.coefficients`` with the default ``channel_order='first'``
is (3, 9), channel-major; ``from_array`` reads a flat list of 27 numbers as
``[r0..r8, g0..g8, b0..b8]``. Both are read here; the flat list is written.
"""

from __future__ import annotations

import numpy as np

from ..errors import UserError
from .base import EngineFormat, Parsed, dump_json, need_count, numbers, parse_json, transform

FRAME = np.diag([1.0, 1.0, -1.0])  # PointAR direction = FRAME @ Mitsuba direction (a mirror in z)


def _from_ours(c, variant):
    c = np.asarray(c, float)
    need_count(c, (9,), "a PointAR SphericalHarmonics")
    return transform(c, FRAME)


def _to_ours(c, variant):
    c = np.asarray(c, float)
    need_count(c, (9,), "a PointAR SphericalHarmonics")
    return transform(c, FRAME.T)


def _write(c, variant, envmap):
    return dump_json(_from_ours(c, variant).T.ravel().tolist())  # channel-major, as from_array reads it


def _channel_major(data, where):
    array = numbers(data, where)
    if array.ndim == 1 and array.size == 27:
        return array.reshape(3, 9).T
    if array.shape == (3, 9):
        return array.T
    raise UserError(f"{where}: PointAR coefficients are 27 numbers [r0..r8, g0..g8, b0..b8] or a (3, 9) "
                    f"channel-first array, got shape {array.shape}")


def _read(text, where):
    doc = parse_json(text, where)
    if isinstance(doc, dict):
        for key in ("sh", "coefficients"):
            if key in doc:
                return Parsed(_channel_major(doc[key], where), "channel-first", doc.get("envmap"))
        return None
    if isinstance(doc, list):
        return Parsed(_channel_major(doc, where), "channel-first")
    return None


FORMAT = EngineFormat(
    name="pointar",
    variants={"channel-first": "SphericalHarmonics.coefficients: 27 radiance numbers [r0..r8, g0..g8, b0..b8] "
                               "(JSON), PointAR's frame"},
    frame=FRAME,
    to_ours=_to_ours,
    from_ours=_from_ours,
    write=_write,
    read=_read,
    source="cake-lab/PointAR: pyreality/math/spherical_harmonics.py, pyreality/io/canvas.py",
    aliases=("PointAR",),
)
