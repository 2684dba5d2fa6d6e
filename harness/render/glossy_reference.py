"""Deterministic references for glossy and mirror materials on convex scenes.

For every sub-sample of the G-buffer (the same s x s film positions, and the
same per-pixel mean, as the exact irradiance reference,
:mod:`harness.render.reference`)::

    I(x, wo) = int_{H^2(n)} L(wi) f(wi, wo) (n . wi) dwi        [W m^-2 sr^-1]

with ``n`` the G-buffer's shading normal, ``wo`` the unit direction from the
hit point to the camera origin (minus the sub-sample's ray direction), ``f cos``
*Mitsuba's own* ``bsdf.eval`` of the material's BSDF in the project's Dr.Jit
variant (so the integrand is exactly what Mitsuba's path tracer integrates),
and ``L`` a pluggable radiance function of world directions:
:class:`BitmapRadiance`, the bilinear envmap lookup of the bitmap exactly as
Mitsuba's ``envmap`` emitter evaluates it (:meth:`harness.envmap.Environment.eval`,
DESIGN.md section 3; ``to_world`` included), or :class:`SHRadiance`, an
SH-reconstructed lighting in the project's basis (the issue's
``sh-exact-brdf`` method: the error due to truncating the lighting alone;
negative SH radiance is integrated as it is), or any callable
``radiance(directions (N, 3) world frame) -> (N, 3)`` (called with numpy
arrays once per grid point; slower than the two traced ones, and not
cacheable). No visibility: on a convex
shape this is the path-traced truth (``max_depth = 2`` and -1 agree there),
as for the irradiance reference.

API::

    img = glossy_reference_image(gbuffer, env, material, eye=camera_origin(assets))
    img.pixels              # (M, 3) float64, covered pixels (gbuffer.pixel_index order)
    img.image               # (H, W, 3) float64; img.samples (M, S, 3) per sub-sample
    img.accuracy_rel_rmse   # its own error estimate (relative RMS of the pixels, pooled RGB)
    img.method, img.seconds, img.continuous, img.refine

    img = glossy_reference_image(gbuffer, SHRadiance(coefficients), material, eye=...)   # sh-exact-brdf
    img = cached_glossy_reference_image(gbuffer, env, material, assets)                  # on-disk cache
    I = glossy_radiance(material, env, normals, wo)     # (N, 3) at any points, one rule

``material``: a Mitsuba BSDF dict for ``mi.load_dict`` or any object with a
``mitsuba_bsdf()`` method returning one (``harness.materials.Material``).
Supported: ``roughconductor`` and ``roughplastic`` (``ggx`` or ``beckmann``,
isotropic ``alpha``) and the smooth ``conductor`` (a mirror).

Method
------
A BSDF is integrated component by component (Mitsuba's
``BSDFContext.component``: a ``roughplastic`` is its GGX coat plus its
diffuse base with internal scattering, and the two evaluations add up to the
whole), each by the rule :func:`plan` gives it:

* **"cut"** -- a bitmap: its bilinear cells integrated exactly into a
  quadtree of blocks (each one point at its luminance-weighted mean direction
  with its RGB power), walked by every sub-sample down to its own cut
  (:mod:`harness.render.light_cuts`): a block is taken as its four children's
  sum, extrapolated by their difference to its centre, unless that difference
  exceeds :data:`CUT_EPSILON` times the sub-sample's first estimate, the block
  straddles the horizon with ten times as much in it, or it lies within two lobe widths
  of the lobe's axis (the reflection of ``wo``; the normal for a diffuse lobe)
  and is wider than a quarter of the lobe. The texture under a narrow lobe is
  so resolved to its cells, and a sun to its texels, at a few thousand BSDF
  evaluations per sub-sample.
* **"grid"** -- an SH radiance or a plain callable (smooth, or not a bitmap):
  a product grid in the GGX half-vector warp: azimuth phi by the midpoint rule
  (periodic), and Gauss-Legendre in x with ``t = t_max(phi) (1 - (1 - x)^3)``,
  t the CDF of ``D(m) cos(theta_m)`` and ``t_max(phi)`` the half-vector tilt
  whose reflection of ``wo`` meets the horizon (closed form), so that the grid
  covers exactly the directions above the horizon and crowds where ``G1(wi)``
  falls to 0 (:mod:`harness.render.lobe_rules`). Weights are ``f cos`` over
  the warp's density; a diffuse base takes the uniform grid in (phi, cos theta).

The mirror (``conductor``): ``F(wo) L(reflect(wo, n))`` per sub-sample, ``F``
from Mitsuba's ``bsdf.sample`` (1 for ``material = "none"``).

One Dr.Jit kernel per component and chunk of sub-samples: the lanes are the
sub-samples, symbolic loops walk the tree or the grid, accumulating RGB.

Own accuracy
------------
``accuracy_rel_rmse`` is :data:`ACCURACY_SAFETY` times the relative RMS
difference of the pixels of about :data:`CHECK_SAMPLES` sub-samples (evenly
strided pixels) between the rule and its refinement (a quarter of the cut's
threshold with every cell it reaches split into 2 x 2 points of its own, or
twice the grid points per side); while it exceeds ``target_accuracy``
(:data:`TARGET_ACCURACY`) the image is recomputed one refinement finer (at
most :data:`MAX_REFINE`). The mirror's is its float32 lookup against the
float64 one. Measured against the cells' 3 x 3 Gauss nodes summed one by one
(docs/performance.md has the figures), the stated accuracy bounded the true
error on the bundled maps.

Neither rule is the pixel's box-filter integral where the reflected image
varies fast within a pixel (a mirror, a sun's highlight at low alpha): like
every image of the harness it is the sub-sample mean, and the z-tests
against Mitsuba use enough sub-samples for that mean to be the pixel's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .. import backend

__all__ = ["BitmapRadiance", "GlossyReferenceImage", "Lobe", "SHRadiance", "as_radiance", "bsdf_dict",
           "cached_glossy_reference_image", "camera_origin", "glossy_radiance", "glossy_reference_image", "lobe_grid",
           "lobes", "view_directions"]

# points per side of the grid rule (SH and callable sources)
DEFAULT_GRID = 16
# the cut's threshold: a block is opened while its children and centre differ by more than this times the
# sub-sample's first estimate (light_cuts.cut_sum); each refinement divides it by 4
CUT_EPSILON = 1e-5
# refinements the accuracy check may add
MAX_REFINE = 1
# sub-samples re-run one refinement finer to state the accuracy
CHECK_SAMPLES = 1024
# the stated accuracy is this many times the difference to the next refinement
ACCURACY_SAFETY = 4.0
# the image is refined (up to MAX_REFINE times) while its stated accuracy is above this; a caller judging
# smaller errors passes its own target
TARGET_ACCURACY = 5e-3
SAMPLE_CHUNK = 1 << 16
# the largest angle [rad] between the Gauss points of a bitmap's cells (cell_nodes): a 512-row map's cell
MAX_NODE_SPACING = math.pi / 511

ROUGH_TYPES = ("roughconductor", "roughplastic")
SMOOTH_TYPES = ("conductor",)


# --------------------------------------------------------------------------- radiance sources

from .radiance_sources import BitmapRadiance, SHRadiance, as_radiance  # noqa: E402


# --------------------------------------------------------------------------- materials


def bsdf_dict(material) -> dict:
    """The Mitsuba BSDF dict of ``material`` (a dict, or an object with ``mitsuba_bsdf()``), validated."""
    if hasattr(material, "mitsuba_bsdf"):
        material = material.mitsuba_bsdf()
    if not isinstance(material, dict):
        raise TypeError(f"material must be a Mitsuba BSDF dict or have .mitsuba_bsdf(), got {type(material).__name__}")
    kind = material.get("type")
    if kind not in ROUGH_TYPES + SMOOTH_TYPES:
        raise ValueError(f"material type {kind!r} has no glossy reference; supported: "
                         f"{', '.join(ROUGH_TYPES + SMOOTH_TYPES)}")
    if kind in ROUGH_TYPES:
        if "alpha_u" in material or "alpha_v" in material:
            raise ValueError("anisotropic alpha_u / alpha_v have no glossy reference; give one isotropic 'alpha'")
        if material.get("distribution", "beckmann") not in ("ggx", "beckmann"):
            raise ValueError(f"distribution must be 'ggx' or 'beckmann', got {material.get('distribution')!r}")
        alpha = material.get("alpha", 0.1)
        if not isinstance(alpha, (int, float)) or not alpha > 0:
            raise ValueError(f"alpha must be a number > 0, got {alpha!r}")
    return dict(material)


# --------------------------------------------------------------------------- kernel

from .light_cuts import LightTree, cut_sum  # noqa: E402
from .lobe_rules import Lobe, _surface, _to_numpy, lobe_grid  # noqa: E402


def _component_context(lobe: Lobe):
    import mitsuba as mi

    ctx = mi.BSDFContext()
    if lobe.component is not None:
        ctx.component = int(lobe.component)
    return ctx


def _grid_sum(bsdf, lobe: Lobe, radiance, normals: np.ndarray, wo: np.ndarray, grid: int) -> np.ndarray:
    """One component's I (N, 3) float64 on the ``grid`` x ``grid`` rule (:func:`harness.render.lobe_rules.lobe_grid`).

    ``normals``, ``wo``: world normals and view directions (N, 3) of the
    sub-samples; ``radiance`` a traced source (``eval_dr``) or a plain callable
    of numpy directions (one kernel and one call per grid point).
    """
    import drjit as dr
    import mitsuba as mi

    m = backend.array_types()
    count = normals.shape[0]
    frame, si = _surface(normals, wo)
    ctx = _component_context(lobe)
    rule_weight, n_points = lobe_grid(lobe, grid)
    if hasattr(radiance, "eval_dr"):
        def grid_body(k, acc):
            wi, weight = rule_weight(bsdf, ctx, si, k)
            lw = radiance.eval_dr(frame.to_world(wi))
            return k + 1, dr.fma(weight, lw, acc)

        _, acc = dr.while_loop((dr.zeros(m.UInt32, count), dr.zeros(mi.Vector3f, count)),
                               lambda k, acc: k < n_points, grid_body)
        return _to_numpy(acc, count)
    total = np.zeros((count, 3), np.float64)
    for k in range(n_points):
        wi, weight = rule_weight(bsdf, ctx, si, dr.full(m.UInt32, k, count))
        d = frame.to_world(wi)
        dr.eval(d, weight)
        lw = np.asarray(radiance(np.asarray(d, np.float64).T), np.float64).reshape(count, 3)
        total += np.asarray(weight, np.float64).T * lw
    return total


def _cut(bsdf, lobe: Lobe, tree, normals: np.ndarray, wo: np.ndarray, epsilon: float, split: int) -> np.ndarray:
    """One component's I (N, 3) float64 by each sub-sample's light cut (:func:`harness.render.light_cuts.cut_sum`)."""
    import mitsuba as mi

    frame, si = _surface(normals, wo)
    axis = frame.n if lobe.alpha is None else frame.to_world(mi.reflect(si.wi))
    value = cut_sum(bsdf, _component_context(lobe), frame, si, axis, lobe.width, tree, epsilon, split=split)
    return _to_numpy(value, normals.shape[0])


def _mirror(bsdf, radiance, normals: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """F(wo) L(reflect(wo, n)) (N, 3) float64 of a smooth conductor, F from Mitsuba's ``bsdf.sample``."""
    import drjit as dr
    import mitsuba as mi

    count = normals.shape[0]
    frame, si = _surface(normals, wo)
    bs, weight = bsdf.sample(mi.BSDFContext(), si, 0.5, mi.Point2f(0.5, 0.5))
    if hasattr(radiance, "eval_dr"):
        lw = radiance.eval_dr(frame.to_world(bs.wo))
    else:
        d = frame.to_world(bs.wo)
        dr.eval(d)
        lw = mi.Vector3f(backend.aligned(np.asarray(radiance(np.asarray(d, np.float64).T), np.float64).T, np.float32))
    ok = (si.wi.z > 0) & (bs.wo.z > 0)
    return _to_numpy(dr.select(ok, mi.Vector3f(weight.x * lw.x, weight.y * lw.y, weight.z * lw.z), 0.0), count)


