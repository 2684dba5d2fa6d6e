"""Monte Carlo SH projection (the seed paper's estimator) with four samplers.

c_i = (1/N) sum_j L(w_j) Y_i(w_j) / p(w_j); for uniform directions p = 1/(4 pi),
which is the seed's  c_i = 4 pi / N sum_j L(w_j) Y_i(w_j).

Samplers (all unbiased):

* ``uniform``    - i.i.d. uniform directions (the seed's);
* ``stratified`` - jittered m x m grid over (cos theta, phi), m = floor(sqrt N),
  the remaining N - m^2 samples i.i.d. uniform;
* ``sobol``      - Owen-scrambled Sobol' points (scipy), mapped to the sphere;
* ``importance`` - pdf proportional to the luminance of Mitsuba's bilinear
  radiance over each cell between samples (mixed with 10 % uniform so the pdf
  is positive everywhere and 1/p is bounded).

Random numbers come from numpy's PCG64 seeded with ``seed``; a sample's value
depends only on its index, so the first N samples of a run with N' > N are
the samples of a run with N (``uniform``, ``sobol``, ``importance``): one pass
over N_max yields every smaller N (``n_samples`` may be a list).

One Dr.Jit kernel does everything after the random numbers: the sphere
mapping (for ``uniform``, ``stratified``, ``sobol``, from the numpy unit-square
points, in float64 as numpy would), Mitsuba's bilinear radiance lookup, the
basis and the sums. Each kernel lane owns one segment of :data:`SEGMENT`
consecutive samples and loops over them (a symbolic loop), accumulating
L Y / p for every coefficient and channel in float32 (four samples summed in
registers, then added to the segment's sum: 64 additions a segment); numpy
then adds the per-segment sums in float64 in a fixed order. No atomics, no
per-sample Python work, and the result is bitwise reproducible whatever the
thread schedule.

Why it is built this way: the radiance lookup and the 243 loop-carried sums
(which spill to the stack) take most of the kernel's time. So each texel
corner is one packet gather of RGBA rather than three scalar gathers, a
sample's inputs are one packet gather ((u1, u2) as an Array2f64, or (x, y, z,
1/p) as an Array4f; the same values and sums), the rotation is read once
outside the loop, and the segment sums are float32 (a float64 sum is two
registers and twice the spill traffic), added in float64 in a fixed order.
Four samples are summed per iteration rather than one: one sample per
iteration puts 256 float32 additions in a segment instead of 64, and a
constant map's L00 error at 2.8e-6 instead of 2.4e-7. One output buffer
written by scatters would make Dr.Jit compile 243 kernels. The variants that
were measured and dropped, with their timings, are on the documentation's
performance page.

The kernel is split into work units of :data:`BLOCK_LANES` lanes
(:func:`_llvm_blocks`) and the uniform draw over threads
(:func:`_fill_uniform`).
"""

from __future__ import annotations

import contextlib
import functools
import math
import signal
import threading
import warnings
import weakref

import numpy as np

from .. import backend
from .. import conventions as cv
from ..envmap.environment import Environment
from ..errors import InputValueError

SAMPLERS = ("uniform", "stratified", "sobol", "importance")
NESTED_SAMPLERS = ("uniform", "sobol", "importance")
SEGMENT = 256  # samples per kernel lane (one partial sum each)
UNROLL = 4  # samples per loop iteration in the kernel
BLOCK_LANES = 64  # lanes (segments) per parallel work unit of the LLVM kernel (a power of two >= 64)
FROZEN_LIMIT = 256  # recorded kernel configurations kept (kind x degree x map size)
UNIFORM_MIX = 0.1
PARALLEL_RNG_MIN = 1 << 19  # doubles per thread below which the uniform draw stays on one thread (a fresh thread waited for a time slice on a loaded machine: 13 ms at 1e5 samples, load 5; the draw now runs on backend.run_parallel's kept workers)


