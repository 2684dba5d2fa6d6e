"""Exact quadrature of Mitsuba's envmap radiance function onto SH.

The lat-long radiance is bilinear in (u, v) between samples at
``u_i = (i + 0.5) / W`` and ``v_j = j / (H - 1)`` (``harness.conventions``).
The integral  int L(w) Y_lm(R w_local) dw  separates in the map's own frame:

* along each row (phi), the periodic piecewise-linear interpolant integrates
  against e^{-i m phi} exactly as  h sinc^2(m h / 2) sum_i row_i e^{-i m phi_i},
  h = 2 pi / W, phi_i = (i + 1/2) h: a Fourier transform per row, of which
  only the L + 1 lowest frequencies are needed;
* down the columns (theta), the integrand ``q_l^m(cos theta) sin^m theta
  sin theta`` is a trigonometric polynomial of degree l + 1, so the integral
  of the (piecewise-linear in theta) column against it is a finite sum of
  its Fourier coefficients times the column's exact moments
  ``int hat_j(theta) {cos, sin}(k theta) dtheta`` (closed form; a DCT/DST-I
  with sinc^2 weights): exact, no quadrature rule;
* this yields coefficients in the map's +Y-polar basis, ``Y(P d)`` with
  ``P d = (-d_z, d_x, d_y)``; one fixed SH rotation per band,
  ``A^l(R P^T)``, takes them to our +Z-polar world basis (and applies the
  environment's ``to_world``).

How it is computed, and why (measured on a 2-core AVX-512 machine, 1024 x 512
map at degree 8: 3-5 ms against 26 ms for a full-map FFT):

* The row transform is a direct DFT against a (W, 2 (L + 1)) table of
  ``h sinc^2 cos(m phi_i)`` / ``... sin`` (cached per (W, L)) as one float64
  matrix product at low degree (for L << W it does fewer
  operations than a full FFT of every row and runs as BLAS); from
  :data:`FFT_MIN_DEGREE` (32, measured at W = 1024-4096) on, a
  real FFT of every row (ducc0's, a dependency: one implementation on every install), whose bins 0..L get the same
  exact weights ``h sinc^2(m/W) e^{-i m h/2}``. Rows go through in chunks of
  at most :data:`CHUNK_ELEMENTS` values, all of one size (:func:`_chunk_rows`),
  spread over threads for maps of :data:`FFT_THREAD_MIN_ELEMENTS` values or
  more (BLAS itself runs on one thread: :func:`harness.backend.pin_blas_to_one_thread`);
  the float64, channel-major copy either
  needs is a reused buffer (:class:`_Scratch`: a 4096 x 2048 map never exists
  in float64, and no call pays fresh page faults).
* The column stage is cached per (H, L) (:class:`ColumnWeights`): the
  Fourier coefficients of every q_l^m sin^m sin (O(L^3), by a folded DCT of
  their samples at L + 2 angles; the same for every H) and the moment tables
  of the northern rows (O(L H); parity gives the southern ones). Per call:
  four matrix products for the moments of the folded columns
  ``s_j +- s_{H-1-j}``, then one small product per m; from
  :data:`PARALLEL_MIN_DEGREE` on, the four classes (m % 2, (l - m) % 2) run on
  worker threads. This replaced a
  Gauss-Legendre rule on every interval, whose table took 1.3 s to build at
  4096 x 2048, L = 128 (at load 4.6-9; now 0.3 s at load 16) and 69 MB to keep (now 6.5 MB).
* The row spectra are written straight into the column stage's layout
  (:func:`_row_spectrum`: per row, the even-m then the odd-m complex
  integrals, ordered (channel, m)), so the equator fold is two whole-array
  additions and each class's moments one product on a contiguous column
  range (no gathers; measured at 4096 x 2048, L = 256: the former per-class
  fancy-index gathers and transposes took as long as the products). Channel
  before m keeps numpy's inner loop over m when the FFT's weights are
  applied (over C = 3 values it was 2.5x slower: 0.65 against 0.26 ms for
  256 rows of 1024 at L128); the moments are reordered to (m, channel) once
  per class, on O(L^2) values.
* The frame change is one :class:`~harness.sh.rotation.SHRotation` per
  ``to_world`` (cached), applied in factored form: O(L^3 C); for the
  identity ``to_world`` its Euler beta is exactly 90 deg, so one J product
  (:meth:`~harness.sh.rotation.SHRotation.apply`), batched over the bands'
  parts of equal padded size, and its z angles are multiples of 90 deg, so
  the z rotations are signed permutations folded into the parts' indices
  (cheaper than two z passes; measured on the performance page).

Everything stays float64: the result is the exact integral to float64
rounding (tests compare against an independent Gauss product rule at 1e-12).
"""

from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass

import numpy as np

from ..backend import run_parallel, worker_threads
from ..conventions import n_coefficients
from ..sh.basis import recurrence_coefficients
from ..sh.rotation import SHRotation

