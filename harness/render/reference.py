"""Exact unshadowed irradiance of Mitsuba's envmap: the deterministic reference.

    E(n) = int L(w) max(0, n . w) dw     [W m^-2]

with L the bilinear radiance function of the lat-long bitmap exactly as
Mitsuba's ``envmap`` emitter evaluates it (DESIGN.md section 3: column i at
u = (i + 1/2)/W, periodic; row j at v = j/(H - 1); bilinear in (u, v); local
direction d = (sin phi sin theta, cos theta, -cos phi sin theta), phi = 2 pi u,
theta = pi v; world = to_world . local). No visibility: on a convex shape this
is the path-traced truth, and on the analytic sphere it is what Mitsuba
converges to (the z-tests of ``tests/test_reference.py``).

API (used by the sweep, the gate and the bench)::

    ref = reference_irradiance(env, normals)            # normals (N, 3), world frame
    ref.irradiance          # (N, 3) float64 [W m^-2]
    ref.accuracy_rel_rmse   # its own error estimate (relative RMS, see below)
    ref.seconds, ref.method, ref.nodes

    img = reference_image(gbuffer, env)                 # Lambertian image of a G-buffer
    img.image               # (H, W, 3) float64: mean over sub-samples of albedo / pi * E
    img.pixels              # (M, 3) float64, covered pixels (gbuffer.pixel_index order)
    img.accuracy_rel_rmse, img.seconds, img.method
    img.continuous          # (M,) bool: pixels where it may be z-tested against Mitsuba

    convex_reason(spec) -> str | None   # (harness.scene) why a scene is eligible, None if not

Method (exact in phi, Gauss-Legendre in theta). In the map's local frame, with
``A = sqrt(n_x^2 + n_z^2)``, ``A cos phi0 = -n_z``, ``A sin phi0 = n_x``::

    n . d = a cos(phi - phi0) + c,    a = A sin theta,  c = n_y cos theta.

Between rows j and j + 1 (theta_j = pi j / (H - 1)) the radiance is
``(1 - t) L_j(phi) + t L_{j+1}(phi)``, t linear in theta, and every row
L_j(phi) is periodic and piecewise linear through its W samples. At fixed
theta the clamped cosine is positive on the arc ``|phi - phi0| < psi0``,
``cos psi0 = -c / a`` (the whole circle when c >= a, nothing when c <= -a),
where the integrand is ``a cos phi0 cos phi + a sin phi0 sin phi + c``. So

    G_j(theta) = a cos phi0 [int L_j cos] + a sin phi0 [int L_j sin] + c [int L_j]

over the arc, and each bracket is a difference of per-row float64 prefix
tables (``int L``, ``int L cos``, ``int L sin`` at the knots, anchored so that
the partial piece of a linear segment is closed-form:
``int (alpha + beta s) cos(phi) = (alpha + beta s) sin phi + beta cos phi``)
-- O(1) per row and theta, direct indexing (uniform knots), periodic wrap by
multiples of the row totals. This is exact up to float64 rounding.

Down theta, ``(1 - t) G_j + t G_{j+1}`` times ``sin theta`` is smooth inside a
band except at the two latitudes where the horizon circle n . w = 0 touches
a row circle, ``theta_t = |pi/2 - theta_n|`` and ``pi - theta_t``: there the
phi integral behaves like ``|theta - theta_t|^(3/2)``. Each band is cut at those
latitudes (H + 1 segments per normal instead of H - 1), and on a segment that
ends at one, theta = ends + w x^2 (or the two-sided 3x^2 - 2x^3) makes the
integrand analytic in x again; then ``nodes`` Gauss-Legendre points per
segment. What is left is the C^2 (third-derivative) kink where an arc end
crosses a phi knot, so the theta rule converges algebraically but fast. A
kink's error is ~ (jump of dL/dphi) x cell^4, so it is a sun's few rows that
dominate (at 2 points on ``city``, 99.9 % of the squared error sat in 1 % of
random normals, those whose horizon crosses the sun): :func:`band_subdivisions`
cuts the bands of rows whose second difference along phi exceeds
:data:`BRIGHT_KINK` times the map's mean radiance into up to :data:`MAX_REFINE`
equal cells (``ceil((K / (100 S))^(1/4))``), which takes the sunny maps' error
down by about two orders of magnitude for a few per cent more cells
(docs/performance.md has the figures).

Own accuracy. ``reference_irradiance(..., check=True)`` (the default) runs the
kernel with ``nodes`` points (:data:`DEFAULT_NODES` = 2) on every normal and
again with ``2 nodes`` points on :data:`CHECK_NORMALS` (1024) evenly strided
ones, and states ``accuracy_rel_rmse = 4 ||E_n - E_2n|| / ||E_2n||`` (pooled
RGB) over those (:data:`ACCURACY_SAFETY`: a strided subset misses part of the
heavy-tailed per-normal errors; before the refinement the bare 2 vs 4
difference under-stated the true error by up to 2.6x on the city sphere, the
3 vs 6 one by 3.9x at random normals), doubling the nodes while that exceeds
:data:`TARGET_ACCURACY` (2e-6: 1 % of the smallest error the default sweep
judges). With the refined cells, at the bench's 16384 random normals, stated /
true at 2 points for subsets of 256 / 512 / 1024 / 2048 / 4096 normals: city
2.7 / 4.1 / 5.4 / 3.5 / 3.8, studio 3.1 / 5.2 / 5.3 / 4.2 / 3.5, forest 2.4 /
3.3 / 3.4 / 3.3 / 3.9, sunset 3.2 / 3.1 / 3.9 / 4.2 / 3.5, courtyard 5.0 / 4.1 /
3.8 / 3.3 / 3.8 (the 1024-normal check costs ~19 % of the 2-point run: 4 points
on 1/16 of the normals, in smaller packets).

Speed. The distinct normals run in :func:`locality_order`: the lanes of one
SIMD packet walk the same theta segments (one trip count) and read
neighbouring knots. The table reads bound the kernel, so the table is 64-byte
aligned (a texel's packet two cache lines, not three); other layouts and
pre-blended tables were tried and were not faster (performance page).
Cost: normals x ~0.64 (H + 1)
segments x nodes x 2 rows x 2 arc ends x one 16-float64 packet load (9
anchored prefixes, the bitmap's two float32 samples widened exactly, a pad),
plus 2 x 9 row totals per segment; the table is 128 bytes per texel (64 MB
for a 1024 x 512 map, memoised for the last two maps). Normals go through in
chunks of :data:`NORMAL_CHUNK`, each normal's theta segments split over up to
:data:`MAX_PARTS` lanes (:data:`LANES` a launch at least), so that a launch is
large enough for Dr.Jit's LLVM back-end to spread it over every thread (a
launch of 16384 lanes ran on one thread). A part walks its segments down
theta, so row j + 1 of one segment is row j of the next, at nearly the same
knots. Against the texel brute force it is about 20x faster with its check
(bench case ``reference/128x128/exact-vs-bruteforce``; figures on the
performance page).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .. import backend

DEFAULT_NODES = 2
NORMAL_CHUNK = 1 << 16
# normals re-run with 2 nodes points to state the accuracy (1024 under-stated the error of a
# 32^2 city sphere at 4 points by 1.2x: the per-normal errors are heavy-tailed)
CHECK_NORMALS = 1024
# The stated accuracy is this many times the n vs 2n difference on the check subset: the
# per-normal errors are heavy-tailed, so a 1024-normal subset under-estimates the RMS, and
# the 2n rule is itself not exact (algebraic convergence). Measured at 3000 random normals
# (true error against 24 points): the bare difference under-stated it by up to 3.9x
# (city, 6 points), 2.2x (studio), 1.8x (sunset).
ACCURACY_SAFETY = 4.0
# The nodes double (up to MAX_NODES) until the stated accuracy is at most this: 1 % of the smallest
# error the default sweep judges against the reference (2.4e-4 relative RMS, sphere at degree 16),
# the requirement of issue 12. A caller judging smaller errors passes its own target.
TARGET_ACCURACY = 2e-6
MAX_NODES = 24
# theta cells over the sphere at least (coarse maps: bands cut into equal cells)
MIN_THETA_CELLS = 256
_STRIDE = 9  # float64 per (row, knot): R_I[3], R_C'[3], R_S'[3]
_SAMPLES = 6  # float32 per (row, knot): L_k[3], L_k+1[3] (the bitmap's own values, exact)
_TOTALS = 9  # per row: total I[3], C[3], S[3]
# bands whose rows have a phi second difference above this many times the map's mean radiance
# get more theta cells (band_subdivisions), at most MAX_REFINE times
BRIGHT_KINK = 100.0
MAX_REFINE = 16
_PACKET = 16  # float64 per (row, knot) on the device: the 9 + 6 above and one pad (one packet load)


@dataclass(frozen=True, eq=False)
class Reference:
    """Exact unshadowed irradiance at a set of normals.

    Attributes
    ----------
    irradiance : ndarray (N, 3) float64
        E(n) [W m^-2] at the given world-frame unit normals.
    accuracy_rel_rmse : float
        Estimated relative RMS error of ``irradiance`` (pooled RGB): the
        difference between ``nodes / 2`` and ``nodes`` Gauss points per
        theta segment. NaN when not checked.
    seconds : float
        Wall time of the computation (all kernel runs).
    method : str
        How it was computed, e.g. ``exact-phi/gauss-theta-6``.
    nodes : int
        Gauss-Legendre points per theta segment of the returned result.
    """

    irradiance: np.ndarray
    accuracy_rel_rmse: float
    seconds: float
    method: str
    nodes: int

    def provenance(self) -> dict:
        return {"method": self.method, "nodes": self.nodes, "accuracy_rel_rmse": self.accuracy_rel_rmse,
                "seconds": self.seconds}


@dataclass(frozen=True, eq=False)
class ReferenceImage:
    """The Lambertian reference image of a G-buffer: mean over sub-samples of albedo / pi * E.

    Attributes
    ----------
    pixels : ndarray (M, 3) float64
        Radiance [W m^-2 sr^-1] of the covered pixels, ``gbuffer.pixel_index`` order.
    image : ndarray (H, W, 3) float64
        The same scattered into the film (0 outside ``gbuffer.mask``).
    irradiance : ndarray (M, S, 3) float64
        E(n) at every sub-sample.
    accuracy_rel_rmse : float
        Estimated relative RMS error of ``pixels`` (pooled RGB, covered pixels).
    seconds : float
    method : str
    continuous : ndarray (M,) bool
        Pixels whose sub-samples see one smooth piece of surface
        (:func:`continuous_pixels`): there the sub-sample mean is the pixel's
        box-filter integral up to O(pixel^2) curvature, so the reference can be
        z-tested against Mitsuba. Elsewhere (a cube's edge, a texture's edge
        inside the pixel) both the reference and the SH image are the mean of
        the sub-samples, which is not Mitsuba's pixel -- they still judge each
        other exactly there.
    """

    pixels: np.ndarray
    image: np.ndarray
    irradiance: np.ndarray
    accuracy_rel_rmse: float
    seconds: float
    method: str
    continuous: np.ndarray | None = None

    def provenance(self) -> dict:
        return {"method": self.method, "accuracy_rel_rmse": self.accuracy_rel_rmse, "seconds": self.seconds}


# --------------------------------------------------------------------------- tables


def row_tables(bitmap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-row knot tables of the piecewise-linear rows, float64.

    Parameters
    ----------
    bitmap : ndarray (H, W, 3)
        Lat-long radiance, Mitsuba's convention.

    Returns
    -------
    table : ndarray (H, W, 15) float64
        For the segment k from phi_k = h (k + 1/2) to phi_k + h (h = 2 pi / W):
        ``alpha = L_k`` (3), ``beta = (L_{k+1} - L_k) / h`` (3), and the prefix
        integrals from phi_0 to phi_k, anchored for the closed-form partial
        piece: ``R_I`` (3), ``R_C - alpha sin phi_k - beta cos phi_k`` (3),
        ``R_S + alpha cos phi_k - beta sin phi_k`` (3).
    totals : ndarray (H, 9) float64
        Row integrals over a period: ``int L``, ``int L cos``, ``int L sin`` (3 each).
    """
    b = np.asarray(bitmap, dtype=np.float64)
    height, width = b.shape[:2]
    h = 2.0 * math.pi / width
    phi = h * (np.arange(width) + 0.5)
    alpha = b
    nxt = np.roll(b, -1, axis=1)
    beta = (nxt - b) / h
    c0, s0 = np.cos(phi)[None, :, None], np.sin(phi)[None, :, None]
    c1, s1 = np.cos(phi + h)[None, :, None], np.sin(phi + h)[None, :, None]
    seg_i = 0.5 * h * (b + nxt)
    seg_c = (alpha + beta * h) * s1 + beta * c1 - alpha * s0 - beta * c0
    seg_s = -(alpha + beta * h) * c1 + beta * s1 + alpha * c0 - beta * s0

    def prefix(seg):
        out = np.zeros_like(seg)
        out[:, 1:] = np.cumsum(seg[:, :-1], axis=1)
        return out

    r_i, r_c, r_s = prefix(seg_i), prefix(seg_c), prefix(seg_s)
    table = np.concatenate([alpha, beta, r_i, r_c - alpha * s0 - beta * c0, r_s + alpha * c0 - beta * s0], axis=2)
    totals = np.concatenate([seg_i.sum(axis=1), seg_c.sum(axis=1), seg_s.sum(axis=1)], axis=1)
    return np.ascontiguousarray(table), np.ascontiguousarray(totals)


