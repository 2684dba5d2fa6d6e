"""Noise-free sphere images of a lighting, for the truth and for predictions alike.

All three spheres of a protocol are convex, so their path-traced image is
a deterministic integral of the lighting (no visibility), computed here
without Monte Carlo noise:

* a ``diffuse`` sphere: the exact unshadowed irradiance of Mitsuba's bilinear
  envmap (:func:`harness.render.reference.reference_image`), albedo / pi x E;
* a glossy lobe (``roughconductor``, ``roughplastic``, and Mitsuba's
  ``principled`` through :func:`principled_radiance`): the fixed quadrature of
  :mod:`harness.render.glossy_reference` over Mitsuba's own ``bsdf.eval``,
  refined until its own accuracy check (the rule against the next refinement
  on about a thousand strided sub-samples, times a safety factor) meets its
  target (:func:`glossy_pixels`);
* a ``mirror``: F(wo) L(reflect(wo, n)) per sub-sample (float32 rounding);
  a ``principled`` lobe narrower than :data:`NARROW_ALPHA` (Mitsuba's
  roughness-0 principled, alpha 0.001): rho(wo) L(reflect(wo, n))
  (:func:`narrow_lobe_pixels`).

Images are the mean over the protocol's sub-samples of each fully covered
pixel, ``pixels`` (M, 3) float64 [W m^-2 sr^-1] in the G-buffer's pixel order.

An SH prediction is shaded as SH through per-pixel transfer matrices
(:func:`sh_transfer`): T[c, p, i] is sphere pixel p's radiance in channel c per
unit of coefficient i, so an image is ``T @ coefficients``. For the
Lambertian sphere T = albedo / pi x Â_l Y_i(n) (exact,
:func:`harness.render.transfer.unshadowed_transfer`); for the glossy and
mirror spheres T_i is the glossy reference of the radiance Y_i (the
reconstructed radiance, negative lobes integrated as they are), by the same
quadrature and accuracy check.

Truth-side images and transfers are cached on disk (``$SHBENCH_CACHE_DIR/score``,
else ``~/.cache/shbench/score``), keyed by the lighting's content, the
protocol's sphere and camera, the Mitsuba/Dr.Jit versions and the source of
the code that computes them.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

TARGET_ACCURACY = 1e-3  # relative RMS, pooled RGB: a tenth of the smallest error the field tabulates (1 %)
ACCURACY_SAFETY = 2.0
CHECK_SAMPLES = 1024
START_GRID = 16
MAX_REFINE = 2
NARROW_ALPHA = 0.005  # principled lobes this narrow are integrated as rho(wo) L(reflect(wo, n))
CACHE_FORMAT = 1


@dataclass(frozen=True, eq=False)
class SphereSetup:
    """The protocol's camera and sphere, traced once: what every image of the protocol is computed at.

    Attributes
    ----------
    gbuffer : harness.render.gbuffer.GBuffer
        ``subpixel`` x ``subpixel`` sub-samples of the covered pixels.
    normals, wo : ndarray (M S, 3) float64
        Unit shading normals and unit directions towards the camera, world frame.
    fingerprint : dict
        The scene's fingerprint (geometry, albedo, camera) and the sub-samples.
    """

    assets: object
    gbuffer: object
    normals: np.ndarray
    wo: np.ndarray
    fingerprint: dict
    eye: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        return self.gbuffer.mask

    def pixel_mean(self, values) -> np.ndarray:
        """(M S, 3) sub-sample values -> (M, 3) pixel means."""
        s = self.gbuffer.samples_per_pixel
        return np.asarray(values, np.float64).reshape(-1, s, 3).mean(axis=1)


_SETUPS: dict = {}


def sphere_setup(protocol, *, subpixel: int | None = None) -> SphereSetup:
    """The protocol's traced sphere (memoised per scene, camera, resolution and sub-samples)."""
    from ..render.gbuffer import build_gbuffer
    from ..scene import build_assets

    s = int(subpixel or protocol.subpixel)
    key = (protocol.scene, protocol.resolution, s, protocol.camera)
    if key not in _SETUPS:
        spec = protocol.scene_spec()
        assets = build_assets(spec)
        gbuffer = build_gbuffer(assets, subpixel=s)
        normals = gbuffer.normals.reshape(-1, 3).astype(np.float64)
        eye = np.asarray(spec.camera.origin, np.float64)
        wo = eye[None, :] - gbuffer.positions.reshape(-1, 3).astype(np.float64)
        wo /= np.linalg.norm(wo, axis=1, keepdims=True)
        fingerprint = {"scene": assets.fingerprint(), "subpixel": s, "n_covered": int(gbuffer.n_covered)}
        _SETUPS[key] = SphereSetup(assets, gbuffer, normals, wo, fingerprint, eye)
    return _SETUPS[key]


