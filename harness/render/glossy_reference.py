"""Deterministic references for glossy and mirror materials on convex scenes.

For every sub-sample of the G-buffer (the same s x s film positions, and the
same per-pixel mean, as the exact irradiance reference,
:mod:`harness.render.reference`)::

    I(x, wo) = int_{H^2(n)} L(wi) f(wi, wo) (n . wi) dwi        [W m^-2 sr^-1]

with ``n`` the G-buffer's shading normal, ``wo = -ray direction`` (from the
camera origin to the hit point), ``f cos`` *Mitsuba's own* ``bsdf.eval`` of the
material's BSDF (so the integrand is exactly what Mitsuba's path tracer
integrates), and ``L`` a pluggable radiance function of world directions:
:class:`BitmapRadiance`, the bilinear envmap lookup of the bitmap exactly as
Mitsuba's ``envmap`` emitter evaluates it (:meth:`harness.envmap.Environment.eval`,
DESIGN.md section 3), or :class:`SHRadiance`, an SH-reconstructed lighting
(the issue's ``sh-exact-brdf`` method: the error due to truncating the
lighting alone; negative SH radiance is integrated as it is). No visibility:
on a convex shape this is the path-traced truth (``max_depth = 2`` and -1
agree there), exactly as for the irradiance reference.

API::

    img = glossy_reference_image(gbuffer, env, material, eye=camera_origin)
    img.pixels              # (M, 3) float64, covered pixels (gbuffer.pixel_index order)
    img.image               # (H, W, 3) float64
    img.accuracy_rel_rmse   # its own error estimate (relative RMS, pooled RGB)
    img.method, img.seconds, img.continuous

    img = glossy_reference_image(gbuffer, SHRadiance(coefficients), material, eye=...)   # sh-exact-brdf
    img = cached_glossy_reference_image(gbuffer, env, material, assets)                  # on-disk cache

``material``: a Mitsuba BSDF dict for ``mi.load_dict`` or any object with a
``mitsuba_bsdf()`` method returning one (``harness.materials.Material``).
Supported: ``roughconductor`` and ``roughplastic`` (``ggx`` or ``beckmann``,
isotropic ``alpha``) and the smooth ``conductor`` (a mirror).

Quadrature (fixed, deterministic). Rough materials: a midpoint grid of
``n x n`` points on the unit square mapped through Mitsuba's own visible-normal
warp of the material's microfacet distribution (``mi.MicrofacetDistribution``
with ``sample_visible``; ``m`` -> ``wi = reflect(wo, m)``): the points sit
where ``D(m) G1(wo)`` puts the lobe's weight, and for ``roughconductor`` the
weight ``f cos / p`` is ``F G1(wi)``, smooth on the lobe. ``roughplastic``
adds an ``n x n`` cosine-weighted grid (``mi.warp.square_to_cosine_hemisphere``)
for its diffuse base, and the two grids are combined with the balance
heuristic, ``I = sum_j f L / (N_lobe p_lobe + N_cos p_cos)`` over the points
of both (the deterministic form of multi-sample MIS: each grid integrates its
share ``p_k / (sum_i N_i p_i)`` of the integrand, a smooth weight). The mirror
(``conductor``): ``F(wo) L(reflect(wo, n))`` per sub-sample, ``F`` from
Mitsuba's ``bsdf.sample`` (1 for ``material = "none"``).

Everything runs in one Dr.Jit kernel per chunk of sub-samples: the lanes are
the sub-samples and a symbolic loop walks the grid points, accumulating the
RGB sum, so no (sub-samples x points) array is stored.

Own accuracy. The integrand is only piecewise smooth (the bilinear map's
kinks, the horizon), so the grid converges algebraically: the stated
``accuracy_rel_rmse`` is :data:`ACCURACY_SAFETY` times the relative RMS
difference (pooled RGB, over pixels) between the ``n``-point grid and the
``2n``-point grid (twice the points per side) on about :data:`CHECK_SAMPLES`
evenly strided pixels' sub-samples; the grid doubles (up to
:data:`MAX_GRID`) while that exceeds the ``target_accuracy``. The mirror is a
lookup per sub-sample: its accuracy is float32 rounding (stated as 0).
Neither is the pixel's box-filter integral where the reflected image varies
fast within a pixel (a mirror, a low alpha): like every image of the harness
it is the sub-sample mean, and the z-tests against Mitsuba use enough
sub-samples for that mean to be the pixel's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .. import backend

# points per side of the rough materials' grids to start from
DEFAULT_GRID = 16
# refinements the accuracy check may add (each doubles the grid per side and halves the bright blocks)
MAX_REFINE = 2
# sub-samples re-run one refinement finer to state the accuracy
CHECK_SAMPLES = 1024
# the stated accuracy is this many times the difference to the next refinement (measured: the true
# error was 0.9-1.4x the difference at random normals and views on the bundled maps)
ACCURACY_SAFETY = 2.0
TARGET_ACCURACY = 2e-3
SAMPLE_CHUNK = 1 << 16
# bitmap blocks with a texel brighter than this many times the map's mean radiance (largest channel) are
# integrated over their own bilinear cells (BrightPart), the rest of the map by the BRDF-lobe grid; at
# most MAX_BRIGHT_BLOCKS of the brightest
BRIGHT_FACTOR = 10.0
MAX_BRIGHT_BLOCKS = 1024
DEFAULT_CELL_NODES = 1
# a bright block spans at most this fraction of the lobe's width (alpha radians) on a side
BLOCK_FRACTION = 0.0625
MAX_BLOCK = 32
# the whole map in at most this many block points ("map" rule), for lobes at least 1 / MAP_FRACTION
# times as wide as such a block
MAP_POINTS = 2048
MAP_FRACTION = 0.25
# the width (radians, like alpha) a diffuse lobe's blocks are sized for
DIFFUSE_WIDTH = 2.0

ROUGH_TYPES = ("roughconductor", "roughplastic")
SMOOTH_TYPES = ("conductor",)


# --------------------------------------------------------------------------- radiance sources


class BitmapRadiance:
    """Mitsuba's bilinear envmap radiance of an :class:`~harness.envmap.Environment`.

    ``radiance(directions)``: (N, 3) world-frame unit directions -> (N, 3)
    float64 [W m^-2 sr^-1] (:meth:`harness.envmap.Environment.eval`);
    :meth:`eval_dr` is the same lookup traced in Dr.Jit (float32), for the kernel.
    """

    def __init__(self, env):
        self.env = env
        self._device = None

    def __call__(self, directions) -> np.ndarray:
        return self.env.eval(directions)

    def key(self) -> dict:
        return {"radiance": "bitmap", "environment": self.env.content_hash()}

    def eval_dr(self, d):
        """Radiance (Array3f) at traced world directions ``d`` (Array3f, unit): the bilinear lookup in float32."""
        import drjit as dr

        m = backend.array_types()
        if self._device is None:
            b = np.ascontiguousarray(self.env.bitmap, dtype=np.float32).reshape(-1)
            self._device = (m.Float(backend.aligned(b)),
                            m.Float(backend.aligned(np.asarray(self.env.to_world, np.float32).ravel())))
        texels, rot = self._device
        height, width = self.env.height, self.env.width
        r = [dr.gather(m.Float, rot, k) for k in range(9)]  # opaque: a rotated map reuses the kernel
        x = r[0] * d.x + r[3] * d.y + r[6] * d.z  # local = to_world^T d
        y = r[1] * d.x + r[4] * d.y + r[7] * d.z
        z = r[2] * d.x + r[5] * d.y + r[8] * d.z
        u = dr.atan2(x, -z) * (0.5 / math.pi)
        u = u - dr.floor(u)
        v = dr.acos(dr.clip(y, -1.0, 1.0)) * (1.0 / math.pi)
        fx = u * width - 0.5
        x0 = dr.floor(fx)
        tx = fx - x0
        i0 = m.Int32(x0)
        i0 = dr.select(i0 < 0, i0 + width, i0)
        i0 = dr.select(i0 >= width, i0 - width, i0)
        i1 = dr.select(i0 + 1 >= width, i0 + 1 - width, i0 + 1)
        fy = dr.clip(v * (height - 1), 0.0, height - 1)
        j0 = dr.minimum(m.Int32(dr.floor(fy)), height - 2)
        ty = fy - m.Float(j0)
        w00, w01 = (1 - tx) * (1 - ty), tx * (1 - ty)
        w10, w11 = (1 - tx) * ty, tx * ty
        base0, base1 = j0 * width, (j0 + 1) * width
        idx = [m.UInt32(base0 + i0) * 3, m.UInt32(base0 + i1) * 3, m.UInt32(base1 + i0) * 3,
               m.UInt32(base1 + i1) * 3]
        out = []
        for c in range(3):
            g = [dr.gather(m.Float, texels, k + c) for k in idx]
            out.append(w00 * g[0] + w01 * g[1] + w10 * g[2] + w11 * g[3])
        return m.Array3f(*out)

    def split(self, block: int, *, factor: float = None, max_blocks: int = None):
        """(residual, bright): the same radiance as a smooth part plus the part of the bright blocks.

        The bilinear lookup is linear in the bitmap, so with ``B = B_rest + B_bright``
        ``L = L_rest + L_bright`` exactly. ``B_bright`` holds the texels of the
        ``block`` x ``block`` texel blocks whose largest channel somewhere exceeds
        ``factor`` (:data:`BRIGHT_FACTOR`) times the map's mean radiance, at most
        ``max_blocks`` (:data:`MAX_BRIGHT_BLOCKS`) of the brightest; ``B_rest``
        the others. ``residual``: a :class:`BitmapRadiance` of ``B_rest``;
        ``bright``: a :class:`BrightPart` of ``B_bright``.
        """
        from ..conventions import texel_solid_angles
        from ..envmap import Environment

        factor = BRIGHT_FACTOR if factor is None else float(factor)
        max_blocks = MAX_BRIGHT_BLOCKS if max_blocks is None else int(max_blocks)
        b = self.env.bitmap
        height, width = b.shape[:2]
        peak = b.max(axis=2).astype(np.float64)
        mean = float((peak * texel_solid_angles(height, width)[:, None]).sum() / (4.0 * math.pi))
        block = max(1, int(block))
        rows, cols = -(-height // block), -(-width // block)
        padded = np.full((rows * block, cols * block), -np.inf)
        padded[:height, :width] = peak
        block_peak = padded.reshape(rows, block, cols, block).max(axis=(1, 3)).ravel()
        chosen = np.flatnonzero(block_peak > factor * mean) if mean > 0 else np.zeros(0, np.int64)
        if chosen.size > max_blocks:
            chosen = chosen[np.argsort(block_peak[chosen], kind="stable")[::-1][:max_blocks]]
        if chosen.size == 0:
            return self, BrightPart(None, self.env.to_world)
        texel_mask = np.zeros((rows, cols), bool)
        texel_mask.ravel()[chosen] = True
        texel_mask = np.repeat(np.repeat(texel_mask, block, axis=0), block, axis=1)[:height, :width]
        rest = np.array(b, dtype=np.float32)
        hot = np.where(texel_mask[..., None], rest, 0.0).astype(np.float32)
        rest[texel_mask] = 0.0
        residual = BitmapRadiance(Environment(rest, self.env.to_world, self.env.name, self.env.source))
        return residual, BrightPart(hot, self.env.to_world)


class BrightPart:
    """The radiance of a bitmap that is zero but for a few bright texels, as weighted directions.

    ``points(block, q)``: every bilinear cell that touches a nonzero texel (a
    cell spans sample rows j, j + 1 and columns i, i + 1) is integrated by a
    q x q Gauss-Legendre rule in (u, theta) (``L_bright(node) sin(theta)
    dtheta dphi``); the nodes of the cells of one ``block`` x ``block`` block
    of cells are then merged into one point, at the luminance-weighted mean of
    their directions (renormalised), carrying their summed RGB weight. Then
    ``int L_bright g dw ~ sum_k weight_k g(d_k)`` for any smooth g, exact for g
    linear in the direction within a block: the error is the second-order
    variation of the BRDF across a block (and of sin(theta) across a cell).
    Returns directions (K, 3) world frame and weights (K, 3) [W m^-2].
    """

    def __init__(self, hot, to_world: np.ndarray):
        self.hot = hot
        self.to_world = np.asarray(to_world, np.float64)
        if hot is None:
            self.cells = np.zeros((0, 2), np.int64)
            return
        height, width = hot.shape[:2]
        nonzero = np.any(hot != 0, axis=2)
        cell = np.zeros((height - 1, width), bool)
        for dj in (0, 1):  # cell (j, i) has corners (j + dj, i + di)
            for di in (0, 1):
                cell |= np.roll(nonzero, -di, axis=1)[dj:height - 1 + dj]
        self.cells = np.argwhere(cell).astype(np.int64)

    def points(self, block: int, q: int) -> tuple[np.ndarray, np.ndarray]:
        if self.cells.shape[0] == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        from ..conventions import rec709_luminance, uv_to_direction

        height, width = self.hot.shape[:2]
        t, w = np.polynomial.legendre.leggauss(int(q))
        t, w = 0.5 * (t + 1.0), 0.5 * w
        tx, ty = np.meshgrid(t, t, indexing="xy")
        wx, wy = np.meshgrid(w, w, indexing="xy")
        tx, ty, ww = tx.ravel()[None, :], ty.ravel()[None, :], (wx * wy).ravel()[None, :]
        j, i = self.cells[:, 0:1], self.cells[:, 1:2]
        b = self.hot.astype(np.float64)
        i1 = (i + 1) % width
        corner = [b[j, i], b[j, i1], b[j + 1, i], b[j + 1, i1]]  # (C, 1, 3) each
        fx, fy = tx[..., None], ty[..., None]
        value = (corner[0] * (1 - fx) * (1 - fy) + corner[1] * fx * (1 - fy) + corner[2] * (1 - fx) * fy
                 + corner[3] * fx * fy)  # (C, q^2, 3)
        delta = math.pi / (height - 1)
        theta = (j + ty) * delta
        local = uv_to_direction((i + 0.5 + tx) / width, theta / math.pi)  # (C, q^2, 3)
        weight = (value * (ww * np.sin(theta) * delta * (2.0 * math.pi / width))[..., None]).reshape(-1, 3)
        local = local.reshape(-1, 3)
        block = max(1, int(block))
        cols = -(-width // block)
        label = np.repeat((j[:, 0] // block) * cols + (i[:, 0] // block), t.size ** 2)
        groups, index = np.unique(label, return_inverse=True)
        lum = np.abs(rec709_luminance(weight)) + 1e-300
        power = np.zeros((groups.size, 3))
        np.add.at(power, index, weight)
        centre = np.zeros((groups.size, 3))
        np.add.at(centre, index, local * lum[:, None])
        centre /= np.linalg.norm(centre, axis=1, keepdims=True)
        return centre @ self.to_world.T, power


class SHRadiance:
    """SH-reconstructed radiance ``L'(w) = sum_i c_i Y_i(w)`` (negative values kept).

    Parameters
    ----------
    coefficients : array_like ((L+1)^2, 3)
        Radiance coefficients, the project's basis (:mod:`harness.conventions`:
        real, orthonormal, no Condon-Shortley phase, polar axis +Z of the world
        frame, index ``l (l + 1) + m``).
    """

    def __init__(self, coefficients):
        c = np.asarray(coefficients, dtype=np.float64)
        if c.ndim != 2 or c.shape[1] != 3:
            raise ValueError(f"SH coefficients must have shape ((L+1)^2, 3), got {c.shape}")
        from ..conventions import degree_of

        self.degree = degree_of(c.shape[0])
        self.coefficients = c
        self._device = None

    def __call__(self, directions) -> np.ndarray:
        from ..sh.basis import sh_basis

        return sh_basis(np.asarray(directions, np.float64), self.degree) @ self.coefficients

    def key(self) -> dict:
        import hashlib

        return {"radiance": "sh", "degree": self.degree,
                "coefficients": hashlib.sha256(np.ascontiguousarray(self.coefficients).tobytes()).hexdigest()}

    def eval_dr(self, d):
        from ..sh.evaluate import _coefficient_array, _weighted_sum

        m = backend.array_types()
        if self._device is None:
            self._device = _coefficient_array(m, self.coefficients, lambda L: np.ones((L + 1) ** 2))
        degree, channels, flat = self._device
        return m.Array3f(*_weighted_sum(m, d.x, d.y, d.z, degree, channels, flat))


def as_radiance(source):
    """A radiance source: an Environment becomes :class:`BitmapRadiance`; one with ``eval_dr`` is kept."""
    if hasattr(source, "eval_dr"):
        return source
    if hasattr(source, "bitmap") and hasattr(source, "to_world"):
        return BitmapRadiance(source)
    raise TypeError(f"radiance source must be an Environment, BitmapRadiance or SHRadiance, got "
                    f"{type(source).__name__}")


# --------------------------------------------------------------------------- materials


def bsdf_dict(material) -> dict:
    """The Mitsuba BSDF dict of ``material`` (a dict, or an object with ``mitsuba_bsdf()``), validated."""
    if hasattr(material, "mitsuba_bsdf"):
        material = material.mitsuba_bsdf()
    if not isinstance(material, dict):
        raise TypeError(f"material must be a Mitsuba BSDF dict or have .mitsuba_bsdf(), got {type(material).__name__}")
    kind = material.get("type")
    if kind not in ROUGH_TYPES + SMOOTH_TYPES:
        raise ValueError(f"material type {kind!r} has no glossy reference; supported: "
                         f"{', '.join(ROUGH_TYPES + SMOOTH_TYPES)}")
    if kind in ROUGH_TYPES:
        if "alpha_u" in material or "alpha_v" in material:
            raise ValueError("anisotropic alpha_u / alpha_v have no glossy reference; give one isotropic 'alpha'")
        if material.get("distribution", "beckmann") not in ("ggx", "beckmann"):
            raise ValueError(f"distribution must be 'ggx' or 'beckmann', got {material.get('distribution')!r}")
        alpha = material.get("alpha", 0.1)
        if not isinstance(alpha, (int, float)) or not alpha > 0:
            raise ValueError(f"alpha must be a number > 0, got {alpha!r}")
    return dict(material)


def _distribution(material: dict):
    """Mitsuba's microfacet distribution of ``material`` (only its ``eval``, D(m), is used)."""
    import mitsuba as mi

    kind = mi.MicrofacetType.GGX if material.get("distribution", "beckmann") == "ggx" else mi.MicrofacetType.Beckmann
    return mi.MicrofacetDistribution(kind, float(material.get("alpha", 0.1)), False)


