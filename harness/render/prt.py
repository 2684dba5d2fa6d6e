"""Precomputed radiance transfer (Sloan, Kautz & Snyder 2002) per G-buffer sample.

For a diffuse surface point x (shading normal n, albedo rho) lit by distant
radiance L(w) = sum_i c_i Y_i(w), the outgoing radiance is linear in c:
``L_o(x) = sum_i T_i(x) c_i``. This module estimates the transfer vectors T
by Monte Carlo ray tracing in the very Mitsuba scene the ground truth renders,
so shading stays one dot product per pixel (:class:`~harness.render.transfer.Transfer`).

Shadowed transfer (``bounces = 0``)::

    T_i(x) = rho / pi  int Y_i(w) V(x, w) max(0, n . w) dw

Interreflected transfer (``bounces = B``, or -1 for unlimited): the shadowed
term plus the light that reaches x after B further diffuse bounces off the
scene itself (``T = T^0 + T^1 + ... + T^B``, Sloan 2002 section 5).

Estimator
---------
Directions are drawn from the cosine-weighted hemisphere about the shading
normal (``pdf = max(0, n . w) / pi``), so each ray of a path carries the
weight rho (f cos / pdf = rho for a Lambertian BSDF) and::

    T_i(x) ~ 1/R  sum_r  rho(x) rho(y_1) ... rho(y_k) Y_i(w_escape)

where a path x -> y_1 -> ... -> y_k leaves the scene towards the environment
in direction ``w_escape`` after k <= B bounces. This is Mitsuba's ``path``
integrator with an SH basis function as the emitter, so it is unbiased for
every B and matches the ground truth of ``max_depth = B + 2`` (2 = shadowed,
-1 = unlimited, where Russian roulette ends paths as Mitsuba does after
``RR_BOUNCES`` bounces). The transfer of a hit point y_1 is thereby
estimated by the same Monte Carlo -- ``INDIRECT_SPLIT`` stratified
continuation rays per first hit, one per later hit -- not read from a
per-vertex table (Sloan's own gather): a table interpolated over triangles
would bias the indirect light by the interpolation, and at the sweep's
resolutions it would need more rays (17k-33k mesh vertices) than the G-buffer
itself (~7k samples at 64^2 with 2 x 2 sub-samples). Checked: under a
band-limited (degree 4) environment, where SH truncation is no error, shadowed
and interreflected PRT at degree 4 equal Mitsuba's ``max_depth`` 2 and -1
renders to within their noise (z = -0.3 and -0.4 on torus-knot,
tests/test_prt.py).

Wavefronts are padded to power-of-two sizes: Mitsuba's LLVM ray-tracing
kernels compile per array size (a 0.1-0.3 s cache miss for every new size),
and hit records are kept as evaluated field arrays (gathering a whole lazy
``SurfaceInteraction3f`` re-traced and recompiled ~2 s per bounce).

Mitsuba's conventions are followed to the letter, so that PRT and the path
tracer differ only by SH truncation and noise:

* rays leave through ``si.spawn_ray`` (origin offset along the geometric
  normal, to the side the ray goes), so there is no self-intersection acne;
* the first direction of each path is stratified: a rank-1 (golden-ratio)
  lattice on [0, 1)^2 with a random Cranley-Patterson shift per sample, mapped
  by Mitsuba's concentric ``square_to_cosine_hemisphere``;
* the ``diffuse`` BSDF is one-sided: a point seen (by the camera or by a
  bounce) from below its shading normal reflects nothing;
* visibility of the shadowed transfer is Mitsuba's vectorised
  ``scene.ray_test``; interreflection uses ``scene.ray_intersect`` for the hit
  records (normal, albedo texture lookup ``eval_diffuse_reflectance``).

Noise. The R rays of a sample are two independent halves A and B of R/2 rays
each; ``Transfer.matrix = (A + B) / 2`` and ``Transfer.difference = (A - B) / 2``,
so the variance of a PRT-shaded pixel is measured for any lighting
(:meth:`Transfer.noise_variance`), as for the ground truth.

Determinism. Dr.Jit traces the rays lane by lane (no atomics, no Dr.Jit
reductions); the escapes are summed per sample by a scipy sparse product
(a sequential loop in CSR order) into float64 in chunk and bounce order, and
the random numbers come from numpy generators seeded per (seed, half, chunk):
the same bytes on any thread count (tests/test_determinism.py).

Transfers are cached on disk like ground-truth renders
(:class:`TransferCache`), keyed by every input that changes them.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .. import backend
from ..conventions import n_coefficients
from ..errors import InputValueError
from .cache import ArrayCache, cache_key
from .transfer import Transfer

PRT_FORMAT = 1  # bump whenever the estimator changes its numbers
TRANSFER_CACHE_ENV = "SHBENCH_CACHE_DIR"
DEFAULT_RAYS = 256
UNLIMITED = -1
# Unlimited bounces: Russian roulette from this many bounces on, survival
# probability min(max throughput, 0.95) (Mitsuba's path tracer: rr_depth 5 =
# 3 bounces after the camera vertex and the first direct-light segment).
RR_BOUNCES = 3
RR_MAX_SURVIVAL = 0.95
MAX_BOUNCES = 64  # hard stop of unlimited paths; roulette ends them long before (survival ~ albedo x hit rate per bounce)
# Paths traced per chunk: bounds memory (a few hundred MB at degree 8) whatever the image size.
LANES_PER_CHUNK = 1 << 17  # measured at 64^2, degree 8: 0.5 GB peak RSS, and no slower than 1 << 18 (0.8 GB)
# First interreflection bounce: each path splits into this many stratified continuations
# (measured on torus-knot / studio, 256 rays: PRT noise 4.2 % -> 3.3 % for +25 % time; 8: 3.1 %).
INDIRECT_SPLIT = 4
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def default_transfer_cache_dir() -> Path:
    """``$SHBENCH_CACHE_DIR/transfer`` if set, else ``~/.cache/shbench/transfer``."""
    env = os.environ.get(TRANSFER_CACHE_ENV)
    return (Path(env).expanduser() if env else Path.home() / ".cache" / "shbench") / "transfer"


@dataclass(frozen=True)
class PRTSettings:
    """How transfer vectors are estimated.

    Attributes
    ----------
    rays : int
        Rays (paths) per G-buffer sample, even (two independent halves);
        a pixel averages ``rays * subpixel^2`` of them. Default 256: at 64^2
        with 2 x 2 sub-samples the shadowed transfer's noise is below the
        ground truth's at 256 spp.
    seed : int
        Seed of the random numbers, in [0, 2^31).
    bounces : int
        0: shadowed transfer (direct light with visibility); B >= 1: B
        interreflection bounces; -1: unlimited (Russian roulette).
    variant : str
        Mitsuba variant or ``auto``.
    """

    rays: int = DEFAULT_RAYS
    seed: int = 0
    bounces: int = 0
    variant: str = "auto"

    def __post_init__(self):
        validate_prt_settings(self)

    @property
    def kind(self) -> str:
        return "shadowed" if self.bounces == 0 else "interreflected"

    @property
    def matching_max_depth(self) -> int:
        """The ``path`` integrator ``max_depth`` whose ground truth this transfer estimates."""
        return matching_max_depth(self.bounces)


def matching_max_depth(bounces: int) -> int:
    """``max_depth`` of the Mitsuba GT that a transfer with ``bounces`` estimates: B + 2, or -1."""
    return UNLIMITED if bounces == UNLIMITED else int(bounces) + 2


def _is_int(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, np.integer))


def validate_prt_settings(s: PRTSettings) -> None:
    """Raise :class:`InputValueError` naming the bad setting and the fix."""
    if not _is_int(s.rays) or s.rays < 2 or s.rays % 2:
        raise InputValueError(f"PRT rays must be an even integer >= 2 (two independent halves), got {s.rays!r}; "
                              "e.g. rays = 256")
    if not _is_int(s.seed) or not 0 <= s.seed < 2**31:
        raise InputValueError(f"PRT seed must be an integer in [0, 2^31), got {s.seed!r}")
    if not _is_int(s.bounces) or not (s.bounces == UNLIMITED or 0 <= s.bounces <= MAX_BOUNCES):
        raise InputValueError(f"PRT bounces must be -1 (unlimited), 0 (shadowed) or 1..{MAX_BOUNCES}, "
                              f"got {s.bounces!r}")
    from .groundtruth import VARIANTS

    if s.variant not in VARIANTS:
        raise InputValueError(f"variant must be one of {', '.join(VARIANTS)}, got {s.variant!r}")


# --------------------------------------------------------------------------- cache


class TransferCache(ArrayCache):
    """Content-addressed store of transfer matrices (``matrix``, ``difference``), like GT renders."""

    def __init__(self, directory=None):
        super().__init__(directory if directory is not None else default_transfer_cache_dir(), label="transfer",
                         format=PRT_FORMAT, dtypes={"matrix": np.float32, "difference": np.float32})


def transfer_inputs(assets, subpixel: int, degree: int, settings: PRTSettings, variant: str) -> dict:
    """JSON-able record of every input that changes a transfer matrix (labels left out)."""
    import drjit as dr
    import mitsuba as mi

    return {
        "format": PRT_FORMAT,
        "kind": settings.kind,
        "scene": assets.fingerprint(),  # geometry, albedo and camera (resolution) by content
        "subpixel": int(subpixel),
        "degree": int(degree),
        "rays": int(settings.rays),
        "seed": int(settings.seed),
        "bounces": int(settings.bounces),
        "russian_roulette": [RR_BOUNCES, RR_MAX_SURVIVAL] if settings.bounces == UNLIMITED else None,
        "lanes_per_chunk": LANES_PER_CHUNK,
        "indirect_split": INDIRECT_SPLIT if settings.bounces != 0 else None,
        "variant": variant,
        "mitsuba": mi.__version__,
        "drjit": dr.__version__,
    }


# --------------------------------------------------------------------------- estimator


def _camera_hits(scene, gbuffer):
    """The G-buffer's sub-sample hits as a Mitsuba SurfaceInteraction3f (width M S, pixel-major)."""
    import mitsuba as mi

    from .gbuffer import film_positions

    sensor = scene.sensors()[0]
    width, height = (int(x) for x in sensor.film().size())
    if (width, height) != (gbuffer.width, gbuffer.height):
        raise ValueError(f"G-buffer is {gbuffer.width}x{gbuffer.height} but the scene's film is {width}x{height}")
    s = gbuffer.samples_per_pixel
    pos = film_positions(width, height, gbuffer.subpixel).astype(np.float32).reshape(height * width, s, 2)
    pos = np.ascontiguousarray(pos[gbuffer.pixel_index].reshape(-1, 2).T)
    ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(pos), mi.Point2f(0.5, 0.5))
    si = scene.ray_intersect(ray)
    if not np.all(np.array(si.is_valid())):
        raise RuntimeError("the scene's camera rays miss pixels the G-buffer marks as covered; "
                           "was the G-buffer built from another scene?")
    return si


