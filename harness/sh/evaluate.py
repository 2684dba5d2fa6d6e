"""Fused Dr.Jit evaluation of SH lighting at many directions.

Each function traces basis, convolution and the dot product with the
coefficients into one kernel: no ((L+1)^2, N) intermediate is stored.
Coefficients travel as a Dr.Jit array (gathered inside the kernel), never as
Python literals, so a new coefficient set reuses the compiled kernel.

Two ways in:

* Dr.Jit arrays (:func:`evaluate_dr`, :func:`irradiance_dr`,
  :func:`shade_lambertian_dr`): a caller that already holds an ``Array3f`` of
  normals (a G-buffer) gets Dr.Jit arrays back and nothing crosses to numpy;
* numpy (:func:`irradiance`, :func:`radiance`, :func:`shade_lambertian`): an
  (N, 3) float32 C-ordered array is read by the kernel in place (no copy, no
  transpose: the kernel gathers x, y, z at stride 3), and the channels are
  copied once into channel-major numpy storage, returned as an (N, C) view.

The numpy functions compile their kernel with vectors of a whole cache line
(:func:`eval_wide`, :func:`harness.backend.wide_llvm_vectors`); a caller of
the Dr.Jit functions evaluates their results with :func:`eval_wide` to get
the same.

How the sum is arranged (m-major, the order of the recurrence): for each m the
kernel accumulates ``P_c = sum_l k_l c_{l,m,c} q_l^m(z)`` and the matching
sine sum, then adds ``Re (x + i y)^m P_c + Im (x + i y)^m Q_c``; that is one
FMA per coefficient and channel plus a few operations per m, instead of also
forming each Y_lm.
"""

from __future__ import annotations

import math

import numpy as np

from .. import backend
from ..conventions import degree_of
from .basis import recurrence_coefficients
from .convolution import clamped_cosine_per_coefficient


def _as_array3f(m, directions):
    if isinstance(directions, m.Array3f):
        return directions
    d = np.asarray(directions, dtype=np.float32).reshape(-1, 3)
    rows = backend.aligned(d.T)
    return m.Array3f(m.Float(rows[0]), m.Float(rows[1]), m.Float(rows[2]))


def _interleaved_components(m, directions):
    """x, y, z of (N, 3) directions read in place from one flat Float (no copy if already aligned float32)."""
    import drjit as dr

    d = backend.aligned(np.asarray(directions).reshape(-1, 3), np.float32)
    if d.shape[0] == 0:
        return [None] * 3, 0
    flat = m.Float(d.reshape(-1))  # zero-copy view of a float32 C-ordered buffer
    index = dr.arange(m.UInt32, d.shape[0]) * 3
    return [dr.gather(m.Float, flat, index + k) for k in range(3)], d.shape[0]


def _scale(degree: int, convolve: bool) -> np.ndarray:
    return clamped_cosine_per_coefficient(degree) if convolve else np.ones((degree + 1) ** 2)


def _coefficient_array(m, coefficients, scale):
    """(degree, channels, Float of (K * C) float32 scaled coefficients, row-major)."""
    c = np.asarray(coefficients, dtype=np.float64)
    if c.ndim == 1:
        c = c[:, None]
    if c.ndim != 2:
        raise ValueError(f"coefficients must have shape (K,) or (K, C), got {c.shape}")
    degree = degree_of(c.shape[0])
    c = c * scale(degree)[:, None]
    return degree, c.shape[1], m.Float(backend.aligned(c.ravel(), np.float32))