def lobes(material, components=None) -> list[Lobe]:
    """The components of ``material`` (:func:`bsdf_dict`): one glossy lobe, or a plastic's coat and diffuse base.

    A plastic whose base reflectance is 0 has the coat alone. ``components``
    (Mitsuba component indices) keeps only those (a plastic's 0: the coat, 1:
    the base).
    """
    spec = bsdf_dict(material)
    if spec["type"] in SMOOTH_TYPES:
        return []
    ggx = spec.get("distribution", "beckmann") == "ggx"
    alpha = float(spec.get("alpha", 0.1))
    if spec["type"] == "roughconductor":
        found = [Lobe(None, alpha, ggx)]
    else:  # roughplastic: the coat, then the diffuse base
        found = [Lobe(0, alpha, ggx)] + ([] if _black(spec.get("diffuse_reflectance", 0.5)) else [Lobe(1, None, ggx)])
    if components is not None:
        found = [lobe for lobe in found if lobe.component in tuple(components)]
    return found


def _black(value) -> bool:
    """Whether a Mitsuba reflectance (a number or an ``rgb`` dict) is exactly 0."""
    if isinstance(value, dict):
        return value.get("type") == "rgb" and not np.any(np.asarray(value.get("value", 1.0), np.float64))
    return isinstance(value, (int, float)) and float(value) == 0.0


