"""Sweep results: one row per point, a column per metric (the ``results.csv`` schema).

Identity columns: scene, envmap, method, sampler, n_samples, seed, window,
transport, degree. ``transport`` is how the coefficients are shaded:
``unshadowed`` (classic SH irradiance), ``shadowed`` or ``interreflected``
(precomputed radiance transfer); ``gt_max_depth`` says which ground truth the
point is judged against (``max_depth`` of Mitsuba's path tracer: 2 = direct
light with shadows, -1 = unlimited bounces).
Metric columns (pooled RGB over covered pixels unless said otherwise):
rmse, rel_rmse, rel_mse, mae, max_error, psnr, rel_rmse_debiased, mse_debiased,
mse_debiased_stderr, debiased_z, gt_noise_rel_rmse, luminance_rel_rmse,
luminance_rel_rmse_debiased, ssim, flip (empty where not computed),
negative_fraction (pixels with negative SH irradiance), sphere_negative_fraction
and sphere_min_irradiance_rel (unshadowed irradiance of the lighting over 4096
Fibonacci directions: the fraction with a negative channel, and min luminance
E / mean E), coeff_rel_error (||c - c_exact|| / ||c_exact|| against the
quadrature at the same degree), radiance_rel_l2 (relative L2 error over the
sphere of the reconstructed light L' = sum c Y against the map's radiance
function, exactly by Parseval: harness.sh.reconstruction), window_strength (Laplacian lambda; 0
otherwise), transfer_noise_rel_rmse (PRT only: RMS Monte Carlo noise of the
PRT-shaded image from the transfer's two independent halves, relative to
rms(GT); part of the point's error, like MC projection noise),
interreflected_gt_rel_rmse_debiased (points of PRT groups with
interreflection: rel_rmse_debiased against the GT the interreflected
transport is judged against, e.g. max_depth -1 -- what ignoring
interreflection costs; equal to rel_rmse_debiased for interreflected points).

Resolution (issue 12): ``resolved`` (``true``/``false``) says whether the
point's error is significantly above zero (``debiased_z >= 3`` against a
noisy GT; always true against an exact reference, whose own accuracy is in
``gt_noise_rel_rmse``), ``rel_rmse_upper`` is its one-sided 95 % upper bound
(what an unresolved point is displayed as: ``< 0.31 %``), ``reference`` what
judged it (``mitsuba``: the path-traced GT; ``exact``: the deterministic
unshadowed-irradiance reference of a convex scene), ``rel_sq_debiased`` the
signed squared relative error mse_debiased / mean(GT^2) and
``rel_sq_noise_stderr`` its GT-noise standard error (how much it moves when
only the GT is rendered again; 0 against the exact reference):
``shbench compare`` tests differences against it.

Representations (issue 15): ``representation`` names the lighting
representation of a ``method = representation`` point (the registry of
:mod:`harness.representations`; empty for the SH points of the other methods)
and ``floats_per_channel`` its storage per colour channel; SH points record
(degree + 1)^2 there.

Materials (issue 29): ``material`` is the surface's :mod:`harness.materials`
string (``diffuse`` for every point outside ``[materials]``), ``glossy_method``
how a glossy point was shaded (:data:`harness.sweep.config.GLOSSY_METHODS`;
empty for diffuse points), ``degree`` empty for ``split-sum`` (it reads the
envmap, not its SH). ``rel_rmse_vs_sh_exact``: zonal points only, the
relative RMSE of the point's image against the ``sh-exact-brdf`` image of the
same degree (the lighting truncated alike): the part of the error that the
zonal approximation adds to truncation.

Files written before the transport axis (no ``transport`` column) read as
``unshadowed``; files without the resolution columns get them computed from
``debiased_z`` and ``mse_debiased_stderr`` (``reference`` = ``mitsuba``).

Streamed results (issue 17): the same rows, typed (:func:`arrow_schema`:
integers int64, ``resolved`` bool, metrics float64, the rest strings; empty
cells null), are written as each unit finishes to
``parts/<unit_id>.parquet`` (one atomic file per unit) and, at the end of the
sweep, merged in results.csv's order into ``results.parquet`` (row groups of
:data:`ROW_GROUP_ROWS`; the key-value metadata ``shbench.provenance`` holds
results.json's provenance as JSON). :func:`iter_results` reads either as
Arrow record batches; :func:`load_results` as a pandas (or polars) DataFrame.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

from ..errors import UserError
from ..io_utils import atomic_path, write_json_atomic, write_text_atomic

# results.json: 2 adds per-group reference / progressive-GT records and unresolved counts; 1 still reads
RESULTS_API_VERSION = 2
READABLE_API_VERSIONS = (1, 2)
IDENTITY = ("scene", "envmap", "method", "sampler", "n_samples", "seed", "window", "transport", "degree",
            "representation", "material", "glossy_method")
METRICS = (
    "rmse", "rel_rmse", "rel_mse", "mae", "max_error", "psnr",
    "rel_rmse_debiased", "rel_rmse_upper", "mse_debiased", "mse_debiased_stderr", "debiased_z", "gt_noise_rel_rmse",
    "rel_sq_debiased", "rel_sq_noise_stderr",
    "luminance_rel_rmse", "luminance_rel_rmse_debiased", "ssim", "flip",
    "negative_fraction", "sphere_negative_fraction", "sphere_min_irradiance_rel",
    "coeff_rel_error", "radiance_rel_l2", "window_strength", "transfer_noise_rel_rmse", "interreflected_gt_rel_rmse_debiased",
    "rel_rmse_vs_sh_exact",
)
INFO = ("gt_max_depth", "reference", "resolved", "floats_per_channel")
COLUMNS = IDENTITY + INFO + METRICS
INTEGER_COLUMNS = ("n_samples", "seed", "degree", "gt_max_depth", "floats_per_channel")
BOOLEAN_COLUMNS = ("resolved",)
# columns added after files were written: (column, value of old files)
MIGRATIONS = (("transport", "unshadowed"), ("representation", None), ("floats_per_channel", None),
              ("material", "diffuse"), ("glossy_method", None))


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "" if not math.isfinite(value) else repr(value)
    return str(value)


def rows_to_csv(rows: list[dict], columns=COLUMNS) -> str:
    """CSV text of ``rows`` (dicts) in ``columns`` (default results.csv's): empty cells for None and non-finite
    floats, ``true``/``false``, floats by ``repr`` (they read back to the same bits)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_format(row.get(c)) for c in columns])
    return buf.getvalue()