# --------------------------------------------------------------------------- principled


def principled_radiance(spec: dict, radiance, normals, wo, *, grid: int, refine: int = 0) -> np.ndarray:
    """Outgoing radiance (N, 3) of Mitsuba's ``principled`` BSDF, by the glossy reference's own rules.

    :mod:`harness.render.glossy_reference` integrates ``roughconductor``,
    ``roughplastic`` and ``conductor``. Mitsuba's ``principled`` evaluates all
    its lobes at once (``BSDFContext.component`` is ignored by its ``eval``), so
    the lobes are separated by linearity in the base colour instead. With
    metallic 1 (reflection only) it is one GGX lobe of alpha = max(0.001,
    roughness^2) (Mitsuba's mapping), integrated by the rule of a GGX lobe of
    that alpha: ``G[f]``. With metallic 0 (and no ``spec_tint``, ``sheen``,
    ``clearcoat``, ``spec_trans``) the diffuse base is proportional to the base
    colour and the specular lobe does not depend on it, so with ``f0`` the same
    BSDF with base colour 0 (its specular lobe alone)::

        I = D[f] - D[f0] + G[f0]

    where ``D`` is the rule of a diffuse lobe applied to the difference
    ``f - f0`` evaluated at the same directions (:class:`_Difference`), so the
    specular lobe cancels to float32 rounding and ``D`` integrates only the
    smooth diffuse base. Each term is Mitsuba's own ``bsdf.eval``. ``refine`` as in
    :func:`harness.render.glossy_reference.glossy_radiance`.
    """
    import mitsuba as mi

    from .. import backend
    from ..render import glossy_reference as gr

    for key in ("spec_trans", "clearcoat", "sheen", "spec_tint"):
        if float(_number(spec.get(key, 0.0))) != 0.0:
            raise ValueError(f"principled {key} has no deterministic reference here; only metallic 0 or 1 "
                             "reflection")
    metallic = float(_number(spec.get("metallic", 0.0)))
    if metallic not in (0.0, 1.0):
        raise ValueError(f"principled metallic must be 0 or 1 for a deterministic reference, got {metallic}")
    backend.ensure_variant()
    source = gr.as_radiance(radiance)
    roughness = float(_number(spec.get("roughness", 0.5)))
    alpha = max(0.001, roughness * roughness)
    n = np.asarray(normals, np.float64).reshape(-1, 3)
    w = np.asarray(wo, np.float64).reshape(-1, 3)

    def integrate(bsdf, lobe):
        return gr.lobe_radiance(bsdf, lobe, source, n, w, grid=grid, refine=refine)

    glossy = gr.Lobe(None, alpha, True)
    if metallic == 1.0:
        return integrate(mi.load_dict(spec), glossy)
    dark = mi.load_dict(dict(spec, base_color={"type": "rgb", "value": [0.0, 0.0, 0.0]}))
    return integrate(_Difference(mi.load_dict(spec), dark), gr.Lobe(None, None, True)) + integrate(dark, glossy)


class _Difference:
    """``f - f0`` of two loaded BSDFs at the same directions (only ``eval``, all a rule calls)."""

    def __init__(self, bsdf, base):
        self.bsdf, self.base = bsdf, base

    def eval(self, ctx, si, wi):
        return self.bsdf.eval(ctx, si, wi) - self.base.eval(ctx, si, wi)


