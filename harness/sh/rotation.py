"""Rotation of SH coefficient vectors, any degree (0..256 and beyond), without a full-basis projection.

For an orthogonal 3x3 matrix Q (rotation or reflection) each band transforms
by a (2l+1)^2 matrix A^l(Q) with ``Y_l(Q x) = A^l(Q) Y_l(x)`` (rows and
columns m = -l..l, the basis of :mod:`harness.conventions`: real, orthonormal,
no Condon-Shortley phase, polar axis +Z). The map is a representation,
``A^l(Q1 Q2) = A^l(Q1) A^l(Q2)``, and every A^l is orthogonal.

How A^l is built
----------------
A rotation is factored into z rotations and one fixed matrix per band
(Pinchon and Hoggan's form; D. Pinchon, P. E. Hoggan, "Rotation matrices for
real spherical harmonics: general rotations of atomic orbitals in space-fixed
axes", J. Phys. A 40 (2007) 1597-1610):

    Q = Rz(alpha) Ry(beta) Rz(gamma),   Ry(beta) = Rz(90) Ry(90) Rz(beta) Ry(-90) Rz(-90)
    A^l(Q) = Z_l(alpha + 90) J_l Z_l(beta) J_l^T Z_l(gamma - 90)

with ``J_l = A^l(Ry(90 deg))`` and ``Z_l(a)`` the z rotation, which in a real
basis only mixes m with -m: ``(Z v)_m = cos(|m| a) v_m - sgn(m) sin(|m| a) v_-m``.
The Euler angles come from well-conditioned combinations of Q's entries
(:func:`_euler_zyz`), so there is no gimbal case.

``J_l`` does not depend on the rotation; it is built once per degree (and
kept) from the Wigner d-matrix ``d^l(pi/2)`` by Risbo's recurrence
(T. Risbo, "Fourier transform summation of Legendre series and D-functions",
J. Geodesy 70 (1996) 383-396): two half-integer steps per degree, each a
combination of four shifted copies of the previous matrix with weights
``sqrt(j - i) sqrt(j - k) / j`` and the like, all at most 1 - the same
recurrence HEALPix and ducc0 use for rotating alm to degrees in the
thousands. ``d`` is in the Condon-Shortley complex basis; our basis differs
from it by ``(-1)^m`` for m > 0 and by the complex-to-real map, under which a
y rotation keeps the cos (m >= 0) and sin (m < 0) parts apart:
``J_mn = w_m w_n (d_mn + d_m,-n + d_-m,n + d_-m,-n) / 2`` for m, n >= 0
(w_0 = 1/sqrt 2, else 1) and ``(d_mn - d_m,-n - d_-m,n + d_-m,-n) / 2`` on
the sin block (d with the sign change applied).

Why not Ivanic-Ruedenberg's recurrence (J. Phys. Chem. 100 (1996) 6342, with
the 1998 corrections), which builds A^l from A^1 and A^{l-1} directly: it is
unstable in float64. Measured with the 1998 formulas: ``|A A^T - I|`` reaches
3e-12 at l = 64, 7e-7 at l = 128 and 4e-4 at l = 160 for a generic rotation
(about x1.2 per band), and at l = 256 the matrices are garbage; the
factorisation above stays orthogonal to ~1e-14 at l = 256 (the tests check
1e-12).

Reflections (det Q = -1) go through the rotation -Q: harmonics of degree l
are homogeneous polynomials, ``Y_l(-x) = (-1)^l Y_l(x)``, so
``A^l(Q) = (-1)^l A^l(-Q)`` exactly.

Cost: applying a rotation to coefficients ((L+1)^2, C) is two products
with J per band (one when the Euler beta is exactly 90 deg, as for the
quadrature's map-frame change with the identity ``to_world``; its z rotations, at multiples of 90 deg,
are then signed permutations composed into the J parts' indices), each on the quarter of its entries that are not zero
(:func:`_compact`: four dense (l/2)^2 parts), O(L^3 C) (:func:`rotate_coefficients`, and the
quadrature's fixed frame change); forming the blocks (:func:`band_matrices`)
one (2l+1)^3 product per band, O(L^4). Building ``J`` up to degree L is
O(L^3) once (Risbo's steps in reused buffers: bit-identical to fresh temporaries and 3-4x
faster to degree 256); it is kept compact (8 (1/3) L^3 bytes: 6 MB at L = 128, 45 MB at 256).

If a lighting function f has coefficients c, the rotated lighting
``f_R(w) = f(R^-1 w)`` has coefficients ``rotate_coefficients(c, R)``: the
environment rotated by an emitter ``to_world`` R. Because the transfer of
diffuse PRT lives in the world frame, rotating the lighting is this one
block-diagonal product on the coefficients; the transfer is never recomputed
(``Transfer.shade(c, rotation=R)``). ``rotation_matrix`` is the one of
:mod:`harness.conventions`.
"""

