"""The gate's glossy rules: SH glossy shading against the convex glossy references, and their diagnosis.

For every (scene, material, envmap) of ``[glossy]`` (convex scenes, white GGX
conductors ``ggx:ALPHA``) the gate shades the exact projection's coefficients,
truncated to every degree 0..``max_degree``, through the pipeline's glossy
transfer (:func:`harness.render.glossy_transfer.zonal_transfer`, with the alpha
:func:`harness.render.glossy_shading.material_alpha` gives it) and judges the
relative RMS error against the group's deterministic reference:

* a bitmap: :func:`harness.render.glossy_reference.cached_glossy_reference_image`,
  Mitsuba's own ``bsdf.eval`` integrated against the map at the G-buffer's
  sub-samples, with its stated accuracy;
* a constant map (the white furnace): ``L * A(n . wo, alpha)`` with ``A``
  :func:`harness.materials.dfg.directional_albedo` (Mitsuba's separable Smith
  G, exact to about 1e-7, interpolated from :data:`FURNACE_NODES` values in
  mu with its interpolation error stated, :func:`furnace_albedo`). Under it every SH degree sees band 0 only, so the
  error is the DFG table's alone: where the real maps' errors are dominated
  by the zonal method's n = v approximation (10-30 % at degree 16), a
  height-correlated table moves them by about 1 % in either direction, but
  the furnace by 0.4-4 %.

Each reference is itself z-tested against Mitsuba (rule ``validation``,
subject ``<group> glossy reference``). The test allows the reference its
stated accuracy ``a``: ``z_excess = (mse_debiased - a^2 mean(GT^2)) /
s.e.`` must be at most ``k`` (and the plain ``z`` at least ``-k``). A plain
``|z| <= k`` would fail a correct reference wherever Mitsuba's noise is
below ``a``.

When a glossy check fails, :func:`diagnose` names the likely mistake: it
rebuilds the shaded images from the library's ingredients (the DFG tables of
:mod:`harness.materials.dfg`, the zonal coefficients of
:mod:`harness.materials.lobes`, the numpy SH basis, the lookup direction
from the G-buffer) as the correct pipeline would make them and as each known
mistake (:data:`MISTAKES`) would, and reports the one that reproduces the
pipeline's images, pooled over every glossy group of the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .points import ErrorPoint, Group, ReferenceBounds, error_point

FURNACE_NODES = 256
"""Exact albedos the white-furnace reference interpolates between (:func:`furnace_albedo`)."""

MISTAKES = {
    "roughness-as-alpha": "the engines' roughness passed where Mitsuba's alpha is expected "
                          "(alpha = sqrt(alpha_true) given to the alpha input)",
    "dfg-missing": "the DFG (env-BRDF) table missing (A = 1)",
    "dfg-height-correlated": "a DFG table made with the height-correlated Smith G (Filament, UE4) instead of "
                             "Mitsuba's separable G1(v) G1(l)",
    "phong-lobe": "Phong's Lambda_l (exponent s = 2/alpha^2 - 2) used for the GGX lobe",
    "normal-lookup": "the lobe looked up at the normal n instead of the reflection vector r",
}
"""The known glossy mistakes :func:`diagnose` can name: key -> phrase."""


@dataclass
class GlossyPoint(ReferenceBounds):
    """SH glossy shading at every degree 0..L of one convex group against its reference.

    ``validation`` is the reference against Mitsuba (on the judged pixels one
    smooth piece of surface covers); ``accuracy`` the reference's stated
    relative RMS accuracy.
    """

    group: Group
    material: str
    alpha: float  # the material's own GGX alpha (not what the pipeline was given)
    method: str
    degrees: tuple[int, ...]
    errors: dict  # degree -> relative RMS error against the reference (pooled RGB, judged pixels)
    accuracy: float
    validation: ErrorPoint
    reference: np.ndarray  # (M, 3) float64 judged pixels
    shaded: np.ndarray  # (M, 3, D) float64 judged pixels, the pipeline's images
    coefficients: np.ndarray  # ((L+1)^2, 3) the exact projection shaded
    seconds: float = 0.0
    reference_method: str = ""

    @property
    def z_excess(self) -> float:
        """z of the reference's difference from Mitsuba beyond its stated accuracy (module docstring)."""
        e = self.validation
        excess = e.mse_debiased - (self.accuracy ** 2) * e.mean_square
        return excess / e.mse_stderr if e.mse_stderr > 0 else (0.0 if excess <= 0 else math.inf)

    def to_dict(self) -> dict:
        return {"errors": {f"L{d}": e for d, e in self.errors.items()}, "accuracy": self.accuracy,
                "material": self.material, "method": self.method, "reference_method": self.reference_method,
                "seconds": self.seconds, "validation": {**self.validation.to_dict(), "z_excess": self.z_excess}}