@dataclass(frozen=True)
class Rule:
    """How one lobe is integrated (:func:`plan`).

    rule "cut": the light tree ``tree`` walked to each sub-sample's cut at
    threshold ``epsilon``, cells split ``split`` x ``split``; "grid": the lobe
    grid of ``grid`` points per side on ``source``.
    """

    rule: str
    source: object
    tree: object = None
    epsilon: float = 0.0
    split: int = 1
    grid: int = DEFAULT_GRID


_TREES: dict = {}
_TREES_KEEP = 4


def light_tree(source: BitmapRadiance) -> LightTree:
    """The :class:`~harness.render.light_cuts.LightTree` of a bitmap source, memoised by the map's content."""
    key = source.env.content_hash()
    if key not in _TREES:
        while len(_TREES) >= _TREES_KEEP:
            _TREES.pop(next(iter(_TREES)))
        bitmap = source.env.bitmap
        _TREES[key] = LightTree(bitmap, source.env.to_world, cell_nodes(bitmap.shape[0]))
    return _TREES[key]


def cell_nodes(height: int) -> int:
    """Gauss points per side of a bilinear cell: enough that a cell's side is at most :data:`MAX_NODE_SPACING`.

    A 1024 x 512 map's cell is 0.35 degrees, one point each; a coarse map gets
    more per cell (measured: a 64-row constant map's white furnace at alpha 0.5
    kept a -3e-4 bias through two refinements with one).
    """
    return max(1, math.ceil((math.pi / (int(height) - 1)) / MAX_NODE_SPACING))