def _lattice(n: int) -> np.ndarray:
    """Rank-1 lattice (n, 2) in [0, 1)^2: ((j + 1/2) / n, frac(j phi^-1))."""
    j = np.arange(n, dtype=np.float64)
    return np.stack([(j + 0.5) / n, np.mod(j * GOLDEN, 1.0)], axis=-1)


MIN_WAVEFRONT = 1 << 10


def _wavefront_size(n: int) -> int:
    """Lanes a wavefront of n rays is padded to: a power of two >= MIN_WAVEFRONT.

    Mitsuba's ray-tracing kernels on the LLVM backend are compiled per array
    size (measured: every new size is a 0.1-0.3 s cache miss), so sizes come
    from a short fixed list and each kernel compiles once.
    """
    return max(MIN_WAVEFRONT, 1 << max(0, int(n) - 1).bit_length())


def _vertices(si, active):
    """The fields of surface interactions a path continues from, evaluated: (dict of Dr.Jit arrays, lit, albedo).

    ``lit``: a valid hit seen from above its shading normal (the one-sided
    ``diffuse`` BSDF reflects nothing otherwise); ``albedo``: the BSDF's own
    texture lookup, zero where not lit.
    """
    import drjit as dr
    import mitsuba as mi

    lit = active & si.is_valid() & (mi.Frame3f.cos_theta(si.wi) > 0)
    albedo = dr.select(lit, si.bsdf().eval_diffuse_reflectance(si, lit), 0.0)
    fields = {"p": si.p, "n": si.n, "s": si.sh_frame.s, "t": si.sh_frame.t, "ns": si.sh_frame.n}
    dr.eval(lit, albedo, *fields.values())
    return fields, lit, albedo