# --------------------------------------------------------------------------- kernel


def _grid_point(m, k, n: int, nodes):
    """(s, x, w) of point k (UInt32) of an n x n product rule on [0, 1]^2 (s fastest).

    s: the midpoint rule (exact for trigonometric polynomials: s is an azimuth);
    x: the Gauss-Legendre node ``nodes[row]`` of the n-point rule on [0, 1], w its weight
    (``nodes``: a Dr.Jit Float of 2 n values, nodes then weights).
    """
    import drjit as dr

    row = k // n
    col = k - row * n
    x = dr.gather(m.Float, nodes, row)
    w = dr.gather(m.Float, nodes, row + n)
    return (m.Float(col) + 0.5) * (1.0 / n), x, w


def _gauss_table(m, n: int):
    t, w = np.polynomial.legendre.leggauss(int(n))
    return m.Float(backend.aligned(np.concatenate([0.5 * (t + 1.0), 0.5 * w]), np.float32))


def _tan2_to_cdf(tan2, alpha2: float, ggx: bool):
    """The half-vector CDF in theta_m of D(m) cos(theta_m): t(tan^2 theta_m)."""
    import drjit as dr

    return tan2 / (alpha2 + tan2) if ggx else 1.0 - dr.exp(-tan2 / alpha2)