from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass

import numpy as np

from ..backend import run_parallel, worker_threads
from ..conventions import degree_of, n_coefficients, rotation_matrix

__all__ = ["SHRotation", "apply_band_matrices", "band_matrices", "full_matrix", "rotate_coefficients",
           "rotation_matrix"]

_J_BLOCKS: list[tuple] = [((slice(0, 1), slice(0, 1), np.ones((1, 1))),)]  # compact J_0, J_1, ..., grown on demand
_J_STATE = {"d": np.ones((1, 1)), "degree": 0}  # Risbo's d^l(pi/2) for the last degree built
_J_LOCK = threading.Lock()


def _risbo_half_step_halfpi(d: np.ndarray, j: int, workspace=None, out=None) -> np.ndarray:
    """d^{j/2}(pi/2) (j+1, j+1) from d^{(j-1)/2}(pi/2) (j, j); index i = m + j/2 (rows and columns).

    Risbo's step couples one spin 1/2 (``cos(beta/2) = sin(beta/2) = 1/sqrt 2``):
    ``out[i, k] = (1/j) sum_{r, q in {0, 1}} c_rq w_r(i) w_q(k) d[i - r, k - q]`` with
    ``w_0(i) = sqrt(j - i)``, ``w_1(i) = sqrt(i)``, ``c = [[c, s], [-s, c]]``;
    done as one pass over rows, then one over columns. ``workspace``: three flat
    float64 buffers of at least (j+1) j entries, reused across steps (fresh
    temporaries at every step cost more in page faults than the arithmetic: 3.5x
    slower to degree 256); ``out``: a flat buffer of (j+1)^2 for the result.
    """
    if workspace is None:
        workspace = [np.empty((j + 1) * j) for _ in range(3)]
    root = np.sqrt(np.arange(j + 1, dtype=np.float64))
    down = root[::-1][:-1]  # sqrt(j - i), i = 0..j-1
    up = root[1:]  # sqrt(i + 1)
    u0, u1, v0 = (buffer[: (j + 1) * j].reshape(j + 1, j) for buffer in workspace)
    np.multiply(d, down[:, None], out=u0[:-1])  # row i: sqrt(j - i) d[i]
    u0[-1] = 0.0
    np.multiply(d, up[:, None], out=u1[1:])  # row i: sqrt(i) d[i - 1]
    u1[0] = 0.0
    np.subtract(u0, u1, out=v0)  # column shift 0: c d[i] - s d[i-1] (with c = s, folded into the scale)
    v1 = np.add(u0, u1, out=u0)  # column shift 1: s d[i] + c d[i-1]
    scale = math.sqrt(0.5) / j
    result = np.empty((j + 1, j + 1)) if out is None else out[: (j + 1) ** 2].reshape(j + 1, j + 1)
    np.multiply(v0, down * scale, out=result[:, :-1])
    result[:, -1] = 0.0
    np.multiply(v1, up * scale, out=u1)
    result[:, 1:] += u1
    return result