def constant_radiance(env) -> np.ndarray | None:
    """The RGB (3,) of a map whose texels are all equal (the white furnace), else None."""
    bitmap = np.asarray(env.bitmap, dtype=np.float64).reshape(-1, 3)
    return bitmap[0].copy() if np.all(bitmap == bitmap[:1]) else None


def _view_cosines(gbuffer) -> np.ndarray:
    """mu = n . wo (M, S) float64 of every sub-sample, wo as the glossy transfer takes it."""
    n = gbuffer.normals.astype(np.float64)
    return np.einsum("msi,msi->ms", n, gbuffer.outgoing_directions().astype(np.float64))


def furnace_albedo(mu: np.ndarray, alpha: float, nodes: int = FURNACE_NODES) -> tuple[np.ndarray, float]:
    """(A(mu, alpha) of every mu, its stated accuracy relative to the RMS of A): the white furnace's albedo.

    :func:`harness.materials.dfg.directional_albedo` is exact to about 1e-7
    but costs ~2 ms a value; it is taken at ``nodes`` values of ``mu`` in
    [min mu, 1], graded as ``x^2`` towards grazing (where shadowing makes A
    change over a width of about alpha), and interpolated by a cubic spline
    in x. The stated accuracy is twice the largest interpolation error at the
    midpoints between nodes (where a spline's error peaks), relative to
    ``rms(A)``. A is 0 where mu <= 0 (the one-sided BSDF).
    """
    from scipy.interpolate import CubicSpline

    from ..materials.dfg import directional_albedo

    mu = np.asarray(mu, dtype=np.float64)
    front = mu > 0
    out = np.zeros_like(mu)
    if not front.any():
        return out, 0.0
    lo = max(float(mu[front].min()), 1e-6)
    x = np.linspace(0.0, 1.0, int(nodes))
    mid = 0.5 * (x[1:] + x[:-1])
    values = directional_albedo(lo + (1.0 - lo) * np.concatenate([x, mid]) ** 2, alpha)
    spline = CubicSpline(x, values[:x.size])
    error = float(np.max(np.abs(spline(mid) - values[x.size:])))
    out[front] = spline(np.sqrt((np.clip(mu[front], lo, 1.0) - lo) / (1.0 - lo)))
    return out, 2.0 * error / math.sqrt(float(np.mean(out * out)))


def _reference(group: Group, material):
    """(pixels (M_covered, 3), stated accuracy, method) of a group's glossy reference."""
    from ..render.glossy_reference import cached_glossy_reference_image
    from ..scene import build_assets

    rgb = constant_radiance(group.env)
    if rgb is None:
        ref = cached_glossy_reference_image(group.gbuffer, group.env, material, build_assets(group.spec))
        return ref.pixels, float(ref.accuracy_rel_rmse), ref.method
    albedo, accuracy = furnace_albedo(_view_cosines(group.gbuffer), material.alpha)
    return albedo.mean(axis=1)[:, None] * rgb[None, :], max(accuracy, 1e-7), "white furnace: L A(mu, alpha)"