# Local envmap frame -> the frame in which the map's (theta, phi) are the
# usual spherical angles about +Z: P d = (-d_z, d_x, d_y).  det(P) = -1.
ENVMAP_TO_POLAR = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

# Values (texels x channels) per chunk of the row transform: 512 Ki float64 (4 MB). With BLAS on one
# thread (harness.backend.pin_blas_to_one_thread) no product pays a thread hand-off, and smaller chunks
# stay in cache (the measurements that chose the size are on the documentation's performance page).
# The split depends on the map's shape alone; a row's bits may depend on it (ducc0 transforms rows in
# SIMD groups: 12 rows of 4096 batched, split 5 + 7 and one by one differ by up to 3.5e-14).
CHUNK_ELEMENTS = 1 << 19
# The row transform switches from the direct DFT product to ducc0's real FFT from this degree on,
# whatever the width: where the FFT overtakes the DFT at every width measured (performance page).
FFT_MIN_DEGREE = 32
# From this degree on the four classes of the column stage run on worker threads (at L = 128 each is
# ~0.9 ms on 1024 x 512, ~10 ms on 4096 x 2048; a thread pool costs ~0.1 ms)
PARALLEL_MIN_DEGREE = 64


def _gauss_points(height: int, degree: int) -> int:
    """Gauss-Legendre points per interval between rows that integrate to float64 rounding.

    The rule of the independent reference in the tests (the projection itself
    integrates in closed form, :class:`ColumnWeights`). On an interval of width Delta the integrand (hat x q_l^m sin^m x sin) is
    a trigonometric polynomial of degree <= L + 1 in theta; the n-point rule's
    error is about ``(n!)^4 / ((2n+1) ((2n)!)^3) (Delta/2)^(2n+1) max|f^(2n)|``
    with ``|f^(2n)| <= (L+1)^(2n) |f|``: n is the least with a relative bound
    below 1e-17, plus 2 + x / 2 (x = (L+1) Delta / 2): the bound alone left
    errors of 1e-13 (H = 64, L = 30) to 5e-10 (H = 2, L = 13) relative,
    measured against 80 points.
    """
    x = (degree + 1) * (math.pi / (height - 1)) / 2.0
    n = 2
    while math.factorial(n) ** 4 / ((2 * n + 1) * math.factorial(2 * n) ** 3) * x ** (2 * n) > 1e-17:
        n += 1
    return n + 2 + int(x / 2)


FLUSH_BELOW = 1e-200


@functools.lru_cache(maxsize=4)
def _legendre_fourier(degree: int) -> dict:
    """Fourier coefficients of ``f_lm(theta) = q_l^m(cos theta) sin^m theta sin theta`` on [0, pi], by class.

    ``f_lm`` is a trigonometric polynomial of degree l + 1: a sine series for
    even m, a cosine series for odd m, with only the k = l + 1 (mod 2) terms
    (its parity under theta -> pi - theta is (-1)^(l-m)). The classes
    ``(m % 2, p)``, p = (l - m) % 2, each share one set of k:
    ``out[(mpar, p)] = (E, ks, ms, offsets)`` with ``E`` (rows, len(ks))
    float64, rows ordered by m (in ``ms``), then l = m + p, m + p + 2, ...;
    rows of m start at ``offsets``. Computed exactly (to rounding) from the
    function's samples at ``theta_i = pi i / N``, N > L + 1 even, by a folded
    DCT-I / DST-I (one matrix product per class); the samples come from the
    normalised recurrence of :func:`~harness.sh.basis.recurrence_coefficients`
    run along the diagonals t = l - m for every m at once (O(L) numpy steps).
    Size (L+1)(L+2)/2 x (L+2)/2 float64: 4.4 MB at L = 128, 34 MB at 256.
    """
    diag, sub, a, b = recurrence_coefficients(degree)
    L = degree
    N = L + 2 + (L % 2)  # even, > L + 1
    half = N // 2
    i = np.arange(half + 1)
    theta = i * (math.pi / N)
    z, s = np.cos(theta), np.sin(theta)
    s[half] = 1.0
    # destination row of (l, m) in the class-major packing
    layout, start = {}, 0
    for mpar in (0, 1):
        for p in (0, 1):
            ms = [m for m in range(mpar, L + 1, 2) if m + p <= L]
            offsets = []
            for m in ms:
                offsets.append(start)
                start += len(range(m + p, L + 1, 2))
            layout[(mpar, p)] = (np.array(ms, dtype=np.int64), np.array(offsets, dtype=np.int64))
    row_of = np.full((L + 1, L + 1), -1, dtype=np.int64)  # [t, m]
    for (mpar, p), (ms, offsets) in layout.items():
        for m, o in zip(ms, offsets):
            t = np.arange(p, L + 1 - m, 2)
            row_of[t, m] = o + t // 2
    samples = np.empty((start, half + 1))
    m = np.arange(L + 1)
    q_mm = np.cumprod(np.asarray(diag))[:, None]
    with np.errstate(under="ignore"):
        current = q_mm * s[None, :] ** m[:, None]  # lambda_mm (L+1, P)
    # Near the poles at high m, sin^m theta is tiny: flushed to 0 below FLUSH_BELOW, so the recurrence
    # never runs on subnormal numbers (100x slower); lambda_lm / lambda_mm < 1e100 for l <= 256, so the
    # values dropped stay below 1e-100 of the largest.
    current[np.abs(current) < FLUSH_BELOW] = 0.0
    previous = None
    for t in range(L + 1):
        count = L + 1 - t
        if t == 1:
            previous, current = current, np.asarray(sub[:count])[:, None] * z * current[:count]
        elif t >= 2:
            a_t = a[m[:count] + t, m[:count]][:, None]
            b_t = b[m[:count] + t, m[:count]][:, None]
            previous, current = current[:count], a_t * z * current[:count] - b_t * previous[:count]
        samples[row_of[t, :count]] = current * s
    samples[:, half] *= 1.0  # (sin(pi/2) = 1: the equator sample is lambda itself)
    # folded quadrature weights: i = 0 and N have weight 1/2, the mirror pairs add (f t_k is even about pi/2)
    v = np.full(half + 1, 2.0)
    v[0] = 1.0
    v[half] = 1.0
    out = {}
    for (mpar, p), (ms, offsets) in layout.items():
        kpar = (mpar + p + 1) % 2
        ks = np.arange(kpar, L + 2, 2)
        angle = np.mod(np.outer(i, ks), 2 * N) * (math.pi / N)
        if mpar:  # odd m: cosine series, a_k = (2/N) c_k sum_i w_i f_i cos(k theta_i), c_0 = 1/2
            basis = np.cos(angle) * np.where(ks == 0, 0.5, 1.0)[None, :]
        else:
            basis = np.sin(angle)
        rows = slice(offsets[0], offsets[-1] + len(range(ms[-1] + p, L + 1, 2))) if len(ms) else slice(0, 0)
        E = samples[rows] @ (basis * (v * (2.0 / N))[:, None])
        E.setflags(write=False)
        out[(mpar, p)] = (E, ks, ms, offsets - (offsets[0] if len(ms) else 0))
    return out