def _horizon_cdf(wo, cos_p, sin_p, alpha2: float, ggx: bool):
    """t_max(phi_m): the CDF at the tilt theta_h where reflect(wo, m) meets the horizon, at azimuth phi_m.

    With m = (sin t cos p, sin t sin p, cos t), wo local: ``reflect(wo, m).z = c sin 2t + d cos 2t``,
    c = wo_xy . (cos p, sin p), d = wo.z, zero at ``2 theta_h = atan2(c, d) + pi / 2``.
    """
    import drjit as dr

    c = wo.x * cos_p + wo.y * sin_p
    theta_h = 0.5 * (dr.atan2(c, wo.z) + 0.5 * math.pi)
    t = dr.tan(dr.minimum(theta_h, 0.5 * math.pi - 1e-6))
    return _tan2_to_cdf(t * t, alpha2, ggx)


def _stretch(x):
    """r(x) = 1 - (1 - x)^3: the lobe grid's nodes crowd towards the horizon end (x = 1), where G1(wi) falls."""
    y = 1.0 - x
    return 1.0 - y * y * y


def _stretch_derivative(x):
    y = 1.0 - x
    return 3.0 * y * y


def _half_vector(sin_p, cos_p, t, alpha2: float, ggx: bool):
    """Microfacet normal (local frame) at azimuth (sin, cos) and CDF value t (:func:`_tan2_to_cdf` inverted)."""
    import drjit as dr
    import mitsuba as mi

    tan2 = alpha2 * (t / (1.0 - t) if ggx else -dr.log(1.0 - t))
    cos_t = dr.rsqrt(1.0 + tan2)
    sin_t = dr.safe_sqrt(1.0 - cos_t * cos_t)
    return mi.Vector3f(sin_t * cos_p, sin_t * sin_p, cos_t)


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
    """One BSDF component and how it is integrated.

    Attributes
    ----------
    component : int or None
        Mitsuba's BSDF component (``BSDFContext.component``; None: all).
    alpha : float or None
        Microfacet alpha of a glossy lobe; None for a diffuse one.
    ggx : bool
        GGX (else Beckmann) microfacets.
    rule : {"lobe", "map"}
        "lobe": the lobe grid (glossy) or the uniform hemisphere grid (diffuse)
        on the map's smooth part plus the bright blocks as points; "map": the
        whole map as block points (no grid), for lobes wide against a texel.
    block : int
        Texels per side of a block (:func:`block_size`).
    """

    component: int | None
    alpha: float | None
    ggx: bool
    rule: str
    block: int