def _weighted_sum(m, x, y, z, degree: int, n_channels: int, flat) -> list:
    """[sum_i flat[i, c] Y_i(x, y, z) for c in channels], traced, not evaluated."""
    import drjit as dr

    diag, sub, a, b = recurrence_coefficients(degree)

    def coefficient(l, mm, c):
        return dr.gather(m.Float, flat, (l * (l + 1) + mm) * n_channels + c)

    acc = None
    cos_m = sin_m = None  # Re / Im of (x + i y)^m
    q_mm = None
    for mm in range(degree + 1):
        # q_l^m by the normalised recurrence, folded into per-channel sums over l
        q_mm = dr.full(m.Float, diag[0], dr.width(x)) if mm == 0 else diag[mm] * q_mm
        cos_sum = [coefficient(mm, mm, c) * q_mm for c in range(n_channels)]
        sin_sum = [coefficient(mm, -mm, c) * q_mm for c in range(n_channels)] if mm else None
        q_prev2, q_prev = None, q_mm
        for l in range(mm + 1, degree + 1):
            if l == mm + 1:
                q = sub[mm] * z * q_mm
            else:
                q = float(a[l, mm]) * z * q_prev - float(b[l, mm]) * q_prev2
            q_prev2, q_prev = q_prev, q
            cos_sum = [dr.fma(coefficient(l, mm, c), q, cos_sum[c]) for c in range(n_channels)]
            if mm:
                sin_sum = [dr.fma(coefficient(l, -mm, c), q, sin_sum[c]) for c in range(n_channels)]
        if mm == 0:
            acc = cos_sum
            continue
        if mm == 1:
            cos_m, sin_m = x, y
        else:
            cos_m, sin_m = dr.fma(x, cos_m, -y * sin_m), dr.fma(x, sin_m, y * cos_m)
        acc = [dr.fma(cos_m, cos_sum[c], dr.fma(sin_m, sin_sum[c], acc[c])) for c in range(n_channels)]
    return acc


def evaluate_dr(directions, coefficients, *, convolve: bool) -> list:
    """Dr.Jit list of per-channel Floats: sum_i k_i c_i Y_i(d), k = Ahat (convolve) or 1.

    Parameters
    ----------
    directions : Array3f, or array_like (N, 3)
        Unit vectors, world frame (``harness.conventions``).
    coefficients : array_like (K,) or (K, C)
        SH coefficients, K = (L+1)^2; uploaded as one Dr.Jit array.
    convolve : bool
        Multiply band l by the clamped-cosine Ahat_l (irradiance) or not (radiance).

    Returns
    -------
    list of C Dr.Jit Floats of width N, traced and not yet evaluated (so the
    caller can fuse more arithmetic into the same kernel).
    """
    m = backend.array_types()
    d = _as_array3f(m, directions)
    degree, n_channels, flat = _coefficient_array(m, coefficients, lambda L: _scale(L, convolve))
    return _weighted_sum(m, d.x, d.y, d.z, degree, n_channels, flat)


def irradiance_dr(normals, coefficients) -> list:
    """Irradiance E(n) [W m^-2] as C Dr.Jit Floats (traced) from an Array3f of normals."""
    return evaluate_dr(normals, coefficients, convolve=True)


def shade_lambertian_dr(normals, coefficients, albedo):
    """Lambertian radiance ``albedo / pi * E(n)`` as a Dr.Jit Array3f, one fused kernel.

    Parameters
    ----------
    normals : Array3f (N,)
        Unit shading normals, world frame.
    coefficients : array_like (K, 3)
        Radiance SH coefficients, RGB.
    albedo : Array3f (N,) or (1,), or a sequence of 3 floats
        Diffuse reflectance; a constant RGB is uploaded as one Dr.Jit array
        (not a literal), so a new albedo reuses the kernel.

    Returns
    -------
    Array3f (N,) [W m^-2 sr^-1], traced (evaluate it with :func:`eval_wide`, or ``dr.eval``).
    """
    import drjit as dr

    m = backend.array_types()
    e = evaluate_dr(normals, coefficients, convolve=True)
    if len(e) != 3:
        raise ValueError(f"coefficients must be RGB, shape (K, 3), got {len(e)} channels")
    if not isinstance(albedo, m.Array3f):
        rgb = np.asarray(albedo, dtype=np.float32).reshape(3)
        values = m.Float(backend.aligned(rgb))
        albedo = m.Array3f(*(dr.gather(m.Float, values, k) for k in range(3)))
    inv_pi = 1.0 / math.pi
    return m.Array3f(e[0] * albedo.x * inv_pi, e[1] * albedo.y * inv_pi, e[2] * albedo.z * inv_pi)


