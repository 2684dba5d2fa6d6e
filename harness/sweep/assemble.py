"""The assemble stage: results.csv, results.parquet and results.json from the finished units.

The rows are streamed from the units' parts in results.csv's order
(:func:`harness.sweep.record.merged_rows`), never held all at once; results.json
gets the provenance, every group's GT records, the unresolved counts and the
names of the seed paper's figures, which the report reads and never rebuilds.
"""

from __future__ import annotations

import platform
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

from .. import __version__
from .config import SweepConfig
from .images import IMAGES_DIR, gt_image_name, image_name
from .glossy import glossy_gt_image_name
from .plan import Group, Unit, iter_groups
from .record import load_unit, merged_rows
from .results import COLUMNS, ResultsWriter, write_results_json


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parents[2],
                             capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or None if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def provenance(config: SweepConfig, variant: str) -> dict:
    import drjit as dr
    import mitsuba as mi

    return {
        "harness_version": __version__,
        "git_commit": _git_commit(),
        "mitsuba": mi.__version__,
        "drjit": dr.__version__,
        "llvm": ".".join(map(str, dr.detail.llvm_version())),
        "variant": variant,
        "python": sys.version.split()[0],
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpu_count": __import__("os").cpu_count()},
        "config": config.to_dict(),
        "config_hash": config.config_hash(),
    }


def assemble_results(out: Path, units: list[Unit], config: SweepConfig, *, variant: str, executor, failures: list,
                     start: float, units_run: int, units_resumed: int, progress: bool) -> tuple[int, float]:
    """Write results.json, then results.csv and results.parquet together, from the finished ``units``.

    A unit without a record (its group failed: it is in ``failures``) is left
    out. Returns (rows written, seconds since ``start`` when results.json was
    made). On any error the half-written tables are removed.
    """
    from ..report.summary import unresolved_counts

    finished, groups = [], {}
    config_hash = config.config_hash()
    for unit in units:
        doc = load_unit(out, unit, config_hash)
        if doc is None:  # its group failed: reported in failures
            continue
        finished.append(unit)
        groups.setdefault(unit.group.label, doc["group"])
        for depth, noise in doc["group"].get("ground_truths", {}).items():  # PRT units add their GTs
            groups[unit.group.label].setdefault("ground_truths", {}).setdefault(depth, noise)
    prov = {**provenance(config, variant), "executor": executor.describe()}
    writer = ResultsWriter(out, prov)
    try:
        unresolved, chunk = {"total": 0, "points": 0, "quadrature": 0, "per_method": {}}, []
        for row in merged_rows(out, finished, config):
            writer.write(row)
            chunk.append(row)
            if len(chunk) >= 4096:
                _add_counts(unresolved, unresolved_counts(chunk))
                chunk = []
        _add_counts(unresolved, unresolved_counts(chunk))
        figures = seed_figures(config, out, progress, groups)
        seconds = time.perf_counter() - start
        document = {
            "provenance": prov,
            "seeds": list(config.seeds),
            "groups": groups,
            "failures": [asdict(f) for f in failures],
            "unresolved": unresolved,
            "timings": {"total_seconds": seconds, "units_run": units_run, "units_resumed": units_resumed,
                        "peak_rss_bytes": _peak_rss_bytes()},
            "columns": list(COLUMNS),
            "figures": figures,
        }
        write_results_json(out / "results.json", document)
    except BaseException:
        writer.abort()
        raise
    writer.close()  # results.csv and results.parquet appear together, after results.json
    return writer.n_rows, seconds


def _add_counts(total: dict, counts: dict) -> None:
    """Add :func:`harness.report.summary.unresolved_counts` of a chunk of rows into ``total``."""
    for name in ("total", "points", "quadrature"):
        total[name] += counts[name]
    for method, n in counts["per_method"].items():
        total["per_method"][method] = total["per_method"].get(method, 0) + n


GRID_DEGREES = (3, 8)  # the model x envmap grid of the report: the seed's degree 3, and 8


def seed_figures(config: SweepConfig, out: Path, progress: bool, groups: dict) -> dict:
    """The seed paper's figures (envmap samples and reconstructions, rotation study and turntables),
    written to ``out``, and the names of every image the report shows (results.json ``figures``):
    the report reads these names, it never rebuilds them.

    ``grid``: {"scenes", "envmaps", "degrees", "cells": {scene: {envmap: {"gt": EXR, "sh": {degree: EXR}}}}}
    (quadrature, no window, unshadowed; only files that exist). ``gt_images``: {"scene/envmap":
    {max_depth: PNG}} for every GT of every group.
    """
    from ..report.seed_figures import envmap_figures
    from .rotations import run_rotations

    say = (lambda text: print(text, file=sys.stderr)) if progress else None
    images = out / IMAGES_DIR
    main = config.ground_truth.max_depth
    degrees = [d for d in GRID_DEGREES if d in config.image_degrees] or list(config.image_degrees[-1:])
    cells = {}
    for scene in config.scenes:
        for envmap in config.envmaps:
            group = Group(scene, envmap)
            gt = f"{gt_image_name(group, main, main)}.exr"
            sh = {str(d): f"{image_name(group, 'quadrature', 'none', None, None, d)}.exr" for d in degrees}
            sh = {d: name for d, name in sh.items() if (images / name).is_file()}
            if (images / gt).is_file() and sh:
                cells.setdefault(scene, {})[envmap] = {"gt": gt, "sh": sh}
    gt_images, material_gt_images = {}, {}
    for group in iter_groups(config):
        if group.material != "diffuse":
            material_gt_images.setdefault(f"{group.scene}/{group.envmap}", {})[group.material] = \
                f"{glossy_gt_image_name(group)}.png"
            continue
        depths = (groups.get(group.label) or {}).get("ground_truths") or {str(main): None}
        gt_images[f"{group.scene}/{group.envmap}"] = {str(d): f"{gt_image_name(group, int(d), main)}.png"
                                                     for d in depths}
    if say:
        say("envmap figures: samples, reconstructions")
    return {"grid": {"scenes": list(config.scenes), "envmaps": list(config.envmaps), "degrees": degrees,
                     "cells": cells},
            "gt_images": gt_images,
            "material_gt_images": material_gt_images,
            "envmaps": envmap_figures(config, out), "rotations": run_rotations(config, out, progress=say)}


def _peak_rss_bytes() -> int:
    """Peak resident set size of this process [bytes] (the client's; Dask workers are not counted)."""
    from ..bench.memory import high_water_rss

    return high_water_rss()
