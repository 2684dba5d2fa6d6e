"""shbench score end to end on small maps: files, zero bound, diagnosis, odd bands, the gate, bad input, Dask."""

import csv
import json

import numpy as np
import pytest

from harness.cli import main
from harness.conventions import rotation_matrix
from harness.engines.base import transform
from harness.envmap import load_environment
from harness.projection import project
from harness.projection.coefficients import SHCoefficients
from harness.render.output import write_exr
from harness.scoring.protocols import resize_environment
from harness.scoring.score import COLUMNS, score, write_results

SMALL = (128, 64)  # truths block-averaged to this (width, height): references in seconds


def _write_json(path, values):
    path.write_text(json.dumps(SHCoefficients(np.asarray(values, float), "quadrature").to_json()))


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    root = tmp_path_factory.mktemp("score")
    truth, pred = root / "truth", root / "pred"
    truth.mkdir()
    (pred / "method").mkdir(parents=True)
    envs = {}
    for name in ("sunset", "studio"):
        env = resize_environment(load_environment(name), *SMALL)
        write_exr(truth / f"{name}.exr", env.bitmap)
        envs[name] = env
    write_exr(pred / "sunset-self.exr", envs["sunset"].bitmap)  # the truth itself
    exact = project(envs["sunset"], 2).values
    _write_json(pred / "sunset.json", exact)
    _write_json(pred / "method" / "sunset-yaw37.json", transform(exact, rotation_matrix([0, 1, 0], 37.0)))
    c4 = project(envs["studio"], 4).values.copy()
    c4[9:16] *= -1.0  # band 3 negated: invisible to a Lambertian object
    _write_json(pred / "studio-odd.json", c4)
    (pred / "notes.txt.bak").write_text("not a prediction")
    result = score(truth, pred, validate=0)
    out = root / "out"
    write_results(result, out)
    return root, result, out


def test_rows_files_and_schema(case):
    root, result, out = case
    assert len(result.rows) == 4 * 3 and {r["sphere"] for r in result.rows} == {"diffuse", "ggx", "mirror"}
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == COLUMNS and len(rows) == 12
    import pyarrow.parquet as pq

    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == 12 and str(table.schema.field("degree").type) == "int64"
    assert str(table.schema.field("rmse").type) == "double"
    html = (out / "report.html").read_text()
    assert "Protocol <code>shbench</code>" in html and "http" not in html.split("<body>")[1]
    document = json.loads((out / "score.json").read_text())
    assert document["predictions"] == 4 and document["protocol"] == "shbench"


def test_the_truth_scored_against_itself_is_a_resolved_zero_printed_as_a_bound(case):
    root, result, out = case
    rows = [r for r in result.rows if r["prediction"] == "sunset-self.exr"]
    assert all(r["rmse"] == 0.0 and r["si_rmse"] == 0.0 and r["angular_error"] == 0.0 for r in rows)
    assert all(r["reference_accuracy"] > 0 for r in rows)  # the bound it is printed as
    summary = (out / "summary.md").read_text()
    line = next(l for l in summary.splitlines() if l.startswith("| sunset-self.exr"))
    cells = [c.strip() for c in line.strip("|").split("|")][2:]
    assert cells and all(c.startswith("< ") for c in cells), line
    assert "0.00 %" not in summary and "0.00%" not in summary


def test_sh_predictions_shaded_as_sh_and_the_exact_projection_has_only_truncation_error(case):
    root, result, out = case
    rows = {r["sphere"]: r for r in result.rows if r["prediction"] == "sunset.json"}
    # degree 2 of a smooth map: the diffuse sphere within a few percent, the mirror far off (truncation)
    assert rows["diffuse"]["rel_rmse"] < 0.05 < rows["mirror"]["rel_rmse"]
    assert rows["diffuse"]["irradiance_l2_rel_rmse"] == pytest.approx(0.0, abs=1e-6)
    assert rows["diffuse"]["coefficient_rel_error"] == pytest.approx(0.0, abs=1e-9)


def test_the_yawed_prediction_is_diagnosed_as_a_yaw_of_37_degrees(case):
    root, result, out = case
    d = next(d for d in result.diagnoses if d["prediction"] == "method/sunset-yaw37.json")
    assert d["hypothesis"] == "yaw" and d["parameters"]["yaw_degrees"] == pytest.approx(37.0, abs=2.0)
    assert "yaw" in (out / "summary.md").read_text()