def _lobe_sum(bsdf, lobe: Lobe, radiance, points, normals: np.ndarray, wo: np.ndarray, grid: int) -> np.ndarray:
    """One component's I (N, 3) float64 at sub-samples with world normals and view directions (N, 3).

    ``radiance`` (``eval_dr``, or None) is integrated on a ``grid`` x ``grid``
    product rule: s (midpoint, periodic) is the azimuth; x (Gauss-Legendre) is,
    for a glossy lobe, ``t = t_max(phi) r(x)`` with t the CDF of D(m) cos(theta_m)
    (:func:`_half_vector`), t_max the horizon of reflect(wo, m) (:func:`_horizon_cdf`)
    and r (:func:`_stretch`) crowding nodes where G1(wi) falls to 0 at the horizon;
    for a diffuse lobe, x = cos(theta_i). ``points`` = (directions, weights,
    K): Dr.Jit Floats of K x 3 (or None), added as ``sum_k weight_k f cos(d_k)``.
    """
    import drjit as dr
    import mitsuba as mi

    m = backend.array_types()
    count = normals.shape[0]
    frame, si = _surface(normals, wo)
    ctx = mi.BSDFContext()
    if lobe.component is not None:
        ctx.component = int(lobe.component)
    wo_l = si.wi
    front = wo_l.z > 0
    acc = dr.zeros(mi.Vector3f, count)
    if radiance is not None:
        n_points = grid * grid
        nodes = _gauss_table(m, grid)
        glossy = lobe.alpha is not None
        if glossy:
            alpha2 = float(lobe.alpha) ** 2
            distr = mi.MicrofacetDistribution(mi.MicrofacetType.GGX if lobe.ggx else mi.MicrofacetType.Beckmann,
                                              float(lobe.alpha), False)

        def grid_body(k, acc):
            s_, x, w = _grid_point(m, k, grid, nodes)
            sin_p, cos_p = dr.sincos(2.0 * math.pi * s_)
            if glossy:
                t_max = _horizon_cdf(wo_l, cos_p, sin_p, alpha2, lobe.ggx)
                r = _stretch(x)
                h = _half_vector(sin_p, cos_p, r * t_max, alpha2, lobe.ggx)
                wi = mi.reflect(wo_l, h)
                dot_h = dr.dot(wi, h)
                # solid angle per unit (s, x): 4 (wi . h) t_max r'(x) / (D(h) cos(theta_h))
                jacobian = 4.0 * dot_h * t_max * _stretch_derivative(x) * dr.rcp(distr.eval(h) * h.z)
                ok = front & (wi.z > 0) & (dot_h > 0) & (t_max > 0)
            else:
                st = dr.safe_sqrt(1.0 - x * x)
                wi = mi.Vector3f(st * cos_p, st * sin_p, x)
                jacobian = m.Float(2.0 * math.pi)
                ok = front & (x > 0)
            value = bsdf.eval(ctx, si, wi)
            lw = radiance.eval_dr(frame.to_world(wi))
            scale = dr.select(ok & dr.isfinite(jacobian), w * (1.0 / grid) * jacobian, 0.0)
            return k + 1, dr.fma(mi.Vector3f(value.x * lw.x, value.y * lw.y, value.z * lw.z), scale, acc)

        _, acc = dr.while_loop((dr.zeros(m.UInt32, count), acc), lambda k, acc: k < n_points, grid_body)
    if points is not None:
        directions, weights, n_bright = points

        def point_body(k, acc):
            index = 3 * k
            d = mi.Vector3f(*(dr.gather(m.Float, directions, index + c) for c in range(3)))
            w = mi.Vector3f(*(dr.gather(m.Float, weights, index + c) for c in range(3)))
            wi = frame.to_local(d)
            value = bsdf.eval(ctx, si, wi)
            ok = front & (wi.z > 0)
            return k + 1, dr.select(ok, dr.fma(mi.Vector3f(value.x, value.y, value.z), w, acc), acc)

        _, acc = dr.while_loop((dr.zeros(m.UInt32, count), acc), lambda k, acc: k < n_bright, point_body)
    return _to_numpy(acc, count)