def _real_y_block(d: np.ndarray, l: int) -> np.ndarray:
    """Our real-basis matrix of a y rotation (2l+1, 2l+1) from its Wigner d^l (Condon-Shortley, i = m + l)."""
    m = np.arange(-l, l + 1)
    sign = np.where((m > 0) & (m % 2 == 1), -1.0, 1.0)  # (-1)^m for m > 0: no Condon-Shortley phase
    dt = d * sign[:, None] * sign[None, :]
    plus = dt + dt[:, ::-1]  # d_mn + d_m,-n
    minus = dt - dt[:, ::-1]
    cos_block = (plus + plus[::-1, :])[l:, l:]  # m, n >= 0
    sin_block = (minus - minus[::-1, :])[l:, l:]  # m, n >= 0 (sin block at -m, -n; row/col 0 unused)
    w = np.ones(l + 1)
    w[0] = math.sqrt(0.5)
    out = np.zeros((2 * l + 1, 2 * l + 1))
    out[l:, l:] = 0.5 * cos_block * w[:, None] * w[None, :]
    out[:l, :l] = 0.5 * sin_block[1:, 1:][::-1, ::-1]  # rows/cols -l..-1 <- m = l..1
    return out


def _compact(block: np.ndarray, l: int) -> tuple:
    """J_l as its four dense parts ``(rows, cols, J[rows, cols])`` (slices of the band); every other entry is 0.

    A y rotation keeps the sin (m < 0) and cos (m >= 0) parts apart, and
    ``d^l_mn(pi/2)`` has the parity ``d_m,-n = (-1)^(l+m) d_mn``, so in the cos
    block only entries with m + n + l even survive and in the sin block only
    m + n + l odd: a quarter of the (2l+1)^2 entries, in four strided blocks.
    """
    parts = []
    for q in (0, 1):  # sin block: local rows a = m + l (m = -l..-1) with a = q (mod 2)
        rows, cols = slice(q, l, 2), slice((q + l + 1) % 2, l, 2)
        parts.append((rows, cols, block[rows, cols]))
    for p in (0, 1):  # cos block: m = p (mod 2)
        rows, cols = slice(l + p, 2 * l + 1, 2), slice(l + (p + l) % 2, 2 * l + 1, 2)
        parts.append((rows, cols, block[rows, cols]))
    return _frozen(parts)


def _frozen(parts) -> tuple:
    """The non-empty (rows, cols, matrix) parts, each matrix contiguous and read-only."""
    out = []
    for rows, cols, matrix in parts:
        if matrix.size:
            matrix = np.ascontiguousarray(matrix)
            matrix.setflags(write=False)
            out.append((rows, cols, matrix))
    return tuple(out)


def _real_y_parts(d: np.ndarray, l: int) -> tuple:
    """:func:`_compact` parts of J_l straight from d^l(pi/2) (as ``_compact(_real_y_block(d, l), l)``, without the dense block).

    On the entries that survive the parity, the four terms of
    :func:`_real_y_block` are equal: ``J = 2 w_m w_n dt_mn`` on the cos block
    (m, n >= 0) and ``2 dt_|m||n|`` on the sin block, ``dt`` being d with
    the Condon-Shortley sign (-1)^m (m > 0) removed.
    """
    index = np.arange(2 * l + 1) - l  # m at each local index of d
    sign = np.where((index > 0) & (index % 2 == 1), -1.0, 1.0)
    w = np.where(index == 0, math.sqrt(0.5), 1.0)
    out = []
    for q in (0, 1):  # sin block rows a = q (mod 2) <-> |m| = l - a, read from d at 2l - a
        rows, cols = slice(q, l, 2), slice((q + l + 1) % 2, l, 2)
        src_rows = slice(2 * l - q, l, -2)  # 2l - a for a in rows (a strided view, no fancy index)
        src_cols = slice(2 * l - cols.start, l, -2)
        out.append((rows, cols, 2.0 * (d[src_rows, src_cols] * sign[src_rows, None]) * sign[None, src_cols]))
    for p in (0, 1):
        rows, cols = slice(l + p, 2 * l + 1, 2), slice(l + (p + l) % 2, 2 * l + 1, 2)
        scale_r, scale_c = 2.0 * sign[rows] * w[rows], sign[cols] * w[cols]
        out.append((rows, cols, (d[rows, cols] * scale_r[:, None]) * scale_c[None, :]))
    return _frozen(out)


