"""The execute stage: one group's units computed, a pure function of its inputs."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

from .. import backend
from .config import SweepConfig
from .context import prepare_group
from .glossy import glossy_group_images, glossy_rows
from .images import group_images
from .plan import Group, Unit
from .points import run_unit
from .refine import refine_glossy_reference, refine_ground_truths


@dataclass
class UnitResult:
    """What computing one unit yields: its results document and its image files."""

    unit: Unit
    doc: dict
    images: list


def compute_group(group: Group, units: list[Unit], config: SweepConfig):
    """Yield a :class:`UnitResult` per unit of ``group``: a pure function of its inputs.

    Runs anywhere (in process or on a Dask worker); writes nothing but the
    GT / transfer caches. The group's GT images travel with its first unit.
    """
    backend.use_variant(config.ground_truth.variant)
    config_hash = config.config_hash()
    ctx = prepare_group(group, config)
    t = time.perf_counter()
    refine_ground_truths(ctx, config)
    ctx.seconds["progressive_ground_truth"] = time.perf_counter() - t
    t = time.perf_counter()
    refine_glossy_reference(ctx, config)
    ctx.seconds["progressive_reference"] = time.perf_counter() - t
    extra = group_images(ctx) if group.material == "diffuse" else glossy_group_images(ctx)
    for unit in units:
        t = time.perf_counter()
        images = list(extra)
        extra = []
        rows = (run_unit if unit.glossy_method is None else glossy_rows)(ctx, unit, config, images)
        doc = {"unit_id": unit.unit_id, "config_hash": config_hash, "unit": asdict(unit),
               "seconds": time.perf_counter() - t, "group": ctx.info(), "rows": rows}
        yield UnitResult(unit, doc, images)