def _sphere_from_unit_square(u1, u2):
    z = 1.0 - 2.0 * u1
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = 2.0 * np.pi * u2
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def _uniform(n, rng):
    u = rng.random((n, 2))
    return _sphere_from_unit_square(u[:, 0], u[:, 1]), np.full(n, 1.0 / (4.0 * np.pi))


def _stratified(n, rng):
    m = int(math.isqrt(n))
    jitter = rng.random((m * m, 2))
    i, j = np.divmod(np.arange(m * m), m)
    grid = np.stack([(i + jitter[:, 0]) / m, (j + jitter[:, 1]) / m], axis=-1)
    rest = rng.random((n - m * m, 2))
    u = np.concatenate([grid, rest]) if m * m < n else grid
    return _sphere_from_unit_square(u[:, 0], u[:, 1]), np.full(n, 1.0 / (4.0 * np.pi))


@contextlib.contextmanager
def _ctrl_c_held():
    """Hold a Ctrl-C (SIGINT) that arrives inside the block; deliver it, to the handler in force before, at its end.

    scipy's Sobol' engine loads its direction numbers once per process inside
    a Cython ``noexcept`` function (``_initialize_v``, scipy 1.17): a
    KeyboardInterrupt raised there is printed as ignored, the run goes on, and
    every point of the sequence is the same point. A sweep interrupted at that
    moment kept a Sobol' unit whose N = 100 and N = 1000 rows were both the
    estimate of one repeated sample (seen once in CI's Ctrl-C-and-resume
    test). Only the main thread runs Python's signal handlers, so elsewhere
    the block needs no holding.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(frame))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        if callable(previous):
            previous(signal.SIGINT, received[0])
        elif previous != signal.SIG_IGN:  # SIG_DFL, or a handler not installed from Python
            raise KeyboardInterrupt


def _sobol_points(n, rng) -> np.ndarray:
    """The first ``n`` points (n, 2) of an Owen-scrambled Sobol' sequence (scipy) scrambled by ``rng``."""
    from scipy.stats import qmc

    with _ctrl_c_held(), warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # balance properties need N = 2^k
        return qmc.Sobol(d=2, scramble=True, rng=rng).random(n)


def _sobol(n, rng):
    u = _sobol_points(n, rng)
    return _sphere_from_unit_square(u[:, 0], u[:, 1]), np.full(n, 1.0 / (4.0 * np.pi))


_CELL_TABLES: dict = {}  # envmap content hash -> _cell_distribution(env): the last few maps
CELL_TABLES_KEPT = 8


def _cell_distribution(env: Environment):
    """Cells between samples: probabilities, theta/phi bounds (local frame), and the probabilities' CDF.

    Computed once per map content (a 1024 x 512 map: ~50 ms of luminance, corner
    means and cumulative sum that every importance projection of a sweep's
    (sampler, seed) points repeated); the arrays are read-only.
    """
    key = env.content_hash()
    table = _CELL_TABLES.get(key)
    if table is None:
        table = _compute_cell_distribution(env)
        for array in table:
            if isinstance(array, np.ndarray):
                array.setflags(write=False)
        while len(_CELL_TABLES) >= CELL_TABLES_KEPT:
            _CELL_TABLES.pop(next(iter(_CELL_TABLES)))
        _CELL_TABLES[key] = table
    return table


def _compute_cell_distribution(env: Environment):
    lum = cv.rec709_luminance(env.bitmap.astype(np.float64))
    lum = np.maximum(lum, 0.0)
    corners = 0.25 * (lum[:-1] + lum[1:] + np.roll(lum[:-1], -1, 1) + np.roll(lum[1:], -1, 1))
    height, width = env.height, env.width
    delta = np.pi / (height - 1)
    theta0 = np.arange(height - 1) * delta
    solid = (np.cos(theta0) - np.cos(theta0 + delta))[:, None] * (2 * np.pi / width)
    weight = corners * solid
    total = weight.sum()
    if not np.isfinite(total) or total <= 0:
        weight = solid * np.ones((1, width))
        total = weight.sum()
    prob = weight.ravel() / total
    return prob, theta0, delta, solid, np.cumsum(prob)