def _mirror(bsdf, radiance, normals: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """F(wo) L(reflect(wo, n)) (N, 3) float64 of a smooth conductor, F from Mitsuba's ``bsdf.sample``."""
    import drjit as dr
    import mitsuba as mi

    count = normals.shape[0]
    frame, si = _surface(normals, wo)
    bs, weight = bsdf.sample(mi.BSDFContext(), si, 0.5, mi.Point2f(0.5, 0.5))
    lw = radiance.eval_dr(frame.to_world(bs.wo))
    ok = (si.wi.z > 0) & (bs.wo.z > 0)
    return _to_numpy(dr.select(ok, mi.Vector3f(weight.x * lw.x, weight.y * lw.y, weight.z * lw.z), 0.0), count)


def block_size(alpha: float, height: int) -> int:
    """Texels per side of a bright block: a power of 2 spanning at most :data:`BLOCK_FRACTION` alpha radians."""
    texel = math.pi / (int(height) - 1)
    size = 1
    while 2 * size <= MAX_BLOCK and 2 * size * texel <= BLOCK_FRACTION * float(alpha):
        size *= 2
    return size


def lobes(material, height: int, width: int) -> list[Lobe]:
    """The components of ``material`` (:func:`bsdf_dict`) and their rules for a map of ``height`` x ``width``.

    The "map" rule tiles the whole map with the smallest power-of-2 blocks that
    give at most :data:`MAP_POINTS` points; a lobe takes it when such a block
    spans at most :data:`MAP_FRACTION` of the lobe's width (alpha radians;
    :data:`DIFFUSE_WIDTH` for a diffuse lobe). The others take the "lobe" rule
    with bright blocks of :func:`block_size`.
    """
    spec = bsdf_dict(material)
    if spec["type"] in SMOOTH_TYPES:
        return []
    ggx = spec.get("distribution", "beckmann") == "ggx"
    alpha = float(spec.get("alpha", 0.1))
    cells = (int(height) - 1, int(width))
    texel = math.pi / (int(height) - 1)
    map_block = 1
    while -(-cells[0] // map_block) * -(-cells[1] // map_block) > MAP_POINTS:
        map_block *= 2

    def lobe(component, a):
        size = DIFFUSE_WIDTH if a is None else a
        if map_block * texel <= MAP_FRACTION * size:
            return Lobe(component, a, ggx, "map", map_block)
        return Lobe(component, a, ggx, "lobe", block_size(size, height))

    if spec["type"] == "roughconductor":
        return [lobe(None, alpha)]
    return [lobe(0, alpha), lobe(1, None)]  # roughplastic: the coat, then the diffuse base


def glossy_radiance(material, radiance, normals, wo, *, grid: int = DEFAULT_GRID, refine: int = 0,
                    sample_chunk: int = SAMPLE_CHUNK) -> np.ndarray:
    """Outgoing radiance I (N, 3) float64 [W m^-2 sr^-1] of ``material`` at N surface points, one rule.

    Parameters
    ----------
    material : dict or Material
        Mitsuba BSDF (:func:`bsdf_dict`).
    radiance : Environment, BitmapRadiance or SHRadiance
        The incident radiance of world directions.
    normals, wo : array_like (N, 3)
        Unit shading normals and unit directions towards the viewer, world frame.
    grid : int
        Points per side of each lobe grid.
    refine : int
        0: the rule as chosen (:func:`lobes`); k: its k-th refinement, for the
        accuracy check: ``2^k`` times the grid points per side, bright points
        merged from ``2^k`` times smaller blocks (or, once a block is one cell,
        ``2^k`` times the Gauss points per cell side). The choice of what is
        bright stays that of ``refine = 0``.
    """
    import mitsuba as mi

    backend.ensure_variant()
    m = backend.array_types()
    spec = bsdf_dict(material)
    source = as_radiance(radiance)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    w = np.asarray(wo, dtype=np.float64).reshape(-1, 3)
    if n.shape != w.shape:
        raise ValueError(f"normals {n.shape} and wo {w.shape} must have the same shape")
    if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)) or grid < 1:
        raise ValueError(f"grid must be an integer >= 1, got {grid!r}")
    out = np.zeros((n.shape[0], 3), np.float64)
    if n.shape[0] == 0:
        return out
    bsdf = mi.load_dict(spec)
    if spec["type"] in SMOOTH_TYPES:
        for start in range(0, n.shape[0], sample_chunk):
            sl = slice(start, start + sample_chunk)
            out[sl] = _mirror(bsdf, source, n[sl], w[sl])
        return out
    bitmap = isinstance(source, BitmapRadiance)
    for lobe in lobes(spec, *(source.env.bitmap.shape[:2] if bitmap else (2, 1))):
        residual, points = source, None
        if bitmap:
            if lobe.rule == "map":
                residual, bright = None, BrightPart(source.env.bitmap, source.env.to_world)
            else:
                residual, bright = source.split(lobe.block)
            merged = lobe.block >> refine
            directions, weights = bright.points(max(1, merged), 2 ** max(0, refine - lobe.block.bit_length() + 1))
            if directions.shape[0]:
                points = (m.Float(backend.aligned(directions.ravel(), np.float32)),
                          m.Float(backend.aligned(weights.ravel(), np.float32)), directions.shape[0])
        for start in range(0, n.shape[0], sample_chunk):
            sl = slice(start, start + sample_chunk)
            out[sl] += _lobe_sum(bsdf, lobe, residual, points, n[sl], w[sl], int(grid) << refine)
    return out