def _dense(parts: tuple, l: int) -> np.ndarray:
    """The (2l+1, 2l+1) matrix of :func:`_compact` parts."""
    out = np.zeros((2 * l + 1, 2 * l + 1))
    for rows, cols, matrix in parts:
        out[rows, cols] = matrix
    return out


def _j_compact(degree: int) -> list[tuple]:
    """[J_0, ..., J_degree] in compact form (:func:`_compact`): J_l = A^l(Ry(90 deg)), by Risbo's recurrence, kept."""
    if degree >= len(_J_BLOCKS):
        with _J_LOCK:
            d, done = _J_STATE["d"], _J_STATE["degree"]
            size = (2 * degree + 1) ** 2
            workspace = [np.empty(size) for _ in range(3)]
            half, full = np.empty(size), [np.empty(size), np.empty(size)]  # results, ping-pong
            while done < degree:
                d = _risbo_half_step_halfpi(_risbo_half_step_halfpi(d, 2 * done + 1, workspace, half),
                                            2 * done + 2, workspace, full[done % 2])
                done += 1
                if done >= len(_J_BLOCKS):
                    _J_BLOCKS.append(_real_y_parts(d, done))
            _J_STATE.update(d=d.copy(), degree=done)
    return _J_BLOCKS[: degree + 1]


# From this degree on the J product's parts are shared among the worker threads: below it one thread
# is faster (the thread hand-off costs more than the split saves; measured on the performance page).
J_PARALLEL_MIN_DEGREE = 112
J_BATCH_STEP = 8  # parts are padded to a multiple of this size, so that all of a size run as one batched product