ALBEDO_NODES = 1025  # theta nodes of the narrow lobe's albedo table, 0 to 90 degrees
ALBEDO_SIDE = 32  # a fixed stratified grid of ALBEDO_SIDE^2 bsdf.sample points per node

_ALBEDOS: dict = {}


def _sampled_albedo(bsdf, mu: np.ndarray, side: int) -> np.ndarray:
    """(K, 3) mean of Mitsuba's ``bsdf.sample`` weights at cos(theta_o) = ``mu``, a fixed side x side grid."""
    import drjit as dr
    import mitsuba as mi

    from .. import backend
    from ..render.lobe_rules import _surface, _to_numpy

    m = backend.array_types()
    k, s = mu.size, side * side
    wo = np.stack([np.sqrt(np.clip(1.0 - mu * mu, 0.0, 1.0)), np.zeros_like(mu), mu], axis=1)
    _, si = _surface(np.repeat(np.array([[0.0, 0.0, 1.0]]), k * s, axis=0), np.repeat(wo, s, axis=0))
    g = (np.arange(side) + 0.5) / side
    a, b = np.meshgrid(g, g, indexing="ij")
    sample2 = mi.Point2f(backend.aligned(np.tile(np.stack([a.ravel(), b.ravel()]), (1, k)), np.float32))
    _, weight = bsdf.sample(mi.BSDFContext(), si, dr.full(m.Float, 0.5, k * s), sample2)
    w = _to_numpy(weight, k * s)
    return np.where(np.isfinite(w), w, 0.0).reshape(k, s, 3).mean(axis=1)


