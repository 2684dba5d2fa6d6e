"""Glossy shading as a linear map of the radiance SH coefficients: transfers for a whole degree sweep.

Every SH glossy method of :mod:`harness.render.glossy_shading` is linear in the
radiance coefficients ``L_lm``, so, like the diffuse transfer of
:mod:`harness.render.transfer`, it is a per-pixel matrix ``T[ch, p, k]``
averaged over the pixel's sub-samples; one GEMM per channel then shades every
degree of a sweep at once (missing higher bands count as zero: truncation).

``zonal`` (and its dominant-direction variants)::

    T[ch, p, k] = mean_s  A(n . wo_s, alpha) Lambda_l(k)(alpha) Y_k(d_s)

with ``d_s = normalize(n + t (r_s - n))`` the method's lookup direction of
sub-sample s, ``r_s = reflect(-wo_s, n)``, ``A`` the DFG albedo of Mitsuba's
separable-Smith GGX (:mod:`harness.materials.dfg`; 0 where ``n . wo <= 0``,
as the one-sided BSDF) and ``Lambda_l`` the GGX lobe's zonal coefficients
(:mod:`harness.materials.lobes`). It computes exactly what
:func:`harness.render.glossy_shading.glossy_radiance` computes per coefficient
set (a fused Dr.Jit kernel each), which is the independent check of this one.
"""

from __future__ import annotations

import numpy as np

from ..conventions import n_coefficients
from .transfer import Transfer


