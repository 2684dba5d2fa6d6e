"""Streamed sweep results (issue 17): per-unit Parquet parts, a merged results.parquet, load_results.

results.csv must be the bytes today's code wrote (every row collected, sorted by
``_sort_key``, formatted by ``rows_to_csv``): the first test recomputes it that
way from the rows the groups yielded and compares.
"""

import json
import random
import sys

import pytest

from harness.errors import UserError
from harness.sweep import GroundTruthConfig, SweepConfig, iter_results, load_results, plan, read_csv, run_sweep
from harness.sweep import record as sweep_record, run as sweep_run
from harness.sweep.results import COLUMNS, IDENTITY, INTEGER_COLUMNS, METADATA_KEY, METRICS, rows_to_csv, write_part

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
pd = pytest.importorskip("pandas")

# quadrature with two windows, MC (two samplers' worth of seeds and N), representations: every row kind
CONFIG = dict(name="stream", envmaps=("studio", "sunset"), scenes=("sphere",), degrees=(0, 1, 2),
              samplers=("uniform",), samples=(100, 1000), seeds=(0, 1), windows=("none", "hann"),
              representations=("sh-l1", "ambient-cube"), ground_truth=GroundTruthConfig(spp=16, resolution=16),
              image_degrees=(2,))
N_UNITS = len(plan(SweepConfig(**CONFIG)))


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The sweep, and the rows its groups yielded (as today's code read them back: through JSON)."""
    mp = pytest.MonkeyPatch()
    real, yielded = sweep_run.compute_group, []

    def capture(group, units, config):
        for result in real(group, units, config):
            yielded.extend(json.loads(json.dumps(result.doc["rows"])))
            yield result

    mp.setattr(sweep_run, "compute_group", capture)
    try:
        out = tmp_path_factory.mktemp("stream")
        result = run_sweep(SweepConfig(**CONFIG), out, progress=False, write_report=False)
    finally:
        mp.undo()
    return result, yielded


def test_csv_is_the_sorted_list_of_every_row_byte_for_byte(swept):
    result, yielded = swept
    config = SweepConfig(**CONFIG)
    expected = rows_to_csv(sorted(yielded, key=lambda r: sweep_record.sort_key(r, config)))
    assert (result.output / "results.csv").read_text() == expected
    assert result.n_points == len(yielded) == len(read_csv(result.output / "results.csv"))


def test_every_unit_has_one_part_and_one_record(swept):
    result, _ = swept
    parts = sorted(p.stem for p in (result.output / "parts").glob("*.parquet"))
    records = sorted(p.stem for p in (result.output / "points").glob("*.json"))
    assert parts == records == sorted(u.unit_id for u in plan(SweepConfig(**CONFIG)))
    record = json.loads((result.output / "points" / f"{records[0]}.json").read_text())
    assert "rows" not in record and record["n_rows"] == pq.read_metadata(result.output / "parts" /
                                                                        f"{records[0]}.parquet").num_rows


def test_load_results_is_typed_and_equals_the_csv(swept):
    result, _ = swept
    df = load_results(result.output)
    assert list(df.columns) == list(COLUMNS) and len(df) == result.n_points
    for column in INTEGER_COLUMNS:
        assert str(df[column].dtype) == "Int64", column
    for column in METRICS:
        assert df[column].dtype == "float64", column
    assert str(df["resolved"].dtype) == "boolean"
    rows = read_csv(result.output / "results.csv")  # the same rows in the same order
    for i, row in enumerate(rows):
        for column in COLUMNS:
            value = df[column].iloc[i]
            if row[column] is None:
                assert pd.isna(value), (i, column)
            elif column in METRICS:
                assert value == row[column], (i, column)  # float64 both ways: exact
            else:
                assert value == row[column], (i, column)


def test_provenance_is_in_attrs_and_in_the_parquet_metadata(swept):
    result, _ = swept
    doc = json.loads((result.output / "results.json").read_text())
    df = load_results(result.output, columns=["scene", "degree", "rel_rmse"])
    assert list(df.columns) == ["scene", "degree", "rel_rmse"]
    assert df.attrs["complete"] is True
    assert df.attrs["provenance"] == doc["provenance"] and df.attrs["groups"] == doc["groups"]
    stored = json.loads(pq.read_schema(result.output / "results.parquet").metadata[METADATA_KEY])
    assert stored == doc["provenance"] and stored["config_hash"] == SweepConfig(**CONFIG).config_hash()


def test_iter_results_yields_batches_of_the_rows(swept):
    result, _ = swept
    batches = list(iter_results(result.output, columns=["envmap", "rmse"], batch_size=7))
    assert all(isinstance(b, pa.RecordBatch) and b.num_rows <= 7 for b in batches)
    assert sum(b.num_rows for b in batches) == result.n_points
    csv_rows = read_csv(result.output / "results.csv")
    assert [v for b in batches for v in b.column("rmse").to_pylist()] == [r["rmse"] for r in csv_rows]
    with pytest.raises(UserError, match="unknown results column"):
        next(iter_results(result.output, columns=["nope"]))


def test_polars_backend(swept, monkeypatch):
    result, _ = swept
    pl = pytest.importorskip("polars")
    frame = load_results(result.output, backend="polars")
    assert isinstance(frame, pl.DataFrame) and frame.height == result.n_points
    assert frame.schema["degree"] == pl.Int64 and frame.schema["resolved"] == pl.Boolean
    monkeypatch.setitem(sys.modules, "polars", None)  # as if not installed
    with pytest.raises(UserError, match="needs polars"):
        load_results(result.output, backend="polars")
    with pytest.raises(UserError, match="unknown backend"):
        load_results(result.output, backend="spark")


def test_not_a_results_folder_is_a_clear_error(tmp_path):
    with pytest.raises(UserError, match="holds no sweep results"):
        load_results(tmp_path)


def test_a_crash_after_n_units_leaves_n_units_readable(swept, tmp_path, monkeypatch):
    """Ctrl-C in the client after 3 units: 3 parts and 3 records on disk, load_results reads them;
    --resume then finishes with the uninterrupted run's bytes."""
    result, _ = swept
    config = SweepConfig(**CONFIG)
    real, calls = sweep_run.write_images, {"n": 0}

    def crash_on_the_fourth_unit(*args, **kwargs):  # the first thing on_result does for a unit
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(sweep_run, "write_images", crash_on_the_fourth_unit)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(config, tmp_path, progress=False, write_report=False)
    records = list((tmp_path / "points").glob("*.json"))
    assert len(records) == 3 and len(list((tmp_path / "parts").glob("*.parquet"))) == 3
    assert not (tmp_path / "results.parquet").exists() and not (tmp_path / "results.csv").exists()
    partial = load_results(tmp_path)
    assert partial.attrs["complete"] is False
    assert partial.attrs["provenance"]["config_hash"] == config.config_hash()
    assert len(partial) == sum(json.loads(p.read_text())["n_rows"] for p in records)
    full = load_results(result.output)
    done = {json.loads(p.read_text())["unit_id"] for p in records}
    first_units = [u for u in plan(config) if u.unit_id in done]
    assert first_units == plan(config)[:3]  # in process the units finish in plan order
    key = list(IDENTITY)
    merged = partial.merge(full, on=key, how="left", suffixes=("", "_full"), indicator=True)
    assert (merged["_merge"] == "both").all()  # every partial row is a row of the full run ...
    assert (merged["rmse"] == merged["rmse_full"]).all()  # ... with the same numbers
    monkeypatch.setattr(sweep_run, "write_images", real)
    resumed = run_sweep(config, tmp_path, resume=True, progress=False, write_report=False)
    assert resumed.units_resumed == 3 and resumed.units_run == N_UNITS - 3
    assert (tmp_path / "results.csv").read_bytes() == (result.output / "results.csv").read_bytes()
    assert load_results(tmp_path).equals(full)
    provenances = [json.loads(pq.read_schema(f / "results.parquet").metadata[METADATA_KEY])
                   for f in (tmp_path, result.output)]
    if provenances[0] == provenances[1]:  # the same commit (a shared checkout may commit in between)
        assert (tmp_path / "results.parquet").read_bytes() == (result.output / "results.parquet").read_bytes()


def test_resume_of_a_folder_written_before_the_parts(swept, tmp_path):
    """Records that still carry their rows (no parts/): resumed, their parts written, same bytes."""
    import shutil

    result, _ = swept
    out = tmp_path / "old"
    shutil.copytree(result.output, out)
    for record in (out / "points").glob("*.json"):
        doc = json.loads(record.read_text())
        part = out / "parts" / f"{record.stem}.parquet"
        doc["rows"] = pq.read_table(part).to_pylist()
        del doc["n_rows"]
        record.write_text(json.dumps(doc))
        part.unlink()
    (out / "results.parquet").unlink()
    (out / "results.csv").unlink()
    again = run_sweep(SweepConfig(**CONFIG), out, resume=True, progress=False, write_report=False)
    assert again.units_resumed == N_UNITS and again.units_run == 0
    assert (out / "results.csv").read_bytes() == (result.output / "results.csv").read_bytes()
    assert len(list((out / "parts").glob("*.parquet"))) == N_UNITS


# ------------------------------------------------------------ the merge itself
def _synthetic_parts(out, config, seed):
    """Parts for the first units of ``config`` whose rows are drawn at random from the key space, so
    that units' key ranges overlap and keys tie across units; each row tagged by ``rmse``."""
    rng = random.Random(seed)
    units = plan(config)[:5]
    tag, everything = 0, []
    for unit in units:
        rows = []
        for _ in range(rng.randint(0, 12)):
            mc = rng.random() < 0.5
            rows.append({"scene": unit.group.scene, "envmap": unit.group.envmap,
                         "method": "mc" if mc else "quadrature", "sampler": "uniform" if mc else None,
                         "seed": rng.choice(config.seeds) if mc else None,
                         "n_samples": rng.choice(config.samples) if mc else None,
                         "window": rng.choice(config.mc_windows if mc else config.windows),
                         "transport": "unshadowed", "degree": rng.choice(config.degrees), "rmse": float(tag)})
            tag += 1
        write_part(sweep_record.part_file(out, unit), rows)
        everything += rows
    return units, everything


@pytest.mark.parametrize("seed", range(5))
def test_merge_of_overlapping_units_is_the_stable_sort(tmp_path, seed):
    config = SweepConfig(**CONFIG)
    units, everything = _synthetic_parts(tmp_path, config, seed)
    expected = [r["rmse"] for r in sorted(everything, key=lambda r: sweep_record.sort_key(r, config))]
    assert [r["rmse"] for r in sweep_record.merged_rows(tmp_path, units, config)] == expected


def test_merge_holds_one_unit_at_a_time(swept, monkeypatch):
    """The real sweep's units do not overlap: while the first unit's rows stream out, no other part
    has been read whole (only its key columns)."""
    result, _ = swept
    config = SweepConfig(**CONFIG)
    real, whole = sweep_record.read_part, []

    def counting(path, columns=None):
        if columns is None:
            whole.append(path)
        return real(path, columns)

    monkeypatch.setattr(sweep_record, "read_part", counting)
    stream = sweep_record.merged_rows(result.output, plan(config), config)
    first = next(stream)
    opened_first = len(whole)
    rows = [first, *stream]
    assert opened_first == 1 and len(whole) == N_UNITS
    assert rows_to_csv(rows) == (result.output / "results.csv").read_text()


def test_writer_row_groups_and_abort(swept, tmp_path):
    """Row groups of the asked size, the same rows as results.csv; an aborted writer leaves no file behind."""
    from harness.sweep.results import ResultsWriter

    result, _ = swept
    rows = read_csv(result.output / "results.csv")
    writer = ResultsWriter(tmp_path, {"config_hash": "x"}, row_group_rows=5)
    for row in rows:
        writer.write(row)
    writer.close()
    meta = pq.read_metadata(tmp_path / "results.parquet")
    assert meta.num_rows == len(rows) and meta.num_row_groups == -(-len(rows) // 5)
    assert (tmp_path / "results.csv").read_bytes() == (result.output / "results.csv").read_bytes()
    assert pq.read_table(tmp_path / "results.parquet").equals(pq.read_table(result.output / "results.parquet"))
    again = tmp_path / "again"
    again.mkdir()
    writer = ResultsWriter(again, {"config_hash": "x"}, row_group_rows=5)
    for row in rows:
        writer.write(row)
    writer.close()
    assert (again / "results.parquet").read_bytes() == (tmp_path / "results.parquet").read_bytes()  # same bytes
    aborted = tmp_path / "aborted"
    aborted.mkdir()
    writer = ResultsWriter(aborted, {}, row_group_rows=5)
    for row in rows[:12]:
        writer.write(row)
    writer.abort()
    assert list(aborted.iterdir()) == []
