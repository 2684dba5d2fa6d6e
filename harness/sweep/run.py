"""Running a sweep: the orchestrator over the stages plan → execute → refine → record → assemble.

Efficiency (what makes the default sweep minutes, not hours):
* one ground truth per judged ``max_depth`` (cached on disk) and one
  G-buffer per (scene, envmap); PRT transfer vectors once per scene (cached
  on disk, shared by every envmap) — :mod:`harness.sweep.context`;
* projection once at max(degrees), truncated for lower degrees;
* MC sample counts nested: one pass per (sampler, seed) yields every N;
* every point shaded by one fused Dr.Jit kernel over all covered pixels
  — :mod:`harness.sweep.points`.

Groups run on an executor (:mod:`harness.sweep.executors`: in process or on
Dask) through :func:`harness.sweep.execute.compute_group`; the client alone
writes files, each finished unit atomically (:mod:`harness.sweep.record`), so
``resume=True`` loses at most the unit in flight, and holds one unit's rows at a
time: at the end, results.csv and results.parquet are written by a streamed
merge of the parts (:func:`harness.sweep.assemble.assemble_results`).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from .. import backend
from ..errors import UserError
from ..io_utils import read_json, write_json_atomic
from .assemble import assemble_results
from .config import SweepConfig
from .execute import UnitResult, compute_group
from .images import IMAGES_DIR, write_images
from .plan import plan
from .record import POINTS_DIR, UnitWriter, load_unit, part_file, unit_file
from .results import PARQUET_NAME, PARTS_DIR, read_csv, write_part


@dataclass
class SweepResult:
    n_points: int  # rows of results.csv
    output: Path
    seconds: float
    units_run: int
    units_resumed: int
    failures: list = field(default_factory=list)  # GroupFailure of groups whose computation raised

    @property
    def rows(self) -> list[dict]:
        """Every row of results.csv, read on access (small sweeps; big ones: :func:`harness.sweep.iter_results`)."""
        return read_csv(self.output / "results.csv")


def _validate_inputs(config: SweepConfig) -> None:
    """Fail fast, before any rendering, on names that do not resolve."""
    from ..envmap import load_environment
    from ..envmap.environment import require_light
    from ..scene import load_scene

    for name in config.envmaps:
        require_light(load_environment(name, sanitize=config.sanitize), name, "drop it from envmaps")
    for name in config.all_scenes:
        load_scene(name)
    for name in getattr(config, "rotation_envmaps", ()):
        load_environment(name, sanitize=config.sanitize)
    for name in getattr(config, "rotation_scenes", ()):
        load_scene(name)


def run_sweep(config: SweepConfig, output, *, resume: bool = False, progress: bool = True,
              write_report: bool = True, executor=None) -> SweepResult:
    """Run every unit of ``config`` and write the results folder ``output``.

    Parameters
    ----------
    config : SweepConfig
    output : path of the results folder (created).
    resume : keep units already finished in ``output`` for this same config.
    progress : show a progress bar with ETA on stderr.
    write_report : also write ``report.html`` and ``summary.md``.
    executor : :class:`~harness.sweep.executors.LocalExecutor` (default) or
        :class:`~harness.sweep.executors.DaskExecutor`; groups run there, results
        are written here, atomically, as they arrive.
    """
    from .executors import LocalExecutor

    start = time.perf_counter()
    out = Path(output)
    if out.exists() and not out.is_dir():
        raise UserError(f"-o {out} is a file, not a folder; name a results folder")
    variant = backend.use_variant(config.ground_truth.variant)
    executor = executor or LocalExecutor()
    _validate_inputs(config)
    units = plan(config)
    config_hash = config.config_hash()
    manifest_path = out / "sweep.json"
    if resume and manifest_path.is_file():
        manifest = read_json(manifest_path, "sweep manifest", "drop --resume to start the sweep again")
        previous = manifest.get("config_hash") if isinstance(manifest, dict) else None
        if previous != config_hash:
            raise UserError(f"{out} holds a sweep of another config ({previous} != {config_hash}); "
                            "drop --resume or choose another -o")
    elif not resume:
        for folder, pattern in ((POINTS_DIR, "*.json"), (PARTS_DIR, "*.parquet")):
            for stale in (out / folder).glob(pattern):
                stale.unlink()
    (out / PARQUET_NAME).unlink(missing_ok=True)  # rewritten at the end; until then readers see the parts
    write_json_atomic(manifest_path, {"config_hash": config_hash, "config": config.to_dict()})
    images_dir = out / IMAGES_DIR

    done = {u.unit_id for u in units if load_unit(out, u, config_hash, check_part=True)} if resume else set()
    pending = [u for u in units if u.unit_id not in done]
    resumed = len(units) - len(pending)
    bar = _progress(len(units), resumed, progress)

    def write_unit(result: UnitResult) -> None:
        write_images(result.images, images_dir)
        record = dict(result.doc)
        rows = record.pop("rows")
        write_part(part_file(out, result.unit), rows)
        write_json_atomic(unit_file(out, result.unit), {**record, "n_rows": len(rows)})  # last: the unit is done
        bar.set_description(result.unit.label)
        bar.update(1)

    by_group = {}
    for unit in pending:
        by_group.setdefault(unit.group, []).append(unit)
    tasks = [(group, group_units, config) for group, group_units in by_group.items()]
    writer = UnitWriter(write_unit)
    try:
        failures = executor.run(tasks, writer.submit,
                                lambda group: bar.set_description(f"{group.label}: ground truth"),
                                compute=compute_group)
    except BaseException:
        writer.close(raise_error=False)  # what was computed is still written: resume keeps it
        bar.close()
        raise
    writer.close()
    bar.close()

    n_rows, seconds = assemble_results(out, units, config, variant=variant, executor=executor,
                                       failures=failures, start=start, units_run=len(pending),
                                       units_resumed=resumed, progress=progress)
    if write_report and n_rows:
        from ..report import write_report as _write_report

        _write_report(out)
    return SweepResult(n_rows, out, seconds, len(pending), resumed, failures)


class _NoBar:
    def update(self, n=1):
        pass

    def set_description(self, text):
        pass

    def close(self):
        pass


def _progress(total: int, done: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="unit", dynamic_ncols=True, file=sys.stderr,
                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}]")
