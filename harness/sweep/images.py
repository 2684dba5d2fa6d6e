"""The images a sweep writes under ``images/``: which points store them, their names, their files."""

from __future__ import annotations

from pathlib import Path

from ..io_utils import image_stem
from .config import SweepConfig
from .context import GroupContext, Judge
from .plan import Group, Unit

IMAGES_DIR = "images"


def stores_images(unit: Unit, config: SweepConfig) -> bool:
    """Whether the unit's points at ``image_degrees`` write images (``report.images``): by default those
    the report shows, the unwindowed quadrature (PRT comparison included) and the first MC sampler's
    first seed; with "all" also every quadrature window and every sampler's first seed."""
    shown_window = bool(config.windows) and unit.window == ("none" if "none" in config.windows else config.windows[0])
    if unit.transport != "unshadowed":  # PRT: the comparison images, quadrature without window
        return unit.method == "quadrature" and shown_window
    every = config.images == "all"
    if unit.method == "quadrature":
        return every or shown_window
    return bool(config.samplers) and (every or unit.sampler == config.samplers[0]) and unit.seed == config.seeds[0] \
        and unit.window == config.mc_windows[0]


def image_name(group: Group, method: str, window: str, sampler, n_samples, degree: int,
               transport: str = "unshadowed") -> str:
    tag = f"q-{window}" if method == "quadrature" else f"mc-{sampler}-{window}-N{n_samples}"
    if transport != "unshadowed":
        tag += f"-{transport}"
    return f"{image_stem(group.scene, group.envmap)}__{tag}__L{degree}"


def gt_image_name(group: Group, max_depth: int, main_depth: int) -> str:
    """``<scene>__<envmap>__gt`` for the main GT; ``__gt-depth<d>`` (``-depthinf`` for -1) for the others."""
    suffix = "" if max_depth == main_depth else f"-depth{'inf' if max_depth == -1 else max_depth}"
    return f"{image_stem(group.scene, group.envmap)}__gt{suffix}"


def point_images(ctx, unit, n_samples, degree, image, judge: Judge) -> list:
    from ..report.images import error_heatmap, preview

    name = image_name(unit.group, unit.method, unit.window, unit.sampler, n_samples, degree, unit.transport)
    return [(f"{name}.exr", image), (f"{name}.png", preview(image, ctx.exposure)),
            (f"{name}__error.png", error_heatmap(judge.image, image, judge.mask))]


def group_images(ctx: GroupContext) -> list:
    """[(file name, array)]: every GT of the group, EXR and tone-mapped PNG."""
    from ..report.images import preview

    main_depth = ctx.gt.settings.max_depth
    files = []
    for depth, judge in ctx.judges.items():
        name = gt_image_name(ctx.group, depth, main_depth)
        files += [(f"{name}.exr", judge.gt.image), (f"{name}.png", preview(judge.gt.image, ctx.exposure))]
    return files


def linear_copy(name: str) -> str | None:
    """Which linear EXR an image file keeps: "float" (the ground truths: the arbiter, with its noise), "half"
    (the quadrature points, unwindowed and PRT, and the material groups' GTs: what the report's HDR tiles
    read), None (MC points, representations and glossy points: their display PNG and error map only).

    ``name``: ``<stem>__gt[-depth<d>].exr`` (:func:`gt_image_name`), ``<stem>__gt-<material>.exr``
    (:func:`harness.sweep.glossy.glossy_gt_image_name`) or ``<stem>__q-<window>[-<transport>]__L<d>.exr``
    (:func:`image_name`), the tag read from the end (a stem may hold ``__`` itself). The MC and
    representation EXRs were 54 % of a default sweep's folder (79.6 of 148.7 MB) and nothing read them.
    """
    import re

    if re.search(r"__gt(?:-depth(?:inf|\d+))?\.exr$", name):
        return "float"
    if re.search(r"__gt-[a-z]+(?:-[0-9.]+)?\.exr$", name):  # a material group's GT: the report's HDR tile
        return "half"
    return "half" if re.search(r"__q-[A-Za-z0-9.+-]+__L\d+\.exr$", name) else None


def write_images(files, images_dir: Path) -> None:
    """Write [(name, array)]: ``.exr`` linear (:func:`linear_copy` says which, float32 or half, ZIP),
    ``.png`` uint8 display pixels (lossless; a palette PNG for the error maps' 256 colours)."""
    from ..io_utils import write_bytes_atomic
    from ..report.images import compact_png_bytes, write_linear_exr

    for name, pixels in files:
        if name.endswith(".exr"):
            kind = linear_copy(name)
            if kind is not None:
                write_linear_exr(images_dir / name, pixels, half=kind == "half")
        else:
            write_bytes_atomic(images_dir / name, compact_png_bytes(pixels))