def write_csv(path, rows: list[dict]) -> None:
    write_text_atomic(path, rows_to_csv(rows))


def _parse(column: str, text: str):
    if text == "":
        return None
    if column in INTEGER_COLUMNS:
        return int(text)
    if column in BOOLEAN_COLUMNS:
        if text not in ("true", "false"):
            raise UserError(f"column {column} must be true or false, got {text!r}")
        return text == "true"
    if column in METRICS:
        return float(text)
    return text


def read_csv(path) -> list[dict]:
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path} does not exist; is this a shbench results folder?")
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        fieldnames = list(reader.fieldnames or [])
        added = [(c, v) for c, v in MIGRATIONS if c not in fieldnames]
        missing = [c for c in IDENTITY if c not in fieldnames and c not in dict(added)]
        if missing:
            raise UserError(f"{path} is not a shbench results.csv (missing columns {', '.join(missing)})")
        rows = [{c: _parse(c, row.get(c, "")) for c in fieldnames} for row in reader]
    for row in rows:
        for column, value in added:
            row[column] = value
        if "resolved" not in fieldnames:
            _add_resolution(row)
    return rows


def _add_resolution(row: dict) -> None:
    """Resolution columns of a row written before they existed (judged against the Mitsuba GT)."""
    from ..metrics import error_upper_bound, is_resolved

    row.setdefault("reference", "mitsuba")
    z, mse, se = row.get("debiased_z"), row.get("mse_debiased"), row.get("mse_debiased_stderr")
    row["resolved"] = bool(is_resolved(float("nan") if z is None else z))
    rmse, rel = row.get("rmse"), row.get("rel_rmse")
    if None not in (mse, se, rmse, rel) and rel > 0:
        mean_square = (rmse / rel) ** 2
        row["rel_rmse_upper"] = error_upper_bound(mse, se, mean_square)
        row["rel_sq_debiased"] = mse / mean_square
    else:
        row["rel_rmse_upper"] = row.get("rel_rmse_debiased")
    row.setdefault("rel_sq_noise_stderr", None)