# --------------------------------------------------------------------------- images


@dataclass(frozen=True, eq=False)
class GlossyReferenceImage:
    """The reference image of a G-buffer under a glossy or mirror material.

    Attributes
    ----------
    pixels : ndarray (M, 3) float64
        Radiance [W m^-2 sr^-1] of the covered pixels, ``gbuffer.pixel_index`` order:
        the mean over the pixel's sub-samples.
    image : ndarray (H, W, 3) float64
        The same scattered into the film (0 outside ``gbuffer.mask``).
    samples : ndarray (M, S, 3) float64
        The radiance at every sub-sample.
    accuracy_rel_rmse : float
        Estimated relative RMS error of ``pixels`` (pooled RGB; module docstring).
    seconds : float
    method : str
    continuous : ndarray (M,) bool
        :func:`harness.render.reference.continuous_pixels`: where it may be z-tested against Mitsuba.
    refine : int
        The refinement level of the returned rule (:func:`glossy_radiance`).
    """

    pixels: np.ndarray
    image: np.ndarray
    samples: np.ndarray
    accuracy_rel_rmse: float
    seconds: float
    method: str
    continuous: np.ndarray
    refine: int = 0
    cache_hit: bool = False

    def provenance(self) -> dict:
        return {"method": self.method, "accuracy_rel_rmse": self.accuracy_rel_rmse, "seconds": self.seconds,
                "refine": self.refine, "cache_hit": self.cache_hit}


