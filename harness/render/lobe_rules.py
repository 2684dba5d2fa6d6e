"""The fixed product rules the glossy references integrate a BSDF component on, as Dr.Jit kernels.

A rule is ``grid`` x ``grid`` points on the unit square: the azimuth by the
midpoint rule (periodic), and Gauss-Legendre in x, mapped either through the
GGX (or Beckmann) half-vector warp of a glossy component, ``t = t_max(phi) r(x)``
with t the CDF of ``D(m) cos(theta_m)`` and ``t_max`` the horizon of
``reflect(wo, m)``, or onto the hemisphere (x = cos theta_i) for a diffuse
one. :func:`lobe_grid` gives each point's direction and ``f cos`` weight over
the rule's density; :mod:`harness.render.glossy_reference` sums them against
a radiance, :mod:`harness.render.glossy_transfer` against every SH basis
function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import backend

DIFFUSE_WIDTH = 0.5
"""The width (radians, like alpha) a diffuse lobe's blocks are sized for."""


def _grid_table(m, n: int, glossy: bool):
    """Per grid point k of the n x n rule, RGBA-packed float32 (sin phi, cos phi, x', w') (Dr.Jit Float, 4 n^2).

    phi = 2 pi s; glossy: x' = r(x) = 1 - (1 - x)^3 (the nodes crowd towards the horizon end, x = 1, where
    G1(wi) falls), w' = w r'(x) / n; diffuse: x' = x, w' = w / n.
    """
    t, w = np.polynomial.legendre.leggauss(int(n))
    x, w = 0.5 * (t + 1.0), 0.5 * w
    s = (np.arange(n) + 0.5) / n
    xx, ss = np.meshgrid(x, s, indexing="ij")  # row = x index, column = s index: k = row n + col
    ww = np.broadcast_to(w[:, None], xx.shape)
    if glossy:
        y = 1.0 - xx
        xs, ws = 1.0 - y ** 3, ww * 3.0 * y * y / n
    else:
        xs, ws = xx, ww / n
    table = np.stack([np.sin(2 * np.pi * ss), np.cos(2 * np.pi * ss), xs, ws], axis=-1).reshape(-1, 4)
    return m.Float(backend.aligned(table.ravel(), np.float32))


def _tan2_to_cdf(tan2, alpha2: float, ggx: bool):
    """The half-vector CDF in theta_m of D(m) cos(theta_m): t(tan^2 theta_m)."""
    import drjit as dr

    return tan2 / (alpha2 + tan2) if ggx else 1.0 - dr.exp(-tan2 / alpha2)


def _horizon_cdf(wo, cos_p, sin_p, alpha2: float, ggx: bool):
    """t_max(phi_m): the CDF at the tilt theta_h where reflect(wo, m) meets the horizon, at azimuth phi_m.

    With m = (sin t cos p, sin t sin p, cos t), wo local: ``reflect(wo, m).z = c sin 2t + d cos 2t``,
    c = wo_xy . (cos p, sin p), d = wo.z, zero at ``2 theta_h = atan2(c, d) + pi / 2``, where
    ``tan(theta_h) = (sqrt(c^2 + d^2) + c) / d``.
    """
    import drjit as dr

    c = wo.x * cos_p + wo.y * sin_p
    d = wo.z
    t = (dr.sqrt(dr.fma(c, c, d * d)) + c) * dr.rcp(d)
    return _tan2_to_cdf(t * t, alpha2, ggx)


def _surface(normals: np.ndarray, wo: np.ndarray):
    """(frame, si) of sub-samples: Mitsuba's shading frame of the normals, ``si.wi`` = wo in it."""
    import drjit as dr
    import mitsuba as mi

    count = normals.shape[0]
    n_dr = mi.Vector3f(backend.aligned(normals.T, np.float32))
    frame = mi.Frame3f(n_dr)
    si = dr.zeros(mi.SurfaceInteraction3f, count)
    si.wi = frame.to_local(mi.Vector3f(backend.aligned(wo.T, np.float32)))
    si.sh_frame = frame
    si.n = n_dr
    return frame, si