@functools.lru_cache(maxsize=4)
def _j_batches(degree: int) -> tuple:
    """The compact J parts of bands 0..degree, batched by padded size: ((stack, rows, cols), ...).

    ``stack`` (n, S, S) holds n parts zero-padded to S (a multiple of
    :data:`J_BATCH_STEP`); ``rows`` / ``cols`` (n, S) their flat row and column
    indices into a ((L+1)^2 + 1)-row array, padding pointing at the last row
    (kept zero on input, discarded on output). A band's parts partition its
    rows and its columns, so one batch product per size replaces four small
    products per band: measured on this 2-core machine at L128, 5.0 ms against
    8.6 ms, and 0.37 against 1.49 ms at L32, for 1.2x the parts' memory.
    """
    size = n_coefficients(degree)
    by_size = {}
    for l, parts in enumerate(_j_compact(degree)):
        local = np.arange(2 * l + 1) + l * l
        for rows, cols, matrix in parts:
            padded = -(-max(matrix.shape) // J_BATCH_STEP) * J_BATCH_STEP
            by_size.setdefault(padded, []).append((local[rows], local[cols], matrix))
    batches = []
    for padded, parts in sorted(by_size.items()):
        stack = np.zeros((len(parts), padded, padded))
        rows, cols = np.full((len(parts), padded), size), np.full((len(parts), padded), size)
        for i, (r, c, matrix) in enumerate(parts):
            stack[i, :len(r), :len(c)] = matrix
            rows[i, :len(r)], cols[i, :len(c)] = r, c
        for array in (stack, rows, cols):
            array.setflags(write=False)
        batches.append((stack, rows, cols))
    return tuple(batches)


@functools.lru_cache(maxsize=8)
def _quarter_turn(degree: int, turns: int) -> tuple[np.ndarray, np.ndarray]:
    """Z(turns x 90 deg) as a signed permutation over the flat index: ``(Z v)_i = sign_i v[source_i]``.

    At a multiple of 90 deg, ``cos(|m| a)`` and ``sin(|m| a)`` are exactly 0 or +-1 (from ``|m| turns``
    mod 4 in integers), so each entry takes one entry, (l, m) or (l, -m), with a sign: the exact z
    rotation, where :func:`_z_all` with float64 ``cos(pi/2) = 6e-17`` adds a 6e-17 share of the other.
    """
    m, mirror = _flat_lm(degree)
    r = (np.abs(m) * turns) % 4
    cos, sin = np.array([1.0, 0.0, -1.0, 0.0])[r], np.sign(m) * np.array([0.0, 1.0, 0.0, -1.0])[r]
    source = np.where(cos != 0.0, np.arange(m.size), mirror)
    sign = np.where(cos != 0.0, cos, -sin)
    for array in (source, sign):
        array.setflags(write=False)
    return source, sign


def _quarter_turns(angle: float) -> int | None:
    """k in 0..3 if ``angle`` is k x 90 deg as float64 arithmetic gives it (``k * (pi / 2)``), else None."""
    for k in range(-4, 8):
        if angle == k * (0.5 * math.pi):
            return k % 4
    return None


@functools.lru_cache(maxsize=8)
def _j_batches_between(degree: int, turns_in: int, turns_out: int, channels: int, reflection: bool) -> tuple:
    """:func:`_j_batches` with the signed permutations of Z(turns_in x 90) before J and Z(turns_out x 90) after
    composed into the parts' index arrays; returns ``(batches, in_sign, out_sign)``, signs (K, channels).

    ``Z_out J Z_in x``: the parts read ``x * in_sign`` at ``source_in[cols]`` (``in_sign[source_in] =
    sign_in``) and write to ``source_out^-1[rows]``, then the result is scaled by ``out_sign = sign_out``
    (times the odd bands' -1 of a ``reflection``). The signs have the data's full shape: a (K, 1)
    broadcast runs numpy's inner loop over only ``channels`` values (:func:`_odd_band_signs`).
    """
    size = n_coefficients(degree)
    source_in, sign_in = _quarter_turn(degree, turns_in)
    source_out, sign_out = _quarter_turn(degree, turns_out)
    in_sign = np.empty(size)
    in_sign[source_in] = sign_in
    into = np.empty(size + 1, dtype=np.int64)  # J's row r -> the position it lands at after Z_out
    into[source_out] = np.arange(size)
    into[size] = size
    read = np.append(source_in, size)  # J's column c <- x at read[c]; the padding row stays padding
    batches = []
    for stack, rows, cols in _j_batches(degree):
        rows, cols = into[rows], read[cols]
        for array in (rows, cols):
            array.setflags(write=False)
        batches.append((stack, rows, cols))
    out_sign = sign_out * _odd_band_signs(degree)[:, 0] if reflection else sign_out
    in_sign, out_sign = (np.repeat(sign[:, None], channels, axis=1) for sign in (in_sign, out_sign))
    for array in (in_sign, out_sign):
        array.setflags(write=False)
    return tuple(batches), in_sign, out_sign


def _j_product(x: np.ndarray, degree: int, transpose: bool = False, batches=None) -> np.ndarray:
    """J x (or J^T x) on every band of x ((L+1)^2, C), by :func:`_j_batches` (or ``batches`` of the same form)."""
    size, channels = x.shape
    padded = np.empty((size + 1, channels))
    padded[:size] = x
    padded[size] = 0.0
    out = np.empty((size + 1, channels))
    # rows moved as whole records (one void item of C float64): np.take / np.put on those is 3x faster than
    # fancy indexing of (n, S) rows (measured at L128, C = 3: gathers 0.25 -> 0.08 ms, scatters 0.27 -> 0.09)
    records = np.dtype((np.void, 8 * channels))
    out_records = out.view(records).reshape(-1)
    batches = _j_batches(degree) if batches is None else batches
    threads = worker_threads() if degree >= J_PARALLEL_MIN_DEGREE else 1

    def part_of(share: int) -> None:  # every batch's parts share::threads; the parts write disjoint rows
        for stack, rows, cols in batches:
            stack, rows, cols = stack[share::threads], rows[share::threads], cols[share::threads]
            if transpose:
                stack, rows, cols = stack.transpose(0, 2, 1), cols, rows
            product = np.matmul(stack, np.take(padded, cols, axis=0))
            np.put(out_records, rows, product.view(records))

    run_parallel(part_of, range(threads), threads)
    return out[:size]


def _j_blocks(degree: int) -> list[np.ndarray]:
    """[J_0, ..., J_degree] as dense (2l+1, 2l+1) matrices (for forming the blocks A^l)."""
    return [_dense(parts, l) for l, parts in enumerate(_j_compact(degree))]


def _euler_zyz(q: np.ndarray) -> tuple[float, float, float]:
    """(alpha, beta, gamma) [rad] with q = Rz(alpha) Ry(beta) Rz(gamma), q a rotation; beta in [0, pi].

    Each angle from entries that determine it well: alpha from the third column
    ``(cos, sin)(alpha) sin(beta)`` (its error eps / sin(beta) moves q by only
    eps), and gamma from ``alpha + gamma`` (``(1 + cos beta) (sin, cos)(alpha + gamma)``
    from ``Q10 - Q01``, ``Q00 + Q11``) when beta <= pi/2, else from
    ``alpha - gamma`` (``(1 - cos beta) ...`` from ``Q10 + Q01``, ``Q11 - Q00``).
    """
    beta = math.atan2(math.hypot(q[2, 0], q[2, 1]), q[2, 2])
    alpha = math.atan2(q[1, 2], q[0, 2])
    if q[2, 2] >= 0.0:
        gamma = math.atan2(q[1, 0] - q[0, 1], q[0, 0] + q[1, 1]) - alpha
    else:
        gamma = alpha - math.atan2(-(q[1, 0] + q[0, 1]), q[1, 1] - q[0, 0])
    return alpha, beta, gamma


def _z_rows(block: np.ndarray, l: int, angle: float) -> np.ndarray:
    """Z_l(angle) @ block, block (2l+1, ...): each row m mixed with row -m."""
    m = np.arange(-l, l + 1)
    cos = np.cos(np.abs(m) * angle)
    sin = np.sign(m) * np.sin(np.abs(m) * angle)
    shape = (-1,) + (1,) * (block.ndim - 1)
    return cos.reshape(shape) * block - sin.reshape(shape) * block[::-1]


@functools.lru_cache(maxsize=8)
def _flat_lm(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """(|m|, sign(m), mirror index of (l, -m)) over the flat index l (l + 1) + m, read-only."""
    l = np.repeat(np.arange(degree + 1), 2 * np.arange(degree + 1) + 1)
    index = np.arange((degree + 1) ** 2)
    m = index - l * (l + 1)
    mirror = l * (l + 1) - m
    for array in (m, mirror):
        array.setflags(write=False)
    return m, mirror


@functools.lru_cache(maxsize=8)
def _odd_band_signs(degree: int, channels: int = 1) -> np.ndarray:
    """(K, channels): -1 on the odd bands, +1 elsewhere (full shape: a (K, 1) broadcast runs numpy's
    inner loop over only ``channels`` values per row, 10x slower at K = 66049, C = 3)."""
    l = np.repeat(np.arange(degree + 1), 2 * np.arange(degree + 1) + 1)
    signs = np.repeat(np.where(l % 2 == 1, -1.0, 1.0)[:, None], channels, axis=1)
    signs.setflags(write=False)
    return signs


@functools.lru_cache(maxsize=64)
def _z_factors(degree: int, angle: float, channels: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """cos(|m| a) and sgn(m) sin(|m| a) per flat entry of a ((L+1)^2, channels) array, flattened."""
    m, _ = _flat_lm(degree)
    k = np.abs(m) * angle
    cos, sin = np.repeat(np.cos(k), channels), np.repeat(np.sign(m) * np.sin(k), channels)
    for array in (cos, sin):
        array.setflags(write=False)
    return cos, sin


@functools.lru_cache(maxsize=8)
def _flat_mirror(degree: int, channels: int) -> np.ndarray:
    """Flat index of entry ((l, -m), c) for each flat entry ((l, m), c) of a ((L+1)^2, channels) array."""
    mirror = _flat_lm(degree)[1]
    index = (mirror[:, None] * channels + np.arange(channels)[None, :]).ravel()
    index.setflags(write=False)
    return index


def _z_all(x: np.ndarray, degree: int, angle: float) -> np.ndarray:
    """Z(angle) on every band of x ((L+1)^2, C): ``cos(|m| a) x_m - sgn(m) sin(|m| a) x_-m``.

    On the flattened array (elementwise the same operations as a (K, 1) broadcast, which
    numpy runs with an inner loop of only C values: 17 ms against ~1 ms at L = 256, C = 3).
    """
    channels = x.shape[1]
    cos, sin = _z_factors(degree, angle, channels)
    flat = np.ascontiguousarray(x).reshape(-1)
    return (cos * flat - sin * flat[_flat_mirror(degree, channels)]).reshape(x.shape)


@dataclass(frozen=True)
class SHRotation:
    """The SH rotation of one orthogonal 3x3 matrix, in factored form.

    ``Y_l(Q x) = A^l Y_l(x)``, ``A^l = (+-1) Z_l(alpha + 90) J_l Z_l(beta) J_l^T Z_l(gamma - 90)``.
    :meth:`apply` costs two (2l+1)^2 products per band (one when beta is 90 deg); :meth:`blocks` forms
    the matrices.
    """

    angles: tuple[float, float, float]
    reflection: bool

    @classmethod
    def of(cls, matrix) -> "SHRotation":
        q = np.asarray(matrix, dtype=np.float64)
        if q.shape != (3, 3) or not np.all(np.isfinite(q)) or not np.allclose(q @ q.T, np.eye(3), atol=1e-9):
            raise ValueError("matrix must be a 3x3 orthogonal matrix")
        reflection = bool(np.linalg.det(q) < 0)
        return cls(_euler_zyz(-q if reflection else q), reflection)

    def _band(self, l: int, x: np.ndarray, j: np.ndarray) -> np.ndarray:
        alpha, beta, gamma = self.angles
        x = _z_rows(x, l, gamma - 0.5 * math.pi)
        x = _z_rows(j.T @ x, l, beta)
        x = _z_rows(j @ x, l, alpha + 0.5 * math.pi)
        return -x if (self.reflection and l % 2) else x

    def apply(self, coefficients) -> np.ndarray:
        """Rotated coefficients ((L+1)^2,) or ((L+1)^2, C) float64: band l times A^l.

        The three z rotations act on all bands at once (elementwise with the
        (l, -m) mirror), the two J products too, as batched products of the bands'
        parts (:func:`_j_batches`). When beta is
        exactly 90 deg (the quadrature's fixed map-frame change is such a
        rotation) ``Ry(beta)`` is the y quarter turn of J itself, so
        ``A = Z(alpha) J Z(gamma)``: two z rotations and one J product per band.
        """
        c = np.asarray(coefficients, dtype=np.float64)
        degree = degree_of(c.shape[0])
        alpha, beta, gamma = self.angles
        turns_in, turns_out = _quarter_turns(gamma), _quarter_turns(alpha)
        if beta == 0.5 * math.pi and turns_in is not None and turns_out is not None:
            # the map-frame change of an axis-aligned to_world: both z rotations are signed permutations,
            # composed into the J parts' indices (two sign products instead of two z passes)
            x = c.reshape(c.shape[0], -1)
            batches, in_sign, out_sign = _j_batches_between(degree, turns_in, turns_out, x.shape[1], self.reflection)
            y = _j_product(x * in_sign, degree, batches=batches)
            y *= out_sign
            return y.reshape(c.shape)
        if beta == 0.5 * math.pi:  # Ry(beta) is Ry(90) itself: A = Z(alpha) J Z(gamma), one J product per band
            x = _j_product(_z_all(c.reshape(c.shape[0], -1), degree, gamma), degree)
            y = _z_all(x, degree, alpha)
            if self.reflection:
                y *= _odd_band_signs(degree, y.shape[1])
            return y.reshape(c.shape)
        x = _j_product(_z_all(c.reshape(c.shape[0], -1), degree, gamma - 0.5 * math.pi), degree, transpose=True)
        x = _j_product(_z_all(x, degree, beta), degree)
        x = _z_all(x, degree, alpha + 0.5 * math.pi)
        if self.reflection:
            x *= _odd_band_signs(degree, x.shape[1])
        return x.reshape(c.shape)

    def blocks(self, degree: int) -> list[np.ndarray]:
        """[A^0, ..., A^degree], A^l (2l+1, 2l+1) float64: one (2l+1)^3 product per band.

        ``A = [Z(alpha') J] [Z(beta) J^T Z(gamma')]`` with ``J^T Z(g) = (Z(-g) J)^T``.
        """
        if degree < 0:
            raise ValueError(f"degree must be >= 0, got {degree}")
        alpha, beta, gamma = self.angles
        out = []
        for l, j in enumerate(_j_blocks(degree)):
            left = _z_rows(j, l, alpha + 0.5 * math.pi)
            right = _z_rows(_z_rows(j, l, 0.5 * math.pi - gamma).T, l, beta)
            block = left @ right
            out.append(-block if (self.reflection and l % 2) else block)
        return out


def band_matrices(matrix, degree: int) -> list[np.ndarray]:
    """[A^0, ..., A^L]: A^l (2l+1, 2l+1) float64 with ``Y_l(Q x) = A^l Y_l(x)``.

    Parameters
    ----------
    matrix : array_like (3, 3)
        Orthogonal (a rotation, or a reflection with det -1).
    degree : int
        L >= 0.

    >>> [b.shape for b in band_matrices(np.eye(3), 2)]
    [(1, 1), (3, 3), (5, 5)]
    """
    return SHRotation.of(matrix).blocks(degree)


def apply_band_matrices(blocks, coefficients) -> np.ndarray:
    """Block-diagonal product: band l of ``coefficients`` ((L+1)^2,) or ((L+1)^2, C) times ``blocks[l]``."""
    c = np.asarray(coefficients, dtype=np.float64)
    out = np.empty_like(c)
    for l, block in enumerate(blocks):
        s = slice(l * l, (l + 1) ** 2)
        out[s] = block @ c[s]
    return out


def rotate_coefficients(coefficients, rotation) -> np.ndarray:
    """Coefficients (K,) or (K, C) of the lighting rotated by ``rotation``.

    ``rotation`` (3, 3) maps old directions to new ones (like an emitter's
    ``to_world``): the result represents ``f(R^-1 w)``. Applied in factored
    form (:class:`SHRotation`), O(L^3 C).
    """
    return SHRotation.of(rotation).apply(coefficients)


def full_matrix(rotation, degree: int) -> np.ndarray:
    """Block-diagonal ((L+1)^2, (L+1)^2) rotation matrix."""
    out = np.zeros((n_coefficients(degree),) * 2)
    for l, block in enumerate(band_matrices(rotation, degree)):
        s = slice(l * l, (l + 1) ** 2)
        out[s, s] = block
    return out