def camera_origin(assets) -> np.ndarray:
    """The perspective camera's origin (3,) float64, world frame, of a SceneAssets or SceneSpec."""
    spec = getattr(assets, "spec", assets)
    return np.asarray(spec.camera.origin, dtype=np.float64)


def view_directions(gbuffer, eye) -> np.ndarray:
    """wo (M, S, 3) float64: unit directions from the G-buffer's hit points to the camera origin ``eye`` (3,)."""
    eye = np.asarray(eye, dtype=np.float64).reshape(3)
    d = eye[None, None, :] - gbuffer.positions.astype(np.float64)
    return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-300)


def method_name(material, radiance) -> str:
    """A short description of the rule :func:`glossy_radiance` uses (for reports and cache headers)."""
    spec = bsdf_dict(material)
    source = as_radiance(radiance)
    if spec["type"] in SMOOTH_TYPES:
        return f"mirror-lookup/{spec['type']}"
    shape = source.env.bitmap.shape[:2] if isinstance(source, BitmapRadiance) else None
    parts = []
    for lobe in lobes(spec, *(shape or (2, 1))):
        name = "diffuse" if lobe.alpha is None else f"alpha{lobe.alpha:g}"
        if shape is None:
            parts.append(f"{name}:grid")
        else:
            parts.append(f"{name}:{lobe.rule}-block{lobe.block}")
    return f"glossy-quadrature/{spec['type']}/" + ",".join(parts)


def _pixel_rel_rmse(coarse: np.ndarray, fine: np.ndarray, s: int) -> float:
    a = coarse.reshape(-1, s, 3).mean(axis=1)
    b = fine.reshape(-1, s, 3).mean(axis=1)
    denom = float(np.sqrt(np.mean(b * b))) if b.size else 0.0
    if denom == 0.0:
        return 0.0 if not np.any(a) else math.inf
    return float(np.sqrt(np.mean((a - b) ** 2)) / denom)


def _mirror_rounding(material, source, normals: np.ndarray, wo: np.ndarray, values: np.ndarray) -> float:
    """Relative RMS of the float32 mirror lookup against the float64 one (numpy) at the same sub-samples."""
    r = 2.0 * np.sum(normals * wo, axis=1, keepdims=True) * normals - wo
    exact = source(r / np.linalg.norm(r, axis=1, keepdims=True))
    spec = bsdf_dict(material)
    if spec.get("material", "none") != "none":
        return math.nan  # the Fresnel factor has no float64 twin here
    exact = np.where((np.sum(normals * wo, axis=1) > 0)[:, None], exact, 0.0)
    denom = float(np.sqrt(np.mean(exact * exact)))
    return float(np.sqrt(np.mean((values - exact) ** 2)) / denom) if denom > 0 else 0.0