def _spawn_rays(fields, index: np.ndarray, u: np.ndarray):
    """Cosine-distributed rays from the vertices ``fields[index]``, directions by ``u`` (n, 2) in [0, 1)^2.

    Padded to :func:`_wavefront_size` lanes; returns (ray, direction, active).
    """
    import drjit as dr
    import mitsuba as mi

    n = index.shape[0]
    size = _wavefront_size(n)
    padded = backend.aligned_empty(size, np.uint32)  # aligned: see backend.aligned
    padded[:n], padded[n:] = index, 0
    uu = backend.aligned_empty((2, size), np.float32)
    uu[:, :n], uu[:, n:] = u.T, 0.0
    idx = mi.UInt32(padded)
    g = {k: dr.gather(type(v), v, idx) for k, v in fields.items()}
    si = dr.zeros(mi.SurfaceInteraction3f, size)
    si.p, si.n = g["p"], g["n"]
    si.sh_frame = mi.Frame3f(g["s"], g["t"], g["ns"])
    d = si.sh_frame.to_world(mi.warp.square_to_cosine_hemisphere(mi.Point2f(uu)))
    active = mi.Bool(backend.aligned(np.arange(size) < n, np.bool_))
    return si.spawn_ray(d), d, active  # spawn_ray: origin offset along the geometric normal, as Mitsuba's


