"""Texel transfers: a sphere's image as one matrix product with the map, for many maps of one size.

A convex sphere's image is linear in its lighting, and Mitsuba's envmap is
bilinear in its texels, so for every map of one size (H rows, W columns)

    pixels = T @ bitmap.reshape(H W, 3),    T[p, t] = 1/S sum_s int hat_t(w) f(w, wo_s) (n_s . w) dw

with ``hat_t`` texel t's bilinear weight in Mitsuba's lookup (column i at
u = (i + 1/2)/W, periodic; row j at v = j/(H - 1); bilinear in (u, v);
:func:`harness.envmap.environment.bilinear_lookup`), ``f cos`` Mitsuba's own
``bsdf.eval`` of the sphere's BSDF at the sub-samples s of pixel p (the
protocol's G-buffer, the same sub-samples and per-pixel mean as
:mod:`harness.scoring.references`). ``T`` is built once per protocol setup,
sphere and map size (:func:`texel_transfer`): every bilinear cell between
four texels gets a ``nodes`` x ``nodes`` Gauss-Legendre rule in (u, v)
(:func:`cell_nodes`: 3 at 256 x 128 and above, more on coarser maps) of
``f cos sin(theta)`` with the cell's four corner weights, one Dr.Jit kernel
per chunk of pixels (about half a million lanes: sub-samples x cells). After
that a map's image costs a float32 matrix product (tens of milliseconds at
256 x 128 for every prediction of the set, in batches), where the per-map
references spend about a second on the glossy quadrature.

Own accuracy. The pixels of :data:`CHECK_PIXELS` evenly strided pixels are
built again with ``2 nodes`` points per side (``T2``, stored with ``T``);
each image states :data:`ACCURACY_SAFETY` times the relative RMS difference
``T[pick] B - T2 B`` (float64), plus the relative RMS of the float32 product
against float64 at those pixels (its rounding). The smooth glossy and
diffuse lobes of the scoring spheres are resolved by the cells' Gauss
points (a GGX lobe of alpha 0.1 spans tens of them at 256 x 128); the
horizon's kink of the clamped cosine is what the check sees. A mirror
(a delta) has no transfer here: it is a lookup per sub-sample already.

Which maps: a run uses a transfer for a map size that has at least
:data:`MIN_MAPS` images to compute (truths and predictions, after the
protocol's resize; decided once from the files' headers, so every map of
that size in the run, truths included, goes through it, whatever the order
or the executor) and at most :data:`MAX_TEXELS` texels (the matrix is
4 x pixels x texels bytes a sphere: 295 MB at 256 x 128 and 64 x 64
pixels). Transfers are cached on disk next to the score references
(``$SHBENCH_CACHE_DIR/score/transfer``), keyed like them.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

NODES = 3  # Gauss-Legendre points per side of a bilinear cell, at least
MAX_SPACING = math.pi / 127 / NODES  # and at most this angle [rad] between them: 3 a cell side at 256 x 128
CHECK_PIXELS = 256  # pixels built again with twice the points per side for the stated accuracy
ACCURACY_SAFETY = 2.0
MIN_MAPS = 24  # a size with fewer images to compute is left to the per-map references
MAX_TEXELS = 1 << 17  # 512 x 256: 1.2 GB a sphere at 64 x 64 pixels
LANES = 1 << 19  # lanes (sub-samples x cells) per kernel launch
CACHE_FORMAT = 1


@dataclass(frozen=True, eq=False)
class TexelTransfer:
    """``matrix`` (P, H W) float32: pixel p's radiance per unit of texel t (RGB alike: grey BSDFs).

    ``pick`` (K,) int64 and ``fine`` (K, H W) float64: the check pixels and
    their rows at twice the Gauss points per side. ``method``: for reports.
    """

    matrix: np.ndarray
    pick: np.ndarray
    fine: np.ndarray
    height: int
    width: int
    method: str
    seconds: float = 0.0
    cache_hit: bool = False
    _coarse: np.ndarray | None = None

    def images(self, bitmaps) -> tuple[np.ndarray, np.ndarray]:
        """(pixels (N, P, 3) float64, stated accuracies (N,)) of N bitmaps (N, H, W, 3) of this size."""
        b = np.asarray(bitmaps, np.float32)
        n = b.shape[0]
        if b.shape[1:] != (self.height, self.width, 3):
            raise ValueError(f"bitmaps of shape {b.shape[1:]} for a transfer of {self.height} x {self.width}")
        columns = np.ascontiguousarray(b.reshape(n, -1, 3).transpose(1, 0, 2).reshape(-1, 3 * n))
        pixels = (self.matrix @ columns).reshape(-1, n, 3).transpose(1, 0, 2).astype(np.float64)
        b64 = columns.astype(np.float64)
        if self._coarse is None:  # the check pixels' rows in float64, once
            object.__setattr__(self, "_coarse", np.asarray(self.matrix[self.pick], np.float64))
        coarse = (self._coarse @ b64).reshape(-1, n, 3)
        fine = (self.fine @ b64).reshape(-1, n, 3)
        got = pixels[:, self.pick].transpose(1, 0, 2)
        accuracy = np.array([ACCURACY_SAFETY * (_rel_rmse(coarse[:, i], fine[:, i]) + _rel_rmse(got[:, i],
                                                                                                coarse[:, i]))
                             for i in range(n)])
        return pixels, accuracy


def _rel_rmse(a, b) -> float:
    scale = math.sqrt(float(np.mean(b * b)))
    return math.sqrt(float(np.mean((a - b) ** 2))) / scale if scale > 0 else 0.0


def supports(sphere) -> bool:
    """Whether ``sphere`` (a protocol Sphere) has a texel transfer: a smooth lobe (not a mirror)."""
    return sphere.kind in ("diffuse", "glossy")


def _cell_rule(height: int, width: int, nodes: int):
    """(directions (G, C, 3), weights (G, C), corners (G, 4)) of the cells' Gauss rule, world frame (identity).

    C = (H - 1) W cells, cell (j, i) between rows j, j + 1 and columns i, i + 1
    (periodic); its G = nodes^2 points at u = (i + 1/2 + a)/W, v = (j + b)/(H - 1),
    weight ``w_a w_b (2 pi / W) (pi / (H - 1)) sin(pi v)``; corners: the
    bilinear weights of texels (j, i), (j, i + 1), (j + 1, i), (j + 1, i + 1).
    """
    from ..conventions import uv_to_direction

    x, w = np.polynomial.legendre.leggauss(int(nodes))
    x, w = 0.5 * (x + 1.0), 0.5 * w
    jj, ii = np.meshgrid(np.arange(height - 1), np.arange(width), indexing="ij")
    directions, weights, corners = [], [], []
    for a in range(nodes):
        for b in range(nodes):
            u = np.mod((ii + 0.5 + x[a]) / width, 1.0).ravel()
            v = ((jj + x[b]) / (height - 1)).ravel()
            directions.append(uv_to_direction(u, v))
            weights.append(w[a] * w[b] * (2.0 * math.pi / width) * (math.pi / (height - 1)) * np.sin(math.pi * v))
            corners.append(((1 - x[a]) * (1 - x[b]), x[a] * (1 - x[b]), (1 - x[a]) * x[b], x[a] * x[b]))
    return np.stack(directions), np.stack(weights), np.array(corners)


def _rows(spec: dict, normals: np.ndarray, wo: np.ndarray, samples: int, height: int, width: int,
          nodes: int) -> np.ndarray:
    """(pixels, H W) float64 transfer rows of pixels whose ``samples`` sub-samples are consecutive in normals/wo."""
    import drjit as dr
    import mitsuba as mi

    from .. import backend

    backend.ensure_variant()
    m = backend.array_types()
    bsdf = mi.load_dict(spec)
    directions, weights, corners = _cell_rule(height, width, nodes)
    cells = directions.shape[1]
    n_pixels = normals.shape[0] // samples
    per = max(1, LANES // (cells * samples))  # pixels a launch
    lanes = per * samples * cells
    index = m.UInt32(np.repeat(np.arange(per * samples, dtype=np.uint32), cells))
    cell = m.UInt32(np.tile(np.arange(cells, dtype=np.uint32), per * samples))
    points = directions.shape[0]
    block = NODES * NODES  # points a kernel: one kernel shape for every block, map size and chunk
    table_d = m.Float(backend.aligned(directions.reshape(-1), np.float32))  # (point, cell, xyz)
    table_q = m.Float(backend.aligned(weights.reshape(-1), np.float32))  # (point, cell)
    table_c = m.Float(backend.aligned(corners.reshape(-1), np.float32))  # (point, corner)
    out = np.zeros((n_pixels, height, width), np.float64)
    ctx = mi.BSDFContext()
    for first in range(0, n_pixels, per):
        count = min(per, n_pixels - first)
        sl = slice(first * samples, (first + count) * samples)
        nn = np.zeros((per * samples, 3))
        ww = np.zeros((per * samples, 3))
        nn[:] = (0.0, 0.0, 1.0)
        ww[:] = (0.0, 0.0, 1.0)
        nn[:count * samples], ww[:count * samples] = normals[sl], wo[sl]
        n_dr = dr.gather(mi.Vector3f, mi.Vector3f(backend.aligned(nn.T, np.float32)), index)
        w_dr = dr.gather(mi.Vector3f, mi.Vector3f(backend.aligned(ww.T, np.float32)), index)
        frame = mi.Frame3f(n_dr)
        si = dr.zeros(mi.SurfaceInteraction3f, lanes)
        si.sh_frame = frame
        si.n = n_dr
        si.wi = frame.to_local(w_dr)
        acc = [dr.zeros(m.Float, lanes) for _ in range(4)]
        spread = dr.zeros(m.Float, lanes)
        for first_point in range(0, points, block):
            base = dr.opaque(m.UInt32, first_point)  # not a literal: one kernel for every block
            for k in range(block):
                point = dr.minimum(base + k, points - 1)
                valid = (base + k) < points
                at = point * cells + cell
                d = mi.Vector3f(*(dr.gather(m.Float, table_d, 3 * at + c) for c in range(3)))
                f = bsdf.eval(ctx, si, frame.to_local(d))
                spread = dr.maximum(spread, dr.maximum(dr.abs(f.y - f.x), dr.abs(f.z - f.x)))
                fq = dr.select(valid, f.x * dr.gather(m.Float, table_q, at), 0.0)
                for c in range(4):
                    acc[c] = dr.fma(fq, dr.gather(m.Float, table_c, 4 * point + c), acc[c])
            dr.eval(acc, spread)
        if float(np.max(np.asarray(dr.max(spread)))) > 1e-6:
            raise ValueError("texel transfers need a grey BSDF (the same f in every channel)")
        c4 = [np.asarray(a, np.float64).reshape(per, samples, height - 1, width).mean(axis=1)[:count] for a in acc]
        rows = out[first:first + count]
        rows[:, :-1] += c4[0]
        rows[:, :-1] += np.roll(c4[1], 1, axis=2)
        rows[:, 1:] += c4[2]
        rows[:, 1:] += np.roll(c4[3], 1, axis=2)
    return out.reshape(n_pixels, height * width)


def cell_nodes(height: int, width: int) -> int:
    """Gauss points per cell side: :data:`NODES`, more on coarse maps (spacing at most :data:`MAX_SPACING`).

    A coarse map's cell is wide against a glossy lobe (64 x 32: 5.8 degrees, half
    the width of a GGX lobe of alpha 0.1), and a strided check misses where its
    few points fall short (measured: 3 points a side there stated 6e-5 and were
    off by 7e-4); at the same spacing as 256 x 128 every size has about the same
    points per sub-sample (~3e5).
    """
    cell = max(math.pi / (int(height) - 1), 2.0 * math.pi / int(width))
    return max(NODES, math.ceil(cell / MAX_SPACING - 1e-9))


def build_transfer(setup, sphere, height: int, width: int, *, nodes: int | None = None) -> TexelTransfer:
    """The :class:`TexelTransfer` of ``sphere`` at the protocol setup ``setup`` for maps of ``height`` x ``width``.

    ``nodes``: Gauss points per cell side (default :func:`cell_nodes`).
    """
    t0 = time.perf_counter()
    nodes = cell_nodes(height, width) if nodes is None else int(nodes)
    spec = sphere.mitsuba_bsdf()
    s = setup.gbuffer.samples_per_pixel
    count = setup.gbuffer.n_covered
    matrix = _rows(spec, setup.normals, setup.wo, s, height, width, nodes).astype(np.float32)
    pick = np.unique(np.linspace(0, count - 1, min(count, CHECK_PIXELS)).astype(np.int64))
    sub = (pick[:, None] * s + np.arange(s)[None, :]).ravel()
    fine = _rows(spec, setup.normals[sub], setup.wo[sub], s, height, width, 2 * nodes)
    return TexelTransfer(matrix, pick, fine, height, width, f"texel-transfer/{spec['type']}/{width}x{height}/"
                         f"gauss{nodes}", time.perf_counter() - t0)


_TRANSFERS: dict = {}


def _directory() -> Path:
    root = os.environ.get("SHBENCH_CACHE_DIR")
    return (Path(root).expanduser() if root else Path.home() / ".cache" / "shbench") / "score" / "transfer"


def texel_transfer(setup, sphere, height: int, width: int) -> TexelTransfer:
    """:func:`build_transfer`, memoised in the process and cached on disk (``.npy`` files, float32 matrix)."""
    from ..render.cache import cache_key
    from .references import _jsonable, _source_hash, _versions

    spec = sphere.mitsuba_bsdf()
    inputs = {"what": "texel-transfer", "bsdf": _jsonable(spec), "height": int(height), "width": int(width),
              "nodes": cell_nodes(height, width), "check_pixels": CHECK_PIXELS, "setup": setup.fingerprint, **_versions(),
              "format": CACHE_FORMAT, "code": _source_hash(__import__(__name__, fromlist=["_"]))}
    key = cache_key(inputs)
    if key in _TRANSFERS:
        return _TRANSFERS[key]
    folder = _directory() / key[:2]
    header_path = folder / f"{key}.json"
    transfer = None
    if header_path.is_file():
        try:
            header = json.loads(header_path.read_text())
            matrix = np.load(folder / f"{key}.matrix.npy", mmap_mode="r")
            fine = np.load(folder / f"{key}.fine.npy")
            pick = np.load(folder / f"{key}.pick.npy")
            if matrix.shape == (setup.gbuffer.n_covered, height * width):
                transfer = TexelTransfer(np.asarray(matrix), pick, fine, int(height), int(width), header["method"],
                                         float(header["seconds"]), True)
        except (OSError, ValueError, KeyError):
            transfer = None
    if transfer is None:
        transfer = build_transfer(setup, sphere, int(height), int(width))
        _store(folder, key, transfer, inputs)
    while len(_TRANSFERS) >= 4:  # a few hundred MB each
        _TRANSFERS.pop(next(iter(_TRANSFERS)))
    _TRANSFERS[key] = transfer
    return transfer


def _store(folder: Path, key: str, transfer: TexelTransfer, inputs: dict) -> None:
    """Write the arrays, then the header (its presence marks a complete entry); a failed write is no error."""
    from ..io_utils import atomic_path

    try:
        folder.mkdir(parents=True, exist_ok=True)
        for name, array in (("matrix", transfer.matrix), ("fine", transfer.fine), ("pick", transfer.pick)):
            with atomic_path(folder / f"{key}.{name}.npy") as tmp:
                with open(tmp, "wb") as f:
                    np.save(f, array)
        with atomic_path(folder / f"{key}.json") as tmp:
            Path(tmp).write_text(json.dumps({"inputs": inputs, "method": transfer.method,
                                             "seconds": transfer.seconds}))
    except OSError:
        pass


def transfer_sizes(counts: dict) -> frozenset:
    """The map sizes (width, height) of ``counts`` {size: images} that get a transfer (:data:`MIN_MAPS`, :data:`MAX_TEXELS`)."""
    return frozenset(size for size, n in counts.items() if n >= MIN_MAPS and size[0] * size[1] <= MAX_TEXELS
                     and size[1] >= 2)