def _half_hat_sine(x: np.ndarray) -> np.ndarray:
    """(x - sin x) / x^2, 0 at x = 0, without cancellation for small x (series below 1)."""
    x = np.asarray(x, dtype=np.float64)
    out = np.zeros_like(x)
    big = x >= 1.0
    out[big] = (x[big] - np.sin(x[big])) / x[big] ** 2
    small = ~big
    xs = x[small]
    term = xs / 6.0  # x/3! - x^3/5! + x^5/7! - ...
    total = term.copy()
    for n in range(1, 12):
        term = -term * xs * xs / ((2 * n + 2) * (2 * n + 3))
        total += term
    out[small] = total
    return out


def _moments(height: int, degree: int, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T_cos, T_sin), each (L+2, len(rows)): ``T[k, j] = int hat_j(theta) {cos, sin}(k theta) dtheta`` [rad].

    ``hat_j`` is row j's hat function in theta (rows at ``theta_j = j Delta``,
    ``Delta = pi / (H - 1)``). An interior hat gives
    ``Delta sinc^2(k Delta / 2) {cos, sin}(k theta_j)``; the half hat of the
    north pole row ``Delta (1 - cos x) / x^2`` and ``Delta (x - sin x) / x^2``
    (x = k Delta); the south pole's follow by theta -> pi - theta:
    ``(-1)^k`` and ``-(-1)^k`` times those. ``k theta_j`` is reduced
    modulo 2 pi in integers.
    """
    intervals = height - 1
    delta = math.pi / intervals
    k = np.arange(degree + 2)
    rows = np.asarray(rows)
    angle = np.mod(np.outer(k, rows), 2 * intervals) * delta
    interior = delta * np.sinc(k / (2.0 * intervals)) ** 2  # np.sinc(t) = sin(pi t) / (pi t)
    t_cos = interior[:, None] * np.cos(angle)
    t_sin = interior[:, None] * np.sin(angle)
    pole_cos, pole_sin = 0.5 * interior, delta * _half_hat_sine(k * delta)
    sign = np.where(k % 2, -1.0, 1.0)
    for column in np.flatnonzero(rows == 0):
        t_cos[:, column], t_sin[:, column] = pole_cos, pole_sin
    for column in np.flatnonzero(rows == intervals):
        t_cos[:, column], t_sin[:, column] = sign * pole_cos, -sign * pole_sin
    return t_cos, t_sin


@functools.lru_cache(maxsize=8)
def _moment_tables(height: int, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """(T_cos, T_sin) (L+2, J) of :func:`_moments` for the J = ceil(H/2) northern rows, folded.

    Row H-1-j has ``(-1)^k T[k, j]`` (cos) and ``(-1)^(k+1) T[k, j]`` (sin),
    so ``sum_j T[k, j] s_j = sum_{j < J} T[k, j] (s_j +- s_{H-1-j})``; the
    middle row of an odd H (its own mirror, counted twice by the fold) is halved.
    """
    J = (height - 1) // 2 + 1
    tables = _moments(height, degree, np.arange(J))
    for table in tables:
        if height % 2:
            table[:, J - 1] *= 0.5
        table.setflags(write=False)
    return tables


@dataclass(frozen=True)
class ColumnWeights:
    """The column stage of one (H, L): moment tables and Legendre Fourier coefficients (read-only).

    The weight of row j for (l, m) is
    ``w_j = int hat_j(theta) q_l^m(cos theta) sin^m theta sin theta dtheta
    = sum_k E_lm,k T[k, j]`` (:func:`_legendre_fourier`, :func:`_moment_tables`):
    the projection first takes the moments ``T s`` of every column (four
    matrix products, one per class of (m % 2, (l - m) % 2)), then per m one
    small product with ``E``. Exact: both factors are exact to rounding.
    """

    height: int
    degree: int
    fourier: dict
    tables: tuple

    def full(self) -> np.ndarray:
        """G (H, (L+1)^2) with m < 0 columns repeating ``|m|`` (for tests and inspection)."""
        H, L = self.height, self.degree
        G = np.zeros((H, n_coefficients(L)))
        t_cos, t_sin = _moments(H, L, np.arange(H))
        for (mpar, p), (E, ks, ms, offsets) in self.fourier.items():
            table = (t_cos if mpar else t_sin)[ks]  # (n_k, H)
            for m, o in zip(ms, offsets):
                l = np.arange(m + p, L + 1, 2)
                w = E[o:o + len(l)] @ table  # (n_l, H)
                G[:, l * (l + 1) + m] = w.T
                G[:, l * (l + 1) - m] = w.T
        return G


FOURIER_GROUP_DEGREE = 32  # one depth group of the Legendre Fourier stack per this many degrees (at most 8)


@functools.lru_cache(maxsize=4)
def _fourier_batched(degree: int) -> dict:
    """Per class of :func:`_legendre_fourier`: its E blocks padded to stacks, in groups of m.

    Returns ``{(mpar, p): (ks, ms, groups)}`` with ``groups`` a tuple of
    ``(i0, i1, stack, take, cos_index, sin_take, sin_index)``: ``stack[i - i0]``
    holds m = ms[i]'s rows (zero-padded to the group's deepest), so all m of a
    group are one batched product; ``take`` picks the real rows of the group's
    flattened (count_m * rows) result and ``cos_index`` gives their flat
    coefficient index l (l + 1) + m; ``sin_take`` / ``sin_index`` the same for
    m > 0 (coefficient l (l + 1) - m). An m has (L - m) / 2 rows, so one stack
    of a class would be half padding (the stacks are O(L^3): 8.2 MiB at L128);
    groups of consecutive m (:data:`FOURIER_GROUP_DEGREE`) cut it to 1/(2 G).
    """
    out = {}
    n_groups = max(1, min(8, degree // FOURIER_GROUP_DEGREE))
    cat = (lambda parts: np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64))
    for key, (E, ks, ms, offsets) in _legendre_fourier(degree).items():
        mpar, p = key
        if not len(ms):
            out[key] = None
            continue
        counts = [len(range(m + p, degree + 1, 2)) for m in ms]
        bounds = sorted({len(ms) * g // n_groups for g in range(n_groups + 1)})
        groups = []
        for i0, i1 in zip(bounds[:-1], bounds[1:]):
            depth = max(counts[i0:i1])
            stack = np.zeros((i1 - i0, depth, len(ks)))
            take, cos_index, sin_take, sin_index = [], [], [], []
            for i in range(i0, i1):
                m, o, c = ms[i], offsets[i], counts[i]
                stack[i - i0, :c] = E[o:o + c]
                l = np.arange(m + p, degree + 1, 2)
                rows = (i - i0) * depth + np.arange(c)
                take.append(rows)
                cos_index.append(l * (l + 1) + m)
                if m > 0:
                    sin_take.append(rows)
                    sin_index.append(l * (l + 1) - m)
            stack.setflags(write=False)
            groups.append((i0, i1, stack, cat(take), cat(cos_index), cat(sin_take), cat(sin_index)))
        out[key] = (ks, ms, tuple(groups))
    return out


@functools.lru_cache(maxsize=8)
def _column_weights_by_m(height: int, degree: int) -> ColumnWeights:
    """The column stage of (H, L) (:class:`ColumnWeights`), cached per (H, L).

    O(L^3) for the Legendre Fourier coefficients (shared by every H) and
    O(L H) for the moment tables.
    """
    if height < 2:
        raise ValueError(f"a lat-long map needs at least 2 rows, got {height}")
    return ColumnWeights(height, degree, _legendre_fourier(degree), _moment_tables(height, degree))


def column_weights(height: int, degree: int) -> np.ndarray:
    """G (H, (L+1)^2): ``int hat_j(theta) q_l^|m|(cos theta) sin^|m| theta sin theta dtheta``.

    ``q`` is the normalised associated Legendre part of Y_lm (sqrt 2 included
    for m != 0); entries for m < 0 repeat those for ``|m|``. Formed from the
    cached :class:`ColumnWeights` (for tests and inspection; the projection
    never forms it).
    """
    return _column_weights_by_m(height, degree).full()


@functools.lru_cache(maxsize=16)
def _row_table(width: int, degree: int) -> np.ndarray:
    """(W, 2 (L+1)) float64: h sinc^2(m/W) cos(m phi_i) | h sinc^2(m/W) sin(m phi_i).

    ``m phi_i = pi m (2 i + 1) / W`` is reduced modulo 2 pi in integers
    before the cosine, so the table is exact to rounding for any m and W.
    """
    h = 2.0 * math.pi / width
    m = np.arange(degree + 1)
    i = np.arange(width)
    residue = np.mod(np.outer(2 * i + 1, m), 2 * width)  # (W, L+1) integers
    angle = residue * (math.pi / width)
    factor = h * np.sinc(m / width) ** 2  # np.sinc(x) = sin(pi x)/(pi x)
    table = np.concatenate([np.cos(angle) * factor, np.sin(angle) * factor], axis=1)
    table.setflags(write=False)
    return table


@functools.lru_cache(maxsize=16)
def _fft_factors(width: int, degree: int) -> np.ndarray:
    """(L+1,) complex128: h sinc^2(m/W) e^{-i m h/2}, the exact weights applied to the DFT of a row.

    ``sum_i row_i e^{-i m phi_i} = e^{-i m h/2} F_m`` with ``F`` the plain DFT;
    the half-texel phase ``pi m / W`` is reduced modulo 2 pi in integers.
    """
    h = 2.0 * math.pi / width
    m = np.arange(degree + 1)
    phase = np.mod(m, 2 * width) * (math.pi / width)
    factors = h * np.sinc(m / width) ** 2 * (np.cos(phase) - 1j * np.sin(phase))
    factors.setflags(write=False)
    return factors


def _rfft_rows(rows: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Real FFT along axis 1 of rows (R, W, ...) float64 into ``out`` (R, W//2 + 1, ...) complex128: ducc0's, on one thread.

    ducc0 (a dependency, so every install gives the same bits: numpy's pocketfft
    differs from it by up to 2e-14 on rows of 4096) is 2x faster than numpy's
    rfft here (measured on this 2-core machine: 1536 rows of 1024, 7.1 against
    15.2 ms). :func:`_row_spectrum` calls it on chunks of rows, the chunks
    spread over threads; the split is fixed by the map's shape (a row's bits may depend on it).
    """
    import ducc0

    return ducc0.fft.r2c(rows, axes=(1,), out=out, nthreads=1)


