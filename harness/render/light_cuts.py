"""Per-sub-sample light cuts of a bitmap: the glossy references' rule for textured environment maps.

The bitmap's bilinear cells, or q x q equal sub-cells of each on a coarse map,
are integrated by their midpoints (:func:`harness.render.radiance_sources.bitmap_cells`)
into a quadtree of
blocks, each one point at its luminance-weighted mean direction carrying its
RGB power [W m^-2]. Every sub-sample (one Dr.Jit lane) walks the tree from
its roots and stops at a *cut*: a block is taken as one point unless its
estimated error, ::

    E = P_lum g_lum(c) (r / max(d - r, w))^2

(``P`` the block's power, ``g`` the BSDF times cosine at its centre ``c``,
``r`` its angular radius, ``d`` the angle from the lobe's axis -- the
reflection of ``wo`` for a glossy lobe, the normal for a diffuse one -- and
``w`` the lobe's width), exceeds ``epsilon`` times a first estimate of the
sub-sample's radiance; a block that straddles the sub-sample's horizon is
opened while its power times ``g`` just above the horizon is above the same
threshold. Cells (the leaves) are always points. The cut is each lane's own:
fine blocks under the lobe and at a bright sun, coarse ones where the BRDF is
smooth against the block or the map is dim, so the texture under a narrow
lobe is resolved to its cells at a cost of a few thousand BSDF evaluations per
sub-sample, where a grid shared by every sub-sample would alias it (Walter
et al. 2005, "Lightcuts", for the idea; here the error bound is the merged
point's second-order term).

The tree is stored in depth-first order with each block's subtree size
("skip"), so the walk is one loop with no stack: open a block -> next index;
take it -> index + skip.
"""

from __future__ import annotations

import math

import numpy as np

from .. import backend

# roots: blocks of 2^depth sub-cells per side with depth the largest keeping at least ROOT_ROWS block rows
ROOT_ROWS = 4
MAX_DEPTH = 7
# blocks within two lobe widths of a lobe's axis are opened until their radius is at most its width over this
CORE_RATIO = 4.0
# the first walk, whose sum only sets each sub-sample's threshold, stops at blocks of radius width / this
ESTIMATE_CORE_RATIO = 2.0
# a block straddling the horizon is opened while it holds more than this many thresholds (the horizon ramp
# takes the rest; docs/performance.md has what 1, 10 and never cost and gave)
STRADDLE_FACTOR = 10.0