def lookup_directions(gbuffer, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(d, mu): the lookup directions (M, S, 3) float32 ``normalize(n + t (r - n))`` and ``mu = n . wo`` (M, S).

    World frame; ``r = 2 (n . wo) n - wo`` is the reflection of the direction
    towards the camera, ``t = 1`` looks up along it.
    """
    n = gbuffer.normals.astype(np.float64)
    wo = gbuffer.outgoing_directions().astype(np.float64)
    mu = np.einsum("msi,msi->ms", n, wo)
    r = 2.0 * mu[..., None] * n - wo
    d = n + t * (r - n)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d.astype(np.float32), mu


def zonal_transfer(gbuffer, *, method: str, alpha: float, degree: int, dfg=None, lobe=None) -> Transfer:
    """The transfer (3, M, (degree+1)^2) of a zonal glossy method of a white GGX reflector (F = 1).

    Parameters
    ----------
    gbuffer : GBuffer
        Covered pixels' shading normals and camera rays (world frame).
    method : {"zonal", "zonal-frostbite", "zonal-filament"}
        The lookup direction (:data:`harness.render.glossy_shading.GLOSSY_METHODS`).
    alpha : float in [0, 1]
        Mitsuba's GGX alpha; 0 is the mirror (Lambda_l = 1, A = 1).
    degree : int
        Highest SH degree of the transfer.
    dfg, lobe
        As :func:`harness.render.glossy_shading.shade_glossy_dr` (defaults: Mitsuba's
        separable-Smith DFG table, the GGX zonal coefficients).
    """
    from ..sh.basis import sh_basis_dr
    from ..sh.evaluate import eval_wide
    from .. import backend
    from .glossy_shading import _default_dfg, glossy_method, zonal_scales

    spec = glossy_method(method)
    if spec.lighting != "sh":
        raise ValueError(f"glossy method {method!r} reads the envmap, not its SH: it has no transfer")
    k = n_coefficients(degree)
    m, s = gbuffer.n_covered, gbuffer.samples_per_pixel
    if m == 0:
        return Transfer(np.zeros((3, 0, k), np.float32), "glossy")
    d, mu = lookup_directions(gbuffer, spec.direction_weight(alpha))
    if alpha == 0.0:
        albedo = (mu > 0).astype(np.float64)
    else:
        table = _default_dfg() if dfg is None else dfg
        albedo = np.where(mu > 0, table.albedo(np.clip(mu, 0.0, 1.0), np.full_like(mu, alpha)), 0.0)
    arrays = backend.array_types()
    terms = sh_basis_dr(arrays.Array3f(backend.aligned(d.reshape(-1, 3).T)), degree)
    eval_wide(*terms)
    basis = np.stack([np.asarray(term, dtype=np.float32) for term in terms], axis=-1).reshape(m, s, k)
    scales = np.repeat(zonal_scales(alpha, degree, lobe), 2 * np.arange(degree + 1) + 1).astype(np.float32)
    matrix = np.einsum("msk,ms->mk", basis * scales, albedo.astype(np.float32)) / np.float32(s)
    matrix = np.ascontiguousarray(np.broadcast_to(matrix, (3, m, k)), dtype=np.float32)
    return Transfer(matrix, "glossy", provenance={"method": method, "alpha": float(alpha), "degree": degree})


# --------------------------------------------------------------------------- sh-exact-brdf

HEMISPHERE_ALPHA = 0.4
"""Lobes at least this wide (and the diffuse base) take the hemisphere rule, narrower ones the lobe rule."""


def sh_exact_rule(alpha: float | None, degree: int) -> tuple[bool, int]:
    """(lobe rule?, points per side) for a BSDF component of microfacet ``alpha`` (None: diffuse) at ``degree``.

    The SH basis to degree L against a lobe: a narrow lobe (alpha < :data:`HEMISPHERE_ALPHA`) is
    integrated in its own CDF warp, where the basis is nearly linear over the lobe, with 2 L points a
    side (2.5 L from alpha 0.2: the basis varies across the wider lobe); a wide one (and a diffuse base)
    on the hemisphere (Gauss-Legendre in cos theta, midpoint in the azimuth, exact for the basis times a
    polynomial in cos theta of low degree) with 2 L points a side; at least 16. Checked against rules of
    80 points a side (tests/test_glossy_transfer.py states the bound).
    """
    if alpha is None or alpha >= HEMISPHERE_ALPHA:
        return False, max(16, 2 * int(degree))
    return True, max(16, -(-5 * int(degree) // 2) if alpha >= 0.2 else 2 * int(degree))


def _lobe_transfer(bsdf, lobe, normals: np.ndarray, wo: np.ndarray, grid: int, degree: int,
                   channels: int, *, lobe_rule: bool = True) -> np.ndarray:
    """``int Y_k(w) f(w, wo) (n . w) dw`` (N, channels, K) for one BSDF component, on the reference's rule.

    The product rule of :func:`harness.render.lobe_rules.lobe_grid` (its
    half-vector warp, or the hemisphere with ``lobe_rule`` False), with the
    radiance replaced by every basis function at once: one symbolic Dr.Jit loop
    over the grid points with a sum per basis function and channel.
    """
    import drjit as dr
    import mitsuba as mi

    from ..sh.basis import sh_basis_dr
    from . import lobe_rules
    from .. import backend

    m = backend.array_types()
    count = normals.shape[0]
    frame, si = lobe_rules._surface(normals, wo)
    ctx = mi.BSDFContext()
    if lobe.component is not None:
        ctx.component = int(lobe.component)
    rule_weight, n_points = lobe_rules.lobe_grid(lobe, grid, lobe_rule=lobe_rule)
    k_total = n_coefficients(degree)

    def body(k, acc):
        wi, weight = rule_weight(bsdf, ctx, si, k)
        basis = sh_basis_dr(frame.to_world(wi), degree)
        weights = [weight.x, weight.y, weight.z][:channels]
        return k + 1, [dr.fma(weights[c], b, a) for c in range(channels)
                       for a, b in zip(acc[c * k_total:(c + 1) * k_total], basis)]

    start = [dr.zeros(m.Float, count) for _ in range(channels * k_total)]
    _, acc = dr.while_loop((dr.zeros(m.UInt32, count), start), lambda k, acc: k < n_points, body)
    dr.eval(acc)
    dr.sync_thread()
    return np.stack([np.stack([np.asarray(a, dtype=np.float64) for a in acc[c * k_total:(c + 1) * k_total]], axis=-1)
                     for c in range(channels)], axis=1)


def _mirror_transfer(bsdf, normals: np.ndarray, wo: np.ndarray, degree: int, channels: int) -> np.ndarray:
    """``F(wo) Y_k(reflect(wo, n))`` (N, channels, K) of a smooth conductor, F from Mitsuba's ``bsdf.sample``."""
    import drjit as dr
    import mitsuba as mi

    from ..sh.basis import sh_basis_dr
    from .lobe_rules import _surface

    frame, si = _surface(normals, wo)
    bs, weight = bsdf.sample(mi.BSDFContext(), si, 0.5, mi.Point2f(0.5, 0.5))
    ok = (si.wi.z > 0) & (bs.wo.z > 0)
    basis = sh_basis_dr(frame.to_world(bs.wo), degree)
    rows = [[dr.select(ok, wc * b, 0.0) for b in basis] for wc in (weight.x, weight.y, weight.z)[:channels]]
    dr.eval(rows)
    dr.sync_thread()
    return np.stack([np.stack([np.asarray(a, dtype=np.float64) for a in row], axis=-1) for row in rows], axis=1)


def _white(spec: dict) -> dict:
    """The BSDF dict with a white diffuse base: the base's transfer is then scaled by each sub-sample's albedo."""
    return {**spec, "diffuse_reflectance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}} if "diffuse_reflectance" in spec \
        else spec


def sh_exact_transfer(gbuffer, material, degree: int, *, eye, grid: int | None = None) -> Transfer:
    """The ``sh-exact-brdf`` transfer (3, M, (degree+1)^2): SH lighting against the exact BRDF x cos.

    ``T[ch, p, k] = mean_s int Y_k(w) f_ch(w, wo_s) (n_s . w) dw`` with ``f``
    Mitsuba's own ``bsdf.eval`` of ``material`` (a :class:`harness.materials.Material`
    or a Mitsuba BSDF dict), unshadowed, each component on a fixed rule of
    :func:`sh_exact_rule` (``grid`` overrides its points per side): ``T @ c``
    is the glossy reference of :mod:`harness.render.glossy_reference` with the
    radiance replaced by the SH lighting ``sum_k c_k Y_k`` (negative lobes as
    they are), for every truncation of ``c`` at once. ``eye`` (3,) is the
    camera origin (world frame): ``wo`` runs from each hit point to it.

    The integrals are made for one channel: the white conductors (F = 1) have
    equal channels, and a plastic's diffuse base is linear in its reflectance
    (``nonlinear`` false), so its white transfer is scaled by the G-buffer's
    albedo of each sub-sample; other coloured BSDFs are integrated per channel.
    """
    import mitsuba as mi

    from .. import backend
    from . import glossy_reference as ref

    backend.ensure_variant()
    spec = ref.bsdf_dict(material)
    k = n_coefficients(degree)
    m_pixels, s = gbuffer.n_covered, gbuffer.samples_per_pixel
    if m_pixels == 0:
        return Transfer(np.zeros((3, 0, k), np.float32), "glossy")
    plastic = spec["type"] == "roughplastic" and not spec.get("nonlinear", False)
    white = spec.get("material") == "none" or plastic
    channels = 1 if white else 3
    normals = gbuffer.normals.reshape(-1, 3).astype(np.float64)
    wo = ref.view_directions(gbuffer, eye).reshape(-1, 3)
    bsdf = mi.load_dict(_white(spec) if plastic else spec)
    albedo = gbuffer.albedo.reshape(-1, 3).astype(np.float64)
    per_pixel = np.zeros((m_pixels, 3, k), np.float64)  # (M, 3, K): sub-samples averaged chunk by chunk
    chunk = max(1, ref.SAMPLE_CHUNK // 4 // s)  # whole pixels a chunk
    grids = []
    for first in range(0, m_pixels, chunk):
        pixels = slice(first, min(m_pixels, first + chunk))
        sl = slice(pixels.start * s, pixels.stop * s)
        parts = []
        if spec["type"] in ref.SMOOTH_TYPES:
            parts.append(_mirror_transfer(bsdf, normals[sl], wo[sl], degree, channels))
        else:
            for lobe in ref.lobes(spec):
                lobe_rule, points = sh_exact_rule(lobe.alpha, degree)
                points = points if grid is None else int(grid)
                grids.append(points)
                part = _lobe_transfer(bsdf, lobe, normals[sl], wo[sl], points, degree, channels,
                                      lobe_rule=lobe_rule)
                if plastic and lobe.alpha is None:  # the diffuse base: white transfer x the sub-sample's albedo
                    part = part * albedo[sl, :, None]
                parts.append(part)
        for part in parts:  # (n, 1 or 3, K): one channel broadcasts to the three
            per_pixel[pixels] += part.reshape(-1, s, part.shape[1], k).mean(axis=1)
    return Transfer(np.ascontiguousarray(np.moveaxis(per_pixel, 1, 0), dtype=np.float32), "glossy",
                    provenance={"method": "sh-exact-brdf", "grids": sorted(set(grids)), "degree": degree})


SH_EXACT_CACHE_FORMAT = 1


def cached_sh_exact_transfer(gbuffer, material, degree: int, assets) -> Transfer:
    """:func:`sh_exact_transfer` cached on disk (``$SHBENCH_CACHE_DIR/glossy-transfer``, else
    ``~/.cache/shbench/glossy-transfer``): it depends on the scene, the material and the G-buffer, not on
    the lighting, so every envmap of a (scene, material) shares one.

    Keyed by the material's BSDF parameters, the scene's fingerprint (geometry,
    albedo, camera, material), the G-buffer's sub-samples, the degree, the
    Mitsuba / Dr.Jit versions and variant, and the source of this module, the
    glossy reference's rules and the G-buffer (a changed algorithm is a new
    key, never a stale hit). ``provenance["cache_hit"]`` says which it was.
    """
    import json
    import os
    import sys
    import time
    from pathlib import Path

    import drjit as dr
    import mitsuba as mi

    from .. import backend
    from ..materials import parse_material
    from . import gbuffer as gbuffer_module
    from . import glossy_reference, lobe_rules
    from .cache import ArrayCache, cache_key, source_hash

    backend.ensure_variant()
    root = os.environ.get("SHBENCH_CACHE_DIR")
    directory = (Path(root).expanduser() if root else Path.home() / ".cache" / "shbench") / "glossy-transfer"
    cache = ArrayCache(directory, label="glossy-transfer", format=SH_EXACT_CACHE_FORMAT,
                       dtypes={"matrix": np.float32})
    code = source_hash(sys.modules[__name__], lobe_rules, glossy_reference, gbuffer_module)
    name = material if isinstance(material, str) else getattr(material, "name", None)
    inputs = {"format": SH_EXACT_CACHE_FORMAT, "material": name, "scene": assets.fingerprint(), "degree": int(degree),
              "samples_per_pixel": int(gbuffer.samples_per_pixel), "n_covered": int(gbuffer.n_covered),
              "variant": mi.variant(), "mitsuba": mi.__version__, "drjit": dr.__version__, "code": code}
    key = cache_key(json.loads(json.dumps(inputs, default=str)))
    k = n_coefficients(degree)
    found = cache.load_arrays(key, ("matrix",))
    if found is not None and found[0]["matrix"].shape == (3, gbuffer.n_covered, k):
        arrays, header = found
        return Transfer(arrays["matrix"], "glossy", provenance={**header.get("provenance", {}), "cache_hit": True})
    start = time.perf_counter()
    bsdf = parse_material(name).mitsuba_bsdf(assets.albedo.mitsuba_dict()) if name is not None else material
    transfer = sh_exact_transfer(gbuffer, bsdf, degree, eye=np.asarray(assets.spec.camera.origin, np.float64))
    provenance = {**transfer.provenance, "seconds": time.perf_counter() - start}
    cache.store_arrays(key, {"matrix": transfer.matrix}, {"inputs": inputs, "provenance": provenance})
    return Transfer(transfer.matrix, "glossy", provenance={**provenance, "cache_hit": False})