class _Scratch:
    """Reused float64/complex128 work buffers of the row stage, one per concurrent chunk.

    Fresh multi-megabyte buffers on every call cost their page faults on every
    call (measured: the copy of a 256 x 512 RGB chunk took 1.4 ms into a fresh
    buffer, 0.5 ms into a reused one); a buffer is taken for one chunk and
    given back, so at most one per thread stays allocated.
    """

    _free: list = []
    _lock = threading.Lock()

    def __init__(self, reals: int, *complexes: int):
        self.sizes = (reals, *complexes)

    def __enter__(self) -> tuple[np.ndarray, ...]:
        with self._lock:
            buffers = self._free.pop() if self._free else None
        if buffers is None or len(buffers) != len(self.sizes) or any(
                b.size < size for b, size in zip(buffers, self.sizes)):
            buffers = (np.empty(self.sizes[0]), *(np.empty(size, np.complex128) for size in self.sizes[1:]))
        self._buffers = buffers
        return buffers

    def __exit__(self, *exc) -> None:
        with self._lock:
            self._free.append(self._buffers)


FFT_THREAD_MIN_ELEMENTS = 1 << 19  # below this (512x256 RGB: 3.9e5 values) threads cost more than they save


def _fft_workers(n_elements: int) -> int:
    """Threads for the row stage (FFT or DFT): :func:`harness.backend.worker_threads` (1 for small maps)."""
    return 1 if n_elements < FFT_THREAD_MIN_ELEMENTS else worker_threads()