def plan(lobe: Lobe, source, refine: int = 0, grid: int = DEFAULT_GRID) -> Rule:
    """The rule of ``lobe`` against a radiance source at refinement ``refine``.

    Bitmaps: the cut (threshold :data:`CUT_EPSILON` / 4^r, cells split 2^r x
    2^r at refinement r); SH and callable sources: the lobe grid (2^r ``grid``
    points per side).
    """
    if isinstance(source, BitmapRadiance):
        return Rule("cut", source, light_tree(source), CUT_EPSILON / 4 ** int(refine), 2 if refine else 1)
    return Rule("grid", source, grid=int(grid) << int(refine))


def lobe_radiance(bsdf, lobe: Lobe, radiance, normals, wo, *, grid: int = DEFAULT_GRID, refine: int = 0,
                  sample_chunk: int = SAMPLE_CHUNK) -> np.ndarray:
    """One BSDF component's outgoing radiance (N, 3) float64 at N surface points, by its :func:`plan`.

    ``bsdf``: a loaded Mitsuba BSDF (``mi.load_dict``); ``lobe`` which of its
    components (:class:`Lobe`) and the width its rule is sized for;
    ``normals``, ``wo`` (N, 3) world frame. Used for any BSDF whose components
    are glossy or diffuse lobes (also Mitsuba's ``principled``, by
    :mod:`harness.scoring.references`).
    """
    source = as_radiance(radiance)
    rule = plan(lobe, source, refine, grid)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    w = np.asarray(wo, dtype=np.float64).reshape(-1, 3)
    out = np.zeros((n.shape[0], 3), np.float64)
    for start in range(0, n.shape[0], sample_chunk):
        sl = slice(start, start + sample_chunk)
        if rule.rule == "cut":
            out[sl] = _cut(bsdf, lobe, rule.tree, n[sl], w[sl], rule.epsilon, rule.split)
        else:
            out[sl] = _grid_sum(bsdf, lobe, rule.source, n[sl], w[sl], rule.grid)
    return out