def _importance(n, rng, env: Environment):
    prob, theta0, delta, solid, cdf = _cell_distribution(env)
    width = env.width
    u = rng.random((n, 4))
    use_uniform = u[:, 0] < UNIFORM_MIX
    cell = np.minimum(_search_sorted_keys(cdf, u[:, 1] * cdf[-1]), prob.size - 1)
    row, col = np.divmod(cell, width)
    cos_lo, cos_hi = np.cos(theta0[row]), np.cos(theta0[row] + delta)
    cos_t = cos_lo + (cos_hi - cos_lo) * u[:, 2]
    uu = (col + 0.5 + u[:, 3]) / width  # cell spans column centres col..col+1
    vv = np.arccos(np.clip(cos_t, -1, 1)) / np.pi
    local = cv.uv_to_direction(uu, vv)
    uniform_local = _sphere_from_unit_square(u[:, 2], u[:, 3])
    local = np.where(use_uniform[:, None], uniform_local, local)
    # pdf of the mixture at the chosen direction (either branch)
    uc, vc = cv.direction_to_uv(local)
    r = np.clip(np.floor(vc * (env.height - 1)).astype(np.int64), 0, env.height - 2)
    c = np.mod(np.floor(uc * width - 0.5).astype(np.int64), width)
    p_cells = prob.reshape(env.height - 1, width)[r, c] / solid[r, 0]
    pdf = UNIFORM_MIX / (4 * np.pi) + (1 - UNIFORM_MIX) * p_cells
    return local @ env.to_world.T, pdf