def _to_numpy(value, count: int) -> np.ndarray:
    import drjit as dr

    dr.eval(value)
    dr.sync_thread()
    return np.asarray(value, dtype=np.float64).T.reshape(count, 3)


@dataclass(frozen=True)
class Lobe:
    """One BSDF component.

    Attributes
    ----------
    component : int or None
        Mitsuba's BSDF component (``BSDFContext.component``; None: all).
    alpha : float or None
        Microfacet alpha of a glossy lobe; None for a diffuse one.
    ggx : bool
        GGX (else Beckmann) microfacets.
    """

    component: int | None
    alpha: float | None
    ggx: bool

    @property
    def width(self) -> float:
        """The lobe's angular scale [rad] that the bitmap's blocks are sized against."""
        return DIFFUSE_WIDTH if self.alpha is None else float(self.alpha)

    @property
    def name(self) -> str:
        return "diffuse" if self.alpha is None else f"alpha{self.alpha:g}"


def lobe_grid(lobe: Lobe, grid: int, *, lobe_rule: bool = True):
    """(weight, n_points): the ``grid`` x ``grid`` product rule of one BSDF component (:func:`_lobe_sum`).

    ``weight(bsdf, ctx, si, k)`` gives grid point k's (wi in the local frame, f cos times the rule's
    weight over the density) at the sub-samples of ``si``. ``lobe_rule`` False integrates a glossy
    component on the hemisphere rule (x = cos theta_i) instead of its half-vector warp.
    """
    import drjit as dr
    import mitsuba as mi

    m = backend.array_types()
    glossy = lobe.alpha is not None and lobe_rule
    alpha2 = float(lobe.alpha) ** 2 if glossy else 0.0
    table = _grid_table(m, grid, glossy)
    inv_pi_alpha2 = 1.0 / (math.pi * alpha2) if glossy else 0.0

    def weight(bsdf, ctx, si, k):
        wo_l = si.wi
        front = wo_l.z > 0
        sin_p, cos_p, x, w = dr.gather(m.Array4f, table, k)
        if glossy:
            t_max = _horizon_cdf(wo_l, cos_p, sin_p, alpha2, lobe.ggx)
            t = x * t_max  # x holds r(x) here, w the rule's weight times r'(x)
            tan2 = alpha2 * (t * dr.rcp(1.0 - t) if lobe.ggx else -dr.log(1.0 - t))
            cos_t = dr.rsqrt(1.0 + tan2)
            sin_t = dr.safe_sqrt(1.0 - cos_t * cos_t)
            h = mi.Vector3f(sin_t * cos_p, sin_t * sin_p, cos_t)
            wi = mi.reflect(wo_l, h)
            dot_h = dr.dot(wi, h)
            # D(h) cos(theta_h) from t: GGX (1 - t)^2 / (pi alpha^2 cos^3), Beckmann (1 - t) / (pi alpha^2 cos^3)
            one_t = 1.0 - t
            d_cos = (one_t * one_t if lobe.ggx else one_t) * inv_pi_alpha2 * dr.rcp(cos_t * cos_t * cos_t)
            # solid angle per unit (s, x): 4 (wi . h) t_max r'(x) / (D(h) cos(theta_h))
            jacobian = 4.0 * dot_h * t_max * dr.rcp(d_cos)
            ok = front & (wi.z > 0) & (dot_h > 0) & (t_max > 0)
        else:
            st = dr.safe_sqrt(1.0 - x * x)
            wi = mi.Vector3f(st * cos_p, st * sin_p, x)
            jacobian = m.Float(2.0 * math.pi)
            ok = front & (x > 0)
        value = bsdf.eval(ctx, si, wi)
        scale = dr.select(ok & dr.isfinite(jacobian), w * jacobian, 0.0)
        return wi, mi.Vector3f(value.x * scale, value.y * scale, value.z * scale)

    return weight, grid * grid