def glossy_reference_image(gbuffer, radiance, material, *, eye, grid: int = DEFAULT_GRID, check: bool = True,
                           check_samples: int = CHECK_SAMPLES, target_accuracy: float = TARGET_ACCURACY,
                           max_refine: int = MAX_REFINE) -> GlossyReferenceImage:
    """Glossy (or mirror) reference of a G-buffer: I(x, wo) at every sub-sample, mean per pixel.

    Parameters
    ----------
    gbuffer : harness.render.GBuffer
        Shading normals and hit points of the sub-samples (world frame).
    radiance : Environment, BitmapRadiance or SHRadiance
        Incident radiance: the map as the scene sees it (``spec.light(env)``), or
        an SH reconstruction (``sh-exact-brdf``).
    material : dict or Material
        Mitsuba BSDF (:func:`bsdf_dict`).
    eye : array_like (3,)
        Camera origin, world frame (:func:`camera_origin`): ``wo`` of a
        sub-sample points from its hit point to it.
    grid : int
        Lobe-grid points per side of the first rule.
    check : bool
        True: recompute the pixels of about ``check_samples`` sub-samples (evenly
        strided pixels) with the next refinement and state
        ``accuracy_rel_rmse`` = :data:`ACCURACY_SAFETY` times their relative RMS
        difference; while that exceeds ``target_accuracy`` the whole image is
        recomputed one refinement finer (at most ``max_refine`` times). The
        mirror's accuracy is the float32 lookup against the float64 one.
        False: one rule, accuracy NaN.

    Valid as the truth only where the scene is convex (:func:`harness.scene.convex_reason`).
    """
    from .reference import _check_subset, continuous_pixels

    start = time.perf_counter()
    count, s = gbuffer.n_covered, gbuffer.samples_per_pixel
    source = as_radiance(radiance)
    spec = bsdf_dict(material)
    method = method_name(spec, source)
    if count == 0:
        return GlossyReferenceImage(np.zeros((0, 3)), np.zeros((gbuffer.height, gbuffer.width, 3)),
                                    np.zeros((0, s, 3)), 0.0, time.perf_counter() - start, method,
                                    np.zeros(0, bool))
    normals = gbuffer.normals.reshape(-1, 3).astype(np.float64)
    wo = view_directions(gbuffer, eye).reshape(-1, 3)
    pixel_pick = _check_subset(count, max(1, int(check_samples) // s))
    pick = (pixel_pick[:, None] * s + np.arange(s)[None, :]).ravel()
    refine = 0
    values = glossy_radiance(spec, source, normals, wo, grid=grid, refine=refine)
    accuracy = math.nan
    if check and spec["type"] in SMOOTH_TYPES:
        accuracy = _mirror_rounding(spec, source, normals[pick], wo[pick], values[pick])
    elif check:
        while True:
            fine = glossy_radiance(spec, source, normals[pick], wo[pick], grid=grid, refine=refine + 1)
            accuracy = ACCURACY_SAFETY * _pixel_rel_rmse(values[pick], fine, s)
            if accuracy <= target_accuracy or refine >= max_refine:
                break
            refine += 1
            values = glossy_radiance(spec, source, normals, wo, grid=grid, refine=refine)
    samples = values.reshape(count, s, 3)
    pixels = samples.mean(axis=1)
    image = np.zeros((gbuffer.height * gbuffer.width, 3), np.float64)
    image[gbuffer.pixel_index] = pixels
    if spec["type"] not in SMOOTH_TYPES:
        method = f"{method}/grid{grid << refine}"
    return GlossyReferenceImage(pixels, image.reshape(gbuffer.height, gbuffer.width, 3), samples, float(accuracy),
                                time.perf_counter() - start, method, continuous_pixels(gbuffer), refine)


# --------------------------------------------------------------------------- cache

CACHE_FORMAT = 1


def _source_hash() -> str:
    """SHA-256 of this module's and the G-buffer's sources: a changed algorithm is a new cache key."""
    import hashlib
    from pathlib import Path

    from . import gbuffer as gbuffer_module
    from . import reference as reference_module

    h = hashlib.sha256()
    for module in (__import__(__name__, fromlist=["_"]), gbuffer_module, reference_module):
        h.update(Path(module.__file__).read_bytes())
    return h.hexdigest()


def cache_directory():
    """``$SHBENCH_CACHE_DIR/glossy-reference`` (else ``~/.cache/shbench/glossy-reference``)."""
    import os
    from pathlib import Path

    root = os.environ.get("SHBENCH_CACHE_DIR")
    return (Path(root).expanduser() if root else Path.home() / ".cache" / "shbench") / "glossy-reference"


def cached_glossy_reference_image(gbuffer, radiance, material, assets, **options):
    """:func:`glossy_reference_image` cached on disk, like the exact irradiance reference.

    Keyed by the radiance's content (the bitmap and ``to_world``, or the SH
    coefficients), the material's BSDF dict, the scene's fingerprint (geometry,
    camera), the G-buffer's sub-samples, the options, the Mitsuba / Dr.Jit
    versions and variant, and the source of this module, the G-buffer and the
    irradiance reference (a changed algorithm is a new key, never a stale hit).
    ``eye`` defaults to the scene camera's origin. Returns a
    :class:`GlossyReferenceImage` (``cache_hit`` True when read from the cache).
    """
    import json

    import drjit as dr
    import mitsuba as mi

    from .cache import ArrayCache, cache_key

    backend.ensure_variant()
    options = dict(options)
    options.setdefault("eye", camera_origin(assets))
    source = as_radiance(radiance)
    spec = bsdf_dict(material)
    cache = ArrayCache(cache_directory(), label="glossy-reference", format=CACHE_FORMAT,
                       dtypes={"samples": np.float64, "continuous": bool})
    inputs = {"format": CACHE_FORMAT, "radiance": source.key(), "material": json.loads(json.dumps(spec, default=str)),
              "scene": assets.fingerprint(), "samples_per_pixel": int(gbuffer.samples_per_pixel),
              "n_covered": int(gbuffer.n_covered),
              "options": {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in options.items()},
              "variant": mi.variant(), "mitsuba": mi.__version__, "drjit": dr.__version__, "code": _source_hash()}
    inputs["options"]["eye"] = [float(x) for x in np.asarray(options["eye"]).reshape(3)]
    key = cache_key(inputs)
    found = cache.load_arrays(key, ("samples", "continuous"))
    s = gbuffer.samples_per_pixel
    if found is not None and found[0]["samples"].shape == (gbuffer.n_covered, s, 3):
        arrays, header = found
        samples = arrays["samples"]
        pixels = samples.mean(axis=1)
        image = np.zeros((gbuffer.height * gbuffer.width, 3), np.float64)
        image[gbuffer.pixel_index] = pixels
        ref = GlossyReferenceImage(pixels, image.reshape(gbuffer.height, gbuffer.width, 3), samples,
                                   float(header["accuracy_rel_rmse"]), float(header["seconds"]), header["method"],
                                   arrays["continuous"], int(header["refine"]), cache_hit=True)
        return ref
    ref = glossy_reference_image(gbuffer, source, spec, **options)
    cache.store_arrays(key, {"samples": ref.samples, "continuous": np.asarray(ref.continuous, bool)},
                       {"inputs": inputs, "accuracy_rel_rmse": float(ref.accuracy_rel_rmse), "method": ref.method,
                        "seconds": float(ref.seconds), "refine": int(ref.refine)})
    return ref