def test_wrong_odd_bands_are_flagged_as_invisible_to_a_lambertian_object(case):
    root, result, out = case
    rows = {r["sphere"]: r for r in result.rows if r["prediction"] == "studio-odd.json"}
    assert rows["diffuse"]["odd_high_rel_error"] == pytest.approx(2.0, rel=1e-9)
    # Ahat_3 = 0: the diffuse sphere cannot see band 3, the mirror can
    assert rows["diffuse"]["irradiance_l2_rel_rmse"] == pytest.approx(0.0, abs=1e-6)
    assert rows["mirror"]["rel_rmse"] > 10 * rows["diffuse"]["rel_rmse"]
    assert "invisible to a Lambertian object" in (out / "summary.md").read_text()
    with open(out / "bands.csv") as f:
        bands = [b for b in csv.DictReader(f) if b["prediction"] == "studio-odd.json"]
    assert [b["visible_to_lambertian"] for b in bands] == ["true", "true", "true", "false", "true"]


def test_cli_gate_exit_codes_and_messages(case, capsys):
    root, result, out = case
    args = ["score", "--truth", str(root / "truth"), "--predictions", str(root / "pred"), "-o", str(root / "cli"),
            "--validate", "0", "-q", "--no-diagnosis"]
    assert main(args + ["--fail-above", "diffuse.rel_rmse=10"]) == 0
    assert main(args + ["--fail-above", "mirror.angular_error=0.5"]) == 1
    assert "mirror angular_error mean" in capsys.readouterr().err
    assert main(args + ["--fail-above", "sharpness=1"]) == 2
    assert "--fail-above 'sharpness=1'" in capsys.readouterr().err
    assert main(["score", "--truth", str(root / "missing"), "--predictions", str(root / "pred"), "-o",
                 str(root / "cli")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_a_broken_prediction_is_a_one_line_error(tmp_path, capsys):
    truth = tmp_path / "truth"
    truth.mkdir()
    write_exr(truth / "studio.exr", resize_environment(load_environment("studio"), 32, 16).bitmap)
    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / "studio.json").write_text("{not json")
    code = main(["score", "--truth", str(truth), "--predictions", str(pred), "-o", str(tmp_path / "o"), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and "prediction studio.json" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_rows(case):
    pytest.importorskip("distributed")
    from harness.sweep.executors import DaskExecutor

    root, result, out = case
    executor = DaskExecutor(n_workers=2)
    try:
        other = score(root / "truth", root / "pred", validate=0, executor=executor)
    finally:
        executor.close()
    assert other.executor["executor"] == "dask"
    assert [(r["prediction"], r["sphere"], r["rmse"]) for r in other.rows] == \
        [(r["prediction"], r["sphere"], r["rmse"]) for r in result.rows]


@pytest.mark.slow
@pytest.mark.parametrize("protocol", ["shbench", "stylelight"])
def test_mitsuba_validates_the_references(protocol):
    from harness.scoring.protocols import get_protocol
    from harness.scoring.validate import validate_references

    p = get_protocol(protocol)
    env = p.lighting(resize_environment(load_environment("sunset"), 256, 128))
    checks = validate_references(p, env, spp=256, passes=4)
    for sphere, v in checks.items():
        assert abs(v["z"]) < 3.0, (sphere, v)  # agreement within Mitsuba's noise (|z| < 3)


def test_stylelight_scores_renders_under_tone_mapped_maps_and_sh_as_a_map(tmp_path):
    from harness.scoring.protocols import get_protocol, sh_environment

    truth, pred = tmp_path / "truth", tmp_path / "pred"
    truth.mkdir()
    pred.mkdir()
    env = resize_environment(load_environment("studio"), *SMALL)
    write_exr(truth / "studio.exr", env.bitmap)
    write_exr(pred / "studio-twice.exr", 2.0 * env.bitmap)  # TonemapHDR's own exposure cancels the factor
    c = project(env, 2).values
    _write_json(pred / "studio.json", c)
    # the same SH written as a map, its negative lobes at 0 as the tone map sets them (the loader refuses them)
    write_exr(pred / "studio-shmap.exr", np.maximum(sh_environment(c, 256, 128).bitmap, 0.0))
    result = score(truth, pred, protocol="stylelight", validate=0)
    rows = {(r["prediction"], r["sphere"]): r for r in result.rows}
    for sphere in ("diffuse", "ggx", "mirror"):
        assert rows[("studio-twice.exr", sphere)]["rel_rmse"] < 1e-5
        sh, as_map = rows[("studio.json", sphere)], rows[("studio-shmap.exr", sphere)]
        assert sh["rmse"] == pytest.approx(as_map["rmse"], rel=1e-6) and sh["rmse"] > 0
        assert sh["degree"] == 2 and sh["coefficient_rel_error"] < 1e-3  # (against the 256 x 128 resize)
    # the truth's rows are in StyleLight's normalisation: truth_rms = sqrt(sum of squares over pixels and RGB / pixels)
    p = get_protocol("stylelight")
    r = rows[("studio-twice.exr", "diffuse")]
    assert r["protocol"] == "stylelight" and r["rmse"] == pytest.approx(r["rel_rmse"] * r["truth_rms"], rel=1e-9)
    assert p.metric_convention == "stylelight"
