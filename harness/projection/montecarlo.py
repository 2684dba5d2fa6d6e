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
over N_max yields every smaller N (``n_samples`` may be a list). Radiance
lookup, basis and sums run in one Dr.Jit kernel; per-segment partial sums are
accumulated in float64 in a fixed order, so results are reproducible.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .. import backend
from .. import conventions as cv
from ..envmap.environment import Environment
from ..sh.basis import sh_basis_dr

SAMPLERS = ("uniform", "stratified", "sobol", "importance")
NESTED_SAMPLERS = ("uniform", "sobol", "importance")
SEGMENT = 256
UNIFORM_MIX = 0.1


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


def _sobol(n, rng):
    from scipy.stats import qmc

    engine = qmc.Sobol(d=2, scramble=True, rng=rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # balance properties need N = 2^k
        u = engine.random(n)
    return _sphere_from_unit_square(u[:, 0], u[:, 1]), np.full(n, 1.0 / (4.0 * np.pi))


def _cell_distribution(env: Environment):
    """Cells between samples: probabilities, theta/phi bounds (local frame)."""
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
    return weight.ravel() / total, theta0, delta, solid


def _importance(n, rng, env: Environment):
    prob, theta0, delta, solid = _cell_distribution(env)
    width = env.width
    u = rng.random((n, 4))
    use_uniform = u[:, 0] < UNIFORM_MIX
    cdf = np.cumsum(prob)
    cell = np.minimum(np.searchsorted(cdf, u[:, 1] * cdf[-1], side="right"), prob.size - 1)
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


def environment_lookup_dr(m, env: Environment, direction):
    """Mitsuba's bilinear envmap lookup in Dr.Jit: Array3f radiance."""
    import drjit as dr

    height, width = env.height, env.width
    rt = env.to_world.T  # world -> local
    d = [float(rt[r, 0]) * direction.x + float(rt[r, 1]) * direction.y + float(rt[r, 2]) * direction.z
         for r in range(3)]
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
    data = m.Float(np.ascontiguousarray(env.bitmap.ravel()))
    out = []
    for ch in range(3):
        def at(j, i):
            return dr.gather(m.Float, data, m.UInt32((j * width + i) * 3 + ch))

        top = at(j0, i0) * (1 - fx) + at(j0, i1) * fx
        bottom = at(j0 + 1, i0) * (1 - fx) + at(j0 + 1, i1) * fx
        out.append(top * (1 - fy) + bottom * fy)
    return m.Array3f(*out)


def _segment_sums(env, directions, pdf, degree, boundaries):
    """float64 sums of L Y / p over consecutive sample segments: (S, K, 3)."""
    import drjit as dr

    m = backend.array_types()
    n = directions.shape[0]
    d = m.Array3f(np.ascontiguousarray(directions.T.astype(np.float32)))
    inv_pdf = m.Float(np.ascontiguousarray((1.0 / pdf).astype(np.float32)))
    segment = np.searchsorted(boundaries, np.arange(n), side="right") - 1
    n_seg = len(boundaries)
    seg = m.UInt32(np.ascontiguousarray(segment.astype(np.uint32)))
    radiance = environment_lookup_dr(m, env, d)
    basis = sh_basis_dr(d, degree)
    k = len(basis)
    out = dr.zeros(m.Float64, n_seg * k * 3)
    for i, y in enumerate(basis):
        weight = y * inv_pdf
        for ch in range(3):
            value = m.Float64(weight * radiance[ch])
            dr.scatter_reduce(dr.ReduceOp.Add, out, value, seg * (k * 3) + (i * 3 + ch),
                              mode=dr.ReduceMode.Local)
    dr.eval(out)
    return np.asarray(out).reshape(n_seg, k, 3)


def project_mc(env: Environment, degree: int, sampler: str, n_samples, seed: int) -> dict[int, np.ndarray]:
    """MC coefficients {N: ((L+1)^2, 3)} for every N in ``n_samples``.

    Nested samplers share one pass over max(N); ``stratified`` runs each N
    separately (a prefix of a jittered grid is not stratified).
    """
    counts = sorted({int(n) for n in np.atleast_1d(n_samples)})
    if sampler not in SAMPLERS:
        raise ValueError(f"unknown sampler {sampler!r}; choose one of {', '.join(SAMPLERS)}")
    if sampler not in NESTED_SAMPLERS:
        out = {}
        for n in counts:
            d, p = sample_directions(env, sampler, n, seed)
            sums = _segment_sums(env, d, p, degree, np.arange(0, n, SEGMENT))
            out[n] = sums.sum(axis=0) / n
        return out
    n_max = counts[-1]
    d, p = sample_directions(env, sampler, n_max, seed)
    boundaries = np.unique(np.concatenate([np.arange(0, n_max, SEGMENT), counts[:-1]]))
    sums = _segment_sums(env, d, p, degree, boundaries)
    ends = np.append(boundaries[1:], n_max)
    cumulative = np.cumsum(sums, axis=0)
    return {n: cumulative[np.searchsorted(ends, n)] / n for n in counts}