# --------------------------------------------------------------------------- kernel


def _gauss(nodes: int):
    t, w = np.polynomial.legendre.leggauss(nodes)
    return 0.5 * (t + 1.0), 0.5 * w


def _theta_cells(height: int, sub) -> tuple[np.ndarray, np.ndarray]:
    """(first cell of every band and the end (H,) int32, cell edges (cells + 1,) float64 [rad]).

    ``sub``: cells per band, an int (every band) or an (H - 1,) array; a band's cells are equal.
    """
    bands = int(height) - 1
    per_band = np.broadcast_to(np.asarray(sub, dtype=np.int64), (bands,))
    if np.any(per_band < 1):
        raise ValueError("theta cells per band must be >= 1")
    start = np.zeros(bands + 1, np.int64)
    start[1:] = np.cumsum(per_band)
    delta = math.pi / bands
    band = np.repeat(np.arange(bands), per_band)
    local = np.arange(start[-1]) - start[band]
    edges = np.empty(start[-1] + 1, np.float64)
    edges[:-1] = band * delta + local * (delta / per_band[band])
    edges[-1] = math.pi
    return start.astype(np.int32), edges


def _kernel_chunk(m, tables, n_local: np.ndarray, height: int, width: int, nodes: int, sub=1) -> np.ndarray:
    """E (N, 3) float64 for local-frame unit normals (N, 3) float64; ``sub``: theta cells per band."""
    import drjit as dr

    F = m.Float64
    table, totals, lit = tables
    two_pi = 2.0 * math.pi
    h = two_pi / width
    inv_h = 1.0 / h
    delta = math.pi / (height - 1)
    # each normal's theta segments are split over ``parts`` lanes (part-major: a SIMD packet holds
    # neighbouring normals on the same part), so that a chunk is wide enough for Dr.Jit to spread over
    # its threads (one block of lanes runs on one thread); the parts are summed in numpy, in order
    count = n_local.shape[0]
    parts = _lane_parts(count)
    nx, ny, nz = (F(backend.aligned(np.tile(n_local[:, k], parts), np.float64)) for k in range(3))
    part = m.Int32(backend.aligned(np.repeat(np.arange(parts, dtype=np.int32), count), np.int32))
    A = dr.sqrt(dr.maximum(nx * nx + nz * nz, 0.0))
    safe = A > 1e-300
    cos_phi0 = dr.select(safe, -nz / dr.select(safe, A, F(1.0)), F(1.0))
    sin_phi0 = dr.select(safe, nx / dr.select(safe, A, F(1.0)), F(0.0))
    phi0 = dr.atan2(sin_phi0, cos_phi0)
    theta_n = dr.acos(dr.clip(ny, -1.0, 1.0))
    t1 = dr.abs(0.5 * math.pi - theta_n)
    t2 = math.pi - t1
    # theta grid: band j cut into sub_j equal cells (coarse maps, bright rows: see band_subdivisions)
    start_np, edges_np = _theta_cells(height, sub)
    cells = dr.opaque(m.Int32, int(edges_np.shape[0]) - 1)  # not a literal: one kernel for every map of this size
    cell_start = m.Int32(backend.aligned(start_np, np.int32))
    edges = F(backend.aligned(edges_np, np.float64))

    def cell_of(theta):
        band = m.Int32(dr.clip(dr.floor(theta / delta), 0, height - 2))
        first = dr.gather(m.Int32, cell_start, m.UInt32(band))
        count = dr.gather(m.Int32, cell_start, m.UInt32(band + 1)) - first
        local = m.Int32(dr.floor((theta - F(band) * delta) * (F(count) / delta)))
        return band, first + dr.clip(local, 0, count - 1)

    band1, b1 = cell_of(t1)
    band2, b2 = cell_of(t2)
    x_nodes, w_nodes = _gauss(nodes)

    def breakpoint(k):
        # merged sorted breakpoints: the cell edges with t1 after edge b1, t2 after edge b2
        idx = dr.select(k <= b1, k, dr.select(k > b2 + 2, k - 2, k - 1))
        p = dr.gather(F, edges, m.UInt32(dr.clip(idx, 0, cells)))
        p = dr.select(k == b1 + 1, t1, p)
        p = dr.select(k == b2 + 2, t2, p)
        return dr.minimum(p, math.pi)

    def arc(a, c):
        """cos, sin, angle of the lit half-arc psi at (a, c) (pi: all lit, 0: all dark)."""
        inside = a > dr.abs(c)
        cos_psi = dr.select(inside, -c / dr.select(inside, a, F(1.0)), dr.select(c > 0.0, F(-1.0), F(1.0)))
        cos_psi = dr.clip(cos_psi, -1.0, 1.0)
        return cos_psi, dr.sqrt(dr.maximum(1.0 - cos_psi * cos_psi, 0.0)), dr.acos(cos_psi)

    def arc_ends(cos_psi, sin_psi, psi):
        """The arc [phi0 - psi, phi0 + psi], start reduced into [0, 2 pi); cos and sin of both ends."""
        start = phi0 - psi
        start = start - two_pi * dr.floor(start / two_pi)
        end = start + 2.0 * psi
        cs = cos_phi0 * cos_psi + sin_phi0 * sin_psi
        ss = sin_phi0 * cos_psi - cos_phi0 * sin_psi
        ce = cos_phi0 * cos_psi - sin_phi0 * sin_psi
        se = sin_phi0 * cos_psi + cos_phi0 * sin_psi
        return (start, cs, ss), (end, ce, se)

    def knot(phi):
        """(wrap multiple, knot in [0, W), offset s [rad]) of phi in [0, 4 pi)."""
        x = phi * inv_h - 0.5
        kf = dr.floor(x)
        k = m.Int32(kf)
        mm = dr.select(k < 0, m.Int32(-1), dr.select(k >= width, m.Int32(1), m.Int32(0)))
        return mm, k - mm * width, (x - kf) * h

    def partial(g, al, be, s, cos_p, sin_p):
        """[Q_I, Q_C, Q_S] per channel at the offset s from the knot (anchored prefix g, piece al + be s)."""
        out = []
        for ch in range(3):
            lin = al[ch] + be[ch] * s
            out.append((g[ch] + s * (al[ch] + 0.5 * be[ch] * s),
                        g[3 + ch] + lin * sin_p + be[ch] * cos_p,
                        g[6 + ch] - lin * cos_p + be[ch] * sin_p))
        return out

    def quantities(row, phi, cos_p, sin_p):
        """(m, [Q_I, Q_C, Q_S] x 3 channels without the m * total term) at phi in [0, 4 pi) on a bitmap row."""
        mm, kk, s = knot(phi)
        # one packet load of the cell's _PACKET float64: 9 anchored prefixes, L_k, L_k+1
        p = dr.gather(m.ArrayXf64, table, m.UInt32(row * width + kk), shape=(_PACKET, dr.width(s)))
        g = [p[q] for q in range(_STRIDE)]
        v = [p[_STRIDE + q] for q in range(_SAMPLES)]
        return mm, partial(g, v[:3], [(v[3 + ch] - v[ch]) * inv_h for ch in range(3)], s, cos_p, sin_p)

    def row_totals(row):
        """The row's 9 period integrals (gathered once per segment, shared by its nodes)."""
        tb = m.UInt32(row * _TOTALS)
        return [dr.gather(F, totals, tb + q) for q in range(_TOTALS)]

    def row_integral(row, tot, ends, a, c):
        (start, cs, ss), (end, ce, se) = ends
        m0, q0 = quantities(row, start, cs, ss)
        m1, q1 = quantities(row, end, ce, se)
        wrap = F(m1 - m0)
        res = []
        for ch in range(3):
            tot_i, tot_c, tot_s = tot[ch], tot[3 + ch], tot[6 + ch]
            di = q1[ch][0] - q0[ch][0] + wrap * tot_i
            dc = q1[ch][1] - q0[ch][1] + wrap * tot_c
            ds = q1[ch][2] - q0[ch][2] + wrap * tot_s
            res.append(a * (cos_phi0 * dc + sin_phi0 * ds) + c * di)
        return res

    # Bands wholly above t1 / below t2 are lit all round or dark: n_y >= 0 lights bands
    # 0 .. band(t1) - 1, n_y < 0 bands band(t2) + 1 .. H - 2, in closed form (lit_band_prefix).
    # The segments from the start of band(t1) to the end of band(t2) go by quadrature:
    # merged-list segments k0 = sub band(t1) .. sub (band(t2) + 1) + 1.
    up = ny >= 0.0
    lb = m.UInt32(band1 * 9)
    hb = m.UInt32((band2 + 1) * 9)
    last = (height - 1) * 9
    lit_acc = []
    for ch in range(3):
        below = [dr.gather(F, lit, lb + q * 3 + ch) for q in range(3)]
        above = [dr.gather(F, lit, last + q * 3 + ch) - dr.gather(F, lit, hb + q * 3 + ch) for q in range(3)]
        xi, xc, xs = (dr.select(up, p, q) for p, q in zip(below, above))
        lit_acc.append(dr.select(part == 0, A * (cos_phi0 * xc + sin_phi0 * xs) + ny * xi, F(0.0)))

    def segment(k):
        """Contribution (3 channels) of merged-list segment k: rows j, j + 1 blended per node."""
        lo = breakpoint(k)
        hi = breakpoint(k + 1)
        width_k = dr.maximum(hi - lo, 0.0)
        left = (k == b1 + 1) | (k == b2 + 2)
        right = (k + 1 == b1 + 1) | (k + 1 == b2 + 2)
        mid = 0.5 * (lo + hi)
        j = m.Int32(dr.clip(dr.floor(mid / delta), 0, height - 2))
        theta_j = F(j) * delta
        tot0, tot1 = row_totals(j), row_totals(j + 1)
        out = [F(0.0), F(0.0), F(0.0)]
        for xg, wg in zip(map(float, x_nodes), map(float, w_nodes)):
            # endpoint clustering: g(x) and g'(x) by which ends are tangency latitudes
            g_both, d_both = xg * xg * (3.0 - 2.0 * xg), 6.0 * xg * (1.0 - xg)
            g_left, d_left = xg * xg, 2.0 * xg
            g_right, d_right = 1.0 - (1.0 - xg) ** 2, 2.0 * (1.0 - xg)
            # (Python floats in select() would give float32: keep every branch Float64)
            gx = dr.select(left & right, F(g_both), dr.select(left, F(g_left), dr.select(right, F(g_right), F(xg))))
            dx = dr.select(left & right, F(d_both), dr.select(left, F(d_left), dr.select(right, F(d_right), F(1.0))))
            theta = lo + width_k * gx
            weight = wg * width_k * dx
            sin_t, cos_t = dr.sincos(theta)
            a = A * sin_t
            c = ny * cos_t
            ends = arc_ends(*arc(a, c))
            t = dr.clip((theta - theta_j) / delta, 0.0, 1.0)
            g0 = row_integral(j, tot0, ends, a, c)
            g1 = row_integral(j + 1, tot1, ends, a, c)
            scale = weight * sin_t
            for ch in range(3):
                out[ch] = out[ch] + scale * ((1.0 - t) * g0[ch] + t * g1[ch])
        return out

    k_first = dr.gather(m.Int32, cell_start, m.UInt32(band1))
    k_total = dr.gather(m.Int32, cell_start, m.UInt32(band2 + 1)) + 2 - k_first  # segments k_first ..
    k_begin = k_first + (k_total * part) // parts
    k_stop = k_first + (k_total * (part + 1)) // parts

    def cond(k, acc):
        return k < k_stop

    def body(k, acc):
        contribution = segment(k)
        return k + 1, tuple(a + b for a, b in zip(acc, contribution))

    _, acc = dr.while_loop((k_begin, tuple(lit_acc)), cond, body)
    dr.eval(acc)
    out = np.stack([np.asarray(a, dtype=np.float64) for a in acc], axis=1).reshape(parts, count, 3)
    total = out[0].copy()
    for q in range(1, parts):  # fixed order: the same bytes on any thread count
        total += out[q]
    return total