def point_key(row: dict) -> tuple:
    return tuple(row.get(c) for c in IDENTITY)


def write_results_json(path, document: dict) -> None:
    write_json_atomic(path, dict(document, api_version=RESULTS_API_VERSION))


def read_results_json(path) -> dict:
    from ..io_utils import read_json

    path = Path(path)
    doc = read_json(path, "results file", "is this a shbench results folder?")
    version = doc.get("api_version") if isinstance(doc, dict) else None
    if version not in READABLE_API_VERSIONS:
        raise UserError(f"{path} has results api_version {version!r}; this shbench reads versions "
                        f"{', '.join(map(str, READABLE_API_VERSIONS))}; re-run the sweep")
    for key in ("provenance", "groups"):
        if not isinstance(doc.get(key), dict):
            raise UserError(f"{path}: {key!r} is missing or not a table; is this a shbench results file? "
                            "(re-run the sweep)")
    return doc


# ------------------------------------------------------------------ streamed, typed results (issue 17)
PARQUET_NAME = "results.parquet"
PARTS_DIR = "parts"
ROW_GROUP_ROWS = 16384  # rows per Parquet row group: what the writer buffers
METADATA_KEY = b"shbench.provenance"
_PYARROW_HINT = "pip install 'pyarrow>=15' (a dependency of shbench: pip install -e .)"


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise UserError(f"typed sweep results need pyarrow: {_PYARROW_HINT}") from None
    return pa, pq


def column_type(column: str):
    """The Arrow type of a results column: int64, bool, float64 or string."""
    pa, _ = _pyarrow()
    if column in INTEGER_COLUMNS:
        return pa.int64()
    if column in BOOLEAN_COLUMNS:
        return pa.bool_()
    if column in METRICS:
        return pa.float64()
    return pa.string()


def arrow_schema(metadata: dict | None = None):
    """The typed schema of results.csv's columns, in its order."""
    pa, _ = _pyarrow()
    return pa.schema([pa.field(c, column_type(c)) for c in COLUMNS], metadata=metadata)


def rows_to_table(rows: list[dict], schema=None):
    """Row dicts (missing keys null) as an Arrow table of :func:`arrow_schema`."""
    pa, _ = _pyarrow()
    schema = schema or arrow_schema()
    return pa.Table.from_arrays([pa.array([r.get(c) for r in rows], type=column_type(c)) for c in COLUMNS],
                                schema=schema)


def write_part(path, rows: list[dict]) -> None:
    """One finished unit's rows as a Parquet file, atomically.

    Without column statistics or the stored Arrow schema (the footer is most of a small part's bytes,
    and the columns' Parquet types read back as :func:`arrow_schema`'s): a part is read whole, by
    :func:`read_part`, never filtered by its statistics.
    """
    _, pq = _pyarrow()
    with atomic_path(path) as tmp:
        pq.write_table(rows_to_table(rows), tmp, write_statistics=False, store_schema=False)


def part_row_count(path) -> int | None:
    """The number of rows in a part file, or None where it cannot be read as Parquet."""
    try:
        return open_parquet(path).metadata.num_rows
    except UserError:
        return None