def principled_albedo(spec: dict):
    """(theta nodes (K,), albedo (K, 3), its error estimate (K, 3)) of a narrow principled lobe, memoised.

    The directional albedo rho(theta_o) is the mean of Mitsuba's own
    ``bsdf.sample`` weights (f cos / pdf: unbiased for the albedo, nearly
    constant for a lobe this narrow) over a fixed stratified grid of
    :data:`ALBEDO_SIDE` squared points, at :data:`ALBEDO_NODES` angles. The error
    estimate per node is the difference to the grid of half the side plus the
    difference between the linear interpolation at the interval's midpoint
    and the value computed there.
    """
    import json

    import mitsuba as mi

    from .. import backend

    key = json.dumps(_jsonable(spec), sort_keys=True)
    if key not in _ALBEDOS:
        backend.ensure_variant()
        bsdf = mi.load_dict(spec)
        theta = np.linspace(0.0, 0.5 * math.pi, ALBEDO_NODES)
        rho = _sampled_albedo(bsdf, np.cos(theta), ALBEDO_SIDE)
        coarse = _sampled_albedo(bsdf, np.cos(theta), ALBEDO_SIDE // 2)
        mid = _sampled_albedo(bsdf, np.cos(0.5 * (theta[1:] + theta[:-1])), ALBEDO_SIDE)
        gap = np.abs(0.5 * (rho[1:] + rho[:-1]) - mid)
        err = np.abs(rho - coarse)
        err[1:] += gap
        err[:-1] += gap
        _ALBEDOS[key] = (theta, rho, err)
    return _ALBEDOS[key]


def narrow_lobe_pixels(setup: SphereSetup, spec: dict, source):
    """(pixels, stated accuracy, method) of a principled lobe narrower than :data:`NARROW_ALPHA`: rho(wo) L(r).

    Mitsuba's ``principled`` clamps alpha at 0.001 (roughness 0 is not a
    delta there, as it is in Cycles). A lobe that narrow sees the radiance at
    the mirror direction ``r = reflect(wo, n)``: ``I = rho(wo) L(r)``, with
    ``rho(wo)`` the lobe's own directional albedo (:func:`principled_albedo`,
    interpolated linearly in theta_o). The stated accuracy is
    :data:`ACCURACY_SAFETY` times the relative RMS of the sum of two parts
    over the sub-samples: ``rho (mean_k L(r_k) - L(r))``, ``r_k`` the four
    directions alpha away from r along the tangent axes (the variation of
    the radiance across the lobe), and the albedo's own error estimate times
    ``L(r)``.
    """
    from ..render import glossy_reference as gr

    radiance = gr.as_radiance(source)
    n, w = setup.normals, setup.wo
    cos = np.sum(n * w, axis=1, keepdims=True)
    theta, table, table_err = principled_albedo(spec)
    angle = np.arccos(np.clip(cos[:, 0], 0.0, 1.0))
    rho = np.stack([np.interp(angle, theta, table[:, c]) for c in range(3)], axis=1)
    rho_err = np.stack([np.interp(angle, theta, table_err[:, c]) for c in range(3)], axis=1)
    r = 2.0 * cos * n - w
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    front = cos > 0
    centre = np.where(front, radiance(r), 0.0)
    values = rho * centre
    roughness = float(_number(spec.get("roughness", 0.5)))
    alpha = max(0.001, roughness * roughness)
    t1 = np.cross(r, np.where(np.abs(r[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]]))
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(r, t1)
    spread = np.zeros_like(values)
    for t in (t1, -t1, t2, -t2):
        d = r + alpha * t
        spread += radiance(d / np.linalg.norm(d, axis=1, keepdims=True))
    spread = np.where(front, spread / 4.0, 0.0)
    pixels = setup.pixel_mean(values)
    error = np.abs(rho * (spread - centre)) + rho_err * np.abs(centre)
    accuracy = ACCURACY_SAFETY * _rel_rmse(setup.pixel_mean(error) + pixels, pixels)
    return pixels, float(accuracy), f"narrow-lobe/principled/alpha{alpha:g}"


def _number(value):
    if isinstance(value, dict):
        value = value.get("value")
    if isinstance(value, (list, tuple)):
        value = value[0]
    return value


# --------------------------------------------------------------------------- one image


def _rel_rmse(coarse, fine) -> float:
    scale = math.sqrt(float(np.mean(fine * fine)))
    return math.sqrt(float(np.mean((coarse - fine) ** 2))) / scale if scale > 0 else 0.0


def glossy_pixels(setup: SphereSetup, spec: dict, source, *, target: float = TARGET_ACCURACY):
    """(pixels (M, 3), stated relative accuracy, method) of a glossy or mirror BSDF under ``source``.

    Registered Mitsuba types go through
    :func:`harness.render.glossy_reference.glossy_reference_image` (its own
    accuracy check and refinement). ``principled`` (:func:`principled_radiance`)
    gets the same check here: the rule at refinement r against r + 1 on
    :data:`CHECK_SAMPLES` evenly strided sub-samples, stated accuracy
    :data:`ACCURACY_SAFETY` times their relative RMS difference, r raised
    while that exceeds ``target`` (at most :data:`MAX_REFINE`).
    """
    from ..render import glossy_reference as gr

    if spec["type"] != "principled":
        img = gr.glossy_reference_image(setup.gbuffer, source, spec, eye=setup.eye)
        return np.asarray(img.pixels, np.float64), float(img.accuracy_rel_rmse), img.method
    roughness = float(_number(spec.get("roughness", 0.5)))
    if max(0.001, roughness * roughness) <= NARROW_ALPHA:
        return narrow_lobe_pixels(setup, spec, source)
    s = setup.gbuffer.samples_per_pixel
    count = setup.gbuffer.n_covered
    pixel_pick = np.unique(np.linspace(0, count - 1, min(count, max(1, CHECK_SAMPLES // s))).astype(np.int64))
    pick = (pixel_pick[:, None] * s + np.arange(s)[None, :]).ravel()
    refine = 0
    values = principled_radiance(spec, source, setup.normals, setup.wo, grid=START_GRID, refine=0)
    while True:
        fine = principled_radiance(spec, source, setup.normals[pick], setup.wo[pick], grid=START_GRID,
                                   refine=refine + 1)
        accuracy = ACCURACY_SAFETY * _rel_rmse(values[pick].reshape(-1, s, 3).mean(axis=1),
                                               fine.reshape(-1, s, 3).mean(axis=1))
        if accuracy <= target or refine >= MAX_REFINE:
            break
        refine += 1
        values = principled_radiance(spec, source, setup.normals, setup.wo, grid=START_GRID, refine=refine)
    return setup.pixel_mean(values), float(accuracy), f"glossy-quadrature/principled/grid{START_GRID << refine}"


@dataclass(frozen=True)
class SphereImage:
    """A noise-free sphere image: ``pixels`` (M, 3) float64 radiance, its stated relative accuracy, how."""

    pixels: np.ndarray
    accuracy: float
    method: str
    seconds: float = 0.0
    cache_hit: bool = False


def sphere_image(setup: SphereSetup, sphere, env) -> SphereImage:
    """The image of ``sphere`` (a :class:`~harness.scoring.protocols.Sphere`) under the Environment ``env``."""
    import time

    from ..render.reference import reference_image

    t0 = time.perf_counter()
    spec = sphere.mitsuba_bsdf()
    if spec["type"] == "diffuse":
        ref = reference_image(setup.gbuffer, env)
        albedo = _grey(spec, "reflectance")
        pixels = np.asarray(ref.pixels, np.float64) * (albedo / _gbuffer_albedo(setup))
        return SphereImage(pixels, float(ref.accuracy_rel_rmse), "exact irradiance", time.perf_counter() - t0)
    pixels, accuracy, method = glossy_pixels(setup, spec, env)
    return SphereImage(pixels, accuracy, method, time.perf_counter() - t0)


def _grey(spec: dict, key: str) -> float:
    value = spec.get(key, {"type": "rgb", "value": 0.5})
    v = np.atleast_1d(np.asarray(_number(value) if not isinstance(value, dict) else value.get("value"), float))
    if not np.all(v == v[0]):
        raise ValueError(f"{key} must be grey for a scoring sphere, got {v}")
    return float(v[0])


def _gbuffer_albedo(setup: SphereSetup) -> float:
    a = setup.gbuffer.albedo
    value = float(a.reshape(-1)[0]) if a.size else 1.0
    if not np.allclose(a, value):
        raise ValueError("the scoring scene's albedo must be constant")
    return value


# --------------------------------------------------------------------------- SH transfer


@dataclass(frozen=True)
class SHTransfer:
    """Per-pixel transfer of SH radiance to a sphere's image: ``pixels = einsum('cpk,kc->pc', matrix, c)``.

    ``matrix`` (3, M, K) float64 (world frame, the basis of :mod:`harness.conventions`);
    ``accuracy``: the stated relative accuracy of its quadrature (0: exact).
    """

    matrix: np.ndarray
    accuracy: float
    method: str

    @property
    def degree(self) -> int:
        from ..conventions import degree_of

        return degree_of(self.matrix.shape[2])

    def shade(self, coefficients) -> np.ndarray:
        """(M, 3) image of radiance coefficients (K', 3), K' <= K (missing bands are zero)."""
        c = np.asarray(coefficients, np.float64)
        k = c.shape[0]
        return np.einsum("cpk,kc->pc", self.matrix[:, :, :k], c)

    def shade_batch(self, coefficients) -> np.ndarray:
        """(P, M, 3) images of P coefficient sets (P, K', 3)."""
        c = np.asarray(coefficients, np.float64)
        return np.einsum("cpk,nkc->npc", self.matrix[:, :, :c.shape[1]], c)


def sh_transfer(setup: SphereSetup, sphere, degree: int) -> SHTransfer:
    """The transfer of ``sphere`` up to ``degree`` (computed, or read from the disk cache)."""
    spec = sphere.mitsuba_bsdf()
    from ..render import transfer as transfer_module

    code = (transfer_module,) if spec["type"] == "diffuse" else _glossy_modules()
    inputs = {"what": "sh-transfer", "bsdf": _jsonable(spec), "degree": int(degree), "setup": setup.fingerprint,
              **_versions(), "code": _source_hash(*code)}
    cached = _cache().load_arrays(_key(inputs), ("matrix",))
    if cached is not None:
        arrays, header = cached
        return SHTransfer(arrays["matrix"], float(header["accuracy"]), header["method"])
    transfer = _compute_transfer(setup, spec, int(degree))
    _cache().store_arrays(_key(inputs), {"matrix": transfer.matrix},
                          {"inputs": inputs, "accuracy": transfer.accuracy, "method": transfer.method})
    return transfer


def _compute_transfer(setup: SphereSetup, spec: dict, degree: int) -> SHTransfer:
    from ..conventions import n_coefficients
    from ..render import glossy_reference as gr
    from ..render.transfer import unshadowed_transfer

    k = n_coefficients(degree)
    if spec["type"] == "diffuse":
        matrix = unshadowed_transfer(setup.gbuffer, degree).matrix.astype(np.float64)
        return SHTransfer(matrix * (_grey(spec, "reflectance") / _gbuffer_albedo(setup)), 0.0, "exact (Â_l)")
    m = setup.gbuffer.n_covered
    matrix = np.zeros((m, k))
    accuracy, method = 0.0, ""
    for first in range(0, k, 3):
        onehot = np.zeros((k, 3))
        for c in range(min(3, k - first)):
            onehot[first + c, c] = 1.0
        pixels, acc, method = glossy_pixels(setup, spec, gr.SHRadiance(onehot))
        for c in range(min(3, k - first)):
            matrix[:, first + c] = pixels[:, c]
        accuracy = max(accuracy, acc if math.isfinite(acc) else 0.0)
    # the scoring BSDFs are grey: every channel has the same transfer
    return SHTransfer(np.broadcast_to(matrix, (3, m, k)).copy(), float(accuracy), method)


# --------------------------------------------------------------------------- cache


def _cache():
    from ..render.cache import ArrayCache

    root = os.environ.get("SHBENCH_CACHE_DIR")
    directory = (Path(root).expanduser() if root else Path.home() / ".cache" / "shbench") / "score"
    return ArrayCache(directory, label="score-reference", format=CACHE_FORMAT, dtypes={"pixels": np.float64,
                                                                                       "matrix": np.float64})


def _key(inputs: dict) -> str:
    from ..render.cache import cache_key

    return cache_key(inputs)


def _versions() -> dict:
    import drjit as dr
    import mitsuba as mi

    from .. import backend

    backend.ensure_variant()
    return {"variant": mi.variant(), "mitsuba": mi.__version__, "drjit": dr.__version__, "format": CACHE_FORMAT}


def _glossy_modules() -> tuple:
    """The modules whose source the glossy references depend on (a change there is a new cache key)."""
    import importlib

    out = []
    for name in ("glossy_reference", "radiance_sources", "lobe_rules"):
        try:
            out.append(importlib.import_module(f"..render.{name}", __package__))
        except ImportError:
            continue
    return tuple(out)


_HASHES: dict = {}


def _source_hash(*modules) -> str:
    h = hashlib.sha256()
    for module in modules + (__import__(__name__, fromlist=["_"]),):
        path = Path(module.__file__)
        stamp = (str(path), path.stat().st_mtime_ns)
        if stamp not in _HASHES:
            _HASHES[stamp] = hashlib.sha256(path.read_bytes()).hexdigest()
        h.update(_HASHES[stamp].encode())
    return h.hexdigest()


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def cached_sphere_image(setup: SphereSetup, sphere, env) -> SphereImage:
    """:func:`sphere_image`, cached on disk by the lighting's content (truths, and envmap predictions)."""
    from ..render import gbuffer as gbuffer_module
    from ..render import reference as reference_module

    spec = sphere.mitsuba_bsdf()
    code = (reference_module, gbuffer_module) if spec["type"] == "diffuse" else _glossy_modules() + (gbuffer_module,)
    inputs = {"what": "sphere-image", "bsdf": _jsonable(spec), "environment": env.content_hash(),
              "setup": setup.fingerprint, **_versions(), "code": _source_hash(*code)}
    key = _key(inputs)
    cached = _cache().load_arrays(key, ("pixels",))
    if cached is not None and cached[0]["pixels"].shape == (setup.gbuffer.n_covered, 3):
        arrays, header = cached
        return SphereImage(arrays["pixels"], float(header["accuracy"]), header["method"], float(header["seconds"]),
                           True)
    image = sphere_image(setup, sphere, env)
    _cache().store_arrays(key, {"pixels": image.pixels}, {"inputs": inputs, "accuracy": image.accuracy,
                                                         "method": image.method, "seconds": image.seconds})
    return image
