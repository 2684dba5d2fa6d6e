"""Brute-force irradiance: direct quadrature over the environment map, no SH.

The seed paper's "traditional method" and our independent cross-check of the
SH path and of the conventions:

    E(n) = int L(w) max(0, n . w) dw  ~=  sum_k W_k L_k max(0, n . w_k)

No visibility (the unshadowed irradiance, equal to the truth on convex shapes).

Two rules for the sum, over Mitsuba's bilinear radiance function
(``harness.conventions``):

* ``subdivisions = 0`` -- the texel rule: one point per texel sample
  (u = (i + 0.5)/W, v = j/(H-1)) with the exact weights
  :func:`~harness.conventions.texel_solid_angles`. It integrates the bilinear
  L exactly against a constant, and against the clamped cosine up to
  O(Delta^2) plus the kink of max(0, .) at the horizon.
* ``subdivisions = s >= 1`` -- s x s Gauss-Legendre points in every bilinear
  cell between neighbouring samples, L interpolated exactly there, weights
  ``sin(theta) dtheta dphi`` of the cell. Converges as O(Delta^{2s}) on smooth
  parts; costs s^2 (H-1)/H times more.

Does the texel rule's O(Delta^2) error matter? Measured against Gauss-Legendre
on ``city`` (sun included): 1e-5 relative RMS on the 1024 x 512 map, 2e-3 on
a 64 x 32 one, where Mitsuba at 1024 spp detects it (z = 5.6 on a 32^2 sphere;
Gauss-Legendre 2 x 2: z = 0.9). The default (``subdivisions=None``) therefore
takes the texel rule for maps of at least ``TEXEL_RULE_MIN_HEIGHT`` rows and
2 x 2 Gauss-Legendre points below (cheap there: small maps have few cells), more
below 32 rows (:func:`default_subdivisions`).

The kernel loops over the quadrature points inside Dr.Jit (a symbolic loop,
so memory is the quadrature plus a few floats per pixel) and over pixels in
chunks of ``pixel_chunk``. Terms are float32, sums float64: a float32
accumulator loses the sky's small terms once the sun is in the sum (measured
on ``city``: 1e-4 relative error with 0.5 M points, 1e-3 with 2 M, 5e-3 with
4.7 M -- comparable to the GT noise floor); float64 costs no measurable time
because the loop is bound by the gathers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import backend
from .. import conventions as cv

DEFAULT_PIXEL_CHUNK = 1 << 18
# Texel rule from this many rows on (its error ~ (pi / H)^2 / 8 < 2e-5 relative).
TEXEL_RULE_MIN_HEIGHT = 256


MIN_POINT_ROWS = 62  # theta rows of Gauss points at least: what 2 x 2 per cell gives a 64 x 32 map


def default_subdivisions(height: int) -> int:
    """0 (texel rule) for maps of >= TEXEL_RULE_MIN_HEIGHT rows, else s x s Gauss-Legendre points per cell:
    2, or more on maps of under 32 rows, so that the H - 1 cell rows hold :data:`MIN_POINT_ROWS` point rows.

    The clamped cosine's kink needs them: with 2 x 2 points, a 4 x 2 constant map's brute force was 20 %
    off Mitsuba (the gate's validation failed at z = 47), a 16 x 8 one failed at z = 13.
    """
    if height >= TEXEL_RULE_MIN_HEIGHT:
        return 0
    return max(2, -(-MIN_POINT_ROWS // max(1, height - 1)))


@dataclass(frozen=True, eq=False)
class Quadrature:
    """Points and weights for  int L(w) f(w) dw ~= sum_k weighted_radiance_k f(w_k).

    Attributes
    ----------
    directions : ndarray (K, 3) float32
        Unit directions w_k, world frame (the environment's ``to_world`` applied).
    weighted_radiance : ndarray (K, 3) float32
        W_k L(w_k) [W m^-2]: solid-angle weight times radiance.
    rule : str
        ``texel`` or ``gauss-legendre-<s>``.
    """

    directions: np.ndarray
    weighted_radiance: np.ndarray
    rule: str

    @property
    def size(self) -> int:
        return int(self.directions.shape[0])

    def integral(self) -> np.ndarray:
        """sum_k W_k L_k (3,): the quadrature's  int L dw."""
        return self.weighted_radiance.astype(np.float64).sum(axis=0)


def texel_quadrature(env, *, subdivisions: int | None = None, rows=None) -> Quadrature:
    """Quadrature of ``env`` (see module docstring).

    Parameters
    ----------
    env : Environment
    subdivisions : int or None
        0 for the texel rule, s >= 1 for s x s Gauss-Legendre points per cell,
        None for :func:`default_subdivisions` (``rows`` given: the texel rule).
    rows : callable (H,) -> (v (H,), weights (H,)), optional
        Replace the row positions/weights of the texel rule (used by tests to
        build deliberately wrong conventions such as v = (j + 0.5)/H).
    """
    height, width = env.height, env.width
    bitmap = env.bitmap.astype(np.float64)
    if subdivisions is None:
        subdivisions = 0 if rows is not None else default_subdivisions(height)
    if isinstance(subdivisions, bool) or not isinstance(subdivisions, (int, np.integer)) or subdivisions < 0:
        raise ValueError(f"subdivisions must be an integer >= 0, got {subdivisions!r}")
    if subdivisions == 0:
        if rows is None:
            v, w = cv.row_v(height), cv.texel_solid_angles(height, width)
        else:
            v, w = rows(height, width)
        U, V = np.meshgrid(cv.column_u(width), v)
        d_local = cv.uv_to_direction(U, V).reshape(-1, 3)
        weighted = (bitmap * w[:, None, None]).reshape(-1, 3)
        rule = "texel"
    else:
        s = int(subdivisions)
        t, g = np.polynomial.legendre.leggauss(s)
        frac, gw = 0.5 * (t + 1.0), 0.5 * g  # nodes/weights on [0, 1]
        dv = 1.0 / (height - 1)
        du = 1.0 / width
        # cell (j, i): rows j..j+1, columns i..i+1 (periodic); local (a, b) in [0,1]^2
        j = np.arange(height - 1)
        i = np.arange(width)
        fb, fa = np.meshgrid(frac, frac, indexing="ij")  # b along v, a along u
        wb, wa = np.meshgrid(gw, gw, indexing="ij")
        fa, fb, wab = fa.ravel(), fb.ravel(), (wa * wb).ravel()
        v = (j[:, None, None] + fb[None, None, :]) * dv  # (H-1, 1, s^2)
        u = (i[None, :, None] + 0.5 + fa[None, None, :]) * du  # (1, W, s^2)
        V = np.broadcast_to(v, (height - 1, width, s * s))
        U = np.broadcast_to(u, (height - 1, width, s * s))
        b00 = bitmap[:-1][:, :, None, :]
        b01 = np.roll(bitmap, -1, axis=1)[:-1][:, :, None, :]
        b10 = bitmap[1:][:, :, None, :]
        b11 = np.roll(bitmap, -1, axis=1)[1:][:, :, None, :]
        A, B = fa[None, None, :, None], fb[None, None, :, None]
        radiance = (b00 * (1 - A) + b01 * A) * (1 - B) + (b10 * (1 - A) + b11 * A) * B
        weight = np.sin(math.pi * V) * (math.pi * dv) * (2 * math.pi * du) * wab[None, None, :]
        d_local = cv.uv_to_direction(U, V).reshape(-1, 3)
        weighted = (radiance * weight[..., None]).reshape(-1, 3)
        rule = f"gauss-legendre-{s}"
    keep = np.any(weighted != 0.0, axis=1)  # black texels cost time, add nothing
    d_world = d_local[keep] @ env.to_world.T
    return Quadrature(np.ascontiguousarray(d_world, dtype=np.float32),
                      np.ascontiguousarray(weighted[keep], dtype=np.float32), rule)


def bruteforce_irradiance(quadrature: Quadrature, normals, *, pixel_chunk: int = DEFAULT_PIXEL_CHUNK) -> np.ndarray:
    """Unshadowed irradiance E(n) [W m^-2] (N, 3) float32 at unit normals (N, 3), world frame."""
    import drjit as dr

    m = backend.array_types()
    n = np.ascontiguousarray(np.asarray(normals, dtype=np.float32).reshape(-1, 3))
    q_dir = [m.Float(np.ascontiguousarray(quadrature.directions[:, k])) for k in range(3)]
    q_wl = [m.Float(np.ascontiguousarray(quadrature.weighted_radiance[:, k])) for k in range(3)]
    size = quadrature.size
    out = np.zeros((n.shape[0], 3), np.float32)
    if size == 0:
        return out
    for start in range(0, n.shape[0], pixel_chunk):
        chunk = n[start:start + pixel_chunk]
        normal = m.Array3f(np.ascontiguousarray(chunk.T))
        count = chunk.shape[0]

        def cond(k, acc, normal):
            return k < size

        def body(k, acc, normal):
            cosine = dr.maximum(normal.x * dr.gather(m.Float, q_dir[0], k)
                                + normal.y * dr.gather(m.Float, q_dir[1], k)
                                + normal.z * dr.gather(m.Float, q_dir[2], k), 0.0)
            acc = m.Array3f64(acc.x + m.Float64(cosine * dr.gather(m.Float, q_wl[0], k)),
                              acc.y + m.Float64(cosine * dr.gather(m.Float, q_wl[1], k)),
                              acc.z + m.Float64(cosine * dr.gather(m.Float, q_wl[2], k)))
            return k + 1, acc, normal

        k0 = dr.zeros(m.UInt32, count)
        acc0 = dr.zeros(m.Array3f64, count)
        _, acc, _ = dr.while_loop((k0, acc0, normal), cond, body)
        dr.eval(acc)
        out[start:start + count] = np.array(acc, dtype=np.float64).T
    return out


def render_bruteforce(gbuffer, env, *, subdivisions: int | None = None, quadrature: Quadrature | None = None) -> np.ndarray:
    """Brute-force Lambertian image (H, W, 3) float32: albedo / pi * E_quadrature(n)."""
    from .shading import shade_irradiance

    q = quadrature if quadrature is not None else texel_quadrature(env, subdivisions=subdivisions)
    e = bruteforce_irradiance(q, gbuffer.normals.reshape(-1, 3))
    return shade_irradiance(gbuffer, e)