def _subtree_sizes(depth: int) -> list[int]:
    """S_k, the node count of a complete quadtree of a level-k block (levels k..0)."""
    return [(4 ** (k + 1) - 1) // 3 for k in range(depth + 1)]


class LightTree:
    """The quadtree of a bitmap's cells for :func:`cut_sum` (directions in the world frame).

    Parameters
    ----------
    bitmap : ndarray (H, W, 3)
        Equirectangular radiance as Mitsuba's ``envmap`` reads it (rows at
        theta = j pi / (H - 1), columns at phi = 2 pi (i + 0.5) / W).
    to_world : ndarray (3, 3)
        The emitter's rotation.
    q : int
        Sub-cells per cell side, each its midpoint (:func:`harness.render.glossy_reference.cell_nodes`).

    Attributes
    ----------
    nodes : int
        Blocks in the tree (empty ones included: they cost one step each).
    power : float
        Total luminance power of the map [W m^-2].
    """

    def __init__(self, bitmap, to_world, q: int = 1):
        from .radiance_sources import bitmap_cells

        bitmap = np.asarray(bitmap, np.float32)
        self.q = int(q)
        self.to_world = np.asarray(to_world, np.float64)
        height, width = bitmap.shape[:2]
        rows, cols = (height - 1) * self.q, width * self.q
        depth = 0
        while depth < MAX_DEPTH and rows >> (depth + 1) >= ROOT_ROWS:
            depth += 1
        self.depth = depth
        side = 1 << depth
        root_rows, root_cols = -(-rows // side), -(-cols // side)
        grid_rows, grid_cols = root_rows * side, root_cols * side
        grid = np.zeros((grid_rows, grid_cols, 7))
        centre = np.zeros((grid_rows, grid_cols, 3))
        local, weight, cells = bitmap_cells(bitmap, self.q, rule="midpoint")  # (C, q^2, 3): sub-cells
        if cells.shape[0]:
            from ..conventions import rec709_luminance

            lum = np.abs(rec709_luminance(weight))
            node = np.arange(self.q * self.q)
            r = cells[:, 0:1] * self.q + node[None, :] // self.q
            c = cells[:, 1:2] * self.q + node[None, :] % self.q
            grid[r, c, :3] = weight
            grid[r, c, 3:6] = local * lum[..., None]
            grid[r, c, 6] = lum
        # every sub-cell's geometric centre, the direction of a block with no luminance
        from ..conventions import uv_to_direction

        v, u = np.meshgrid(np.minimum((np.arange(grid_rows) + 0.5) / rows, 1.0), (np.arange(grid_cols) + 0.5) / cols,
                           indexing="ij")
        centre[:] = uv_to_direction(u + 0.5 / width, v)
        sizes = _subtree_sizes(depth)
        count = root_rows * root_cols * sizes[depth]
        packed_a = np.zeros((count, 4), np.float32)  # direction (world), angular radius
        packed_b = np.zeros((count, 4), np.float32)  # RGB power, luminance power
        skip = np.zeros(count, np.uint32)
        cell = np.zeros(count, np.uint32)  # a leaf's sub-cell, row * (W q) + column
        level_grid, level_centre = grid, centre
        for level in range(depth + 1):
            if level:
                level_grid = level_grid.reshape(level_grid.shape[0] // 2, 2, level_grid.shape[1] // 2, 2, 7).sum(
                    axis=(1, 3))
                level_centre = level_centre.reshape(level_centre.shape[0] // 2, 2, level_centre.shape[1] // 2, 2,
                                                    3).sum(axis=(1, 3))
            n_rows, n_cols = level_grid.shape[:2]
            y, x = np.meshgrid(np.arange(n_rows), np.arange(n_cols), indexing="ij")
            y, x = y.ravel(), x.ravel()
            span = depth - level  # levels from this one up to the roots
            index = ((y >> span) * root_cols + (x >> span)) * sizes[depth]
            for j in range(level, depth):  # descend from level j + 1 to level j
                digit = 2 * ((y >> (j - level)) & 1) + ((x >> (j - level)) & 1)
                index = index + 1 + digit * sizes[j]
            g = level_grid.reshape(-1, 7)
            direction = g[:, 3:6].copy()
            empty = np.linalg.norm(direction, axis=1) <= 0
            direction[empty] = level_centre.reshape(-1, 3)[empty]
            direction /= np.linalg.norm(direction, axis=1, keepdims=True)
            radius = self._half_diagonal(y, 1 << level, rows, cols)
            if level == 0:
                cell[index] = np.where((y < rows) & (x < cols), y * cols + x, 0)
            else:  # the centre is not the block's middle: add how far it is from it
                middle = level_centre.reshape(-1, 3)
                middle = middle / np.maximum(np.linalg.norm(middle, axis=1, keepdims=True), 1e-300)
                radius = radius + np.arccos(np.clip(np.sum(middle * direction, axis=1), -1.0, 1.0))
            packed_a[index, :3] = direction @ self.to_world.T
            packed_a[index, 3] = radius
            packed_b[index, :3] = g[:, :3]
            packed_b[index, 3] = g[:, 6]
            skip[index] = index + sizes[level]
        self.nodes = count
        self.power = float(grid[..., 6].sum())
        self.shape = (height, width)
        texels = np.zeros((height, width, 4), np.float32)
        texels[..., :3] = bitmap
        # per block, for the horizon ramp (cut_sum's point): sin r, sin(r / 2), cos(r / 2), 1 / (4 sin r sin(r / 2))
        r = np.minimum(packed_a[:, 3].astype(np.float64), 0.5 * math.pi)
        with np.errstate(divide="ignore"):
            packed_c = np.stack([np.sin(r), np.sin(0.5 * r), np.cos(0.5 * r),
                                 np.where(r > 0, 1.0 / (4.0 * np.sin(r) * np.sin(0.5 * r)), 0.0)], axis=1)
        self._packed = (packed_a, packed_b, packed_c.astype(np.float32), skip, cell, texels)
        self._device = None

    @staticmethod
    def _half_diagonal(y, size, rows, cols):
        """Half the diagonal [rad] of blocks of ``size`` sub-cells in block row ``y``: theta side size pi / rows,
        phi side size 2 pi / cols at the rows' largest sin(theta) (an upper bound of the angle from the block's
        middle to its corners)."""
        d_theta = math.pi / rows
        top, bottom = y * size * d_theta, np.minimum((y + 1) * size, rows) * d_theta
        far = np.where(bottom < 0.5 * math.pi, bottom, np.where(top > 0.5 * math.pi, top, 0.5 * math.pi))
        return 0.5 * np.hypot(np.maximum(bottom - top, 0.0), np.sin(far) * size * 2.0 * math.pi / cols)

    def device(self):
        """(A, B, C, skip, cell, texels, to_world): the tree as Dr.Jit arrays (made once)."""
        if self._device is None:
            m = backend.array_types()
            a, b, c, skip, cell, texels = self._packed
            self._device = (m.Float(backend.aligned(a.ravel())), m.Float(backend.aligned(b.ravel())),
                            m.Float(backend.aligned(c.ravel())),
                            m.UInt32(backend.aligned(skip)), m.UInt32(backend.aligned(cell)),
                            m.Float(backend.aligned(texels.ravel())),
                            m.Float(backend.aligned(self.to_world.ravel(), np.float32)))
        return self._device


def cut_sum(bsdf, ctx, frame, si, axis, width: float, tree: LightTree, epsilon: float, *, split: int = 1,
            extrapolate: bool = True):
    """Each lane's sum over its cut of the light tree: Array3f [W m^-2 sr^-1], one lane per sub-sample.

    ``frame``, ``si``: the sub-samples' shading frames and interactions
    (:func:`harness.render.lobe_rules._surface`); ``axis`` (Array3f, world):
    the lobe's axis per lane; ``width`` [rad] the lobe's; ``epsilon`` the
    error threshold relative to the lane's first estimate (smaller: a finer
    cut). ``split`` > 1 evaluates every cell the cut reaches at split x split
    points of its own (the bilinear texture at each), the refinement below the
    tree's leaves that the accuracy check uses.

    Every step opens a block or takes it: the block's centre and its four
    children's are evaluated; a block is opened when the two estimates differ by
    more than the threshold (a posteriori), when it straddles the horizon with
    more than :data:`STRADDLE_FACTOR` thresholds in it, or when it lies near the lobe's axis and is
    wider than the lobe over :data:`CORE_RATIO`; else its children's sum is
    taken, extrapolated where the children are blocks (``extrapolate``: the
    centre's error being second order in the block's size, children +
    (children - centre) / 3; not at the cells, whose texture is no smooth
    function of their size).
    """
    import drjit as dr
    import mitsuba as mi

    m = backend.array_types()
    count = dr.width(si.wi)
    a_nodes, b_nodes, c_nodes, skips, cells, texels, rotation = tree.device()
    n_world = frame.n
    total = tree.nodes
    front = si.wi.z > 0
    height, width_px = tree.shape
    q = tree.q
    cols = width_px * q

    def point(k):
        """P f cos at block k's centre (RGB; a straddling block by the horizon ramp), whether it straddles, and
        the block's (direction and radius, power)."""
        a = dr.gather(m.Array4f, a_nodes, k)
        b = dr.gather(m.Array4f, b_nodes, k)
        sin_r, sin_half, cos_half, ramp_scale = dr.gather(m.Array4f, c_nodes, k)
        c = mi.Vector3f(a.x, a.y, a.z)
        cn = dr.dot(c, n_world)
        straddle = dr.abs(cn) < sin_r
        lifted = dr.normalize(c - cn * n_world) * cos_half + n_world * sin_half
        value = bsdf.eval(ctx, si, frame.to_local(dr.select(straddle, lifted, c)))
        # f cos falls linearly to 0 at the horizon (cos theta_i, and G1 with it): across a straddling
        # block n . w spans about [cn - s, cn + s], s = sin r, and the block's share is (cn + s)^2 / (4 s)
        # times the slope f cos(lifted) / sin(r / 2)
        ramp = dr.select(straddle, dr.square(cn + sin_r) * ramp_scale, 1.0)
        return mi.Vector3f(b.x * value.x, b.y * value.y, b.z * value.z) * ramp, straddle, a, b

    rot = None

    def split_cell(index):
        """A leaf's sub-cell integrated at split x split midpoints of the bilinear texture (RGB)."""
        nonlocal rot
        if rot is None:
            rot = [dr.gather(m.Float, rotation, k) for k in range(9)]
        sub = dr.gather(m.UInt32, cells, index)
        row, col = sub // cols, sub % cols
        j, i = row // q, col // q
        a0, b0 = m.Float(row - j * q), m.Float(col - i * q)
        i1 = dr.select(i + 1 >= width_px, 0, i + 1)
        t00, t01, t10, t11 = (dr.gather(m.Array4f, texels, k) for k in
                              (j * width_px + i, j * width_px + i1, (j + 1) * width_px + i, (j + 1) * width_px + i1))
        d_theta = math.pi / (height - 1)
        area = d_theta / (q * split) * (2.0 * math.pi / (width_px * q * split))
        out = dr.zeros(mi.Vector3f, count)
        for p in range(split):
            for t in range(split):
                fy = (a0 + (p + 0.5) / split) * (1.0 / q)
                fx = (b0 + (t + 0.5) / split) * (1.0 / q)
                theta = (m.Float(j) + fy) * d_theta
                phi = (m.Float(i) + 0.5 + fx) * (2.0 * math.pi / width_px)
                st, ct = dr.sin(theta), dr.cos(theta)
                sp, cp = dr.sin(phi), dr.cos(phi)
                lx, ly, lz = sp * st, ct, -cp * st
                d = mi.Vector3f(rot[0] * lx + rot[1] * ly + rot[2] * lz, rot[3] * lx + rot[4] * ly + rot[5] * lz,
                                rot[6] * lx + rot[7] * ly + rot[8] * lz)
                value = bsdf.eval(ctx, si, frame.to_local(d))
                top = [dr.fma(fx, t01[c] - t00[c], t00[c]) for c in range(3)]
                bottom = [dr.fma(fx, t11[c] - t10[c], t10[c]) for c in range(3)]
                texture = [dr.fma(fy, bottom[c] - top[c], top[c]) * (st * area) for c in range(3)]
                out += mi.Vector3f(texture[0] * value.x, texture[1] * value.y, texture[2] * value.z)
        return out

    def lum(v):
        return 0.2126 * v.x + 0.7152 * v.y + 0.0722 * v.z

    def walk(threshold, core):
        def body(i, acc):
            skip = dr.gather(m.UInt32, skips, i)
            size = skip - i
            stride = (size - 1) // 4
            whole, straddle, a, b = point(i)
            parts = dr.zeros(mi.Vector3f, count)
            for j in range(4):
                k = dr.select(size > 1, i + 1 + j * stride, i)
                part, _, _, b_child = point(k)
                if split > 1 and threshold is not None:
                    part = dr.select((stride <= 1) & (b_child.w > 0), split_cell(k), part)
                parts += dr.select(size > 1, part, whole * (1.0 if j == 0 else 0.0))
            c = mi.Vector3f(a.x, a.y, a.z)
            d = dr.acos(dr.clip(dr.dot(c, axis), -1.0, 1.0))
            # near the axis, the centre and the children may all miss a narrow lobe: open regardless
            refine = (stride > 1) & front & (d - a.w < 2.0 * width) & (a.w * core > width)
            if threshold is not None:
                refine |= (stride > 1) & front & ((dr.abs(lum(parts - whole)) > threshold)
                                                  | (straddle & (dr.abs(lum(whole)) > threshold * STRADDLE_FACTOR)))
            take = parts
            if extrapolate:  # not at the cells: the texture within a cell is no smooth function of its size
                take = dr.select(stride > 1, parts + (parts - whole) * (1.0 / 3.0), parts)
            acc = dr.select(refine, acc, acc + take)
            return dr.select(refine, i + 1, skip), acc

        _, acc = dr.while_loop((dr.zeros(m.UInt32, count), dr.zeros(mi.Vector3f, count)),
                               lambda i, acc: i < total, body)
        return acc

    first = walk(None, ESTIMATE_CORE_RATIO)
    return walk(float(epsilon) * dr.abs(lum(first)), CORE_RATIO)
