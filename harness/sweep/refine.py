"""The refine stage: progressive ground truth, rendered until it resolves the group's quadrature errors, and the
convex glossy reference, recomputed finer while it leaves a glossy point unresolved."""

from __future__ import annotations

import math

from .config import SweepConfig
from .context import GroupContext, exact_judge, mitsuba_judge
from .glossy import glossy_rows
from .plan import Group, Unit, iter_group_units
from .points import unit_rows


def _quadrature_units(group: Group, config: SweepConfig) -> list[Unit]:
    """The units whose errors the GT must resolve: the quadrature's (a material group: every glossy unit)."""
    if group.material != "diffuse":
        return list(iter_group_units(config, group))
    if not config.quadrature:
        return []
    return [Unit(group, "quadrature", window, transport=t) for window in config.windows
            for t in config.transports_of(group.scene, group.envmap, "quadrature", window)]


def refine_ground_truths(ctx: GroupContext, config: SweepConfig) -> None:
    """Progressive ground truth: render more spp until the GT resolves the group's quadrature errors.

    For every Mitsuba GT that judges quadrature points (the exact reference
    needs none): compute those points' errors, and while the GT's noise floor
    is above the target -- 1/3 of the smallest of those errors, or
    ``ground_truth.target_noise`` if that is lower -- continue its stream of
    batches (:func:`harness.render.refine_ground_truth`: the samples already
    rendered are kept; the floor falls as spp^-1/2, so the spp the target
    needs, at most 16x a step, rounded up to the schedule ``spp 2^k``), up to
    ``ground_truth.max_spp``. The
    errors are recomputed after each step (a smaller floor debiases them
    better). Each GT's record (``noise["progressive"]``) gets the steps, the
    final spp and ``budget_exhausted`` (the target was not reached within
    ``max_spp``).
    """
    from ..render import refine_ground_truth

    g = config.ground_truth
    units = _quadrature_units(ctx.group, config)
    for depth in list(ctx.judges):
        judge = ctx.judges[depth]
        mine = [u for u in units if ctx.judge_of(u.transport, config) is judge]
        if not mine:
            continue
        steps = []
        while True:
            errors = [r["rel_rmse_debiased"] for u in mine
                      for r in (unit_rows if u.glossy_method is None else glossy_rows)(ctx, u, config, None, probe=True)]
            errors = [e for e in errors if e is not None]
            smallest = min(errors) if errors else 0.0
            floor = judge.noise["gt_noise_rel_rmse"]
            target = smallest / 3.0 if g.target_noise <= 0 else min(smallest / 3.0, g.target_noise)
            spp = int(judge.gt.settings.spp)
            steps.append({"spp": spp, "floor": floor, "smallest_quadrature_error": smallest, "target": target,
                          "render_seconds": judge.gt.render_seconds, "cache_hit": judge.gt.cache_hit})
            reached = floor <= target
            if reached or spp >= g.max_spp:
                break
            # floor ~ spp^-1/2 (multijitter converges a little faster: measured 3.7x lower at 8x the spp on the
            # torus, so this rarely needs a second step). The GT's own stream continues (its schedule doubles:
            # base 2^k spp), so the samples already rendered are reused and only the missing batches rendered.
            need = spp * (floor / target) ** 2 * 1.05 if target > 0 else math.inf
            step = min(16 * spp, need) if need < math.inf else 16 * spp
            gt = refine_ground_truth(judge.gt, ctx.assets, ctx.env, spp=int(min(g.max_spp, max(spp + 1, step))),
                                     max_spp=g.max_spp)
            if int(gt.settings.spp) <= spp:  # no further batch of the schedule fits in max_spp
                break
            judge = mitsuba_judge(gt, ctx.gbuffer, ctx.group, ctx.spec.camera.width)
            ctx.set_judge(depth, judge, config)
        record = {"spp": spp, "floor": floor, "target": target, "smallest_quadrature_error": smallest,
                  "max_spp": g.max_spp, "budget_exhausted": not reached, "steps": steps}
        judge.noise["progressive"] = record
        if depth == g.max_depth and ctx.reference is None:
            ctx.noise["progressive"] = record


# refinements the refine stage may ask of a glossy reference (glossy_reference_image's max_refine)
GLOSSY_REFERENCE_MAX_REFINE = 2


def refine_glossy_reference(ctx: GroupContext, config: SweepConfig) -> None:
    """A convex glossy group's exact reference, recomputed finer while it leaves a glossy point unresolved.

    A point is resolved when its error exceeds :data:`harness.metrics.RESOLVED_Z`
    times the reference's stated accuracy. When the smallest error of the
    group's glossy units is below that, the reference is recomputed with
    ``target_accuracy`` = smallest / (1.05 RESOLVED_Z) and up to
    :data:`GLOSSY_REFERENCE_MAX_REFINE` refinements
    (:func:`harness.render.glossy_reference.glossy_reference_image`; cached on
    disk like the first), and judges the group instead; the record
    (``reference_info["progressive"]``) has both accuracies. A mirror's
    reference (a lookup, its accuracy float32 rounding) is never refined.
    """
    from ..metrics import RESOLVED_Z

    material = ctx.spec.material
    if ctx.reference is None or not material.is_glossy or material.kind == "mirror":
        return
    units = list(iter_group_units(config, ctx.group))
    errors = [r["rel_rmse"] for u in units for r in glossy_rows(ctx, u, config, None, probe=True)
              if r.get("rel_rmse") is not None]
    smallest = min(errors) if errors else math.inf
    accuracy = ctx.reference.accuracy
    record = {"accuracy": accuracy, "smallest_error": smallest, "refined": False}
    if smallest <= RESOLVED_Z * accuracy and smallest > 0:
        target = smallest / (1.05 * RESOLVED_Z)
        judge, info = exact_judge(ctx.gbuffer, ctx.env, ctx.judges[config.ground_truth.max_depth],
                                  ctx.reference_info.get("convex", "convex"), ctx.assets, target_accuracy=target,
                                  max_refine=GLOSSY_REFERENCE_MAX_REFINE)
        record.update(refined=True, target=target, refined_accuracy=judge.accuracy)
        ctx.reference, ctx.reference_info = judge, info
        ctx.noise["gt_noise_rel_rmse"] = judge.accuracy
    ctx.reference_info["progressive"] = record