def glossy_radiance(material, radiance, normals, wo, *, grid: int = DEFAULT_GRID, refine: int = 0, components=None,
                    sample_chunk: int = SAMPLE_CHUNK) -> np.ndarray:
    """Outgoing radiance I (N, 3) float64 [W m^-2 sr^-1] of ``material`` at N surface points, one rule.

    Parameters
    ----------
    material : dict or Material
        Mitsuba BSDF (:func:`bsdf_dict`).
    radiance : Environment, BitmapRadiance or SHRadiance
        The incident radiance of world directions.
    normals, wo : array_like (N, 3)
        Unit shading normals and unit directions towards the viewer, world frame.
    grid : int
        Points per side of each lobe grid.
    refine : int
        0: the rule of :func:`plan`; k: its k-th refinement, for the accuracy
        check: the cut's threshold over 4^k with the cells it reaches split
        2 x 2, or 2^k times the grid points per side.
    components : sequence of int or None
        Only these BSDF components (:func:`lobes`).
    """
    import mitsuba as mi

    backend.ensure_variant()
    spec = bsdf_dict(material)
    source = as_radiance(radiance)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    w = np.asarray(wo, dtype=np.float64).reshape(-1, 3)
    if n.shape != w.shape:
        raise ValueError(f"normals {n.shape} and wo {w.shape} must have the same shape")
    if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)) or grid < 1:
        raise ValueError(f"grid must be an integer >= 1, got {grid!r}")
    out = np.zeros((n.shape[0], 3), np.float64)
    if n.shape[0] == 0:
        return out
    bsdf = mi.load_dict(spec)
    if spec["type"] in SMOOTH_TYPES:
        for start in range(0, n.shape[0], sample_chunk):
            sl = slice(start, start + sample_chunk)
            out[sl] = _mirror(bsdf, source, n[sl], w[sl])
        return out
    for lobe in lobes(spec, components):
        out += lobe_radiance(bsdf, lobe, source, n, w, grid=grid, refine=refine, sample_chunk=sample_chunk)
    return out


# --------------------------------------------------------------------------- images