def _search_sorted_keys(cdf: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """``np.searchsorted(cdf, keys, side="right")``, the same indices, with the keys searched in sorted order:
    consecutive searches then reuse the cached part of the table (10^5 keys in 524k cells: 19 against 42 ms)."""
    order = np.argsort(keys)
    cells = np.empty(keys.shape, np.int64)
    cells[order] = np.searchsorted(cdf, keys[order], side="right")
    return cells


def sample_directions(env: Environment, sampler: str, n: int, seed: int):
    """World directions (n, 3) and their pdf (n,) [1/sr] for one sampler."""
    rng = np.random.default_rng(np.random.PCG64(seed))
    if sampler == "uniform":
        return _uniform(n, rng)
    if sampler == "stratified":
        return _stratified(n, rng)
    if sampler == "sobol":
        return _sobol(n, rng)
    if sampler == "importance":
        return _importance(n, rng, env)
    raise ValueError(f"unknown sampler {sampler!r}; choose one of {', '.join(SAMPLERS)}")


def _unit_square(sampler: str, n: int, rng):
    """Unit-square points (n, 2) float64 for the samplers that map them uniformly to the sphere.

    Draws exactly the random numbers :func:`sample_directions` draws, so both
    give the same samples.
    """
    if sampler == "uniform":
        out = backend.aligned_empty((n, 2), np.float64)
        _fill_uniform(rng, out)  # the same stream as rng.random((n, 2)), straight into aligned memory
        return out
    if sampler == "stratified":
        m = int(math.isqrt(n))
        jitter = rng.random((m * m, 2))
        i, j = np.divmod(np.arange(m * m), m)
        grid = np.stack([(i + jitter[:, 0]) / m, (j + jitter[:, 1]) / m], axis=-1)
        rest = rng.random((n - m * m, 2))
        return np.concatenate([grid, rest]) if m * m < n else grid
    if sampler == "sobol":
        return _sobol_points(n, rng)
    raise ValueError(f"sampler {sampler!r} does not map the unit square uniformly")


def _fill_uniform(rng, out: np.ndarray) -> None:
    """``rng.random(out=out)`` (C-contiguous float64), the stream split over Dr.Jit's thread count.

    Each double takes one 64-bit PCG64 output, so the part starting at
    element ``k`` is drawn by a copy of the generator advanced by ``k``
    (``PCG64.advance``): the same numbers as one sequential fill, whatever
    the thread count. numpy releases the GIL while filling. ``rng`` ends
    where the sequential fill would leave it.
    """
    import drjit as dr

    flat = out.reshape(-1)
    threads = max(1, min(dr.thread_count(), flat.size // PARALLEL_RNG_MIN))
    if threads == 1 or not isinstance(rng.bit_generator, np.random.PCG64):
        rng.random(out=flat)
        return
    bounds = [flat.size * t // threads for t in range(threads + 1)]
    generators = [rng]
    for t in range(1, threads):
        part = np.random.PCG64()
        part.state = rng.bit_generator.state
        part.advance(bounds[t])
        generators.append(np.random.Generator(part))
    backend.run_parallel(lambda t: generators[t].random(out=flat[bounds[t]:bounds[t + 1]]), range(threads), threads)
    rng.bit_generator.advance(flat.size - bounds[1])


_ENVIRONMENT_ARRAYS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _environment_arrays(m, env: Environment):
    """The bitmap (flat RGBA: RGB and a zero pad) and world-to-local rotation (row-major 3x3) as Dr.Jit Floats.

    Four floats per texel so that one corner's colour is one packet gather of
    an Array4f (16 bytes, one load per lane) instead of three scalar gathers.
    Kept per Environment (which is immutable) and back-end, so repeated
    projections of one map upload its bitmap once.
    """
    per_env = _ENVIRONMENT_ARRAYS.setdefault(env, {})
    if m.__name__ not in per_env:
        rgba = backend.aligned_empty((env.height * env.width, 4), np.float32)
        rgba[:, :3] = env.bitmap.reshape(-1, 3)
        rgba[:, 3] = 0.0
        data = m.Float(rgba.reshape(-1))
        rotation = m.Float(backend.aligned(env.to_world.T.ravel(), np.float32))  # world -> local
        per_env[m.__name__] = (data, rotation)
    return per_env[m.__name__]


def _rotation_rows(m, rotation):
    """The 3x3 world-to-local rotation as nine Dr.Jit Floats (gathered once, outside any loop)."""
    import drjit as dr

    return [[dr.gather(m.Float, rotation, 3 * r + c) for c in range(3)] for r in range(3)]


def _bilinear_lookup_dr(m, data, rt, height: int, width: int, direction):
    """Mitsuba's bilinear lookup: RGB (Array3f) at world ``direction``; ``rt`` from :func:`_rotation_rows`."""
    import drjit as dr

    d = [rt[r][0] * direction.x + rt[r][1] * direction.y + rt[r][2] * direction.z for r in range(3)]
    u = dr.atan2(d[0], -d[2]) * (1.0 / (2.0 * math.pi))
    u = u - dr.floor(u)
    v = dr.acos(dr.clip(d[1], -1.0, 1.0)) * (1.0 / math.pi)
    x = u * width - 0.5
    y = dr.clip(v * (height - 1), 0.0, height - 1.0)
    x0 = dr.floor(x)
    fx = x - x0
    i0 = m.Int32(x0)
    i0 = dr.select(i0 < 0, i0 + width, i0)
    i0 = dr.select(i0 >= width, i0 - width, i0)
    i1 = dr.select(i0 + 1 >= width, 0, i0 + 1)
    j0 = dr.minimum(m.Int32(dr.floor(y)), height - 2)
    fy = y - m.Float(j0)

    def at(j, i):
        return dr.gather(m.Array4f, data, m.UInt32(j * width + i))  # RGBA of one texel

    c00, c01, c10, c11 = at(j0, i0), at(j0, i1), at(j0 + 1, i0), at(j0 + 1, i1)
    out = []
    for ch in range(3):
        top = c00[ch] * (1 - fx) + c01[ch] * fx
        bottom = c10[ch] * (1 - fx) + c11[ch] * fx
        out.append(top * (1 - fy) + bottom * fy)
    return m.Array3f(*out)


def environment_lookup_dr(m, env: Environment, direction):
    """Mitsuba's bilinear envmap lookup in Dr.Jit: Array3f radiance at world directions.

    The bitmap and the world-to-local rotation go to the kernel as Dr.Jit
    arrays (not literals), so another map or rotation of the same size reuses
    the compiled kernel.
    """
    data, rotation = _environment_arrays(m, env)
    return _bilinear_lookup_dr(m, data, _rotation_rows(m, rotation), env.height, env.width, direction)


def _sphere_dr(m, u1, u2):
    """Uniform sphere direction (Array3f) from unit-square Float64 points, float64 math as numpy's."""
    import drjit as dr

    z = 1.0 - 2.0 * u1
    r = dr.sqrt(dr.maximum(0.0, 1.0 - z * z))
    sin_phi, cos_phi = dr.sincos((2.0 * math.pi) * u2)
    return m.Array3f(m.Float(r * cos_phi), m.Float(r * sin_phi), m.Float(z))


def _segment_kernel(kind: str, degree: int, height: int, width: int, unroll: int,
                    samples: tuple, k0, end, zero, data, rotation) -> list:
    """Per-segment float32 sums (K * 3 Float of width S) of L Y / p; pure Dr.Jit.

    ``kind`` is ``"sphere"`` (``samples`` = one Float64 of interleaved
    unit-square pairs u1, u2, mapped uniformly, p = 1/(4 pi)) or ``"directions"`` (``samples`` = one Float of
    interleaved x, y, z, 1/p). Lane s sums samples ``k0[s] .. end[s]``; ``zero`` (S,) starts the
    sums. Every array the kernel reads is an argument, so
    :func:`_frozen_segment_kernel` can replay it.
    """
    import drjit as dr

    from ..sh.basis import _basis_terms

    m = backend.array_types()
    rt = _rotation_rows(m, rotation)  # lane-invariant: read once, outside the loop
    # each sample is one packet gather (a pair of float64, four float32), never scalar gathers: on the
    # 2-core machine a scalar gather cost 6.8-19 ns a lane even from L1, a packet gather 0.7-2
    if kind == "sphere":
        (u,) = samples  # interleaved (u1, u2) pairs, as numpy draws them
        inv_pdf = 4.0 * math.pi

        def sample(k, active):
            pair = dr.gather(m.Array2f64, u, k, active)
            return _sphere_dr(m, pair[0], pair[1]), inv_pdf
    else:
        (packed,) = samples  # interleaved (x, y, z, 1/p)

        def sample(k, active):
            x, y, z, w = dr.gather(m.Array4f, packed, k, active)
            # inactive lanes get (0, 0, 1): a valid direction whose weight is then zeroed
            return m.Array3f(x, y, dr.select(active, z, 1.0)), w

    n_values = 3 * (degree + 1) ** 2

    def cond(index, acc):
        return index < end

    def body(index, acc):
        # ``unroll`` samples per iteration: their products are summed in float32
        # registers, then added once to the float32 segment accumulators (the
        # per-lane sums are float64 from the segment level up: numpy adds them).
        part = [None] * n_values
        one = m.Float(1.0)
        for g in range(unroll):
            sample_index = index + g
            valid = sample_index < end
            direction, weight = sample(sample_index, valid)
            radiance = _bilinear_lookup_dr(m, data, rt, height, width, direction)
            w = [dr.select(valid, radiance[ch] * weight, 0.0) for ch in range(3)]
            for i, y in _basis_terms(direction.x, direction.y, direction.z, degree, one):
                for ch in range(3):
                    j = i * 3 + ch
                    part[j] = y * w[ch] if g == 0 else dr.fma(y, w[ch], part[j])
        return index + unroll, [a + p for a, p in zip(acc, part)]

    _, acc = dr.while_loop((k0, [zero] * n_values), cond, body)
    return acc


@functools.lru_cache(maxsize=None)
def _frozen_segment_kernel():
    """:func:`_segment_kernel` under ``dr.freeze``: traced once per (kind, degree, map size).

    Tracing the kernel (thousands of operations at degree 8) costs more than
    running it below ~1e5 samples; a frozen function replays the recorded
    kernel. ``limit`` bounds the recordings kept (one per configuration).
    """
    import drjit as dr

    return dr.freeze(_segment_kernel, limit=FROZEN_LIMIT, warn_after=FROZEN_LIMIT)


def _segment_sums(env, degree, starts, ends, *, unit_square=None, directions=None, pdf=None):
    """Sums of L Y / p over consecutive sample segments (float32 in the kernel), as float64 (K * 3, S), row i * 3 + channel.

    Segment s holds samples ``starts[s] .. ends[s]`` (segments may overlap). Samples come either as unit-square points (n, 2) float64,
    mapped uniformly to the sphere in the kernel (p = 1/(4 pi)), or as world
    ``directions`` (n, 3) with their ``pdf`` (n,).
    """
    import drjit as dr

    m = backend.array_types()
    starts = np.asarray(starts, dtype=np.uint32)
    k0 = m.UInt32(backend.aligned(starts, np.uint32))
    end = m.UInt32(backend.aligned(np.asarray(ends, dtype=np.uint32), np.uint32))
    if unit_square is not None:
        u = np.asarray(unit_square, dtype=np.float64)
        kind = "sphere"
        samples = (m.Float64(backend.aligned(u, np.float64).reshape(-1)),)  # read in place
    else:
        kind = "directions"
        packed = backend.aligned_empty((len(pdf), 4), np.float32)
        packed[:, :3] = directions
        packed[:, 3] = 1.0 / np.asarray(pdf, dtype=np.float64)
        samples = (m.Float(packed.reshape(-1)),)
    data, rotation = _environment_arrays(m, env)
    zero = dr.opaque(m.Float, 0.0, len(starts))  # opaque: a literal's width would be recorded
    with _llvm_blocks(BLOCK_LANES):
        acc = _frozen_segment_kernel()(kind, degree, env.height, env.width, UNROLL,
                                       samples, k0, end, zero, data, rotation)
        dr.eval(acc)  # one kernel for all sums (a frozen function's outputs already are)
    return _pack_rows(m, acc)


def _llvm_block_size_functions():
    """drjit-core's ``jit_llvm_block_size`` / ``jit_llvm_set_block_size`` (:func:`harness.backend.drjit_core_function`),
    or None where they are missing: the kernel then runs with Dr.Jit's default work split, same results."""
    import ctypes

    get = backend.drjit_core_function("_Z19jit_llvm_block_sizev", ctypes.c_uint32, ())
    put = backend.drjit_core_function("_Z23jit_llvm_set_block_sizej", None, (ctypes.c_uint32,))
    return None if get is None or put is None else (get, put)


@contextlib.contextmanager
def _llvm_blocks(lanes: int):
    """Launch LLVM kernels in work units of ``lanes`` lanes (a power of two >= 64) inside the block.

    The MC kernel has one lane per segment: 391 lanes at 1e5 samples, 3907 at
    1e6. Dr.Jit's default (16384 lanes per work unit, fewer than that: one
    unit per thread) gives each thread one half, so a thread that the OS
    deschedules (a shared machine) holds up the whole kernel; units of a few
    SIMD packets are shared out as threads free up. Lanes are independent and
    each sums its own segment in a fixed order: the results do not depend on
    the split.
    """
    functions = _llvm_block_size_functions() if backend.array_types().__name__.startswith("drjit.llvm") else None
    if functions is None:
        yield
        return
    get, put = functions
    before = get()
    put(lanes)
    try:
        yield
    finally:
        put(before)


def _pack_rows(m, rows) -> np.ndarray:
    """(R, S) numpy array from R evaluated Dr.Jit arrays of width S.

    ``.numpy()`` views each (about 3 us); scattering them into one Dr.Jit
    buffer would launch a kernel per row, ``np.asarray`` costs ~20 us per row.
    """
    out = np.empty((len(rows), len(rows[0])), dtype=np.float64)
    for j, row in enumerate(rows):
        out[j] = row.numpy()
    return out


def _sums_for(env, degree, sampler, n, seed, starts, ends):
    rng = np.random.default_rng(np.random.PCG64(seed))
    if sampler == "importance":
        d, p = _importance(n, rng, env)
        return _segment_sums(env, degree, starts, ends, directions=d, pdf=p)
    return _segment_sums(env, degree, starts, ends, unit_square=_unit_square(sampler, n, rng))


def _grid_segments(n: int):
    """Starts and ends of the :data:`SEGMENT`-sample segments of a run of ``n`` samples (the last may be short)."""
    starts = np.arange(0, n, SEGMENT)
    return starts, np.minimum(starts + SEGMENT, n)


def _check_memory(degree: int, n: int) -> None:
    """Refuse, in one line, a projection whose per-segment sums would not fit in half the machine's memory.

    The kernel keeps 3 (L+1)^2 float32 sums per :data:`SEGMENT` samples (read back as float64), beside
    the samples' 16-32 bytes: degree 64 with 1e8 samples would need 37 GiB of sums.
    """
    import os

    segments = -(-n // SEGMENT) + 8
    need = 12.0 * 3 * (degree + 1) ** 2 * segments + 32.0 * n
    try:
        memory = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return
    if need > 0.5 * memory:
        raise InputValueError(f"MC projection to degree {degree} with {n:,} samples needs about "
                              f"{need / 2**30:.1f} GiB (3 (L+1)^2 sums per {SEGMENT} samples), more than half of "
                              f"this machine's {memory / 2**30:.0f} GiB; use fewer samples or a lower degree")


def project_mc(env: Environment, degree: int, sampler: str, n_samples, seed: int) -> dict[int, np.ndarray]:
    """MC coefficients {N: ((L+1)^2, 3)} for every N in ``n_samples``.

    Nested samplers share one pass over max(N); ``stratified`` runs each N
    separately (a prefix of a jittered grid is not stratified). A run of N
    sums the segments of :func:`_grid_segments` (float32 within a segment,
    float64 over segments); a shared pass gives each smaller N that is not a
    multiple of :data:`SEGMENT` one extra lane for its short last segment, so
    every N gets the same float32 segment sums as a run of N alone.
    """
    counts = sorted({int(n) for n in np.atleast_1d(n_samples)})
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputValueError(f"MC seed must be an integer >= 0 (numpy's PCG64 seed), got {seed!r}")
    if sampler not in SAMPLERS:
        raise ValueError(f"unknown sampler {sampler!r}; choose one of {', '.join(SAMPLERS)}")
    _check_memory(degree, counts[-1])
    shape = ((degree + 1) ** 2, 3)
    if sampler not in NESTED_SAMPLERS:
        out = {}
        for n in counts:
            sums = _sums_for(env, degree, sampler, n, seed, *_grid_segments(n))
            out[n] = sums.sum(axis=1).reshape(shape) / n
        return out
    n_max = counts[-1]
    starts, ends = _grid_segments(n_max)
    short = [n for n in counts[:-1] if n % SEGMENT]  # their last segments: extra lanes after the grid
    grid = len(starts)
    starts = np.concatenate([starts, [n - n % SEGMENT for n in short]]).astype(np.int64)
    ends = np.concatenate([ends, short]).astype(np.int64)
    sums = _sums_for(env, degree, sampler, n_max, seed, starts, ends)
    # running total over whole grid segments, in segment order, read off at each count
    out, total, done = {}, np.zeros(sums.shape[0]), 0
    for n in counts:
        whole = grid if n == n_max else n // SEGMENT
        total = total + sums[:, done:whole].sum(axis=1)
        done = whole
        value = total + sums[:, grid + short.index(n)] if n in short else total
        out[n] = value.reshape(shape) / n
    return out