def _escape_basis(d, esc: np.ndarray, degree: int) -> np.ndarray:
    """The SH basis (K, E) float32 at the evaluated directions ``d`` (Array3f) of the escaped lanes ``esc``.

    Only the escaped directions are compacted and evaluated, and each term is
    one contiguous row (no basis for the lanes that hit the scene or pad the
    wavefront, no transposed copy; the same float32 values as evaluating it on
    the whole wavefront).
    """
    import mitsuba as mi

    from ..sh.basis import sh_basis_dr
    from ..sh.evaluate import eval_wide

    compact = mi.Vector3f(*(mi.Float(np.take(c.numpy(), esc, out=backend.aligned_empty(esc.size, np.float32)))
                            for c in (d.x, d.y, d.z)))  # one copy each, straight into aligned memory
    terms = sh_basis_dr(compact, degree)
    eval_wide(*terms)  # K outputs a lane: whole-line stores (3-6x faster on AVX2, the same bits)
    return np.stack([t.numpy() for t in terms])


def _owner_sums(owner: np.ndarray, weight: np.ndarray, n: int):
    """Sparse (3 n, E) matrix: row ``c n + o`` holds the channel-c weights (E, 3) of the paths of sample o.

    ``owner`` (E,) must be non-decreasing (paths stay in their samples' order),
    so the matrix is built in CSR form directly (a COO build sorted 0.3 s per
    400k paths).
    """
    from scipy import sparse

    count = weight.shape[0]
    assert not np.any(owner[1:] < owner[:-1]), "paths out of their samples' order"
    indptr = np.zeros(3 * n + 1, np.int64)
    indptr[1:] = np.cumsum(np.tile(np.bincount(owner, minlength=n), 3))
    indices = np.tile(np.arange(count, dtype=np.int32), 3)
    return sparse.csr_matrix((np.ascontiguousarray(weight.T).ravel(), indices, indptr), shape=(3 * n, count))