@dataclass(frozen=True, eq=False)
class GlossyReferenceImage:
    """The reference image of a G-buffer under a glossy or mirror material.

    Attributes
    ----------
    pixels : ndarray (M, 3) float64
        Radiance [W m^-2 sr^-1] of the covered pixels, ``gbuffer.pixel_index`` order:
        the mean over the pixel's sub-samples.
    image : ndarray (H, W, 3) float64
        The same scattered into the film (0 outside ``gbuffer.mask``).
    samples : ndarray (M, S, 3) float64
        The radiance at every sub-sample.
    accuracy_rel_rmse : float
        Estimated relative RMS error of ``pixels`` (pooled RGB; module docstring).
    seconds : float
    method : str
    continuous : ndarray (M,) bool
        :func:`harness.render.reference.continuous_pixels`: where it may be z-tested against Mitsuba.
    refine : int
        The refinement level of the returned rule (:func:`glossy_radiance`).
    """

    pixels: np.ndarray
    image: np.ndarray
    samples: np.ndarray
    accuracy_rel_rmse: float
    seconds: float
    method: str
    continuous: np.ndarray
    refine: int = 0
    cache_hit: bool = False

    def provenance(self) -> dict:
        return {"method": self.method, "accuracy_rel_rmse": self.accuracy_rel_rmse, "seconds": self.seconds,
                "refine": self.refine, "cache_hit": self.cache_hit}


def camera_origin(assets) -> np.ndarray:
    """The perspective camera's origin (3,) float64, world frame, of a SceneAssets or SceneSpec."""
    spec = getattr(assets, "spec", assets)
    return np.asarray(spec.camera.origin, dtype=np.float64)


def view_directions(gbuffer, eye) -> np.ndarray:
    """wo (M, S, 3) float64: unit directions from the G-buffer's hit points to the camera origin ``eye`` (3,)."""
    eye = np.asarray(eye, dtype=np.float64).reshape(3)
    d = eye[None, None, :] - gbuffer.positions.astype(np.float64)
    return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-300)


def method_name(material, radiance) -> str:
    """A short description of the rule :func:`glossy_radiance` uses (for reports and cache headers)."""
    spec = bsdf_dict(material)
    source = as_radiance(radiance)
    if spec["type"] in SMOOTH_TYPES:
        return f"mirror-lookup/{spec['type']}"
    rule = f"cut{CUT_EPSILON:g}" if isinstance(source, BitmapRadiance) else f"grid{DEFAULT_GRID}"
    return f"glossy-quadrature/{spec['type']}/" + ",".join(f"{lobe.name}:{rule}" for lobe in lobes(spec))


def _pixel_rel_rmse(coarse: np.ndarray, fine: np.ndarray, s: int) -> float:
    a = coarse.reshape(-1, s, 3).mean(axis=1)
    b = fine.reshape(-1, s, 3).mean(axis=1)
    denom = float(np.sqrt(np.mean(b * b))) if b.size else 0.0
    if denom == 0.0:
        return 0.0 if not np.any(a) else math.inf
    return float(np.sqrt(np.mean((a - b) ** 2)) / denom)


def _mirror_rounding(material, source, normals: np.ndarray, wo: np.ndarray, values: np.ndarray) -> float:
    """Relative RMS of the float32 mirror lookup against the float64 one (numpy) at the same sub-samples."""
    r = 2.0 * np.sum(normals * wo, axis=1, keepdims=True) * normals - wo
    exact = source(r / np.linalg.norm(r, axis=1, keepdims=True))
    spec = bsdf_dict(material)
    if spec.get("material", "none") != "none":
        return math.nan  # the Fresnel factor has no float64 twin here
    exact = np.where((np.sum(normals * wo, axis=1) > 0)[:, None], exact, 0.0)
    denom = float(np.sqrt(np.mean(exact * exact)))
    return float(np.sqrt(np.mean((values - exact) ** 2)) / denom) if denom > 0 else 0.0


