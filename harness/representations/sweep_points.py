"""The sweep's ``representations`` axis: every listed representation shaded on a group's G-buffer.

One unit per (scene, envmap) group (method ``representation``) yields one row
per representation, judged like the unshadowed SH points (the group's exact
reference on convex scenes, else the Mitsuba GT, with its noise floor). The
lighting is projected exactly to :data:`~harness.representations.base.FIT_DEGREE`
once per group and every representation is fitted from it; each is then
evaluated with its Dr.Jit kernel at every G-buffer sub-sample normal, shaded
Lambertian (``albedo / pi * E``) and averaged over the pixel's sub-samples
(the same footprint as the SH transfer of :mod:`harness.render.transfer`).

Rows carry ``representation`` and ``floats_per_channel``; ``degree`` is the SH
degree for the ``sh`` family and empty otherwise; ``sphere_min_irradiance_rel``
and ``sphere_negative_fraction`` come from the representation's irradiance over
4096 Fibonacci normals (ringing and negativity, as for SH points).
"""

from __future__ import annotations

import math

import numpy as np

from ..io_utils import image_stem
from .base import get_representation

SPHERE_NORMALS = 4096


def representation_image_name(group, name: str) -> str:
    return f"{image_stem(group.scene, group.envmap)}__rep-{name}"


def _fit_coefficients(ctx) -> np.ndarray:
    key = ("representation-coefficients",)
    if key not in ctx.memo:
        from .base import fit_coefficients_of

        ctx.memo[key] = fit_coefficients_of(ctx.env)
    return ctx.memo[key]


def shade_representation(rep, encoding, gbuffer) -> np.ndarray:
    """Lambertian pixel radiance (M, 3) of the G-buffer's covered pixels under ``encoding``."""
    m, s = gbuffer.n_covered, gbuffer.samples_per_pixel
    if m == 0:
        return np.zeros((0, 3))
    e = rep.irradiance(encoding, gbuffer.normals_dr()).astype(np.float64).reshape(m, s, 3)
    return (e * gbuffer.albedo / math.pi).mean(axis=1)


def representation_rows(ctx, unit, config, images: list | None) -> list[dict]:
    """Rows of the group's representation unit (one per name in ``config.representations``)."""
    from ..metrics import flip_masked, ssim_masked
    from ..metrics import finite_or_none as _finite, judged_statistics, point_statistics
    from ._common import fibonacci_directions
    from .sphere_metric import ringing_statistics

    coefficients = _fit_coefficients(ctx)
    judge = ctx.judge_of("unshadowed", config)
    reps, shaded, rings = [], [], []
    normals = fibonacci_directions(SPHERE_NORMALS).astype(np.float32)
    for name in config.representations:
        rep = get_representation(name)
        encoding = rep.fit(coefficients)
        reps.append(rep)
        shaded.append(shade_representation(rep, encoding, ctx.gbuffer))
        rings.append(ringing_statistics(rep.irradiance(encoding, normals)))
    shaded = np.stack(shaded, axis=-1)  # (M, 3, P)
    pixels, rgb, lum = judged_statistics(judge, shaded)
    negative = (pixels < 0).any(axis=1).mean(axis=0)
    rows = []
    for p, rep in enumerate(reps):
        row = {"scene": unit.group.scene, "envmap": unit.group.envmap, "method": "representation",
               "sampler": None, "n_samples": None, "seed": None, "window": getattr(rep, "window", "none"),
               "transport": "unshadowed", "degree": getattr(rep, "degree", None) if rep.family == "sh" else None,
               "representation": rep.name, "material": unit.group.material, "glossy_method": None,
               "floats_per_channel": rep.floats_per_channel,
               "gt_max_depth": judge.max_depth, "reference": judge.kind, "resolved": bool(rgb["resolved"][p])}
        row.update(point_statistics(rgb, lum, p))
        row["negative_fraction"] = float(negative[p])
        row["sphere_min_irradiance_rel"] = _finite(rings[p][0])
        row["sphere_negative_fraction"] = float(rings[p][1])
        if images is not None or config.perceptual == "all":  # FLIP costs 0.2-2 s a point
            image = ctx.gbuffer.scatter(shaded[:, :, p])
            if config.perceptual == "all":
                row["ssim"] = _finite(ssim_masked(judge.image, image, judge.mask, ctx.exposure))
                row["flip"] = _finite(flip_masked(judge.image, image, judge.mask))
            if images is not None:
                from ..report.images import error_heatmap, preview

                base = representation_image_name(unit.group, rep.name)
                images.extend([(f"{base}.exr", image), (f"{base}.png", preview(image, ctx.exposure)),
                               (f"{base}__error.png", error_heatmap(judge.image, image, judge.mask))])
        rows.append(row)
    return rows