def _trace_half(scene, camera, sample_ids: np.ndarray, rays: int, bounces: int, degree: int,
                rng_first, rng_paths, split: int) -> np.ndarray:
    """Transfer (n, K, 3) float32 of ``sample_ids`` from ``rays`` paths each.

    ``camera`` = (fields, lit, albedo) of the camera hits (:func:`_vertices`),
    the last two as numpy arrays. At the first interreflection bounce every
    path splits into ``split`` stratified continuations of weight 1/split.
    """
    import drjit as dr

    fields, lit0, albedo0 = camera
    n = sample_ids.shape[0]
    k_coeffs = n_coefficients(degree)
    # stratified first directions: one lattice, a random shift per sample (unbiased, decorrelated pixels)
    shift = rng_first.random((n, 1, 2))
    u = np.mod(_lattice(rays)[None] + shift, 1.0).reshape(-1, 2)
    owner = np.repeat(np.arange(n), rays)  # which sample of the chunk each path belongs to
    index = np.repeat(sample_ids, rays)
    keep = np.flatnonzero(lit0[index])
    index, owner, u, w = index[keep], owner[keep], u[keep], albedo0[index[keep]]
    out = np.zeros((3, n, k_coeffs), np.float64)
    bounce = 0
    while owner.size:
        ray, d, active = _spawn_rays(fields, index, u)
        if bounces == 0:
            escaped = active & ~scene.ray_test(ray, active)
        else:
            hit = scene.ray_intersect(ray, active)
            escaped = active & ~hit.is_valid()
            fields, lit, albedo = _vertices(hit, active)
        dr.eval(escaped, d)
        size = owner.size
        esc = np.flatnonzero(escaped.numpy()[:size])
        if esc.size:
            out += (_owner_sums(owner[esc], w[esc], n) @ _escape_basis(d, esc, degree).T).reshape(3, n, k_coeffs)
        if bounces == 0 or bounce == bounces or bounce >= MAX_BOUNCES:
            break
        bounce += 1
        w = w * np.array(albedo, dtype=np.float32).T[:size]
        go = np.array(lit, dtype=bool)[:size] & (w.max(axis=1) > 0)
        if bounces == UNLIMITED and bounce >= RR_BOUNCES:
            q = np.minimum(w.max(axis=1), RR_MAX_SURVIVAL)
            go &= rng_paths.random(size) < q
            w = w / np.where(go, q, 1.0)[:, None].astype(np.float32)
        keep = np.flatnonzero(go)
        index, owner, w = keep, owner[keep], w[keep]
        if bounce == 1 and split > 1:
            shift = rng_paths.random((keep.size, 1, 2))
            u = np.mod(_lattice(split)[None] + shift, 1.0).reshape(-1, 2)
            index, owner = np.repeat(index, split), np.repeat(owner, split)
            w = np.repeat(w, split, axis=0) / np.float32(split)
        else:
            u = rng_paths.random((keep.size, 2))
    return (out / rays).astype(np.float32).transpose(1, 2, 0)