def _components(m, directions):
    """(x, y, z) Dr.Jit Floats and N for an Array3f or an (N, 3) array (read in place)."""
    import drjit as dr

    if isinstance(directions, m.Array3f):
        return (directions.x, directions.y, directions.z), dr.width(directions)
    return _interleaved_components(m, directions)


def eval_wide(*values) -> None:
    """``dr.eval(*values)`` and wait, the kernel compiled with vectors of at least a cache line
    (:func:`harness.backend.wide_llvm_vectors`: 16 float32 lanes on an AVX2 CPU instead of 8; the same bits,
    whole-line stores)."""
    import drjit as dr

    with backend.wide_llvm_vectors():
        dr.eval(*values)
    dr.sync_thread()  # the LLVM back-end runs kernels asynchronously


def _channel_major_numpy(m, channels, n: int) -> np.ndarray:
    """Evaluate C traced Floats of width N in one kernel; return an (N, C) view of (C, N) numpy storage."""
    # One kernel with C outputs, then one copy per channel into one buffer.
    # (Scattering the channels into one Dr.Jit buffer launches a kernel per
    # scatter, each recomputing the sum; an Array3f conversion copies too.)
    eval_wide(*channels)
    out = np.empty((len(channels), n), np.float32)
    for c, value in enumerate(channels):
        out[c] = value.numpy()
    return out.T


def _evaluate_numpy(directions, coefficients, convolve: bool) -> np.ndarray:
    m = backend.array_types()
    degree, n_channels, flat = _coefficient_array(m, coefficients, lambda L: _scale(L, convolve))
    (x, y, z), n = _components(m, directions)
    if n == 0:
        return np.zeros((0, n_channels), np.float32)
    return _channel_major_numpy(m, _weighted_sum(m, x, y, z, degree, n_channels, flat), n)


def irradiance(normals, coefficients) -> np.ndarray:
    """Irradiance E(n) [W m^-2] (N, C) float32 from radiance coefficients (K, C).

    ``normals`` (N, 3) unit vectors, world frame (or a Dr.Jit Array3f).
    E(n) = sum_l Ahat_l sum_m L_lm Y_lm(n). The result is a transposed view of
    channel-major storage (``np.ascontiguousarray`` it for row-major).
    """
    return _evaluate_numpy(normals, coefficients, convolve=True)


def radiance(directions, coefficients) -> np.ndarray:
    """Reconstructed radiance L'(s) = sum_i L_i Y_i(s), (N, C) float32 (a view, as above)."""
    return _evaluate_numpy(directions, coefficients, convolve=False)


def shade_lambertian(normals, coefficients, albedo) -> np.ndarray:
    """Lambertian radiance ``albedo / pi * E(n)`` (N, 3) float32, one fused kernel, numpy in and out.

    Parameters
    ----------
    normals : array_like (N, 3) or Array3f
        Unit shading normals, world frame; float32 C-ordered input is read in place.
    coefficients : array_like (K, 3)
        Radiance SH coefficients, RGB.
    albedo : array_like (N, 3) or (3,)
        Diffuse reflectance per point, or one RGB for all.

    Returns
    -------
    ndarray (N, 3) float32 [W m^-2 sr^-1], a transposed view of channel-major storage.
    """

    m = backend.array_types()
    (x, y, z), n = _components(m, normals)
    a = np.asarray(albedo, dtype=np.float32)
    if a.shape not in ((3,), (n, 3)):
        raise ValueError(f"albedo must have shape (3,) or ({n}, 3), got {a.shape}")
    if n == 0:
        return np.zeros((0, 3), np.float32)
    if a.shape == (3,):
        albedo_dr = a
    else:
        (ax, ay, az), _ = _interleaved_components(m, a)
        albedo_dr = m.Array3f(ax, ay, az)
    shaded = shade_lambertian_dr(m.Array3f(x, y, z), coefficients, albedo_dr)
    return _channel_major_numpy(m, [shaded.x, shaded.y, shaded.z], n)
