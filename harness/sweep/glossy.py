"""The material axis: the rows and images of a glossy (scene, envmap, material) group.

Every unit of a material group shades the exact projection's coefficients,
truncated to each of ``materials.degrees``, with one glossy method
(``Unit.glossy_method``, :data:`harness.sweep.config.GLOSSY_METHODS`):

* ``zonal``, ``zonal-frostbite``, ``zonal-filament``: SH radiance times the GGX
  lobe's zonal coefficients at the reflection vector or a dominant direction,
  times the DFG albedo -- a per-pixel transfer (:mod:`harness.render.glossy_transfer`),
  so one GEMM shades every degree;
* ``sh-exact-brdf``: the SH lighting integrated against the exact BRDF, the
  error of truncating the lighting alone (also a transfer, made once per scene
  and material and cached on disk: it does not depend on the envmap);
* ``split-sum``: the engines' prefiltered map at the reflection vector, times
  the same DFG albedo; it reads the envmap, not its SH, so it is one point per
  group with no degree.

The zonal points also record ``rel_rmse_vs_sh_exact``: their error against the
``sh-exact-brdf`` image of the same degree, the part of the error the zonal
approximation adds to truncation (the decomposition of the report).
"""

from __future__ import annotations

import math

import numpy as np

from ..conventions import n_coefficients
from ..io_utils import image_stem
from ..metrics import finite_or_none as _finite, judged_statistics, point_statistics
from .config import SweepConfig
from .context import GroupContext
from .plan import DEGREE_FREE_METHODS, Group, Unit
from .points import _lighting_points

GLOSSY_IMAGES = {"zonal": (2, 8, 16), "split-sum": (None,), "sh-exact-brdf": (8,)}
"""The images a material group stores (method -> degrees, also among report.image_degrees): the report's
highlight grids (GT | reference | zonal L2, L8, L16 | split-sum | sh-exact-brdf L8)."""


def material_tag(material: str) -> str:
    """A file-name form of a material string: ``ggx:0.1`` -> ``ggx-0.1``."""
    return material.replace(":", "-")


def glossy_image_name(group: Group, method: str, degree: int | None) -> str:
    """``<scene>__<envmap>__<material>-<method>[__L<degree>]`` (PNG only: :func:`harness.sweep.images.linear_copy`)."""
    name = f"{image_stem(group.scene, group.envmap)}__{material_tag(group.material)}-{method}"
    return name if degree is None else f"{name}__L{degree}"


def glossy_gt_image_name(group: Group) -> str:
    """``<scene>__<envmap>__gt-<material>``: the material group's Mitsuba ground truth."""
    return f"{image_stem(group.scene, group.envmap)}__gt-{material_tag(group.material)}"


def glossy_group_images(ctx: GroupContext) -> list:
    """[(file name, array)]: the group's Mitsuba GT (EXR and PNG) and, for a convex scene, its reference (PNG)."""
    from ..report.images import preview

    name = glossy_gt_image_name(ctx.group)
    files = [(f"{name}.exr", ctx.gt.image), (f"{name}.png", preview(ctx.gt.image, ctx.exposure))]
    if ctx.reference is not None:
        files.append((f"{image_stem(ctx.group.scene, ctx.group.envmap)}__{material_tag(ctx.group.material)}"
                      "-reference.png", preview(ctx.reference.image, ctx.exposure)))
    return files


def material_of(ctx: GroupContext):
    return ctx.spec.material


def glossy_transfer(ctx: GroupContext, method: str, config: SweepConfig):
    """The group's transfer of an SH glossy method at the sweep's largest glossy degree (made once a group)."""
    if method not in ctx.transfers:
        from ..render.glossy_shading import material_alpha
        from ..render.glossy_transfer import cached_sh_exact_transfer, zonal_transfer

        degree = max(config.glossy_degrees)
        material = material_of(ctx)
        if method == "sh-exact-brdf":
            ctx.transfers[method] = cached_sh_exact_transfer(ctx.gbuffer, material, degree, ctx.assets)
        else:
            ctx.transfers[method] = zonal_transfer(ctx.gbuffer, method=method, alpha=material_alpha(material),
                                                   degree=degree)
    return ctx.transfers[method]


def _split_sum(ctx: GroupContext) -> np.ndarray:
    """The split-sum image's covered pixels (M, 3, 1)."""
    from ..render.glossy_shading import glossy_radiance, material_alpha

    shaded = glossy_radiance(ctx.gbuffer, method="split-sum", alpha=material_alpha(material_of(ctx)),
                             environment=ctx.env)
    return shaded.astype(np.float64)[:, :, None]


def glossy_rows(ctx: GroupContext, unit: Unit, config: SweepConfig, images: list | None, *,
                probe: bool = False) -> list[dict]:
    """Rows of one glossy unit: a degree each (``split-sum``: one, with no degree); ``probe``: no images."""
    judge = ctx.judge_of("unshadowed", config)
    method = unit.glossy_method
    degrees = config.glossy_degrees
    lighting = _lighting_points(ctx, unit, config, degrees)
    batch = lighting.coefficients  # (K_max, 3, P), exact coefficients truncated per degree, zero-padded
    versus = None
    if method in DEGREE_FREE_METHODS:
        shaded = _split_sum(ctx)
        points = [(None, None)]
    else:
        transfer = glossy_transfer(ctx, method, config)
        k = transfer.matrix.shape[-1]
        shaded = transfer.shade(batch[:k]).astype(np.float64)
        points = [(degree, p) for p, (_, degree, _, _) in enumerate(lighting.points)]
        if method.startswith("zonal") and "sh-exact-brdf" in config.glossy_methods:
            exact = glossy_transfer(ctx, "sh-exact-brdf", config).shade(batch[:k]).astype(np.float64)
            y = judge.y
            difference = shaded[judge.judged] - exact[judge.judged]
            versus = np.sqrt((difference ** 2).mean(axis=(0, 1))) / math.sqrt(float((y * y).mean()))
    _, rgb, lum = judged_statistics(judge, shaded)
    rows = []
    for p, (degree, lighting_index) in enumerate(points):
        row = {"scene": unit.group.scene, "envmap": unit.group.envmap, "method": unit.method,
               "sampler": None, "n_samples": None, "seed": None, "window": unit.window,
               "transport": unit.transport, "degree": degree, "representation": None,
               "material": unit.group.material, "glossy_method": method,
               "floats_per_channel": None if degree is None else n_coefficients(degree),
               "gt_max_depth": judge.max_depth, "reference": judge.kind, "resolved": bool(rgb["resolved"][p])}
        row.update(point_statistics(rgb, lum, p))
        if lighting_index is not None:
            row["coeff_rel_error"] = lighting.points[lighting_index][3]
            row["radiance_rel_l2"] = _finite(lighting.radiance_error[lighting_index])
        row["rel_rmse_vs_sh_exact"] = None if versus is None else _finite(versus[p])
        if (images is not None and not probe and degree in GLOSSY_IMAGES.get(method, ())
                and (degree is None or degree in config.image_degrees)):
            image = ctx.gbuffer.scatter(shaded[:, :, p])
            images.extend(_point_images(ctx, unit, degree, image, judge))
        rows.append(row)
    return rows


def _point_images(ctx, unit, degree, image, judge) -> list:
    from ..report.images import error_heatmap, preview

    name = glossy_image_name(unit.group, unit.glossy_method, degree)
    return [(f"{name}.png", preview(image, ctx.exposure)),
            (f"{name}__error.png", error_heatmap(judge.image, image, judge.mask))]
