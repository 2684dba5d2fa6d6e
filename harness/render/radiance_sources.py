"""Radiance sources of the glossy references: the bitmap as Mitsuba's envmap reads it, and SH lighting.

Each source is a callable of world directions (N, 3) -> radiance (N, 3)
[W m^-2 sr^-1] with an ``eval_dr`` for Dr.Jit kernels and a ``key`` for caches:
:class:`BitmapRadiance` (Mitsuba's bilinear envmap lookup of the bitmap, its
``to_world`` included; :class:`BrightPart` splits its bright texels off into
points integrated exactly), :class:`SHRadiance` (an SH reconstruction, negative
values kept: the ``sh-exact-brdf`` lighting).
"""

from __future__ import annotations

import math

import numpy as np

from .. import backend

# bitmap texels brighter than this many times the map's mean radiance (largest channel) are integrated
# over their own bilinear cells (BrightPart), the rest of the map by the BRDF-lobe grid ("lobe" rule);
# at most MAX_BRIGHT_BLOCKS of the brightest. Measured at alpha 0.1, 1000 random points and views, error
# against two refinements finer, factor 3 / 10 / 30: courtyard 1.2e-2 / 2.5e-2 / 4.0e-2, forest 1.8e-2 /
# 2.4e-2 / 4.1e-2, city 5.2e-3 / 6.7e-3 / 7.4e-3 (a budget-bound merge of more of the map beats a
# finely merged small part: the lobe grid's error is that of the texture it does not resolve)
BRIGHT_FACTOR = 3.0
MAX_BRIGHT_BLOCKS = 1 << 16
MAX_LEVEL = 6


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