def measure_glossy(group: Group, material_text: str, glossy_config) -> GlossyPoint:
    """The pipeline's SH glossy images of degrees 0..max against the group's reference, and its z vs Mitsuba.

    The pipeline's functions are looked up on their modules at call time, so
    a mutation (:mod:`harness.gate.mutations`) that replaces one is seen here.
    """
    import time

    from .. import projection
    from ..conventions import n_coefficients
    from ..materials import parse_material
    from ..render import glossy_shading, glossy_transfer
    from ..render.reference import continuous_pixels

    material = parse_material(material_text)
    t = time.perf_counter()
    pixels, accuracy, method = _reference(group, material)
    seconds = time.perf_counter() - t
    r = pixels[group.judged]
    max_degree = glossy_config.max_degree
    exact = projection.project(group.env, max_degree).values
    transfer = glossy_transfer.zonal_transfer(group.gbuffer, method=glossy_config.method,
                                              alpha=glossy_shading.material_alpha(material), degree=max_degree)
    matrix = transfer.matrix[:, group.judged, :].astype(np.float64)  # (3, M, K)
    degrees = tuple(range(max_degree + 1))
    shaded = np.zeros(r.shape + (len(degrees),))
    for p, d in enumerate(degrees):
        k = n_coefficients(d)
        shaded[:, :, p] = np.stack([matrix[ch, :, :k] @ exact[:k, ch] for ch in range(3)], axis=1)
    norm = math.sqrt(float((r * r).mean()))
    errors = {d: math.sqrt(float(((shaded[:, :, p] - r) ** 2).mean())) / norm for p, d in enumerate(degrees)}
    # the z-test where the sub-sample mean is Mitsuba's box-filtered pixel; continuity judged by the normals
    # alone (the G-buffer's "albedo" of a conductor is not a surface property)
    geometry = replace(group.gbuffer, albedo=np.zeros_like(group.gbuffer.albedo), _device={})
    smooth = continuous_pixels(geometry)[group.judged]
    sub = replace(group, judged=group.judged[smooth], y=group.y[smooth], var=group.var[smooth])
    validation = error_point(sub, r[smooth])
    return GlossyPoint(group, material_text, float(material.alpha), glossy_config.method, degrees, errors,
                       accuracy, validation, r, shaded, np.asarray(exact, np.float64), seconds, method)


# --------------------------------------------------------------------------- diagnosis


def _hypothesis_images(point: GlossyPoint, mistake: str | None) -> np.ndarray:
    """(M, 3, D) the correct pipeline's images of a point, or with one :data:`MISTAKES` key made."""
    from ..conventions import n_coefficients
    from ..materials.dfg import dfg_table
    from ..materials.lobes import ggx_zonal_coefficients, phong_zonal_coefficients
    from ..sh.basis import sh_basis

    gb = point.group.gbuffer
    judged = point.group.judged
    degree = point.degrees[-1]
    alpha = math.sqrt(point.alpha) if mistake == "roughness-as-alpha" else point.alpha
    n = gb.normals[judged].astype(np.float64)  # (M, S, 3)
    wo = gb.outgoing_directions()[judged].astype(np.float64)
    mu = np.einsum("msi,msi->ms", n, wo)
    r = 2.0 * mu[..., None] * n - wo
    d = n if mistake == "normal-lookup" else r
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    if mistake == "dfg-missing":
        albedo = (mu > 0).astype(np.float64)
    else:
        table = dfg_table(shadowing="height-correlated" if mistake == "dfg-height-correlated" else "separable")
        albedo = np.where(mu > 0, table.albedo(np.clip(mu, 0.0, 1.0), np.full_like(mu, alpha)), 0.0)
    if mistake == "phong-lobe":
        scales = np.asarray(phong_zonal_coefficients(2.0 / alpha ** 2 - 2.0, degree))
    else:
        scales = np.asarray(ggx_zonal_coefficients(alpha, degree))
    m, s = mu.shape
    basis = sh_basis(d.reshape(-1, 3), degree).reshape(m, s, -1)
    transfer = np.einsum("msk,ms->mk", basis, albedo) / s * np.repeat(scales, 2 * np.arange(degree + 1) + 1)
    out = np.zeros((m, 3, len(point.degrees)))
    for p, deg in enumerate(point.degrees):
        k = n_coefficients(deg)
        out[:, :, p] = transfer[:, :k] @ point.coefficients[:k]
    return out