def _use_fft(width: int, degree: int) -> bool:
    """Whether the FFT beats the direct DFT product for rows of ``width`` at ``degree`` (FFT_MIN_DEGREE).

    A function of (W, L) only, so the result's bits never depend on the machine or the extras.
    """
    return FFT_MIN_DEGREE <= degree <= width // 2


def _class_offsets(degree: int) -> tuple[int, int]:
    """(n_0, n_1): how many m of each parity (block mpar of :func:`_row_spectrum` starts at column ``mpar * 2 C n_0``)."""
    return degree // 2 + 1, (degree + 1) // 2


def _row_stage(bitmap: np.ndarray, degree: int, method: str = "auto"):
    """``(rows, work, transform)`` of the row stage: rows per chunk (:func:`_chunk_rows`), the complex work
    buffer ``work(r)`` that ``r`` rows need, and ``transform(sources, reals, complexes, dest)``, which copies
    the rows of ``sources`` (bitmap row ranges (R_i, W, C), one after the other) to float64 in ``reals`` and
    writes their exact integrals into ``dest`` ((sum R_i, C (L+1)) complex128) in the column stage's layout
    (:func:`_row_spectrum`).

    The FFT reads the rows pixel-major, (R, W, C), along axis 1: a plain float32 -> float64 copy rather
    than a channel-major transpose (faster, the same bits). The DFT product needs channel-major rows.
    """
    height, width, channels = bitmap.shape
    n = degree + 1
    n0, n1 = _class_offsets(degree)
    if method == "auto":
        method = "fft" if _use_fft(width, degree) else "dft"
    if method == "fft" and degree > width // 2:
        raise ValueError(f"the FFT row transform needs degree <= W/2 = {width // 2}, got {degree}")
    if method not in ("dft", "fft"):
        raise ValueError(f"method must be 'auto', 'dft' or 'fft', got {method!r}")

    def blocks_of(dest: np.ndarray) -> list[np.ndarray]:
        count = dest.shape[0]
        return [dest[:, :channels * n0].reshape(count, channels, n0),
                dest[:, channels * n0:].reshape(count, channels, n1)]

    def copy(sources, reals: np.ndarray, channel_major: bool) -> np.ndarray:
        count = sum(len(source) for source in sources)
        shape = (count, channels, width) if channel_major else (count, width, channels)
        chunk = reals[: count * width * channels].reshape(shape)
        start = 0
        for source in sources:
            chunk[start:start + len(source)] = source.transpose(0, 2, 1) if channel_major else source
            start += len(source)
        return chunk

    if method == "fft":
        factors = _fft_factors(width, degree)
        parity_factors = [factors[mpar::2] for mpar in (0, 1)]
        bins = width // 2 + 1

        def work(r: int) -> int:
            return r * channels * bins

        def transform(sources, reals: np.ndarray, complexes: np.ndarray, dest: np.ndarray) -> None:
            chunk = copy(sources, reals, channel_major=False)  # (R, W, C)
            count = chunk.shape[0]
            spectrum = _rfft_rows(chunk, complexes[: count * bins * channels].reshape(count, bins, channels))
            for mpar, block in enumerate(blocks_of(dest)):  # weights and class split in one pass
                np.multiply(spectrum[:, mpar:n:2, :].transpose(0, 2, 1), parity_factors[mpar], out=block)
    else:
        table = _row_table(width, degree)
        k = table.shape[1]

        def work(r: int) -> int:
            return (r * channels * k + 1) // 2

        def transform(sources, reals: np.ndarray, complexes: np.ndarray, dest: np.ndarray) -> None:
            chunk = copy(sources, reals, channel_major=True)  # (R, C, W)
            count = chunk.shape[0] * channels
            part = np.matmul(chunk.reshape(count, width), table,
                             out=complexes.view(np.float64)[: count * k].reshape(count, k))
            part = part.reshape(chunk.shape[0], channels, k)
            for mpar, block in enumerate(blocks_of(dest)):
                block.real = part[:, :, mpar:n:2]
                np.negative(part[:, :, n + mpar::2], out=block.imag)

    return _chunk_rows(height, width * channels), work, transform