# lanes per kernel launch the normals' theta segments are spread over (at least): enough work units
# for both threads (16384 lanes ran on one), few parts per normal (see the module docstring)
LANES = 1 << 18
MAX_PARTS = 64


def _lane_parts(count: int) -> int:
    """Parts each normal's theta segments are split into, so that ``count x parts >= LANES``."""
    return int(min(MAX_PARTS, max(1, -(-LANES // max(int(count), 1)))))


def lit_band_prefix(totals: np.ndarray) -> np.ndarray:
    """Prefix over bands of the fully lit band integrals, (H, 9) float64.

    Where the whole row circle is lit (theta below ``|pi/2 - theta_n|``), the
    phi integral is ``A sin(theta) (cos phi0 T_C + sin phi0 T_S) + n_y cos(theta) T_I``
    with the row totals T, so a band contributes
    ``A (cos phi0 X_C + sin phi0 X_S) + n_y X_I`` with
    ``X_C = int sin^2(theta) [(1 - t) T_C,j + t T_C,j+1] dtheta`` (likewise X_S) and
    ``X_I = int sin(theta) cos(theta) [(1 - t) T_I,j + t T_I,j+1] dtheta``:
    smooth integrands, 8 Gauss points per band give them to float64 rounding.
    Row j of the result sums bands 0 .. j - 1 (order: X_I, X_C, X_S, 3 channels each).
    """
    height = totals.shape[0]
    delta = math.pi / (height - 1)
    x, w = _gauss(8)
    theta = (np.arange(height - 1)[:, None] + x[None, :]) * delta  # (H-1, 8)
    wt = w[None, :] * delta
    s2 = np.sin(theta) ** 2 * wt
    sc = np.sin(theta) * np.cos(theta) * wt
    lo = totals[:-1]
    hi = totals[1:]

    def band(kernel, a, b):
        return (kernel * (1 - x)[None, :]).sum(axis=1)[:, None] * a + (kernel * x[None, :]).sum(axis=1)[:, None] * b

    x_i = band(sc, lo[:, 0:3], hi[:, 0:3])
    x_c = band(s2, lo[:, 3:6], hi[:, 3:6])
    x_s = band(s2, lo[:, 6:9], hi[:, 6:9])
    per_band = np.concatenate([x_i, x_c, x_s], axis=1)
    out = np.zeros((height, 9))
    out[1:] = np.cumsum(per_band, axis=0)
    return out


_TABLES: dict = {}
# device tables of the last few maps (63 MB each at 1024 x 512, 0.5-0.65 s to build): the default
# sweep's five, whose convex groups come scene by scene (with 2 kept, 15 builds instead of 5)
_TABLES_KEEP = 5


def _device_tables(m, env):
    """Row tables of ``env``'s bitmap on the device, memoised by content for the last :data:`_TABLES_KEEP` maps."""
    key = (_bitmap_digest(env), env.bitmap.shape, id(m))
    if key not in _TABLES:
        table, totals = row_tables(env.bitmap)
        # the bitmap's own float32 samples, widened exactly to float64
        b = np.asarray(env.bitmap, dtype=np.float32).astype(np.float64)
        # 64-byte aligned, so that a texel's 128-byte packet is two cache lines, not three (numpy's own
        # allocation starts 16 bytes past a page; the aligned table is faster, performance page)
        packed = backend.aligned_empty(table.shape[:2] + (_PACKET,), np.float64)
        packed[..., _STRIDE + _SAMPLES:] = 0.0
        packed[..., :_STRIDE] = table[..., 6:]
        packed[..., _STRIDE:_STRIDE + 3] = b
        packed[..., _STRIDE + 3:_STRIDE + 6] = np.roll(b, -1, axis=1)
        while len(_TABLES) >= _TABLES_KEEP:
            _TABLES.pop(next(iter(_TABLES)))
        _TABLES[key] = (m.Float64(packed.reshape(-1)), m.Float64(backend.aligned(totals.ravel())),
                        m.Float64(backend.aligned(lit_band_prefix(totals).ravel())))
    return _TABLES[key]


def _bitmap_digest(env) -> str:
    import hashlib

    return hashlib.sha256(np.ascontiguousarray(env.bitmap).tobytes()).hexdigest()


def band_subdivisions(bitmap: np.ndarray, base: int = 1, threshold: float = None, cap: int = None) -> np.ndarray:
    """theta cells per band (H - 1,) int64: ``base`` times a refinement where a row has a strong phi kink.

    The theta rule's error comes from the C^2 kinks where an arc end crosses a
    phi knot (module docstring): a kink's error is ~ (L jump in slope) x cell^4,
    so a band gets ``ceil((K / (threshold S))^(1/4))`` times more cells, with K
    the largest second difference along phi of its two rows (any channel) and
    S the map's mean radiance (all channels): a sun's few rows get up to
    ``cap`` times the cells, the rest of the map none.
    """
    threshold = BRIGHT_KINK if threshold is None else float(threshold)
    cap = MAX_REFINE if cap is None else int(cap)
    b = np.asarray(bitmap, dtype=np.float64)
    kink = np.abs(np.roll(b, -1, axis=1) - 2.0 * b + np.roll(b, 1, axis=1)).max(axis=(1, 2))
    scale = float(b.mean())
    band_kink = np.maximum(kink[:-1], kink[1:])
    if scale <= 0.0:
        factor = np.ones(band_kink.shape, np.int64)
    else:
        factor = np.ceil((band_kink / (threshold * scale)) ** 0.25 - 1e-9).astype(np.int64)
    return int(base) * np.clip(factor, 1, cap)


def default_subdivisions(height: int) -> int:
    """theta cells per band: at least :data:`MIN_THETA_CELLS` cells over the sphere (1 from 257 rows on)."""
    return max(1, -(-MIN_THETA_CELLS // (int(height) - 1)))


def locality_order(n_local: np.ndarray, bands: int | None = None) -> np.ndarray:
    """Permutation (N,) int64 of local-frame normals for the kernel's lanes: serpentine over theta_n bands.

    Neighbouring lanes then walk the same theta segments (one loop trip count
    per SIMD packet instead of the packet's longest) and read neighbouring
    knots of the same rows (cache lines shared by the packet and the next
    one). ``bands``: theta_n bands (default ~sqrt(N / 2)), phi_n alternating
    up and down from one to the next. Only the speed depends on it.
    """
    n = np.asarray(n_local, dtype=np.float64).reshape(-1, 3)
    count = n.shape[0]
    if count < 2:
        return np.arange(count)
    k = max(1, int(math.sqrt(count / 2.0))) if bands is None else max(1, int(bands))
    theta = np.arccos(np.clip(n[:, 1], -1.0, 1.0))
    phi = np.arctan2(n[:, 0], -n[:, 2])
    band = np.minimum((theta * (k / math.pi)).astype(np.int64), k - 1)
    return np.lexsort((np.where(band % 2 == 0, phi, -phi), band))


def exact_irradiance(env, normals, *, nodes: int = DEFAULT_NODES, tables=None,
                     normal_chunk: int = NORMAL_CHUNK, subdivisions: int | None = None) -> np.ndarray:
    """E(n) (N, 3) float64 [W m^-2] at world-frame unit normals (N, 3), one rule of ``nodes`` points.

    ``subdivisions``: theta cells per band (None: :func:`default_subdivisions`).
    See the module docstring; :func:`reference_irradiance` adds the accuracy check.
    """
    if isinstance(nodes, bool) or not isinstance(nodes, (int, np.integer)) or nodes < 1:
        raise ValueError(f"nodes must be an integer >= 1, got {nodes!r}")
    m = backend.array_types()
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    if n.shape[0] == 0:
        return np.zeros((0, 3), np.float64)
    if subdivisions is None:
        sub = band_subdivisions(env.bitmap, default_subdivisions(env.height))
    elif np.ndim(subdivisions) == 0:
        sub = int(subdivisions)
    else:
        sub = np.asarray(subdivisions, dtype=np.int64)
    # E depends on the normal alone: flat faces (a cube: 6 normals) and scenes that
    # share a G-buffer's normals (sphere and Poke ball) are computed once.
    unique, inverse = np.unique(n, axis=0, return_inverse=True)
    key = _irradiance_key(env, unique, int(nodes), sub)
    if key not in _IRRADIANCE:
        norm = np.linalg.norm(unique, axis=1, keepdims=True)
        unit = np.divide(unique, norm, out=np.zeros_like(unique), where=norm > 0)
        n_local = unit @ np.asarray(env.to_world, dtype=np.float64)  # to_world^T n
        order = locality_order(n_local)
        n_local = np.ascontiguousarray(n_local[order])
        tables = tables if tables is not None else _device_tables(m, env)
        values = np.zeros((unique.shape[0], 3), np.float64)
        for start in range(0, unique.shape[0], normal_chunk):
            chunk = n_local[start:start + normal_chunk]
            values[order[start:start + chunk.shape[0]]] = _kernel_chunk(m, tables, chunk, env.height, env.width,
                                                                        int(nodes), sub)
        while _IRRADIANCE and (len(_IRRADIANCE) >= _IRRADIANCE_KEEP or values.nbytes
                               + sum(v.nbytes for v in _IRRADIANCE.values()) > _IRRADIANCE_BYTES):
            _IRRADIANCE.pop(next(iter(_IRRADIANCE)))
        _IRRADIANCE[key] = values
    else:  # most recently used last
        _IRRADIANCE[key] = _IRRADIANCE.pop(key)
    return _IRRADIANCE[key][inverse.reshape(-1)]


_IRRADIANCE: dict = {}
# irradiance sets of the last (map, normals) pairs, by content: enough for the default sweep's
# sphere groups to serve its Poke ball groups (the same G-buffer normals) after the cube's
_IRRADIANCE_KEEP = 64
_IRRADIANCE_BYTES = 256 << 20


def _irradiance_key(env, unique_normals: np.ndarray, nodes: int, sub: int) -> tuple:
    import hashlib

    digest = hashlib.sha256()
    for part in (env.bitmap, np.asarray(env.to_world, dtype=np.float64), unique_normals):
        digest.update(np.ascontiguousarray(part).tobytes())
        digest.update(str(np.shape(part)).encode())
    return digest.hexdigest(), nodes, np.asarray(sub, dtype=np.int64).tobytes()


def _converged(env, normals: np.ndarray, pick: np.ndarray, nodes: int, check: bool, target: float, tables,
               measure) -> tuple[np.ndarray, float, int]:
    """(E at every normal, accuracy, nodes): double the nodes until the check meets ``target``.

    ``measure(coarse_rows, fine_rows, pick)`` gives the relative RMS difference
    of the quantity being judged (irradiance or pixels) on the check subset.
    """
    sub = band_subdivisions(env.bitmap, default_subdivisions(env.height))  # once for every run below
    result = exact_irradiance(env, normals, nodes=nodes, tables=tables, subdivisions=sub)
    if not check or normals.shape[0] == 0:
        return result, math.nan, nodes
    while True:
        fine = exact_irradiance(env, normals[pick], nodes=2 * nodes, tables=tables, subdivisions=sub)
        accuracy = ACCURACY_SAFETY * measure(result[pick], fine, pick)
        if accuracy <= target or 2 * nodes > MAX_NODES:
            return result, accuracy, nodes
        nodes *= 2
        result = exact_irradiance(env, normals, nodes=nodes, tables=tables, subdivisions=sub)


def _rel_rmse(coarse: np.ndarray, fine: np.ndarray) -> float:
    denom = float(np.sqrt(np.mean(fine * fine))) if fine.size else 0.0
    if denom == 0.0:
        return 0.0 if not np.any(coarse) else math.inf
    return float(np.sqrt(np.mean((coarse - fine) ** 2)) / denom)


# A pixel's sub-sample normals spread wider than this around their mean: a crease
# inside the pixel (a cube edge: 45 deg from the mean). Smooth shapes stay far
# below it except at the silhouette, where few pixels are fully covered.
CREASE_DEG = 20.0
# Sub-sample albedos differing by more than this: a texture edge inside the pixel.
ALBEDO_STEP = 1e-4


def continuous_pixels(gbuffer) -> np.ndarray:
    """(M,) bool: one smooth piece of surface over the pixel and its 4 neighbours.

    A pixel qualifies when every sub-sample normal of it and of its covered
    4-neighbours is within :data:`CREASE_DEG` of the pixel's mean normal and
    their albedos span at most :data:`ALBEDO_STEP` -- a crease or a texture
    edge may cross a pixel between its sub-samples, and then shows in a
    neighbour. Uncovered neighbours (the silhouette) are skipped.
    """
    count = gbuffer.n_covered
    if count == 0:
        return np.zeros(0, bool)
    h, w, s = gbuffer.height, gbuffer.width, gbuffer.samples_per_pixel
    n = gbuffer.normals.astype(np.float64)
    mean = n.mean(axis=1)
    mean /= np.maximum(np.linalg.norm(mean, axis=1, keepdims=True), 1e-30)
    a = gbuffer.albedo.astype(np.float64)
    grid_n = np.full((h * w, s, 3), np.nan)
    grid_a = np.full((h * w, s, 3), np.nan)
    grid_n[gbuffer.pixel_index], grid_a[gbuffer.pixel_index] = n, a
    grid_n, grid_a = grid_n.reshape(h, w, s, 3), grid_a.reshape(h, w, s, 3)
    j, i = np.divmod(gbuffer.pixel_index, w)
    cos_min = np.einsum("msk,mk->ms", n, mean).min(axis=1)
    lo, hi = a.min(axis=1), a.max(axis=1)
    for dj, di in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        jj, ii = j + dj, i + di
        inside = (jj >= 0) & (jj < h) & (ii >= 0) & (ii < w)
        nb = np.full((count, s, 3), np.nan)
        ab = np.full((count, s, 3), np.nan)
        nb[inside] = grid_n[jj[inside], ii[inside]]
        ab[inside] = grid_a[jj[inside], ii[inside]]
        covered = ~np.isnan(nb[:, 0, 0])
        c = np.einsum("msk,mk->ms", np.nan_to_num(nb, nan=0.0), mean).min(axis=1)
        cos_min = np.where(covered, np.minimum(cos_min, c), cos_min)
        lo = np.where(covered[:, None], np.minimum(lo, np.nan_to_num(ab, nan=np.inf).min(axis=1)), lo)
        hi = np.where(covered[:, None], np.maximum(hi, np.nan_to_num(ab, nan=-np.inf).max(axis=1)), hi)
    return (cos_min >= math.cos(math.radians(CREASE_DEG))) & ((hi - lo).max(axis=1) <= ALBEDO_STEP)


def _check_subset(count: int, limit: int) -> np.ndarray:
    """Evenly strided indices (at most ``limit``) of ``count`` items, for the accuracy check."""
    if count <= limit:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, limit).round().astype(np.int64))


def reference_irradiance(env, normals, *, nodes: int = DEFAULT_NODES, check: bool = True,
                         check_normals: int = CHECK_NORMALS, target_accuracy: float = TARGET_ACCURACY) -> Reference:
    """Exact unshadowed irradiance at normals, with its own accuracy stated.

    Parameters
    ----------
    env : Environment
        Lighting as the scene sees it (``to_world`` included).
    normals : array (N, 3)
        Unit normals, world frame.
    nodes : int
        Gauss-Legendre points per theta segment to start from.
    check : bool
        True: recompute ``check_normals`` evenly strided normals with ``2 nodes``
        points and state the relative RMS difference as ``accuracy_rel_rmse``
        (an estimate of the returned result's error: the finer rule converges
        much faster than the difference); while it exceeds ``target_accuracy``
        the nodes double (up to :data:`MAX_NODES`). False: one run, accuracy NaN.
    """
    start = time.perf_counter()
    m = backend.array_types()
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    tables = _device_tables(m, env)
    pick = _check_subset(n.shape[0], check_normals)
    result, accuracy, used = _converged(env, n, pick, nodes, check, target_accuracy, tables,
                                        lambda coarse, fine, _pick: _rel_rmse(coarse, fine))
    return Reference(result, accuracy, time.perf_counter() - start, f"exact-phi/gauss-theta-{used}", int(used))


def reference_image(gbuffer, env, *, nodes: int = DEFAULT_NODES, check: bool = True,
                    check_normals: int = CHECK_NORMALS, target_accuracy: float = TARGET_ACCURACY) -> ReferenceImage:
    """Lambertian reference of a G-buffer: albedo / pi * E at every sub-sample, mean per pixel.

    The same sub-samples and the same per-pixel mean as the SH path
    (:func:`harness.render.shading.shade_irradiance`), in float64. Valid as the
    truth only where the scene is convex (:func:`harness.scene.convex_reason`).
    ``accuracy_rel_rmse``: relative RMS difference of the pixels (pooled RGB)
    against ``2 nodes`` points on the pixels of about ``check_normals``
    sub-samples (nodes doubled until it is at most ``target_accuracy``).
    """
    start = time.perf_counter()
    count, s = gbuffer.n_covered, gbuffer.samples_per_pixel
    albedo = gbuffer.albedo.astype(np.float64)
    if count == 0:
        return ReferenceImage(np.zeros((0, 3)), np.zeros((gbuffer.height, gbuffer.width, 3)),
                              np.zeros((0, s, 3)), 0.0, time.perf_counter() - start,
                              f"exact-phi/gauss-theta-{nodes}", np.zeros(0, bool))
    m = backend.array_types()
    tables = _device_tables(m, env)
    normals = gbuffer.normals.reshape(-1, 3).astype(np.float64)
    pixel_pick = _check_subset(count, max(1, check_normals // s))
    pick = (pixel_pick[:, None] * s + np.arange(s)[None, :]).ravel()

    def shade(e, pixels):
        return (albedo[pixels] * e.reshape(len(pixels), s, 3)).mean(axis=1) / math.pi

    e, accuracy, used = _converged(env, normals, pick, nodes, check, target_accuracy, tables,
                                   lambda coarse, fine, _p: _rel_rmse(shade(coarse, pixel_pick),
                                                                      shade(fine, pixel_pick)))
    e = e.reshape(count, s, 3)
    pixels = (albedo * e).mean(axis=1) / math.pi
    image = np.zeros((gbuffer.height * gbuffer.width, 3), np.float64)
    image[gbuffer.pixel_index] = pixels
    return ReferenceImage(pixels, image.reshape(gbuffer.height, gbuffer.width, 3), e, accuracy,
                          time.perf_counter() - start, f"exact-phi/gauss-theta-{used}", continuous_pixels(gbuffer))