def glossy_reference_image(gbuffer, radiance, material, *, eye, grid: int = DEFAULT_GRID, components=None,
                           check: bool = True, check_samples: int = CHECK_SAMPLES, target_accuracy: float = TARGET_ACCURACY,
                           max_refine: int = MAX_REFINE) -> GlossyReferenceImage:
    """Glossy (or mirror) reference of a G-buffer: I(x, wo) at every sub-sample, mean per pixel.

    Parameters
    ----------
    gbuffer : harness.render.GBuffer
        Shading normals and hit points of the sub-samples (world frame).
    radiance : Environment, BitmapRadiance or SHRadiance
        Incident radiance: the map as the scene sees it (``spec.light(env)``), or
        an SH reconstruction (``sh-exact-brdf``).
    material : dict or Material
        Mitsuba BSDF (:func:`bsdf_dict`).
    eye : array_like (3,)
        Camera origin, world frame (:func:`camera_origin`): ``wo`` of a
        sub-sample points from its hit point to it.
    grid : int
        Lobe-grid points per side of the first rule.
    components : sequence of int or None
        Only these BSDF components (:func:`lobes`; a plastic's 1: its base alone).
    check : bool
        True: recompute the pixels of about ``check_samples`` sub-samples (evenly
        strided pixels) with the next refinement and state
        ``accuracy_rel_rmse`` = :data:`ACCURACY_SAFETY` times their relative RMS
        difference; while that exceeds ``target_accuracy`` the whole image is
        recomputed one refinement finer (at most ``max_refine`` times). The
        mirror's accuracy is the float32 lookup against the float64 one.
        False: one rule, accuracy NaN.

    Valid as the truth only where the scene is convex (:func:`harness.scene.convex_reason`).
    """
    from .reference import _check_subset, continuous_pixels

    start = time.perf_counter()
    count, s = gbuffer.n_covered, gbuffer.samples_per_pixel
    source = as_radiance(radiance)
    spec = bsdf_dict(material)
    method = method_name(spec, source)
    if count == 0:
        return GlossyReferenceImage(np.zeros((0, 3)), np.zeros((gbuffer.height, gbuffer.width, 3)),
                                    np.zeros((0, s, 3)), 0.0, time.perf_counter() - start, method,
                                    np.zeros(0, bool))
    normals = gbuffer.normals.reshape(-1, 3).astype(np.float64)
    wo = view_directions(gbuffer, eye).reshape(-1, 3)
    pixel_pick = _check_subset(count, max(1, int(check_samples) // s))
    pick = (pixel_pick[:, None] * s + np.arange(s)[None, :]).ravel()
    refine = 0
    values = glossy_radiance(spec, source, normals, wo, grid=grid, refine=refine, components=components)
    accuracy = math.nan
    if check and spec["type"] in SMOOTH_TYPES:
        accuracy = _mirror_rounding(spec, source, normals[pick], wo[pick], values[pick])
    elif check:
        while True:
            fine = glossy_radiance(spec, source, normals[pick], wo[pick], grid=grid, refine=refine + 1,
                                   components=components)
            accuracy = ACCURACY_SAFETY * _pixel_rel_rmse(values[pick], fine, s)
            if accuracy <= target_accuracy or refine >= max_refine:
                break
            refine += 1
            values = glossy_radiance(spec, source, normals, wo, grid=grid, refine=refine, components=components)
    samples = values.reshape(count, s, 3)
    pixels = samples.mean(axis=1)
    image = np.zeros((gbuffer.height * gbuffer.width, 3), np.float64)
    image[gbuffer.pixel_index] = pixels
    if spec["type"] not in SMOOTH_TYPES and refine:
        method = f"{method}/refined{refine}"
    return GlossyReferenceImage(pixels, image.reshape(gbuffer.height, gbuffer.width, 3), samples, float(accuracy),
                                time.perf_counter() - start, method, continuous_pixels(gbuffer), refine)


# --------------------------------------------------------------------------- cache

CACHE_FORMAT = 1


def _source_hash() -> str:
    """SHA-256 of this module's and the G-buffer's sources: a changed algorithm is a new cache key."""
    import hashlib
    from pathlib import Path

    from . import gbuffer as gbuffer_module
    from . import lobe_rules, radiance_sources
    from . import reference as reference_module

    h = hashlib.sha256()
    for module in (__import__(__name__, fromlist=["_"]), lobe_rules, radiance_sources, gbuffer_module,
                   reference_module):
        h.update(Path(module.__file__).read_bytes())
    return h.hexdigest()


def cache_directory():
    """``$SHBENCH_CACHE_DIR/glossy-reference`` (else ``~/.cache/shbench/glossy-reference``)."""
    import os
    from pathlib import Path

    root = os.environ.get("SHBENCH_CACHE_DIR")
    return (Path(root).expanduser() if root else Path.home() / ".cache" / "shbench") / "glossy-reference"


def cached_glossy_reference_image(gbuffer, radiance, material, assets, **options):
    """:func:`glossy_reference_image` cached on disk, like the exact irradiance reference.

    Keyed by the radiance's content (the bitmap and ``to_world``, or the SH
    coefficients), the material's BSDF dict, the scene's fingerprint (geometry,
    camera), the G-buffer's sub-samples, the options, the Mitsuba / Dr.Jit
    versions and variant, and the source of this module, the G-buffer and the
    irradiance reference (a changed algorithm is a new key, never a stale hit).
    ``eye`` defaults to the scene camera's origin. Returns a
    :class:`GlossyReferenceImage` (``cache_hit`` True when read from the cache).
    """
    import json

    import drjit as dr
    import mitsuba as mi

    from .cache import ArrayCache, cache_key

    backend.ensure_variant()
    options = dict(options)
    options.setdefault("eye", camera_origin(assets))
    source = as_radiance(radiance)
    if not hasattr(source, "key"):
        raise TypeError("a plain radiance callable has no content to key the cache with; use BitmapRadiance or "
                        "SHRadiance, or glossy_reference_image (uncached)")
    spec = bsdf_dict(material)
    cache = ArrayCache(cache_directory(), label="glossy-reference", format=CACHE_FORMAT,
                       dtypes={"samples": np.float64, "continuous": bool})
    inputs = {"format": CACHE_FORMAT, "radiance": source.key(), "material": json.loads(json.dumps(spec, default=str)),
              "scene": assets.fingerprint(), "samples_per_pixel": int(gbuffer.samples_per_pixel),
              "n_covered": int(gbuffer.n_covered),
              "options": {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in options.items()},
              "variant": mi.variant(), "mitsuba": mi.__version__, "drjit": dr.__version__, "code": _source_hash()}
    inputs["options"]["eye"] = [float(x) for x in np.asarray(options["eye"]).reshape(3)]
    key = cache_key(inputs)
    found = cache.load_arrays(key, ("samples", "continuous"))
    s = gbuffer.samples_per_pixel
    if found is not None and found[0]["samples"].shape == (gbuffer.n_covered, s, 3):
        arrays, header = found
        samples = arrays["samples"]
        pixels = samples.mean(axis=1)
        image = np.zeros((gbuffer.height * gbuffer.width, 3), np.float64)
        image[gbuffer.pixel_index] = pixels
        ref = GlossyReferenceImage(pixels, image.reshape(gbuffer.height, gbuffer.width, 3), samples,
                                   float(header["accuracy_rel_rmse"]), float(header["seconds"]), header["method"],
                                   arrays["continuous"], int(header["refine"]), cache_hit=True)
        return ref
    ref = glossy_reference_image(gbuffer, source, spec, **options)
    cache.store_arrays(key, {"samples": ref.samples, "continuous": np.asarray(ref.continuous, bool)},
                       {"inputs": inputs, "accuracy_rel_rmse": float(ref.accuracy_rel_rmse), "method": ref.method,
                        "seconds": float(ref.seconds), "refine": int(ref.refine)})
    return ref