def diagnose(points) -> list[tuple[str, float]]:
    """[(mistake key or "none", relative distance of the pipeline's images from it)], best first.

    The distance is ``||P - H||`` over every glossy point, degree and pixel
    pooled, relative to ``||H_none||``: ``P`` the pipeline's images, ``H`` the
    images the correct pipeline ("none") or one with the mistake would make.
    """
    if not points:
        return []
    hypotheses = [None, *MISTAKES]
    squared = dict.fromkeys(hypotheses, 0.0)
    norm = 0.0
    for p in points:
        for h in hypotheses:
            images = _hypothesis_images(p, h)
            squared[h] += float(((p.shaded - images) ** 2).sum())
            if h is None:
                norm += float((images * images).sum())
    scale = math.sqrt(norm) if norm > 0 else 1.0
    return sorted(((h or "none", math.sqrt(v) / scale) for h, v in squared.items()), key=lambda x: x[1])


def diagnosis_text(points) -> str:
    """One sentence naming the mistake that reproduces the pipeline's glossy images, or saying none does."""
    ranked = diagnose(points)
    if not ranked:
        return "no glossy point measured"
    given = dict(ranked)["none"]
    best, distance = ranked[0]
    if best == "none":
        return (f"the glossy images equal the correct pipeline's (to {given:.2g} relative): the shading is as "
                "intended, so the reference, the coefficients or the limits moved")
    text = f"the glossy images differ from the correct pipeline's by {given:.3g} (relative)"
    if distance <= 0.25 * given:
        return f"{text}; looks like {MISTAKES[best]} (that mistake reproduces them to {distance:.2g})"
    return f"{text}; no known glossy mistake explains it (nearest: {MISTAKES[best]}, leaves {distance:.3g})"


# --------------------------------------------------------------------------- rules


def validation_checks(measurements, k: float) -> list:
    """Each glossy reference against Mitsuba: ``z_excess <= k`` and ``z >= -k`` (module docstring)."""
    from .rules import FAIL, PASS, Check, _fmt

    out = []
    for p in getattr(measurements, "glossy", ()):
        e = p.validation
        worst = max(p.z_excess, -e.z)
        status = PASS if worst <= k else FAIL
        detail = (f"z = {e.z:+.2f}, beyond the stated accuracy {p.z_excess:+.2f}; glossy reference vs Mitsuba "
                  f"rel_rmse {_fmt(e.rel_rmse)}, debiased {_fmt(e.rel_rmse_debiased)}, GT noise floor "
                  f"{_fmt(e.floor)}; reference accuracy {_fmt(p.accuracy, 2)} ({p.reference_method})")
        out.append(Check("validation", f"{p.group.label} glossy reference", worst,
                         f"|z| <= {k:.2f} (stated accuracy allowed)", status, detail))
    return out


def glossy_checks(config, measurements) -> list:
    """SH glossy shading against the reference per (scene, material, envmap, judged degree), diagnosed on failure."""
    from ..metrics import format_error
    from .rules import FAIL, PASS, UNRESOLVED, Check, _fmt

    c = config.glossy
    points = list(getattr(measurements, "glossy", ()))
    out = []
    for p in points:
        limits = c.limits[(p.group.scene.label, p.material, p.group.lighting.text)]
        for d in c.degrees:
            value = p.errors[d]
            detail = (f"{p.method} vs {p.reference_method}; reference accuracy {_fmt(p.accuracy, 2)} "
                      f"({_fmt(p.accuracy / value if value else math.inf, 2)} of the error)")
            display = ""
            if value > limits[d]:
                status = FAIL
            elif not p.resolved(d, c.resolved_fraction):
                status = UNRESOLVED
                display = format_error(value, p.upper(d), resolved=False)
                detail += f"; above {c.resolved_fraction:g} of the error: the reference cannot vouch for it"
            else:
                status = PASS
            out.append(Check("glossy", f"{p.group.label} L{d}", value, f"<= {limits[d]:.4g}", status, detail, display))
    if any(check.status == FAIL for check in out):
        note = diagnosis_text(points)
        out = [replace(check, detail=f"{check.detail}; diagnosis: {note}") if check.status == FAIL else check
               for check in out]
    return out