def open_parquet(path):
    """``pyarrow.parquet.ParquetFile(path)``; a damaged file is a one-line :class:`UserError`."""
    _, pq = _pyarrow()
    try:
        return pq.ParquetFile(path)
    except (OSError, ValueError) as error:
        raise UserError(f"{path} is not a readable Parquet file ({str(error).splitlines()[0]}); "
                        "run the sweep again (--resume recomputes damaged parts)") from None


def read_part(path, columns=None) -> list[dict]:
    """The rows of a part file as dicts (python int, float, bool, str; None for null)."""
    _, pq = _pyarrow()
    return pq.ParquetFile(path).read(columns=columns, use_threads=False).to_pylist()  # no dataset discovery


class ResultsWriter:
    """results.csv and results.parquet written together from rows in their final order.

    Rows are buffered up to :data:`ROW_GROUP_ROWS` (one Parquet row group),
    so the writer holds at most that many. Both files are temporary until
    :meth:`close` renames them into place; :meth:`abort` removes them.
    """

    def __init__(self, folder, provenance: dict | None = None, row_group_rows: int = ROW_GROUP_ROWS):
        _, pq = _pyarrow()
        folder = Path(folder)
        self._csv_ctx = atomic_path(folder / "results.csv")
        self._pq_ctx = atomic_path(folder / PARQUET_NAME)
        self._csv_tmp, self._pq_tmp = self._csv_ctx.__enter__(), self._pq_ctx.__enter__()
        metadata = {METADATA_KEY: json.dumps(provenance or {}, sort_keys=True).encode()}
        self.schema = arrow_schema(metadata)
        self._csv = open(self._csv_tmp, "w", newline="", encoding="utf-8")
        self._writer = csv.writer(self._csv, lineterminator="\n")
        self._writer.writerow(COLUMNS)
        self._parquet = pq.ParquetWriter(self._pq_tmp, self.schema)
        self._buffer, self._rows = [], row_group_rows
        self.n_rows = 0

    def write(self, row: dict) -> None:
        self._writer.writerow([_format(row.get(c)) for c in COLUMNS])
        self._buffer.append(row)
        self.n_rows += 1
        if len(self._buffer) >= self._rows:
            self._flush()

    def _flush(self) -> None:
        if self._buffer:
            self._parquet.write_table(rows_to_table(self._buffer, self.schema), row_group_size=self._rows)
            self._buffer = []

    def close(self) -> None:
        self._flush()
        self._parquet.close()
        self._csv.flush()
        os.fsync(self._csv.fileno())
        self._csv.close()
        self._csv_ctx.__exit__(None, None, None)
        self._pq_ctx.__exit__(None, None, None)

    def abort(self) -> None:
        error = RuntimeError("results writer aborted")
        for handle in (self._parquet, self._csv):
            try:
                handle.close()
            except Exception:  # noqa: BLE001 - best effort; the temporary files are removed below
                pass
        for ctx in (self._csv_ctx, self._pq_ctx):
            try:
                ctx.__exit__(RuntimeError, error, None)
            except RuntimeError:
                pass


def _part_paths(folder: Path) -> list[Path]:
    """A results folder's part files, in the sweep's plan order when sweep.json says it (else by name)."""
    parts = {p.stem: p for p in sorted((folder / PARTS_DIR).glob("*.parquet")) if not p.name.startswith(".")}
    try:
        from .config import from_dict
        from .plan import plan

        config = from_dict(json.loads((folder / "sweep.json").read_text())["config"])
        order = [u.unit_id for u in plan(config)]
    except Exception:  # noqa: BLE001 - no readable plan: name order
        return list(parts.values())
    ranked = {uid: i for i, uid in enumerate(order)}
    return sorted(parts.values(), key=lambda p: (ranked.get(p.stem, len(ranked)), p.stem))


