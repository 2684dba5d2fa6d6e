"""Glossy (GGX, F = 1) shading of a G-buffer: SH zonal filtering and the engines' split-sum.

Every method estimates the outgoing radiance of a white GGX reflector (Mitsuba's
``roughconductor`` with ``material = "none"``: F = 1, separable Smith G)

    L_o(wo) = int L(l) f(wo, l) (n . l) dl  ~=  Lbar(d) * A(n . wo, alpha)      [W m^-2 sr^-1]

as a lobe-averaged radiance ``Lbar`` at a lookup direction ``d`` times the DFG
(env-BRDF) directional albedo ``A(mu, alpha) = int f (n . l) dl`` of
:mod:`harness.materials.dfg`. The lobe is the GGX lobe with n = v, the kernel
``K(r . l) = D(h) (r . l)``, ``h = normalize(r + l)``, zonal about the
reflection vector ``r = reflect(-wo, n) = 2 (n . wo) n - wo``. The methods
differ in how ``Lbar`` is formed, and each is named by a string
(:data:`GLOSSY_METHODS`, the ``glossy_method`` of a result row):

``zonal``
    ``Lbar(d) = sum_l Lambda_l(alpha) sum_m L_lm Y_lm(d)`` at ``d = r``: the SH
    radiance filtered by the lobe's zonal coefficients
    (:func:`harness.materials.lobes.ggx_zonal_coefficients`, Lambda_0 = 1;
    by Funk-Hecke this is ``int L K / int K`` for the radiance's band-limited part).
``zonal-frostbite``
    the same at the dominant direction ``normalize(lerp(n, r, (1 - a)(sqrt(1 - a) + a)))``
    (Lagarde & de Rousiers 2014, Frostbite).
``zonal-filament``
    the same at ``normalize(mix(r, n, a^2))`` (Filament, three.js).
``split-sum``
    not an SH method: the engines' prefiltered environment (Karis 2013).
    ``Lbar(r)`` is the bilinear lookup, in Mitsuba's mapping, of a lat-long map
    that holds the exact convolution of the full-resolution envmap bitmap with
    ``K`` normalised (:func:`prefilter_environment`); the n = v = r assumption
    is the one the engines make.

All four are ``d = normalize(n + t (r - n))`` with one weight ``t(alpha)``
(1, Frostbite's, ``1 - a^2``, 1), so one traced Dr.Jit kernel per method
kind, vectorised over every sub-sample of every covered pixel. Coefficients,
lobe scales, the DFG column, ``t``, the prefiltered texels, their size and the
map's rotation all travel as Dr.Jit arrays or opaque scalars, never as Python
literals: a new coefficient set, alpha or map reuses the compiled kernel
(DESIGN.md section 3, "Dr.Jit details").

Limits: ``alpha = 0`` is the mirror (Lambda_l = 1: the SH reconstruction at
``r``; split-sum: the bitmap itself at ``r``; A = 1). Where ``n . wo <= 0``
the result is 0, as Mitsuba's one-sided BSDFs give.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .. import backend
from .gbuffer import GBuffer

# --------------------------------------------------------------------------- methods


def _t_reflection(alpha: float) -> float:
    return 1.0


def _t_frostbite(alpha: float) -> float:
    a = min(max(float(alpha), 0.0), 1.0)
    return (1.0 - a) * (math.sqrt(1.0 - a) + a)


def _t_filament(alpha: float) -> float:
    a = min(max(float(alpha), 0.0), 1.0)
    return 1.0 - a * a


@dataclass(frozen=True)
class GlossyMethod:
    """One way to shade the GGX lobe; see the module docstring.

    Attributes
    ----------
    name : str
        The ``glossy_method`` string.
    lighting : {"sh", "prefiltered"}
        What it reads: radiance SH coefficients, or the envmap's prefiltered bitmap.
    direction_weight : callable alpha -> t
        Lookup direction ``normalize(n + t (r - n))``: t = 1 is the reflection vector.
    summary : str
    """

    name: str
    lighting: str
    direction_weight: Callable[[float], float]
    summary: str


GLOSSY_METHODS: dict[str, GlossyMethod] = {m.name: m for m in (
    GlossyMethod("zonal", "sh", _t_reflection, "SH radiance times GGX zonal Lambda_l(alpha) at r, times A"),
    GlossyMethod("zonal-frostbite", "sh", _t_frostbite,
                 "zonal at lerp(n, r, (1-a)(sqrt(1-a)+a)) (Frostbite dominant direction), times A"),
    GlossyMethod("zonal-filament", "sh", _t_filament, "zonal at mix(r, n, a^2) (Filament dominant direction), times A"),
    GlossyMethod("split-sum", "prefiltered", _t_reflection,
                 "engines' split-sum: n=v=r GGX-prefiltered envmap at r, times A"),
)}
"""The glossy methods by name (insertion order is the report order)."""


def glossy_method(name: str) -> GlossyMethod:
    """The :class:`GlossyMethod` called ``name``; ``ValueError`` naming the choices otherwise."""
    if not isinstance(name, str):
        raise TypeError(f"glossy method must be a string, got {type(name).__name__}")
    try:
        return GLOSSY_METHODS[name]
    except KeyError:
        raise ValueError(f"unknown glossy method {name!r}; choose one of {', '.join(GLOSSY_METHODS)}") from None


def material_alpha(material) -> float:
    """The GGX alpha a :class:`harness.materials.Material` is shaded with here: its ``alpha`` for ``ggx``,
    0 for ``mirror``; ``ValueError`` for the others (``diffuse`` is :func:`harness.render.shade_sh`'s,
    ``plastic`` is a coat over a diffuse base, not one lobe)."""
    if material.kind == "mirror":
        return 0.0
    if material.kind == "ggx" and material.alpha is not None:
        return _check_alpha(material.alpha)
    raise ValueError(f"material {material.name!r} ({material.kind}) is not a single GGX lobe: the glossy methods "
                     "shade ggx:ALPHA and mirror")


def _check_alpha(alpha) -> float:
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float, np.integer, np.floating)):
        raise TypeError(f"alpha must be a number, got {type(alpha).__name__}")
    alpha = float(alpha)
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha (GGX microfacet roughness, Mitsuba's `alpha`) must be in [0, 1], got {alpha}")
    return alpha


# --------------------------------------------------------------------------- lobe and DFG data


def zonal_scales(alpha: float, degree: int, lobe: Callable | None = None) -> np.ndarray:
    """Lambda_l(alpha) for l = 0..degree, (degree+1,) float64; all 1 at alpha = 0 (the mirror).

    ``lobe(alpha, l_max)`` defaults to :func:`harness.materials.lobes.ggx_zonal_coefficients`.
    """
    alpha = _check_alpha(alpha)
    if alpha == 0.0:
        return np.ones(degree + 1)
    if lobe is None:
        from ..materials.lobes import ggx_zonal_coefficients as lobe
    scales = np.asarray(lobe(alpha, degree), dtype=np.float64).reshape(-1)
    if scales.shape != (degree + 1,):
        raise ValueError(f"zonal coefficients for degree {degree} must have shape ({degree + 1},), got {scales.shape}")
    return scales


_DFG_DEFAULT: dict = {}


def _default_dfg():
    if "table" not in _DFG_DEFAULT:
        from ..materials.dfg import dfg_table

        _DFG_DEFAULT["table"] = dfg_table(shadowing="separable")
    return _DFG_DEFAULT["table"]


# --------------------------------------------------------------------------- GGX lobe and prefiltering


def ggx_lobe_half_width(alpha: float) -> float:
    """Angle [rad] from r at which ``D(h)`` falls to half its peak: ``2 atan(alpha sqrt(sqrt(2) - 1))``."""
    return 2.0 * math.atan(float(alpha) * math.sqrt(math.sqrt(2.0) - 1.0))


SAMPLES_PER_HALF_WIDTH = 8
"""Output texels a lobe half width (:func:`prefiltered_size`): the lookup's bilinear interpolation error
shrinks with it (see :func:`prefilter_environment`)."""

MAX_TEXEL_ANGLE = math.pi / 64
"""Largest output texel spacing [rad]: the lobe's kink at the horizon (r . l = 0), sharp for rough lobes,
makes a sun crossing r's horizon a kink of the prefiltered map that the lobe's half width does not see."""


def prefiltered_size(alpha: float, height: int, width: int, samples_per_half_width: float = SAMPLES_PER_HALF_WIDTH,
                     max_texel_angle: float = MAX_TEXEL_ANGLE) -> tuple[int, int]:
    """(H_out, W_out) of the prefiltered map for a source of (height, width) texels.

    Row spacing ``pi / (H_out - 1)`` and column spacing ``2 pi / W_out`` at most
    ``min(half_width / samples_per_half_width, max_texel_angle)``, never finer
    than the source; W_out divides ``width`` (the columns come out of an FFT at
    the source's columns).

    Examples
    --------
    >>> prefiltered_size(0.3, 512, 1024), prefiltered_size(1.0, 512, 1024)
    ((67, 256), (65, 128))
    """
    step = min(ggx_lobe_half_width(alpha) / samples_per_half_width, max_texel_angle)
    h_out = min(height, max(3, math.ceil(math.pi / step) + 1))
    k = 1
    while width % (2 * k) == 0 and 2.0 * math.pi * 2 * k / width <= step and width // (2 * k) >= 4:
        k *= 2
    return h_out, width // k


KINK_POINT_SPACING = math.pi / 128
"""Largest Gauss point spacing [rad] of the far-field texel rule: the lobe's kink at the horizon (r . l = 0)
converges slowest (one point a texel: 3e-4 relative on a 65 x 128 map at alpha = 1; two: 9e-5)."""

NEAR_HALF_WIDTHS = 8
"""Texel cells within this many lobe half widths (plus a texel) of theta_r get the near-field rule."""


def _sub_samples(alpha: float, height: int) -> tuple[int, int]:
    """(far, near) Gauss points per texel side: far enough for the horizon kink (at most 4); near, in the
    rows about the lobe's peak, 3 points a lobe half width as well (at most 8)."""
    spacing = math.pi / (height - 1)
    far = int(min(4, max(1, math.ceil(spacing / KINK_POINT_SPACING - 1e-9))))
    near = int(min(8, max(far, math.ceil(3.0 * spacing / ggx_lobe_half_width(alpha) - 1e-9))))
    return far, near


class _CellRule:
    """An n x n Gauss-Legendre rule on every texel cell, and the bilinear hats' shares in the Fourier domain.

    Cell c (rows c, c + 1) has theta nodes ``(c + f_g) dtheta``; cell c' (columns c', c' + 1) phi nodes
    ``(c' + 0.5 + f_h) dphi``. A node gives ``1 - f`` of its weight to the cell's first texel and ``f`` to
    the second. Along phi that is, per node h, the factor ``(1 - f_h) + f_h exp(-2 pi i k / W)`` on the
    node row's spectrum; along theta the source spectrum is taken to the nodes' rows,
    ``(1 - f_g) S_c + f_g S_{c+1}``, so each node row meets the texels it shares.
    """

    def __init__(self, n: int, spectrum: np.ndarray, width: int, phi_r0: float):
        nodes, gauss_w = np.polynomial.legendre.leggauss(n)
        height = spectrum.shape[0]
        self.n, self.width = n, width
        f = 0.5 * (nodes + 1.0)
        gw = 0.5 * gauss_w
        d_theta, d_phi = math.pi / (height - 1), 2.0 * math.pi / width
        self.theta = ((np.arange(height - 1)[:, None] + f[None, :]) * d_theta).ravel()  # (H-1) n, cell-major
        self.row_w = np.tile(d_theta * gw, height - 1) * np.sin(self.theta)
        phi = (np.arange(width)[:, None] + 0.5 + f[None, :]) * d_phi - phi_r0  # (W, n)
        # 1 - r . l = 2 sin^2((theta_r - theta)/2) + 2 sin(theta_r) sin(theta) sin^2(dphi/2): no cancellation
        self.sin2_half_phi = (np.sin(0.5 * phi) ** 2).ravel()
        self.col_w = np.tile(d_phi * gw, width)
        frequency = np.arange(width // 2 + 1)
        self.col_factor = (1.0 - f)[:, None] + f[:, None] * np.exp(-2j * math.pi * frequency / width)[None, :]
        self.node_spectrum = ((1.0 - f)[None, :, None, None] * spectrum[:-1, None]
                              + f[None, :, None, None] * spectrum[1:, None]).reshape(-1, *spectrum.shape[1:])

    def correlate(self, c0: int, c1: int, theta_r: float, a2: float):
        """(sum over cells c0..c1-1 of the hat-weighted lobe times the source, per output column's spectrum
        (W/2+1, C); the weights' total), the lobe up to its constant a^2 / pi."""
        if c1 <= c0:
            return 0.0, 0.0
        rows = slice(c0 * self.n, c1 * self.n)
        theta = self.theta[rows]
        a = 2.0 * np.sin(0.5 * (theta_r - theta)) ** 2
        b = 2.0 * math.sin(theta_r) * np.sin(theta)
        u = np.multiply.outer(b, self.sin2_half_phi)  # 1 - t
        u += a[:, None]
        den = u * (0.5 * (1.0 - a2))
        den += a2  # (r . h)^2 (a^2 - 1) + 1 = a^2 + (1 - a^2) (1 - t) / 2
        den *= den
        k = np.subtract(1.0, u, out=u)
        np.maximum(k, 0.0, out=k)  # t > 0 only
        k /= den
        k *= self.row_w[rows, None]
        k *= self.col_w[None, :]
        total = k.sum()
        spectrum = np.fft.rfft(k.reshape(len(theta), self.width, self.n), axis=1)  # per phi node h
        weights = np.einsum("rkh,hk->rk", spectrum, self.col_factor)
        # out[q] = sum_i L[i] w[i - q]  ->  FFT: L_hat * conj(w_hat)
        return np.einsum("rk,rkc->kc", np.conj(weights), self.node_spectrum[rows]), total


@dataclass(frozen=True, eq=False)
class PrefilteredEnvironment:
    """A lat-long map of ``int L K(r . l) dl / int K`` at every texel direction r.

    Attributes
    ----------
    bitmap : ndarray (H, W, 3) float32
        Lobe-averaged radiance [W m^-2 sr^-1], emitter local frame, Mitsuba's
        lat-long layout (row j at v = j / (H - 1), column i at u = (i + .5) / W,
        read bilinearly as the ``envmap`` emitter reads its bitmap).
    to_world : ndarray (3, 3) float64
        The source Environment's rotation (the convolution is zonal, so it commutes).
    alpha : float
        GGX roughness; 0 means the source bitmap itself.
    """

    bitmap: np.ndarray
    to_world: np.ndarray
    alpha: float

    def eval(self, directions) -> np.ndarray:
        """Lobe-averaged radiance (N, 3) float64 at world directions (N, 3) — numpy reference of the kernel's lookup."""
        from .. import conventions as cv
        from ..envmap.environment import bilinear_lookup

        u, v = cv.direction_to_uv(np.asarray(directions, dtype=np.float64) @ self.to_world)
        return bilinear_lookup(self.bitmap, u, v)


def prefilter_bitmap(bitmap, alpha: float, *, size: tuple[int, int] | None = None,
                     sub_samples: int | None = None) -> np.ndarray:
    """Exact convolution of a Mitsuba lat-long bitmap with the normalised n = v GGX lobe.

    Parameters
    ----------
    bitmap : array_like (H, W, C)
        Radiance texels, Mitsuba's layout; the radiance function is their
        bilinear interpolation (``harness.conventions``).
    alpha : float in (0, 1]
    size : (H_out, W_out), optional
        Output texels (default :func:`prefiltered_size`); ``W`` must be a multiple of ``W_out``.
    sub_samples : int, optional
        Gauss-Legendre points per texel side for every texel's weight. Default: in the texel rows within
        8 lobe half widths of r, 3 points a lobe half width (at most 8); elsewhere a spacing of pi / 128 at
        most (the horizon kink; at most 4).

    Returns
    -------
    ndarray (H_out, W_out, C) float64: ``sum_ij w_ij(r) L_ij / sum_ij w_ij(r)`` at each output texel's
    direction r, with ``w_ij(r) = int hat_ij(l) K(r . l) dl`` (``hat_ij`` the bilinear basis function of
    texel ij) by a product Gauss rule on each texel cell.

    Notes
    -----
    The kernel is zonal, so for an output row at polar angle theta_r the weight
    of texel ij depends on its row and on ``phi_i - phi_r`` only: the row's
    output is, for each source row, a circular correlation along phi, done by
    FFT (one (H, W) weight array per output row, cost O(H_out H W log W)).
    Normalising by the same weights makes a constant map come back exactly.
    """
    b = np.asarray(bitmap, dtype=np.float64)
    if b.ndim != 3 or b.shape[0] < 2:
        raise ValueError(f"bitmap must have shape (H >= 2, W, C), got {b.shape}")
    alpha = _check_alpha(alpha)
    if alpha == 0.0:
        raise ValueError("alpha = 0 is the mirror: look the bitmap up directly (no prefiltering)")
    height, width, _ = b.shape
    h_out, w_out = prefiltered_size(alpha, height, width) if size is None else (int(size[0]), int(size[1]))
    if h_out < 2 or w_out < 1 or width % w_out:
        raise ValueError(f"output size ({h_out}, {w_out}) must have >= 2 rows and columns dividing {width}")
    far, near = _sub_samples(alpha, height) if sub_samples is None else (int(sub_samples),) * 2
    d_theta = math.pi / (height - 1)
    phi_r0 = math.pi / w_out  # the first output column; the FFT gives the others at the source's spacing
    spectrum = np.fft.rfft(b, axis=1)  # (H, W/2+1, C)
    rules = {n: _CellRule(n, spectrum, width, phi_r0) for n in {far, near}}
    near_window = NEAR_HALF_WIDTHS * ggx_lobe_half_width(alpha) + d_theta
    step = width // w_out
    out = np.empty((h_out, w_out, b.shape[2]))
    a2 = alpha * alpha

    def output_row(j: int) -> None:
        theta_r = j * (math.pi / (h_out - 1))
        # only cells within pi/2 of theta_r reach r's hemisphere (r . l <= cos(theta - theta_r))
        c0 = max(0, math.floor((theta_r - 0.5 * math.pi) / d_theta))
        c1 = min(height - 1, math.ceil((theta_r + 0.5 * math.pi) / d_theta))
        n0 = min(max(c0, math.floor((theta_r - near_window) / d_theta)), c1)
        n1 = max(min(c1, math.ceil((theta_r + near_window) / d_theta)), n0)
        parts = [rules[far].correlate(c0, n0, theta_r, a2), rules[near].correlate(n0, n1, theta_r, a2),
                 rules[far].correlate(n1, c1, theta_r, a2)]
        correlation = sum(p[0] for p in parts)
        total = sum(p[1] for p in parts)
        out[j] = np.fft.irfft(correlation, n=width, axis=0)[::step] / total

    # each output row alone, in a fixed order within it: the same bits on any number of threads
    backend.run_parallel(output_row, range(h_out), backend.worker_threads())
    return out


_PREFILTER_CACHE: dict = {}
_PREFILTER_CACHE_SIZE = 16
_PREFILTER_LOCK = threading.Lock()  # a sweep's groups may shade from several threads


PREFILTER_CACHE_FORMAT = 1


def _cached_prefilter(env, alpha: float, size, sub_samples) -> np.ndarray:
    """:func:`prefilter_bitmap` of ``env``'s bitmap (float32), cached on disk (``$SHBENCH_CACHE_DIR/prefiltered``,
    else ``~/.cache/shbench/prefiltered``), keyed by the bitmap's content, alpha, the size and points, and
    this module's source."""
    import os
    import sys
    from pathlib import Path

    from .cache import ArrayCache, cache_key, source_hash

    root = os.environ.get("SHBENCH_CACHE_DIR")
    directory = (Path(root).expanduser() if root else Path.home() / ".cache" / "shbench") / "prefiltered"
    cache = ArrayCache(directory, label="prefiltered", format=PREFILTER_CACHE_FORMAT, dtypes={"bitmap": np.float32})
    inputs = {"format": PREFILTER_CACHE_FORMAT, "bitmap": _bitmap_hash(env.bitmap), "alpha": float(alpha),
              "size": None if size is None else [int(x) for x in size],
              "sub_samples": None if sub_samples is None else int(sub_samples),
              "code": source_hash(sys.modules[__name__])}
    key = cache_key(inputs)
    found = cache.load_arrays(key, ("bitmap",))
    if found is not None:
        return found[0]["bitmap"]
    bitmap = prefilter_bitmap(env.bitmap, alpha, size=size, sub_samples=sub_samples).astype(np.float32)
    cache.store_arrays(key, {"bitmap": bitmap}, {"inputs": inputs})
    return bitmap


def _bitmap_hash(bitmap) -> str:
    import hashlib

    b = np.ascontiguousarray(bitmap)
    return hashlib.sha256(repr((b.dtype.str, b.shape)).encode() + b.tobytes()).hexdigest()


def prefilter_environment(env, alpha: float, *, size: tuple[int, int] | None = None,
                          sub_samples: int | None = None) -> PrefilteredEnvironment:
    """The split-sum's prefiltered map of an :class:`harness.envmap.Environment` for ``alpha``.

    alpha = 0 returns the bitmap itself (the mirror). Results are kept per
    (content hash, alpha, size, sub_samples), the last 16.

    Accuracy, as tests/test_glossy_shading.py measures it against direct
    summation of the lobe over 12-24 Gauss points a texel side: the texels
    of the map (:func:`prefilter_bitmap` with its default points) agree to
    within 1e-4 relative, on maps with a texel 200-300x the rest, for alpha
    from 0.01 to 1. The lookup between texels is bilinear, as the engines'
    is; at the default size (:func:`prefiltered_size`) it adds at most 0.3 %
    of the map's largest value next to a 4 degree sun. So the looked-up
    lighting term is the exact n = v = r convolution to within that.
    """
    alpha = _check_alpha(alpha)
    key = (env.content_hash(), alpha, size, sub_samples)
    with _PREFILTER_LOCK:
        cached = _PREFILTER_CACHE.get(key)
    if cached is not None:
        return cached
    if alpha == 0.0:
        bitmap = np.asarray(env.bitmap, dtype=np.float32)
    else:
        bitmap = _cached_prefilter(env, alpha, size, sub_samples)
    result = PrefilteredEnvironment(bitmap, np.asarray(env.to_world, dtype=np.float64), alpha)
    with _PREFILTER_LOCK:
        while len(_PREFILTER_CACHE) >= _PREFILTER_CACHE_SIZE:
            _PREFILTER_CACHE.pop(next(iter(_PREFILTER_CACHE)))
        _PREFILTER_CACHE[key] = result
    return result


# --------------------------------------------------------------------------- Dr.Jit kernels


def _upload(m, values, dtype=np.float32):
    """A Dr.Jit array holding ``values`` (flattened): data the kernel gathers from, never literals."""
    return (m.Float if dtype == np.float32 else m.UInt32)(backend.aligned(np.ravel(values), dtype))


def _dfg_albedo_dr(m, mu, array, n_mu: int, offset: int):
    """Linear interpolation of a DFG column (``array[offset:offset + n_mu]``, at texel centres (i + 0.5) / n_mu,
    clamped to the edge texels, as :meth:`DFGTable.albedo`) at mu; 0 where mu <= 0 (one-sided BSDF)."""
    import drjit as dr

    x = dr.clip(mu * n_mu - 0.5, 0.0, n_mu - 1.0)
    i0 = dr.minimum(m.UInt32(x), n_mu - 2)
    frac = x - m.Float(i0)
    a0 = dr.gather(m.Float, array, i0 + offset)
    a1 = dr.gather(m.Float, array, i0 + (offset + 1))
    return dr.select(mu > 0.0, dr.fma(frac, a1 - a0, a0), 0.0)


def _lookup_direction_dr(m, normals, outgoing, t):
    """(d, n . wo): ``d = normalize(n + t (r - n))``, ``r = 2 (n . wo) n - wo``; t an opaque Float."""
    import drjit as dr

    mu = dr.dot(normals, outgoing)
    r = 2.0 * mu * normals - outgoing
    return dr.normalize(dr.fma(t, r - normals, normals)), mu


def _bilinear_latlong_dr(m, d, texels, size, rotation):
    """Mitsuba's bilinear envmap lookup in the kernel: ``texels`` (H W 3,) Float, ``size`` UInt32 [H, W],
    ``rotation`` Float (9,) to_world row-major; the world direction d is taken to the local frame first."""
    import drjit as dr

    rot = [dr.gather(m.Float, rotation, k) for k in range(9)]
    # local = to_world^T d  (Environment.eval: d @ to_world)
    x = rot[0] * d.x + rot[3] * d.y + rot[6] * d.z
    y = rot[1] * d.x + rot[4] * d.y + rot[7] * d.z
    z = rot[2] * d.x + rot[5] * d.y + rot[8] * d.z
    height = dr.gather(m.UInt32, size, 0)
    width = dr.gather(m.UInt32, size, 1)
    u = dr.atan2(x, -z) * (0.5 / math.pi)
    u = u - dr.floor(u)
    v = dr.safe_acos(y) * (1.0 / math.pi)
    fx = u * m.Float(width) - 0.5
    x0 = dr.floor(fx)
    tx = fx - x0
    i0 = dr.select(x0 < 0.0, width - 1, m.UInt32(dr.maximum(x0, 0.0)))
    i0 = dr.select(i0 >= width, i0 - width, i0)
    i1 = dr.select(i0 + 1 >= width, 0, i0 + 1)
    fy = dr.clip(v * m.Float(height - 1), 0.0, m.Float(height - 1))
    j0 = dr.minimum(m.UInt32(fy), height - 2)
    ty = fy - m.Float(j0)
    j1 = j0 + 1
    out = []
    for c in range(3):
        def texel(j, i):
            return dr.gather(m.Float, texels, (j * width + i) * 3 + c)
        top = dr.lerp(texel(j0, i0), texel(j0, i1), tx)
        bottom = dr.lerp(texel(j1, i0), texel(j1, i1), tx)
        out.append(dr.lerp(top, bottom, ty))
    return out


def _dfg_table_column(alpha: float, dfg):
    """(column at the table's mu nodes for alpha, n_mu); the kernel's lerp in mu of it is the table's bilinear."""
    table = _default_dfg() if dfg is None else dfg
    mu = np.asarray(table.mu, dtype=np.float64)
    n_mu = mu.shape[0]
    if n_mu < 2 or not np.allclose(mu, (np.arange(n_mu) + 0.5) / n_mu, rtol=0, atol=1e-12):
        raise ValueError("the DFG table's mu must be texel centres (i + 0.5) / n_mu, n_mu >= 2 (dfg_table's layout)")
    if alpha == 0.0:
        return np.ones(n_mu), n_mu
    return np.asarray(table.albedo(mu, np.full_like(mu, alpha)), dtype=np.float64), n_mu


def _as_array3f(m, values):
    if isinstance(values, m.Array3f):
        return values
    d = np.asarray(values, dtype=np.float32).reshape(-1, 3)
    return m.Array3f(backend.aligned(d.T))


def shade_glossy_dr(normals, outgoing, *, method: str, alpha: float, coefficients=None, prefiltered=None,
                    dfg=None, lobe=None):
    """Glossy outgoing radiance as a traced Dr.Jit ``Array3f``: one fused kernel per method kind.

    Parameters
    ----------
    normals : Array3f (N,), or array_like (N, 3)
        Unit shading normals n, world frame.
    outgoing : Array3f (N,), or array_like (N, 3)
        Unit directions wo from the surface towards the camera, world frame.
    method : str
        A key of :data:`GLOSSY_METHODS`.
    alpha : float in [0, 1]
        GGX microfacet roughness (Mitsuba's ``alpha``; engines' roughness squared); 0 is the mirror.
    coefficients : SHCoefficients or array ((L+1)^2, 3), for the SH methods
        Radiance SH coefficients L_lm, world frame (``harness.conventions``).
    prefiltered : PrefilteredEnvironment, for ``split-sum``
        From :func:`prefilter_environment` with the same ``alpha``.
    dfg : DFGTable, optional
        Default ``harness.materials.dfg.dfg_table(shadowing="separable")`` (Mitsuba's G).
    lobe : callable (alpha, l_max) -> (l_max+1,), optional
        Zonal coefficients; default ``harness.materials.lobes.ggx_zonal_coefficients``.

    Returns
    -------
    Array3f (N,) [W m^-2 sr^-1], traced and not evaluated (evaluate with
    :func:`harness.sh.evaluate.eval_wide`).
    """
    import drjit as dr

    from ..conventions import degree_of
    from ..sh.evaluate import _coefficient_array, _weighted_sum
    from .shading import coefficient_values

    spec = glossy_method(method)
    alpha = _check_alpha(alpha)
    m = backend.array_types()
    n = _as_array3f(m, normals)
    wo = _as_array3f(m, outgoing)
    column, n_mu = _dfg_table_column(alpha, dfg)
    params = _upload(m, np.concatenate([[spec.direction_weight(alpha)], column]))
    t = dr.gather(m.Float, params, 0)
    d, mu = _lookup_direction_dr(m, n, wo, t)
    albedo = _dfg_albedo_dr(m, mu, params, n_mu, offset=1)  # the column follows t in the same array
    if spec.lighting == "sh":
        if coefficients is None:
            raise ValueError(f"glossy method {method!r} needs radiance SH coefficients (coefficients=)")
        values = coefficient_values(coefficients)
        degree = degree_of(values.shape[0])
        scales = zonal_scales(alpha, degree, lobe)
        per_coefficient = np.repeat(scales, 2 * np.arange(degree + 1) + 1)
        degree, n_channels, flat = _coefficient_array(m, values, lambda _L: per_coefficient)
        channels = _weighted_sum(m, d.x, d.y, d.z, degree, n_channels, flat)
    else:
        if not isinstance(prefiltered, PrefilteredEnvironment):
            raise ValueError(f"glossy method {method!r} needs a PrefilteredEnvironment (prefiltered=, "
                             "from prefilter_environment)")
        if abs(prefiltered.alpha - alpha) > 1e-12:
            raise ValueError(f"the prefiltered map is for alpha {prefiltered.alpha}, the material's is {alpha}")
        bitmap = prefiltered.bitmap
        channels = _bilinear_latlong_dr(m, d, _upload(m, bitmap), _upload(m, bitmap.shape[:2], np.uint32),
                                        _upload(m, prefiltered.to_world))
    return m.Array3f(channels[0] * albedo, channels[1] * albedo, channels[2] * albedo)


def glossy_radiance(gbuffer: GBuffer, *, method: str, alpha: float, coefficients=None, environment=None,
                    prefiltered=None, dfg=None, lobe=None) -> np.ndarray:
    """Glossy outgoing radiance (M, 3) float32 [W m^-2 sr^-1] of each covered pixel (sub-samples averaged).

    Parameters
    ----------
    gbuffer : GBuffer
        Normals and camera rays (:meth:`GBuffer.outgoing_dr`) of the covered pixels.
    method : str
        A key of :data:`GLOSSY_METHODS`.
    alpha : float in [0, 1]
        GGX microfacet roughness (Mitsuba's); 0 is the mirror.
    coefficients : SHCoefficients or array ((L+1)^2, 3)
        Radiance SH coefficients, world frame; the SH methods' lighting.
    environment : harness.envmap.Environment, optional
        ``split-sum``'s lighting, prefiltered here (:func:`prefilter_environment`, cached) ...
    prefiltered : PrefilteredEnvironment, optional
        ... or already prefiltered for this ``alpha``.
    dfg, lobe
        As :func:`shade_glossy_dr`.

    Returns
    -------
    ndarray (M, 3) float32, the rows in ``gbuffer.pixel_index`` order (``gbuffer.scatter`` makes the image).
    """
    from ..sh.evaluate import eval_wide

    spec = glossy_method(method)
    if gbuffer.n_covered == 0:
        return np.zeros((0, 3), np.float32)
    if spec.lighting == "prefiltered" and prefiltered is None:
        if environment is None:
            raise ValueError(f"glossy method {method!r} needs environment= (an Environment) or prefiltered=")
        prefiltered = prefilter_environment(environment, alpha)
    shaded = shade_glossy_dr(gbuffer.normals_dr(), gbuffer.outgoing_dr(), method=method, alpha=alpha,
                             coefficients=coefficients, prefiltered=prefiltered, dfg=dfg, lobe=lobe)
    channels = [shaded.x, shaded.y, shaded.z]
    eval_wide(*channels)
    out = np.stack([np.asarray(c, dtype=np.float32) for c in channels], axis=-1)
    return out.reshape(gbuffer.n_covered, gbuffer.samples_per_pixel, 3).mean(axis=1)


def shade_glossy(gbuffer: GBuffer, **kwargs) -> np.ndarray:
    """Glossy image (H, W, 3) float32 [W m^-2 sr^-1], zero outside ``gbuffer.mask``; arguments as
    :func:`glossy_radiance`."""
    return gbuffer.scatter(glossy_radiance(gbuffer, **kwargs))


# --------------------------------------------------------------------------- benchmark inputs


def benchmark_implementations(width: int = 1920, height: int = 1080, degree: int = 8, alpha: float = 0.3,
                              *, environment=None, seed: int = 1) -> dict:
    """Callables {name: f()} shading ``width x height`` random pixels, for paired timing (``bench.suite.time_paired``).

    ``"diffuse"`` is today's Lambertian kernel (:func:`harness.sh.evaluate.shade_lambertian_dr`) on the same
    normals and coefficients, the reference the glossy methods are timed against; the others are the keys
    of :data:`GLOSSY_METHODS`. Each call traces, compiles on first use, evaluates with
    :func:`harness.sh.evaluate.eval_wide` (which waits for the kernel), and keeps the result on the device.
    Normals are uniform on the sphere, wo uniform on each normal's hemisphere, coefficients the projection
    of ``environment`` (default the bundled ``city``) at ``degree``, its split-sum map prefiltered once here.
    """
    from ..envmap import load_environment
    from ..projection.quadrature import project_latlong
    from ..sh.evaluate import eval_wide, shade_lambertian_dr

    m = backend.array_types()
    rng = np.random.default_rng(seed)
    n = width * height
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    outgoing = rng.normal(size=(n, 3))
    outgoing /= np.linalg.norm(outgoing, axis=1, keepdims=True)
    outgoing *= np.sign(np.einsum("nk,nk->n", normals, outgoing))[:, None]
    normals_dr, outgoing_dr = _as_array3f(m, normals), _as_array3f(m, outgoing)
    albedo_dr = _as_array3f(m, np.ones((n, 3), np.float32))
    env = load_environment("city") if environment is None else environment
    coefficients = project_latlong(env.bitmap, degree, env.to_world)
    prefiltered = prefilter_environment(env, alpha)

    def glossy(method):
        def run():
            out = shade_glossy_dr(normals_dr, outgoing_dr, method=method, alpha=alpha, coefficients=coefficients,
                                  prefiltered=prefiltered)
            eval_wide(out.x, out.y, out.z)
            return out
        return run

    def diffuse():
        out = shade_lambertian_dr(normals_dr, coefficients, albedo_dr)
        eval_wide(out.x, out.y, out.z)
        return out

    return {"diffuse": diffuse, **{name: glossy(name) for name in GLOSSY_METHODS}}