def estimate_transfer(assets, gbuffer, degree: int, settings: PRTSettings, *, scene=None):
    """(matrix, difference) (3, M, K) float32 of ``gbuffer``'s pixels; uncached, see :func:`prt_transfer`."""
    backend.use_variant(settings.variant)
    k = n_coefficients(degree)
    m, s = gbuffer.n_covered, gbuffer.samples_per_pixel
    halves = np.zeros((2, m * s, k, 3), np.float32)
    if m:
        if scene is None:
            from ..scene.build import mitsuba_scene

            scene = mitsuba_scene(assets)
        fields, lit, albedo = _vertices(_camera_hits(scene, gbuffer), True)
        camera = (fields, np.array(lit, dtype=bool), np.array(albedo, dtype=np.float32).T)
        half_rays = settings.rays // 2
        per_chunk = max(1, LANES_PER_CHUNK // half_rays)
        for half in range(2):
            for chunk, start in enumerate(range(0, m * s, per_chunk)):
                ids = np.arange(start, min(start + per_chunk, m * s))
                rng_first = np.random.default_rng([settings.seed, half, chunk, 0])
                rng_paths = np.random.default_rng([settings.seed, half, chunk, 1])
                halves[half, ids] = _trace_half(scene, camera, ids, half_rays, settings.bounces, degree,
                                                rng_first, rng_paths, INDIRECT_SPLIT)
    per_pixel = halves.reshape(2, m, s, k, 3).mean(axis=2)  # box filter over the sub-samples
    matrix = np.ascontiguousarray(0.5 * (per_pixel[0] + per_pixel[1]).transpose(2, 0, 1), dtype=np.float32)
    difference = np.ascontiguousarray(0.5 * (per_pixel[0] - per_pixel[1]).transpose(2, 0, 1), dtype=np.float32)
    return matrix, difference


def prt_transfer(assets, gbuffer, degree: int, settings: PRTSettings | None = None, *,
                 cache: TransferCache | None | bool = None, scene=None) -> Transfer:
    """Shadowed or interreflected transfer of ``gbuffer``'s covered pixels, from the cache if there.

    Parameters
    ----------
    assets : harness.scene.SceneAssets
        The scene the G-buffer was built from (geometry, albedo, camera).
    gbuffer : harness.render.GBuffer
        ``build_gbuffer(assets, subpixel=s)``.
    degree : int
        SH degree L of the transfer vectors ((L+1)^2 coefficients); lower
        degrees shade with its leading columns.
    settings : PRTSettings
        ``bounces = 0`` shadowed, ``B`` or -1 interreflected.
    cache : TransferCache, None or False
        None: the default cache (:func:`default_transfer_cache_dir`); False: none.
    scene : mi.Scene, optional
        A loaded scene of ``assets`` (any emitter), to skip loading one.

    Returns
    -------
    Transfer
        ``kind`` "shadowed" or "interreflected", world frame, with
        ``difference`` for the noise estimate and ``provenance``.
    """
    settings = settings or PRTSettings()
    if not _is_int(degree) or degree < 0:
        raise InputValueError(f"degree must be an integer >= 0, got {degree!r}")
    start = time.perf_counter()
    variant = backend.use_variant(settings.variant)
    inputs = transfer_inputs(assets, gbuffer.subpixel, degree, settings, variant)
    key = cache_key(inputs)
    store = None if cache is False else (cache if isinstance(cache, TransferCache) else TransferCache())
    info = {"key": key, "settings": asdict(settings), "degree": int(degree), "variant": variant,
            "matching_max_depth": settings.matching_max_depth}
    if store is not None:
        found = store.load_arrays(key, ("matrix", "difference"))
        if found is not None and found[0]["matrix"].shape == (3, gbuffer.n_covered, n_coefficients(degree)):
            arrays, header = found
            info.update(cache_hit=True, compute_seconds=float(header.get("compute_seconds", 0.0)),
                        load_seconds=time.perf_counter() - start)
            return Transfer(arrays["matrix"], settings.kind, arrays["difference"], info)
    t0 = time.perf_counter()
    matrix, difference = estimate_transfer(assets, gbuffer, degree, settings, scene=scene)
    seconds = time.perf_counter() - t0
    if not (np.all(np.isfinite(matrix)) and np.all(np.isfinite(difference))):
        raise RuntimeError("the transfer estimate has non-finite values; the scene's geometry is invalid")
    if store is not None:
        store.store_arrays(key, {"matrix": matrix, "difference": difference},
                           {"inputs": inputs, "compute_seconds": seconds,
                            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    info.update(cache_hit=False, compute_seconds=seconds, load_seconds=time.perf_counter() - start)
    return Transfer(matrix, settings.kind, difference, info)


def shadowed_transfer(assets, gbuffer, degree: int, *, rays: int = DEFAULT_RAYS, seed: int = 0,
                      variant: str = "auto", cache=None, scene=None) -> Transfer:
    """T_i = rho/pi int Y_i V max(0, n.w) dw per pixel (visibility by ``scene.ray_test``); see :func:`prt_transfer`."""
    return prt_transfer(assets, gbuffer, degree, PRTSettings(rays=rays, seed=seed, bounces=0, variant=variant),
                        cache=cache, scene=scene)


def interreflected_transfer(assets, gbuffer, degree: int, *, rays: int = DEFAULT_RAYS, seed: int = 0,
                            bounces: int = UNLIMITED, variant: str = "auto", cache=None, scene=None) -> Transfer:
    """Shadowed transfer plus ``bounces`` diffuse interreflections (-1: unlimited); see :func:`prt_transfer`.

    ``bounces = B`` estimates the ground truth of ``max_depth = B + 2``; the
    default -1 that of ``max_depth = -1``.
    """
    if bounces == 0:
        raise InputValueError("interreflected transfer needs bounces >= 1 or -1 (unlimited); "
                              "bounces = 0 is shadowed_transfer")
    return prt_transfer(assets, gbuffer, degree, PRTSettings(rays=rays, seed=seed, bounces=bounces,
                                                             variant=variant), cache=cache, scene=scene)