def _results_source(folder) -> tuple[list[Path], bool]:
    """([Parquet files], complete): results.parquet, or the parts of an unfinished sweep."""
    folder = Path(folder)
    if (folder / PARQUET_NAME).is_file():
        return [folder / PARQUET_NAME], True
    parts = _part_paths(folder) if (folder / PARTS_DIR).is_dir() else []
    if parts:
        return parts, False
    if (folder / "results.csv").is_file():
        raise UserError(f"{folder} has results.csv but no {PARQUET_NAME} (written by an older shbench); "
                        "re-run the sweep with --resume to write it")
    raise UserError(f"{folder} holds no sweep results ({PARQUET_NAME} or {PARTS_DIR}/); "
                    "is this a shbench results folder?")


def iter_results(folder, columns=None, batch_size: int = 65536):
    """Yield a results folder's rows as ``pyarrow.RecordBatch`` es of at most ``batch_size`` rows.

    Reads ``results.parquet`` (in results.csv's order) or, for a sweep that
    has not finished, its per-unit ``parts/`` in plan order. ``columns``
    selects columns (default: all of :data:`COLUMNS`); memory is one batch.
    """
    _pyarrow()  # a clear error where pyarrow is missing
    files, _ = _results_source(folder)
    if columns is not None:
        unknown = [c for c in columns if c not in COLUMNS]
        if unknown:
            raise UserError(f"unknown results column(s) {', '.join(unknown)}; known: {', '.join(COLUMNS)}")
        columns = list(columns)
    for path in files:
        yield from open_parquet(path).iter_batches(batch_size=batch_size, columns=columns)


def read_metadata(folder) -> dict:
    """What describes a results folder's rows: results.json's document if there is one, else the
    provenance stored in the Parquet file; ``complete`` says whether the sweep finished."""
    _pyarrow()
    folder = Path(folder)
    files, complete = _results_source(folder)
    meta = {}
    stored = open_parquet(files[0]).schema_arrow.metadata or {}
    if METADATA_KEY in stored:
        meta["provenance"] = json.loads(stored[METADATA_KEY])
    elif (folder / "sweep.json").is_file():
        sweep = json.loads((folder / "sweep.json").read_text())
        meta["provenance"] = {"config": sweep.get("config"), "config_hash": sweep.get("config_hash")}
    if complete and (folder / "results.json").is_file():
        doc = read_results_json(folder / "results.json")
        if doc.get("provenance", {}).get("config_hash") == meta.get("provenance", {}).get("config_hash"):
            meta = doc  # not a stale results.json of another sweep in the same folder
    meta["complete"] = complete
    return meta


def load_results(folder, columns=None, backend: str = "pandas"):
    """A results folder's rows as a DataFrame with typed columns (:func:`arrow_schema`).

    ``backend="pandas"`` (default): a ``pandas.DataFrame`` (nullable integers
    and booleans, float64 metrics with NaN for empty cells, strings) whose
    ``attrs`` hold :func:`read_metadata` (results.json: provenance, groups,
    failures, timings; ``complete``). ``backend="polars"``: a
    ``polars.DataFrame`` (polars frames carry no metadata: use
    :func:`read_metadata`). An unfinished sweep gives the units finished so far.
    """
    pa, _ = _pyarrow()
    if backend not in ("pandas", "polars"):
        raise UserError(f"unknown backend {backend!r}; choose pandas or polars")
    batches = list(iter_results(folder, columns))
    schema = arrow_schema() if columns is None else pa.schema([pa.field(c, column_type(c)) for c in columns])
    table = pa.Table.from_batches(batches, schema=schema) if batches else schema.empty_table()
    if backend == "polars":
        try:
            import polars as pl
        except ImportError:
            raise UserError("load_results(..., backend='polars') needs polars: pip install polars "
                            "(or pip install -e '.[polars]')") from None
        return pl.from_arrow(table)
    try:
        import pandas as pd
    except ImportError:
        raise UserError("load_results needs pandas: pip install 'pandas>=2.1' (a dependency of shbench)") from None
    types = {pa.int64(): pd.Int64Dtype(), pa.bool_(): pd.BooleanDtype(), pa.string(): pd.StringDtype()}
    frame = table.to_pandas(types_mapper=types.get)
    frame.attrs.update(read_metadata(folder))
    return frame