def _row_spectrum(bitmap: np.ndarray, degree: int, method: str = "auto") -> np.ndarray:
    """(H, 2 C (L+1)) float64: the exact row integrals of :func:`_row_transform`, in the column stage's layout.

    Row j holds two blocks, even m then odd m; block mpar is (C, n_mpar) complex,
    ``[c, i] = int row_j,c(phi) e^{-i m phi} dphi`` with m = mpar + 2 i, i.e. the
    pairs (cos integral, minus the sin integral) ordered (channel, m, part). So
    every class of the column stage reads one contiguous column range of this matrix.
    """
    height, width, channels = bitmap.shape
    rows, work, transform = _row_stage(bitmap, degree, method)
    out = np.empty((height, channels * (degree + 1)), dtype=np.complex128)

    def rows_of(r0: int) -> None:  # one chunk of rows
        r1 = min(height, r0 + rows)
        with _Scratch(rows * channels * width, work(rows)) as (reals, complexes):
            transform([bitmap[r0:r1]], reals, complexes, out[r0:r1])

    # chunks write disjoint rows of out; the split (by shape, not by thread count) fixes every bit
    run_parallel(rows_of, range(0, height, rows), _fft_workers(height * width * channels))
    return out.view(np.float64)


def _folded_row_spectrum(bitmap: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """``(s_j + s_{H-1-j}, s_j - s_{H-1-j})`` for the J = ceil(H/2) northern rows j, each (J, 2 C (L+1)) float64.

    The :func:`_row_spectrum` rows folded about the equator (an odd H's middle row is its own
    mirror: 2 s and 0). Each task transforms northern rows ``a:b`` and their mirrors as one
    chunk (north, then the mirrors from the south up) and folds them itself, so the whole
    spectrum is never formed and no serial fold waits for the last task (faster than a fold after the
    row stage from large spectra on; measured on the performance page). Rows may round otherwise
    than in :func:`_row_spectrum` (ducc0 and BLAS group a chunk's rows by position): by up to
    1e-16 relative.
    """
    height, width, channels = bitmap.shape
    rows, work, transform = _row_stage(bitmap, degree)
    north = (height - 1) // 2 + 1
    half = max(1, rows // 2)  # a task's northern rows: with their mirrors, one chunk of the row stage
    size = channels * (degree + 1)
    plus = np.empty((north, size), dtype=np.complex128)
    minus = np.empty((north, size), dtype=np.complex128)

    def fold_rows(a: int) -> None:
        b = min(north, a + half)
        count = b - a
        with _Scratch(2 * half * channels * width, work(2 * half), 2 * half * size) as (reals, complexes, spectra):
            spectrum = spectra[: 2 * count * size].reshape(2 * count, size)
            # northern rows, then their mirrors from the south up: row H-1-j at count + j - a
            transform([bitmap[a:b], bitmap[height - b:height - a][::-1]], reals, complexes, spectrum)
            np.add(spectrum[:count], spectrum[count:], out=plus[a:b])
            np.subtract(spectrum[:count], spectrum[count:], out=minus[a:b])
            if b == north and height % 2:  # the middle row met itself: exactly 2 s and 0, whatever its rounding
                np.add(spectrum[count - 1], spectrum[count - 1], out=plus[b - 1])
                minus[b - 1] = 0.0

    run_parallel(fold_rows, range(0, north, half), _fft_workers(height * width * channels))
    return plus.view(np.float64), minus.view(np.float64)


def _chunk_rows(height: int, row_elements: int) -> int:
    """Rows per chunk of the row stage: at most :data:`CHUNK_ELEMENTS` values, the chunks of one size
    (a 512-row map at 3 x 1024 values a row: two chunks of 256, not 341 + 171, so two threads share
    it evenly). A function of the map's shape alone: the split never depends on the thread count."""
    most = max(1, min(height, CHUNK_ELEMENTS // max(1, row_elements)))
    chunks = -(-height // most)
    return -(-height // chunks)


def _row_transform(bitmap: np.ndarray, degree: int, method: str = "auto") -> np.ndarray:
    """(H, C, 2 (L+1)) float64: exact  int row(phi) {cos, sin}(m phi) dphi.

    ``method``: ``"dft"`` (the direct product with :func:`_row_table`),
    ``"fft"`` (a real FFT of each row, then the exact weights of
    :func:`_fft_factors` on bins 0..L; needs L <= W / 2) or ``"auto"`` (the
    faster one, :func:`_use_fft`). Both give the same integrals to float64
    rounding. (The projection reads :func:`_row_spectrum`'s layout; this is the same numbers by (C, part, m).)
    """
    bitmap = np.asarray(bitmap)
    height, _, channels = bitmap.shape
    n = degree + 1
    n0, n1 = _class_offsets(degree)
    spectrum = _row_spectrum(bitmap, degree, method).view(np.complex128)
    out = np.empty((height, channels, 2 * n))
    for mpar, (start, count) in enumerate(((0, n0), (channels * n0, n1))):
        block = spectrum[:, start:start + channels * count].reshape(height, channels, count)
        out[:, :, mpar:n:2] = block.real
        out[:, :, n + mpar::2] = -block.imag
    return out


def row_fourier(bitmap: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact  int row_j(phi) cos(m phi) dphi  and  ... sin(m phi) ...  for m <= L.

    Returns two arrays (H, L+1, C) float64.
    """
    bitmap = np.asarray(bitmap)
    spectrum = _row_transform(bitmap if bitmap.ndim == 3 else bitmap[..., None], degree)
    n = degree + 1
    return spectrum[:, :, :n].transpose(0, 2, 1), spectrum[:, :, n:].transpose(0, 2, 1)


@functools.lru_cache(maxsize=32)
def _world_rotation(matrix_bytes: bytes) -> SHRotation:
    """The SH rotation from the map's +Y-polar basis to the world basis (det -1: a reflection)."""
    matrix = np.frombuffer(matrix_bytes, dtype=np.float64).reshape(3, 3)
    return SHRotation.of(matrix @ ENVMAP_TO_POLAR.T)


@functools.lru_cache(maxsize=8)
def _column_plan(height: int, degree: int, channels: int) -> tuple:
    """Per class (mpar, p) of (H, L): what :func:`project_latlong_polar` reads, prepared once (read-only).

    ``(parity, start, width, count, table, groups)``: the class's columns ``start:start + width`` of the
    folded :func:`_row_spectrum` (the block of its m parity: (C, m, part); the class's m are its first
    ``count``), its moment table (contiguous, rows ks) and per
    group of m of :func:`_fourier_batched` ``(i0, i1, stack, cos_src, cos_dst, sin_src, sin_dst)``:
    the group's Legendre Fourier stack and flat indices from its product (m * rows, (C, part)) into
    the flat ((L+1)^2, C) result (a row-wise fancy index moves only C values per row: 10x slower at
    L = 256).
    """
    t_cos, t_sin = _column_weights_by_m(height, degree).tables
    n_by_parity = _class_offsets(degree)  # a block holds every m of its parity; a class reads its first len(ms)
    c = np.arange(channels)[None, :]
    plan = []
    for (mpar, parity), batch in _fourier_batched(degree).items():
        if batch is None:
            continue
        ks, ms, fourier_groups = batch
        table = np.ascontiguousarray((t_cos if mpar else t_sin)[ks])  # (n_k, J)
        table.setflags(write=False)
        start = mpar * 2 * channels * n_by_parity[0]
        groups = []
        for i0, i1, stack, take, cos_index, sin_take, sin_index in fourier_groups:
            flat = [(take[:, None] * 2 * channels + 2 * c).ravel(), (cos_index[:, None] * channels + c).ravel(),
                    (sin_take[:, None] * 2 * channels + 2 * c + 1).ravel(), (sin_index[:, None] * channels + c).ravel()]
            for index in flat:
                index.setflags(write=False)
            groups.append((i0, i1, stack, *flat))
        plan.append((parity, start, 2 * channels * n_by_parity[mpar], len(ms), table, tuple(groups)))
    return tuple(plan)


def project_latlong_polar(bitmap: np.ndarray, degree: int) -> np.ndarray:
    """Exact projection ((L+1)^2, C) float64 onto the map's own +Y-polar basis.

    Rows: :func:`_folded_row_spectrum` (in class order, folded about the equator,
    ``s_j +- s_{H-1-j}``, by the row stage's workers). Columns
    (:class:`ColumnWeights`): the theta
    moments of each class (m % 2, (l-m) % 2) are one matrix product on a
    contiguous column range of the fold (all m of the class at once), then
    one batched product per group of m of a class with the Legendre Fourier coefficients of
    all its m (zero-padded to a few stacks, by depth).
    """
    bitmap = np.asarray(bitmap)
    height, _, channels = bitmap.shape
    if height < 2:
        raise ValueError(f"a lat-long map needs at least 2 rows, got {height}")
    plan = _column_plan(height, degree, channels)
    folded = _folded_row_spectrum(bitmap, degree)  # s_j +- s_{H-1-j}, (J, 2 C n), class layout
    polar = np.zeros((n_coefficients(degree), channels))
    flat_polar = polar.reshape(-1)

    def column_class(entry) -> None:  # the classes write disjoint coefficients
        parity, start, width, count, table, groups = entry
        moments = table @ folded[parity][:, start:start + width]  # (n_k, (C, m, part))
        moments = moments.reshape(len(table), channels, -1, 2)[:, :, :count].transpose(2, 0, 1, 3)
        moments = np.ascontiguousarray(moments).reshape(count, len(table), 2 * channels)  # (m, k, (C, part))
        for i0, i1, stack, cos_src, cos_dst, sin_src, sin_dst in groups:
            part = np.matmul(stack, moments[i0:i1]).reshape(-1)  # (m * rows, (C, part)), flat
            flat_polar[cos_dst] = part[cos_src]
            flat_polar[sin_dst] = -part[sin_src]  # the layout holds minus the sin integral

    run_parallel(column_class, plan, worker_threads() if degree >= PARALLEL_MIN_DEGREE else 1)
    return polar


def project_latlong(bitmap: np.ndarray, degree: int, to_world=None) -> np.ndarray:
    """Exact SH projection ((L+1)^2, C) float64 of a lat-long bitmap (H, W, C).

    Parameters
    ----------
    bitmap : ndarray (H, W, C), any float dtype
        Lat-long radiance in Mitsuba's convention (local envmap frame).
    degree : int
        l_max >= 0.
    to_world : ndarray (3, 3), optional
        The environment's local-to-world rotation (default identity).

    Returns
    -------
    ndarray ((L+1)^2, C) float64, world frame, ``harness.conventions`` basis.
    """
    polar = project_latlong_polar(bitmap, degree)
    rot = np.eye(3) if to_world is None else np.asarray(to_world, dtype=np.float64)
    return _world_rotation(np.ascontiguousarray(rot).tobytes()).apply(polar)
