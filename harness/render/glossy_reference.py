"""Deterministic references for glossy and mirror materials on convex scenes.

For every sub-sample of the G-buffer (the same s x s film positions, and the
same per-pixel mean, as the exact irradiance reference,
:mod:`harness.render.reference`)::

    I(x, wo) = int_{H^2(n)} L(wi) f(wi, wo) (n . wi) dwi        [W m^-2 sr^-1]

with ``n`` the G-buffer's shading normal, ``wo`` the unit direction from the
hit point to the camera origin (minus the sub-sample's ray direction), ``f cos``
*Mitsuba's own* ``bsdf.eval`` of the material's BSDF in the project's Dr.Jit
variant (so the integrand is exactly what Mitsuba's path tracer integrates),
and ``L`` a pluggable radiance function of world directions:
:class:`BitmapRadiance`, the bilinear envmap lookup of the bitmap exactly as
Mitsuba's ``envmap`` emitter evaluates it (:meth:`harness.envmap.Environment.eval`,
DESIGN.md section 3; ``to_world`` included), or :class:`SHRadiance`, an
SH-reconstructed lighting in the project's basis (the issue's
``sh-exact-brdf`` method: the error due to truncating the lighting alone;
negative SH radiance is integrated as it is), or any callable
``radiance(directions (N, 3) world frame) -> (N, 3)`` (called with numpy
arrays once per grid point; slower than the two traced ones, and not
cacheable). No visibility: on a convex
shape this is the path-traced truth (``max_depth = 2`` and -1 agree there),
as for the irradiance reference.

API::

    img = glossy_reference_image(gbuffer, env, material, eye=camera_origin(assets))
    img.pixels              # (M, 3) float64, covered pixels (gbuffer.pixel_index order)
    img.image               # (H, W, 3) float64; img.samples (M, S, 3) per sub-sample
    img.accuracy_rel_rmse   # its own error estimate (relative RMS of the pixels, pooled RGB)
    img.method, img.seconds, img.continuous, img.refine

    img = glossy_reference_image(gbuffer, SHRadiance(coefficients), material, eye=...)   # sh-exact-brdf
    img = cached_glossy_reference_image(gbuffer, env, material, assets)                  # on-disk cache
    I = glossy_radiance(material, env, normals, wo)     # (N, 3) at any points, one rule

``material``: a Mitsuba BSDF dict for ``mi.load_dict`` or any object with a
``mitsuba_bsdf()`` method returning one (``harness.materials.Material``).
Supported: ``roughconductor`` and ``roughplastic`` (``ggx`` or ``beckmann``,
isotropic ``alpha``) and the smooth ``conductor`` (a mirror).

Method
------
A BSDF is integrated component by component (Mitsuba's
``BSDFContext.component``: a ``roughplastic`` is its GGX coat plus its
diffuse base with internal scattering, and the two evaluations add up to the
whole), each with one of two fixed rules (:func:`plan`):

* **"map"** -- for lobes wide against a texel (a diffuse base; GGX from
  alpha ~0.4 on the bundled 1024 x 512 maps): the whole map as weighted
  directions. Every bilinear cell between four samples is integrated by a
  Gauss rule in (u, theta) (``L sin(theta) dtheta dphi``; its midpoint on
  maps of 512 rows or more, :func:`cell_nodes`); the nodes are merged
  by a quadtree (:meth:`BrightPart.adaptive_points`) into blocks, each one
  point at the luminance-weighted mean direction carrying the block's RGB
  weight, so that the integral is ``sum_k weight_k f cos(d_k)``. A merged
  point is exact for a BRDF linear over its block; the error indicator is
  the power-weighted ``(block size / lobe width)^2``, and the tree refines
  the bright regions (a sun stays cells, a dim sky becomes 20-degree blocks)
  until its mean is :data:`MERGE_TOLERANCE`, within :data:`MAP_POINTS` points.
* **"lobe"** -- for narrow lobes: the map is split exactly, ``B = B_rest +
  B_bright`` (:meth:`BitmapRadiance.split`; the lookup is linear in the
  bitmap), the bright texels (above :data:`BRIGHT_FACTOR` times the
  mean) as merged points as above (:data:`BRIGHT_TOLERANCE`,
  :data:`BRIGHT_POINTS`), and ``L_rest`` on a product grid in the GGX
  half-vector warp: azimuth phi by the midpoint rule (periodic), and
  Gauss-Legendre in x with ``t = t_max(phi) (1 - (1 - x)^3)``, t the CDF of
  ``D(m) cos(theta_m)`` and ``t_max(phi)`` the half-vector tilt whose
  reflection of ``wo`` meets the horizon (closed form), so that the grid
  covers exactly the directions above the horizon and crowds where
  ``G1(wi)`` falls to 0. Weights are ``f cos`` over the warp's density. SH
  sources take this grid alone (a diffuse base: the uniform grid in
  (phi, cos theta)).

The mirror (``conductor``): ``F(wo) L(reflect(wo, n))`` per sub-sample, ``F``
from Mitsuba's ``bsdf.sample`` (1 for ``material = "none"``).

One Dr.Jit kernel per component and chunk of sub-samples: the lanes are the
sub-samples, symbolic loops walk the grid and the points, accumulating RGB.

Own accuracy
------------
``accuracy_rel_rmse`` is :data:`ACCURACY_SAFETY` times the relative RMS
difference of the pixels of about :data:`CHECK_SAMPLES` sub-samples (evenly
strided pixels) between the rule and its refinement (twice the grid points
per side, a quarter of the tolerance with four times the points: blocks half
the size); while it exceeds ``target_accuracy`` (:data:`TARGET_ACCURACY`)
the image is recomputed one refinement finer (at most :data:`MAX_REFINE`).
The mirror's is its float32 lookup against the float64 one.

Measured on 64^2 sphere images (2 x 2 sub-samples) of the five bundled maps,
the first rule against two refinements finer: GGX alpha 0.5 (map rule)
2.9e-4 to 7.4e-4; alpha 0.1 (lobe rule) 6.0e-4 (studio), 2.7e-3 (city),
4.2e-3 (sunset), 4.4e-3 (courtyard), 6.0e-3 (forest: fine texture a 16 x 16
grid does not resolve); roughplastic alpha 0.5 2.1e-4 to 4.9e-4, alpha 0.1
4.3e-4 to 2.6e-3. The true error was 1.1 to 1.9 times the difference to the
next refinement, and 3.7 times for courtyard's plastic at alpha 0.1: hence
the factor 4. The white furnace (a constant 64-row map, 50 views) agrees with
:func:`harness.materials.dfg.directional_albedo` (Mitsuba's separable Smith
G) to 2.9e-4 at alpha 0.5 (map rule; 2e-5 two refinements finer) and 3e-4 at
alpha 0.1 after one refinement. The map rule's error is that of its merged
points, not of the map: under a constant map it is 4.4e-4 on a 32^2 sphere
at alpha 0.5 (stated 1.1e-3), which Mitsuba resolves at 4096 spp (z = 7),
where the lobe grid alone would have been exact to ~2e-5.

Neither rule is the pixel's box-filter integral where the reflected image
varies fast within a pixel (a mirror, a sun's highlight at low alpha): like
every image of the harness it is the sub-sample mean, and the z-tests
against Mitsuba use enough sub-samples for that mean to be the pixel's.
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
MAX_REFINE = 1
# sub-samples re-run one refinement finer to state the accuracy
CHECK_SAMPLES = 1024
# the stated accuracy is this many times the difference to the next refinement: measured on 64^2 sphere
# images (5 bundled maps x GGX 0.1, 0.5, plastic 0.1, 0.5; truth: two refinements finer) the true error
# was 1.1-1.9 times the difference, and 3.7 times on courtyard's plastic at alpha 0.1
ACCURACY_SAFETY = 4.0
# the image is refined (up to MAX_REFINE times) while its stated accuracy is above this; a caller judging
# smaller errors passes its own target
TARGET_ACCURACY = 5e-3
SAMPLE_CHUNK = 1 << 16
# bitmap texels brighter than this many times the map's mean radiance (largest channel) are integrated
# over their own bilinear cells (BrightPart), the rest of the map by the BRDF-lobe grid ("lobe" rule);
# at most MAX_BRIGHT_BLOCKS of the brightest. Measured at alpha 0.1, 1000 random points and views, error
# against two refinements finer, factor 3 / 10 / 30: courtyard 1.2e-2 / 2.5e-2 / 4.0e-2, forest 1.8e-2 /
# 2.4e-2 / 4.1e-2, city 5.2e-3 / 6.7e-3 / 7.4e-3 (a budget-bound merge of more of the map beats a
# finely merged small part: the lobe grid's error is that of the texture it does not resolve)
BRIGHT_FACTOR = 3.0
MAX_BRIGHT_BLOCKS = 1 << 16
# quadtree merging of the cells into block points (BrightPart.adaptive_points): the power-weighted mean
# of (block size / lobe width)^2 over the points is at most MERGE_TOLERANCE (measured: uniform blocks of
# 16 texels at alpha 0.5 on city, 0.038, gave a relative error of 6e-4)
MERGE_TOLERANCE = 0.05
# the same for the "lobe" rule's bright part: a narrow lobe's error grows faster with the block (measured:
# studio at alpha 0.1, 0.05 left 2.6e-2 where 0.01 left 1e-3)
BRIGHT_TOLERANCE = 0.01
MAX_LEVEL = 6
# points of the "map" rule (the whole map) and of the "lobe" rule's bright part
MAP_POINTS = 2048
BRIGHT_POINTS = 2048
# the largest gain of the quadtree over uniform blocks that plan() expects (it skips the whole map's tree
# for lobes too narrow even then; measured: studio at alpha 0.5 met the tolerance at 1127 points where
# uniform blocks would have needed 40 times more)
MAP_GAIN = 30.0
# the largest angle [rad] between the Gauss points of a bitmap's cells (cell_nodes): a 512-row map's cell
MAX_NODE_SPACING = math.pi / 511
# the width (radians, like alpha) a diffuse lobe's blocks are sized for
DIFFUSE_WIDTH = 0.5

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
            # RGBA texels: one 16-byte packet load per texel instead of three scalar gathers
            b = np.zeros(self.env.bitmap.shape[:2] + (4,), np.float32)
            b[..., :3] = self.env.bitmap
            self._device = (m.Float(backend.aligned(b.reshape(-1))),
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
        base0, base1 = j0 * width, (j0 + 1) * width
        g00, g01, g10, g11 = (dr.gather(m.Array4f, texels, m.UInt32(k))
                              for k in (base0 + i0, base0 + i1, base1 + i0, base1 + i1))
        top = [dr.fma(tx, g01[c] - g00[c], g00[c]) for c in range(3)]
        bottom = [dr.fma(tx, g11[c] - g10[c], g10[c]) for c in range(3)]
        return m.Array3f(*(dr.fma(ty, bottom[c] - top[c], top[c]) for c in range(3)))

    def split(self, block: int = 1, *, factor: float = None, max_blocks: int = None):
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
        self._memo, self._trees = {}, {}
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

    def _cell_nodes(self, q: int):
        """Directions (C, q^2, 3), local frame, and weights (C, q^2, 3) [W m^-2] of the cells' Gauss nodes."""
        from ..conventions import uv_to_direction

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
        return local, value * (ww * np.sin(theta) * delta * (2.0 * math.pi / width))[..., None]

    def points(self, block: int, q: int) -> tuple[np.ndarray, np.ndarray]:
        """Uniform merging: the cells of each ``block`` x ``block`` block of cells into one point."""
        if self.cells.shape[0] == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        from ..conventions import rec709_luminance

        width = self.hot.shape[1]
        local, weight = self._cell_nodes(q)
        local, weight = local.reshape(-1, 3), weight.reshape(-1, 3)
        block = max(1, int(block))
        cols = -(-width // block)
        j, i = self.cells[:, 0], self.cells[:, 1]
        label = np.repeat((j // block) * cols + (i // block), int(q) ** 2)
        groups, index = np.unique(label, return_inverse=True)
        lum = np.abs(rec709_luminance(weight)) + 1e-300
        power = np.zeros((groups.size, 3))
        np.add.at(power, index, weight)
        centre = np.zeros((groups.size, 3))
        np.add.at(centre, index, local * lum[:, None])
        centre /= np.linalg.norm(centre, axis=1, keepdims=True)
        return centre @ self.to_world.T, power

    def adaptive_points(self, width: float, tolerance: float, budget: int, q: int = 1):
        """Block points merged by a quadtree: coarse where the map is dim, fine where it is bright.

        Blocks of 2^l x 2^l sub-cells (l <= :data:`MAX_LEVEL`; a sub-cell is
        one of a cell's q x q Gauss nodes, the cell itself for q = 1) carry an
        error indicator ``E = P (2^l delta / width)^2`` (P the block's
        luminance weight, delta the sub-cell's angle, ``width`` the lobe's in
        radians): the
        merged point's error is second order in the block's size against the
        lobe's. Blocks are split while their E exceeds a threshold E*, the
        largest with ``sum E <= tolerance sum P`` over the leaves, raised until
        at most ``budget`` leaves remain. E only decreases from a block to its
        children, so a block is a leaf exactly for E* in [E, E_parent) (a cell:
        [0, E_parent)), and the leaf count and indicator sum of every candidate
        E* follow from sorted interval ends. Returns (directions (K, 3) world
        frame, weights (K, 3) [W m^-2], the leaves' indicator sum over sum P).
        """
        key = (float(width), float(tolerance), int(budget), int(q))
        if key in self._memo:
            return self._memo[key]
        if self.cells.shape[0] == 0:
            return np.zeros((0, 3)), np.zeros((0, 3)), 0.0
        levels, where, lo, hi, candidates, count, indicator, total = self._tree(int(q))
        # every E is P (2^l delta)^2 / width^2: the tree is built for width 1 and scaled here
        scale = float(width) ** 2
        # count falls and the indicator grows with E*: the largest E* meeting both (the fewest points), else,
        # the tolerance being out of the budget's reach, the smallest E* within the budget (the most points)
        meets = np.flatnonzero((indicator <= tolerance * total * scale) & (count <= budget))
        within = np.flatnonzero(count <= budget)
        choice = meets[-1] if meets.size else (within[0] if within.size else candidates.size - 1)
        threshold = candidates[choice]
        leaf = (lo <= threshold) & (hi > threshold)
        rows = []
        for level, grid in enumerate(levels):
            rows.append(grid.reshape(-1, 7)[where[leaf & (where[:, 0] == level), 1]])
        blocks = np.concatenate(rows)
        norm = np.linalg.norm(blocks[:, 3:6], axis=1, keepdims=True)
        keep = norm[:, 0] > 0
        result = ((blocks[keep, 3:6] / norm[keep]) @ self.to_world.T, blocks[keep, :3],
                  float(indicator[choice] / (total * scale)) if total else 0.0)
        self._memo[key] = result
        return result

    def _tree(self, q: int):
        """The quadtree of the cells at unit lobe width (memoised per q): blocks, leaf intervals, sorted sums."""
        if q in self._trees:
            return self._trees[q]
        from ..conventions import rec709_luminance

        height, cols = self.hot.shape[0] - 1, self.hot.shape[1]
        local, weight = self._cell_nodes(q)  # (C, q^2, 3) each
        lum = np.abs(rec709_luminance(weight))
        values = np.concatenate([weight, local * lum[..., None], lum[..., None]], axis=2)
        # (C, q^2, 7): power RGB, luminance-weighted direction, luminance of every node; the tree's level 0 is a
        # node's share of its cell (q x q sub-cells), so that the blocks of a coarse map can be finer than a cell
        side = 1 << MAX_LEVEL
        q = int(q)
        grid = np.zeros((-(-height * q // side) * side, -(-cols * q // side) * side, 7))
        node = np.arange(q * q)
        rows = self.cells[:, 0:1] * q + node[None, :] // q
        columns = self.cells[:, 1:2] * q + node[None, :] % q
        grid[rows, columns] = values
        delta = math.pi / height / q
        levels, energies = [], []
        for level in range(MAX_LEVEL + 1):
            if level:
                grid = grid.reshape(grid.shape[0] // 2, 2, grid.shape[1] // 2, 2, 7).sum(axis=(1, 3))
            levels.append(grid)
            energies.append(grid[..., 6] * ((1 << level) * delta) ** 2)
        total = float(levels[-1][..., 6].sum())
        # per block: the interval [lo, hi) of E* for which it is a leaf, and its E
        lows, highs, es, where = [], [], [], []
        for level, (g, e) in enumerate(zip(levels, energies)):
            idx = np.flatnonzero(g[..., 6] > 0)
            if level < MAX_LEVEL:
                parent = energies[level + 1][np.unravel_index(idx, e.shape)[0] // 2,
                                             np.unravel_index(idx, e.shape)[1] // 2]
            else:
                parent = np.full(idx.size, np.inf)
            lows.append(np.zeros(idx.size) if level == 0 else e.ravel()[idx])
            highs.append(parent)
            es.append(e.ravel()[idx])
            where.append(np.stack([np.full(idx.size, level), idx], axis=1))
        lo, hi, e, where = (np.concatenate(a) for a in (lows, highs, es, where))
        candidates = np.unique(np.concatenate([lo, hi[np.isfinite(hi)]]))
        lo_order, hi_order = np.argsort(lo, kind="stable"), np.argsort(hi, kind="stable")
        e_lo = np.concatenate([[0.0], np.cumsum(e[lo_order])])
        e_hi = np.concatenate([[0.0], np.cumsum(e[hi_order])])
        a = np.searchsorted(lo[lo_order], candidates, side="right")  # blocks with lo <= E*
        b = np.searchsorted(hi[hi_order], candidates, side="right")  # blocks with hi <= E*
        self._trees[q] = (levels, where, lo, hi, candidates, a - b, e_lo[a] - e_hi[b], total)
        return self._trees[q]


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
    """A radiance source: an Environment becomes :class:`BitmapRadiance`; anything callable is kept.

    A source with ``eval_dr`` (:class:`BitmapRadiance`, :class:`SHRadiance`) is
    traced into the kernel; a plain callable ``radiance(directions (N, 3) world
    frame) -> (N, 3)`` is called with numpy arrays once per grid point (slower:
    one kernel launch and one call each), and is integrated by the grid alone.
    """
    if hasattr(source, "eval_dr") or (callable(source) and not hasattr(source, "bitmap")):
        return source
    if hasattr(source, "bitmap") and hasattr(source, "to_world"):
        return BitmapRadiance(source)
    raise TypeError(f"radiance source must be an Environment, BitmapRadiance, SHRadiance or a callable of (N, 3) "
                    f"world directions, got {type(source).__name__}")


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


def _grid_table(m, n: int, glossy: bool):
    """Per grid point k of the n x n rule, RGBA-packed float32 (sin phi, cos phi, x', w') (Dr.Jit Float, 4 n^2).

    phi = 2 pi s; glossy: x' = r(x) (:func:`_stretch`), w' = w r'(x) / n; diffuse: x' = x, w' = w / n.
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
    c = wo_xy . (cos p, sin p), d = wo.z, zero at ``2 theta_h = atan2(c, d) + pi / 2``, where
    ``tan(theta_h) = (sqrt(c^2 + d^2) + c) / d``.
    """
    import drjit as dr

    c = wo.x * cos_p + wo.y * sin_p
    d = wo.z
    t = (dr.sqrt(dr.fma(c, c, d * d)) + c) * dr.rcp(d)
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
        rule_weight, n_points = lobe_grid(lobe, grid)

        def grid_weight(k):
            return rule_weight(bsdf, ctx, si, k)

        if hasattr(radiance, "eval_dr"):
            def grid_body(k, acc):
                wi, weight = grid_weight(k)
                lw = radiance.eval_dr(frame.to_world(wi))
                return k + 1, dr.fma(weight, lw, acc)

            _, acc = dr.while_loop((dr.zeros(m.UInt32, count), acc), lambda k, acc: k < n_points, grid_body)
        else:  # a plain callable of numpy directions: one kernel and one call per grid point
            total = np.zeros((count, 3), np.float64)
            for k in range(n_points):
                wi, weight = grid_weight(dr.full(m.UInt32, k, count))
                d = frame.to_world(wi)
                dr.eval(d, weight)
                lw = np.asarray(radiance(np.asarray(d, np.float64).T), np.float64).reshape(count, 3)
                total += np.asarray(weight, np.float64).T * lw
            acc = acc + mi.Vector3f(backend.aligned(total.T, np.float32))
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
    if hasattr(radiance, "eval_dr"):
        lw = radiance.eval_dr(frame.to_world(bs.wo))
    else:
        d = frame.to_world(bs.wo)
        dr.eval(d)
        lw = mi.Vector3f(backend.aligned(np.asarray(radiance(np.asarray(d, np.float64).T), np.float64).T, np.float32))
    ok = (si.wi.z > 0) & (bs.wo.z > 0)
    return _to_numpy(dr.select(ok, mi.Vector3f(weight.x * lw.x, weight.y * lw.y, weight.z * lw.z), 0.0), count)


def lobes(material) -> list[Lobe]:
    """The components of ``material`` (:func:`bsdf_dict`): one glossy lobe, or a plastic's coat and diffuse base."""
    spec = bsdf_dict(material)
    if spec["type"] in SMOOTH_TYPES:
        return []
    ggx = spec.get("distribution", "beckmann") == "ggx"
    alpha = float(spec.get("alpha", 0.1))
    if spec["type"] == "roughconductor":
        return [Lobe(None, alpha, ggx)]
    return [Lobe(0, alpha, ggx), Lobe(1, None, ggx)]  # roughplastic: the coat, then the diffuse base


@dataclass(frozen=True)
class Rule:
    """How one lobe is integrated against a bitmap (:func:`plan`).

    rule "map": the whole map as quadtree block points (no grid); "lobe": the
    lobe grid on the map's smooth part plus its bright texels as block points.
    """

    rule: str
    residual: object
    directions: np.ndarray
    weights: np.ndarray
    indicator: float


_PARTS: dict = {}
_PARTS_KEEP = 4


def _parts(source) -> dict:
    """{None: the whole map's part, factor: (residual, bright part)} of a BitmapRadiance, memoised by content."""
    key = source.env.content_hash()
    if key not in _PARTS:
        while len(_PARTS) >= _PARTS_KEEP:
            _PARTS.pop(next(iter(_PARTS)))
        _PARTS[key] = {None: BrightPart(source.env.bitmap, source.env.to_world)}
    return _PARTS[key]


def _split(source, factor: float):
    parts = _parts(source)
    if factor not in parts:
        parts[factor] = source.split(1, factor=factor)
    return parts[factor]


def cell_nodes(height: int) -> int:
    """Gauss points per side of a bilinear cell: enough that a cell's side is at most :data:`MAX_NODE_SPACING`.

    The cells' rule is not refined by ``refine`` (a 1024 x 512 map's cell is
    0.35 degrees: its midpoint is exact to ~1e-6), so a coarse map gets more
    points per cell from the start (measured: a 64-row constant map's white
    furnace at alpha 0.5 kept a -3e-4 bias through two refinements with one).
    """
    return max(1, math.ceil((math.pi / (int(height) - 1)) / MAX_NODE_SPACING))


def plan(lobe: Lobe, source, refine: int = 0) -> Rule:
    """The rule of ``lobe`` against a radiance source at refinement ``refine``.

    Bitmaps: the whole map's quadtree (:meth:`BrightPart.adaptive_points`) gives
    the "map" rule when it meets :data:`MERGE_TOLERANCE` within :data:`MAP_POINTS`
    points. Else the "lobe" rule: the texels above :data:`BRIGHT_FACTOR` times
    the map's mean are the bright part, merged by their quadtree within
    :data:`BRIGHT_TOLERANCE` and :data:`BRIGHT_POINTS`, and the rest goes to
    the lobe grid. Refinement r divides the tolerance by 4^r and multiplies the
    budget by 4^r (blocks half the size); the choice of the rule is that of
    r = 0. SH sources: the grid alone.
    """
    if not isinstance(source, BitmapRadiance):
        return Rule("grid", source, np.zeros((0, 3)), np.zeros((0, 3)), 0.0)
    scale = 4 ** int(refine)
    height, width = source.env.bitmap.shape[:2]
    nodes = cell_nodes(height)
    # uniform blocks would need an indicator of cells delta^2 / (points width^2); the quadtree gains on a
    # high-dynamic-range map, but not MAP_GAIN times: beyond that the whole map's tree is not even built
    uniform = (height - 1) * width * (math.pi / (height - 1)) ** 2 / (MAP_POINTS * lobe.width ** 2)
    if uniform <= MAP_GAIN * MERGE_TOLERANCE:
        full = _parts(source)[None]
        if full.adaptive_points(lobe.width, MERGE_TOLERANCE, MAP_POINTS, nodes)[2] <= MERGE_TOLERANCE:
            d, w, ind = full.adaptive_points(lobe.width, MERGE_TOLERANCE / scale, MAP_POINTS * scale, nodes)
            return Rule("map", None, d, w, ind)
    factor = BRIGHT_FACTOR
    residual, bright = _split(source, factor)
    d, w, ind = bright.adaptive_points(lobe.width, BRIGHT_TOLERANCE / scale, BRIGHT_POINTS * scale, nodes)
    return Rule(f"lobe{factor:g}", residual, d, w, ind)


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
    for lobe in lobes(spec):
        rule = plan(lobe, source, refine)
        points = None
        if rule.directions.shape[0]:
            points = (m.Float(backend.aligned(rule.directions.ravel(), np.float32)),
                      m.Float(backend.aligned(rule.weights.ravel(), np.float32)), rule.directions.shape[0])
        for start in range(0, n.shape[0], sample_chunk):
            sl = slice(start, start + sample_chunk)
            out[sl] += _lobe_sum(bsdf, lobe, rule.residual, points, n[sl], w[sl], int(grid) << refine)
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
    parts = []
    for lobe in lobes(spec):
        rule = plan(lobe, source)
        parts.append(f"{lobe.name}:{rule.rule}" + (f"-{rule.directions.shape[0]}pts" if rule.rule != "grid" else ""))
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
    if not hasattr(source, "key"):
        raise TypeError("a plain radiance callable has no content to key the cache with; use BitmapRadiance or "
                        "SHRadiance, or glossy_reference_image (uncached)")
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
