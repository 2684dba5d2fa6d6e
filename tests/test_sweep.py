"""Sweeps end to end on a tiny configuration (32^2 pixels, 64 spp)."""

import base64
import csv
import dataclasses
import re

import pytest

from harness.cli import main
from harness.errors import UserError
from harness.sweep import GroundTruthConfig, SweepConfig, from_dict, load_config, run_sweep
from harness.sweep import execute as sweep_execute, images as sweep_images
from harness.sweep.results import COLUMNS, IDENTITY, read_csv

TINY = dict(name="tiny", envmaps=("studio", "sunset"), scenes=("sphere",), degrees=(0, 1, 2),
            samplers=("uniform", "stratified"), samples=(100, 1000), seeds=(0, 1), windows=("none",),
            ground_truth=GroundTruthConfig(spp=64, resolution=32), image_degrees=(0, 2))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    result = run_sweep(SweepConfig(**TINY), out, progress=False)
    return result


def test_csv_has_exactly_the_expected_rows(tiny):
    rows = read_csv(tiny.output / "results.csv")
    expected = set()
    for env in TINY["envmaps"]:
        for d in TINY["degrees"]:
            expected.add(("sphere", env, "quadrature", None, None, None, "none", "unshadowed", d, None, "diffuse", None))
            for s in TINY["samplers"]:
                for seed in TINY["seeds"]:
                    for n in TINY["samples"]:
                        expected.add(("sphere", env, "mc", s, n, seed, "none", "unshadowed", d, None, "diffuse", None))
    keys = [tuple(r[c] for c in IDENTITY) for r in rows]
    assert len(keys) == len(expected) == 2 * 3 * (1 + 2 * 2 * 2)
    assert set(keys) == expected
    with open(tiny.output / "results.csv") as f:
        assert next(csv.reader(f)) == list(COLUMNS)
    for r in rows:
        assert r["rel_rmse"] > 0 and r["gt_noise_rel_rmse"] > 0 and r["rmse"] > 0
        assert r["gt_max_depth"] == 2 and r["transfer_noise_rel_rmse"] is None
        if r["method"] == "quadrature":
            assert r["ssim"] is not None and r["flip"] is not None
            assert r["coeff_rel_error"] == 0.0


def test_error_falls_with_degree_on_real_maps(tiny):
    rows = read_csv(tiny.output / "results.csv")
    for env in TINY["envmaps"]:
        q = {r["degree"]: r["rel_rmse_debiased"] for r in rows if r["method"] == "quadrature" and r["envmap"] == env}
        assert q[2] < q[0] / 3


def test_html_is_self_contained_and_has_every_figure(tiny):
    from urllib.parse import unquote

    page = (tiny.output / "report.html").read_text()
    # the report's figures inline; the sweep's images linked from images/ beside the page (never embedded
    # twice); section links within the page
    links = re.findall(r"(?:src|href)=[\"']([^\"']+)", page)
    outside = [u for u in links if not u.startswith(("data:", "images/", "#"))]
    assert not outside, outside
    assert all((tiny.output / unquote(u)).is_file() for u in links if u.startswith("images/"))
    assert "http://" not in page and "https://" not in page
    images = re.findall(r'<img src="data:image/(png|webp);base64,([^"]+)" alt="([^"]*)"', page)
    assert len(images) >= 5  # the opening figures, each scene's curves, the MC coefficients
    assert page.count("url(data:image/png;base64,") == 1  # the error colour bar: once, for every legend
    assert len(re.findall(r'<img class="tile" loading="lazy" src="images/', page)) >= 8  # the image grids' tiles
    for kind, data, alt in images:  # plots are PNG
        blob = base64.b64decode(data)
        assert blob[:8] == b"\x89PNG\r\n\x1a\n" if kind == "png" else blob[:4] + blob[8:12] == b"RIFFWEBP", alt
    for name in ("error vs SH degree", "error vs sample count", "coefficients against the exact quadrature",
                 "Quadrature, degree 0", "Quadrature, degree 2", "SH images", "error maps", "Summary", "GT noise floor"):
        assert name in page
    summary = (tiny.output / "summary.md").read_text()
    assert "| sphere | studio |" in summary and "| sphere | sunset |" in summary


def test_results_json_provenance(tiny):
    import json

    doc = json.loads((tiny.output / "results.json").read_text())
    p = doc["provenance"]
    for key in ("harness_version", "git_commit", "mitsuba", "drjit", "variant", "machine", "config", "config_hash"):
        assert key in p
    assert doc["seeds"] == [0, 1]
    for group in doc["groups"].values():
        assert group["gt_noise_rel_rmse"] > 0 and "render_seconds" in group["seconds"] or "ground_truth" in group["seconds"]
    assert doc["timings"]["total_seconds"] > 0


def test_images_written(tiny):
    names = {p.name for p in (tiny.output / "images").iterdir()}
    for env in TINY["envmaps"]:
        assert f"sphere__{env}__gt.exr" in names and f"sphere__{env}__q-none__L2.png" in names
        assert f"sphere__{env}__mc-uniform-none-N100__L0__error.png" in names


def test_nested_counts_equal_separate_runs(tiny, tmp_path):
    config = SweepConfig(**dict(TINY, samples=(1000,), envmaps=("studio",)))
    separate = run_sweep(config, tmp_path, progress=False, write_report=False)
    nested = {tuple(r[c] for c in IDENTITY): r for r in read_csv(tiny.output / "results.csv")}
    for row in read_csv(separate.output / "results.csv"):
        other = nested[tuple(row[c] for c in IDENTITY)]
        for metric in ("rmse", "rel_rmse_debiased", "coeff_rel_error"):
            assert row[metric] == pytest.approx(other[metric], rel=1e-9), metric


def test_resume_after_interruption_gives_the_same_table(tiny, tmp_path, monkeypatch):
    config = SweepConfig(**TINY)
    real = sweep_execute.run_unit
    calls = {"n": 0}

    def flaky(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 7:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(sweep_execute, "run_unit", flaky)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(config, tmp_path, progress=False)
    assert len(list((tmp_path / "points").glob("*.json"))) == 6
    assert not (tmp_path / "results.csv").exists()
    monkeypatch.setattr(sweep_execute, "run_unit", real)
    result = run_sweep(config, tmp_path, resume=True, progress=False)
    assert result.units_resumed == 6 and result.units_run == 2 * (1 + 2 * 2) - 6
    assert (tmp_path / "results.csv").read_bytes() == (tiny.output / "results.csv").read_bytes()


def test_mc_degrees_subset(tmp_path):
    config = SweepConfig(**dict(TINY, envmaps=("studio",), mc_degrees=(0, 2), image_degrees=()))
    rows = read_csv(run_sweep(config, tmp_path, progress=False, write_report=False).output / "results.csv")
    assert {r["degree"] for r in rows if r["method"] == "mc"} == {0, 2}
    assert {r["degree"] for r in rows if r["method"] == "quadrature"} == {0, 1, 2}
    assert from_dict({"degrees": [0, 1, 2], "mc": {"degrees": [1]}}).mc_degrees == (1,)
    assert from_dict({"degrees": [0, 1, 2]}).mc_degrees == (0, 1, 2)


def test_resume_refuses_another_config(tiny, tmp_path):
    run_sweep(SweepConfig(**dict(TINY, samplers=(), envmaps=("studio",))), tmp_path, progress=False, write_report=False)
    with pytest.raises(UserError, match="another config"):
        run_sweep(SweepConfig(**dict(TINY, samplers=(), envmaps=("sunset",))), tmp_path, resume=True, progress=False)


def test_report_and_compare_commands(tiny, tmp_path, capsys):
    (tiny.output / "report.html").unlink()
    assert main(["report", str(tiny.output)]) == 0
    assert (tiny.output / "report.html").is_file()
    assert main(["compare", str(tiny.output), str(tiny.output), "--top", "2", "-o", str(tmp_path / "d.csv")]) == 0
    out = capsys.readouterr().out
    assert "0 worse, 0 better" in out
    assert len((tmp_path / "d.csv").read_text().splitlines()) == 1 + 2 * 3 * 9


def test_compare_warns_when_the_ground_truths_differ(tiny, tmp_path, capsys):
    import json
    import shutil

    other = tmp_path / "b"
    shutil.copytree(tiny.output, other)
    assert not [w for w in _compare_warnings(tiny.output, other)]  # the same settings: silent
    doc = json.loads((other / "results.json").read_text())
    doc["provenance"]["config"]["ground_truth"]["resolution"] *= 2
    (other / "results.json").write_text(json.dumps(doc))
    (message,) = _compare_warnings(tiny.output, other)
    resolution = doc["provenance"]["config"]["ground_truth"]["resolution"]
    assert f"resolution {resolution // 2} vs {resolution}" in message


def _compare_warnings(a, b) -> list[str]:
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["compare", str(a), str(b)]) == 0
    return [str(w.message) for w in caught if "ground truths" in str(w.message)]


def test_compare_shows_a_change(tiny, tmp_path, capsys):
    """A large, certain change of one point's squared error is flagged; nothing else is."""
    import shutil

    other = tmp_path / "b"
    shutil.copytree(tiny.output, other)
    text = (other / "results.csv").read_text().splitlines()
    header = text[0].split(",")
    cells = text[1].split(",")  # sphere / studio, quadrature L0: a ~40 % error, certainly resolved
    for column, factor in (("rel_rmse_debiased", 2.0), ("rel_sq_debiased", 4.0)):
        col = header.index(column)
        cells[col] = repr(float(cells[col]) * factor)
    text[1] = ",".join(cells)
    (other / "results.csv").write_text("\n".join(text) + "\n")
    assert main(["compare", str(tiny.output), str(other)]) == 0
    assert "1 worse, 0 better" in capsys.readouterr().out
    assert main(["compare", str(tiny.output), str(other), "--fail-on-worse"]) == 1
    assert main(["compare", str(other), str(tiny.output)]) == 0
    assert "0 worse, 1 better" in capsys.readouterr().out


# ------------------------------------------------------------ transport axis
PRT = dict(name="prt", envmaps=("studio",), scenes=("sphere",), degrees=(0, 1, 2, 4), samplers=("uniform",),
           samples=(100,), seeds=(0,), windows=("none", "hann"), ground_truth=GroundTruthConfig(spp=64, resolution=32),
           image_degrees=(4,), prt_scenes=("torus-knot",), prt_rays=16)


@pytest.fixture(scope="module")
def prt_sweep(tmp_path_factory):
    return run_sweep(SweepConfig(**PRT), tmp_path_factory.mktemp("prt"), progress=False)


def test_prt_rows_have_a_transport_and_their_own_ground_truth(prt_sweep):
    rows = read_csv(prt_sweep.output / "results.csv")
    keys = {tuple(r[c] for c in IDENTITY) for r in rows}
    assert len(keys) == len(rows)
    knot = [r for r in rows if r["scene"] == "torus-knot"]
    # a PRT-only scene is swept with the PRT sources only (quadrature, no window), every transport
    assert {(r["method"], r["window"], r["transport"]) for r in knot} == {
        ("quadrature", "none", t) for t in ("unshadowed", "shadowed", "interreflected")}
    assert len(knot) == 3 * len(PRT["degrees"])
    depth = {"unshadowed": 2, "shadowed": 2, "interreflected": -1}
    for r in knot:
        assert r["gt_max_depth"] == depth[r["transport"]]
        assert (r["transfer_noise_rel_rmse"] is None) == (r["transport"] == "unshadowed")
        assert r["ssim"] is None and r["flip"] is None  # FLIP is slow: not for the transport comparison
        # and every point of the group also against the interreflected GT (max_depth -1)
        cross = r["interreflected_gt_rel_rmse_debiased"]
        assert cross is not None
        if r["transport"] == "interreflected":
            assert cross == r["rel_rmse_debiased"]
    assert {r["transport"] for r in rows if r["scene"] == "sphere"} == {"unshadowed"}
    assert all(r["interreflected_gt_rel_rmse_debiased"] is None for r in rows if r["scene"] == "sphere")
    err = {(r["transport"], r["degree"]): r["rel_rmse_debiased"] for r in knot}
    assert err[("shadowed", 4)] < 0.7 * err[("unshadowed", 4)]  # the shadows unshadowed SH cannot have
    # rows sorted: scene, envmap, transport, ...
    order = [(r["scene"], r["transport"]) for r in rows if r["scene"] == "torus-knot"]
    assert order == sorted(order, key=lambda x: ("unshadowed", "shadowed", "interreflected").index(x[1]))


def test_prt_groups_record_both_ground_truths_and_the_transfers(prt_sweep):
    import json

    doc = json.loads((prt_sweep.output / "results.json").read_text())
    group = doc["groups"]["torus-knot / studio"]
    assert set(group["ground_truths"]) == {"2", "-1"}
    assert set(group["transfers"]) == {"shadowed", "interreflected"}
    assert group["transfers"]["interreflected"]["matching_max_depth"] == -1
    names = {p.name for p in (prt_sweep.output / "images").iterdir()}
    assert {"torus-knot__studio__gt.png", "torus-knot__studio__gt-depthinf.png",
            "torus-knot__studio__q-none-shadowed__L4.png",
            "torus-knot__studio__q-none-interreflected__L4__error.png"} <= names


def test_report_shows_the_transport_comparison(prt_sweep):
    page = (prt_sweep.output / "report.html").read_text()
    assert "Shadowed and interreflected PRT" in page
    assert "unshadowed SH, shadowed PRT and interreflected PRT" in page  # the plot's caption
    assert "torus-knot, degree 4: rows = envmaps" in page  # the image grid
    summary = (prt_sweep.output / "summary.md").read_text()
    assert "| torus-knot | studio | interreflected | -1 |" in summary
    assert "| torus-knot | studio | shadowed | -1 |" in summary  # the cross-judgement


def test_results_without_a_transport_column_read_as_unshadowed(tiny, tmp_path):
    text = (tiny.output / "results.csv").read_text().splitlines()
    header = text[0].split(",")
    col = header.index("transport")
    old = [",".join(c for i, c in enumerate(line.split(",")) if i != col) for line in text]
    (tmp_path / "results.csv").write_text("\n".join(old) + "\n")
    rows = read_csv(tmp_path / "results.csv")
    assert rows and all(r["transport"] == "unshadowed" for r in rows)


# ------------------------------------------------------------- configuration
def test_default_config_is_the_issue_default():
    c = load_config()
    assert c.envmaps == ("city", "courtyard", "forest", "studio", "sunset")
    assert c.scenes == ("sphere", "cube", "donut", "suzanne", "pokeball") and c.degrees == tuple(range(17))  # issue 14
    assert c.seeds_of("suzanne") == c.seeds[:2] and c.rotation_angles and c.rotation_scenes == ("pokeball", "suzanne")
    g = c.ground_truth  # issue 12: 128^2, progressive GT, the exact reference on convex scenes
    assert g.resolution == 128 and g.max_spp > g.spp and g.reference == "auto"
    assert c.quadrature and set(c.samplers) == {"uniform", "stratified", "sobol", "importance"}
    assert c.samples == (100, 1000, 10_000, 100_000) and len(c.seeds) == 8
    assert set(c.windows) == {"none", "hann", "lanczos", "laplacian", "auto"}
    # the PRT comparison on the strongly non-convex scene
    assert c.prt_scenes == ("torus-knot",) and c.prt_transports == ("shadowed", "interreflected")
    assert c.prt_bounces == -1 and c.gt_max_depth("interreflected") == -1 and c.gt_max_depth("shadowed") == 2


@pytest.mark.parametrize("doc,message", [
    ({"envmapz": ["city"]}, "unknown key 'envmapz'"),
    ({"mc": {"sampler": ["uniform"]}}, "unknown key mc.'sampler'"),
    ({"degrees": "2"}, "degrees must be"),
    ({"degrees": [0, -1]}, r"degrees entries must be integers in \[0, "),
    ({"mc": {"samplers": ["uniform"], "samples": [0]}}, r"mc.samples entries must be integers in \[1, "),
    ({"mc": {"samplers": ["bogus"]}}, "unknown mc.sampler 'bogus'.*uniform"),
    ({"ground_truth": {"spp": 0}}, "ground_truth.spp must be an integer >= 2"),
    ({"ground_truth": {"spp": 33}}, "must be even"),
    ({"ground_truth": {"resolution": 0}}, "ground_truth.resolution must be an integer >= 1"),
    ({"ground_truth": {"fov": 3}}, "unknown key ground_truth.'fov'"),
    ({"report": {"perceptual": "some"}}, "report.perceptual must be one of"),
    ({"quadrature": {"windows": ["box"]}}, "unknown quadrature.window 'box'"),
    ({"prt": {"scenes": ["torus-knot"], "rays": 15}}, "prt.rays must be an even integer"),
    ({"prt": {"scenes": ["torus-knot"], "bounces": 0}}, "prt.bounces must be -1"),
    ({"prt": {"scenes": ["torus-knot"], "transports": ["ambient"]}}, "unknown prt.transport 'ambient'"),
    ({"prt": {"scenes": ["torus-knot"], "envmaps": ["nowhere"]}}, "unknown prt.envmap 'nowhere'"),
    ({"prt": {"scenes": ["torus-knot"], "windows": ["hann"]}}, "selects no coefficient source"),
    ({"prt": {"ray": 16}}, "unknown key prt.'ray'"),
])
def test_bad_config_values(doc, message):
    with pytest.raises(UserError, match=message):
        from_dict(doc, "test.toml")


def test_malformed_toml_names_the_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\ndegrees = [0, 1\nscenes = ["sphere"]\n')
    with pytest.raises(UserError, match=r"bad.toml: malformed TOML: .*line 3"):
        load_config(path)


def test_quick_preset_is_a_small_full_sweep():
    from harness.sweep.config import CONFIGS_DIR
    from harness.commands.sweep import QUICK_CONFIG

    quick, full = load_config(CONFIGS_DIR / QUICK_CONFIG), load_config()
    assert set(quick.envmaps) < set(full.envmaps) and set(quick.scenes) <= set(full.scenes)
    assert quick.quadrature and quick.samplers and quick.image_degrees and quick.ground_truth.max_spp > quick.ground_truth.spp


@pytest.mark.parametrize("doc,message", [
    ({"ground_truth": {"target_noise": -0.1}}, "ground_truth.target_noise must be"),
    ({"ground_truth": {"target_noise": "low"}}, "ground_truth.target_noise must be"),
    ({"ground_truth": {"spp": 256, "max_spp": 128}}, r"max_spp \(128\) must be >= ground_truth.spp"),
    ({"ground_truth": {"max_spp": 1001}}, "max_spp must be an even integer"),
    ({"ground_truth": {"reference": "analytic"}}, "ground_truth.reference must be one of auto, mitsuba"),
    ({"degrees": [0, 1], "mc": {"samplers": ["uniform"], "degrees": [2]}}, "mc.degrees must be among degrees"),
])
def test_bad_ground_truth_targets(doc, message):
    with pytest.raises(UserError, match=message):
        from_dict(doc, "test.toml")


def test_sweep_cli_bad_config_is_one_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('bogus = 1\n')
    assert main(["sweep", str(path), "-o", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "unknown key 'bogus'" in err and err.count("\n") == 1


# ------------------------------------------------------------ honest display (issue 12)
SMOOTH = dict(name="smooth", envmaps=("studio", "synthetic:gradient-sky"), scenes=("sphere",), degrees=(0, 2, 6),
              samplers=("uniform",), samples=(100, 100_000), seeds=(0,), windows=("none",),
              ground_truth=GroundTruthConfig(spp=64, resolution=32, reference="mitsuba"), image_degrees=(6,))


@pytest.fixture(scope="module")
def smooth(tmp_path_factory):
    return run_sweep(SweepConfig(**SMOOTH), tmp_path_factory.mktemp("smooth"), progress=False)


def test_unresolved_points_are_bounds_everywhere(smooth):
    import json

    rows = read_csv(smooth.output / "results.csv")
    # a smooth sky at degree 6: the SH error is far below the 64-spp floor
    point = next(r for r in rows if r["envmap"] == "synthetic:gradient-sky" and r["method"] == "quadrature"
                 and r["degree"] == 6)
    assert point["resolved"] is False and point["debiased_z"] < 3 and point["reference"] == "mitsuba"
    assert point["rel_rmse_upper"] >= point["rel_rmse_debiased"] and point["rel_rmse_upper"] > 0
    from harness.metrics import format_error

    bound = format_error(point["rel_rmse_debiased"], point["rel_rmse_upper"], False)
    assert bound.startswith("< ")
    summary = (smooth.output / "summary.md").read_text()
    assert "0.00 %" not in summary and bound in summary
    page = (smooth.output / "report.html").read_text()
    assert "0.00 %" not in page and f"&lt; {bound[2:]}" in page
    # the CSV columns, as text
    with open(smooth.output / "results.csv") as f:
        raw = list(csv.DictReader(f))
    assert {r["resolved"] for r in raw} == {"true", "false"}
    for r in rows:
        assert r["resolved"] == (r["debiased_z"] >= 3)
    # a resolved point: its value, no bound
    big = next(r for r in rows if r["envmap"] == "studio" and r["method"] == "quadrature" and r["degree"] == 0)
    assert big["resolved"] and format_error(big["rel_rmse_debiased"]) in summary
    doc = json.loads((smooth.output / "results.json").read_text())
    counts = doc["unresolved"]
    assert counts["total"] == sum(1 for r in rows if not r["resolved"]) > 0
    assert counts["quadrature"] == sum(1 for r in rows if not r["resolved"] and r["method"] == "quadrature") >= 1
    assert sum(counts["per_method"].values()) == counts["total"] and counts["points"] == len(rows)


def test_old_results_get_the_resolution_columns(smooth, tmp_path):
    text = (smooth.output / "results.csv").read_text().splitlines()
    header = text[0].split(",")
    drop = {header.index(c) for c in ("reference", "resolved", "rel_rmse_upper", "rel_sq_debiased",
                                      "rel_sq_noise_stderr")}
    old = [",".join(c for i, c in enumerate(line.split(",")) if i not in drop) for line in text]
    (tmp_path / "results.csv").write_text("\n".join(old) + "\n")
    new = {tuple(r[c] for c in IDENTITY): r for r in read_csv(smooth.output / "results.csv")}
    for r in read_csv(tmp_path / "results.csv"):
        n = new[tuple(r[c] for c in IDENTITY)]
        assert r["resolved"] == n["resolved"] and r["reference"] == "mitsuba"
        assert r["rel_rmse_upper"] == pytest.approx(n["rel_rmse_upper"], rel=1e-9)


# ------------------------------------------------------------ significance-aware compare (issue 12)
PAIR = dict(name="pair", envmaps=("studio", "sunset"), scenes=("sphere", "torus"), degrees=(0, 1, 2, 3, 4),
            samplers=("uniform", "stratified"), samples=(100, 10_000), seeds=(0, 1), windows=("none", "hann"),
            ground_truth=GroundTruthConfig(spp=64, resolution=32, reference="mitsuba"), image_degrees=(),
            perceptual="none")


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    base = tmp_path_factory.mktemp("pair")
    a = run_sweep(SweepConfig(**PAIR), base / "a", progress=False, write_report=False)
    reseeded = dict(PAIR, ground_truth=GroundTruthConfig(spp=64, resolution=32, reference="mitsuba", seed=1))
    b = run_sweep(SweepConfig(**reseeded), base / "b", progress=False, write_report=False)
    return a, b


def test_compare_rerendered_gt_flags_almost_nothing(pair):
    """Same sweep, GT rendered with another seed: the old compare called about half the points worse."""
    from harness.sweep.compare import compare_rows

    a, b = (read_csv(r.output / "results.csv") for r in pair)
    cmp = compare_rows(a, b)
    assert len(cmp.changes) == len(a) == len(b) == 200 and cmp.n_tested == len(a)
    changed = sum(1 for x, y in zip(a, b) if x["rel_rmse_debiased"] != y["rel_rmse_debiased"])
    assert changed > len(a) / 2  # the GT really changed every point
    flagged = cmp.count("worse") + cmp.count("better")
    assert flagged <= 0.001 * len(a)
    naive = sum(1 for x, y in zip(a, b) if (y["rel_rmse_debiased"] or 0) > (x["rel_rmse_debiased"] or 0))
    assert naive > len(a) / 5  # what the plain ratio test flags


def test_compare_flags_a_coefficient_regression(pair, tmp_path, monkeypatch):
    """Band 1 of the exact coefficients negated (a mirrored-axis convention bug): every quadrature point
    from L1 up is worse. (Scaling band 1 is not a sure regression: it can offset the truncation error.)"""
    import harness.projection as projection
    from harness.sweep.compare import compare_rows

    real = projection.project

    def perturbed(env, degree, *args, **kwargs):
        c = real(env, degree, *args, **kwargs)
        values = c.values.copy()
        values[1:4] *= -1.0
        return dataclasses.replace(c, values=values)

    monkeypatch.setattr(projection, "project", perturbed)
    worse = run_sweep(SweepConfig(**PAIR), tmp_path, progress=False, write_report=False)
    a, b = read_csv(pair[0].output / "results.csv"), read_csv(worse.output / "results.csv")
    cmp = compare_rows(a, b)
    flagged = [c for c in cmp.changes if c.verdict == "worse"]
    quad = [c for c in cmp.changes if c.key[2] == "quadrature" and c.key[8] >= 1]
    assert all(c.key[2] == "quadrature" for c in flagged)  # MC coefficients were not touched
    assert len(quad) == 2 * 2 * 2 * 4 and all(c.verdict == "worse" for c in quad)
    assert cmp.count("better") == 0


# ------------------------------------------------------------ exact reference and progressive GT (issue 12)
CONVEX = dict(name="convex", envmaps=("studio", "sunset"), scenes=("sphere", "torus"), degrees=(0, 2, 8),
              samplers=(), windows=("none",), ground_truth=GroundTruthConfig(spp=64, resolution=24), image_degrees=(2,))


@pytest.fixture(scope="module")
def convex(tmp_path_factory):
    return run_sweep(SweepConfig(**CONVEX), tmp_path_factory.mktemp("convex"), progress=False)


def test_convex_scene_is_judged_against_the_exact_reference(convex):
    import json

    from harness.sweep.compare import sidak_z

    rows = read_csv(convex.output / "results.csv")
    doc = json.loads((convex.output / "results.json").read_text())
    for env in CONVEX["envmaps"]:
        group = doc["groups"][f"sphere / {env}"]
        ref = group["reference"]
        assert ref["used"] and ref["convex"] and 0 <= ref["accuracy"] < 1e-4
        # Mitsuba stays the arbiter: the reference agrees with its GT within the family-wise z limit
        assert abs(ref["z_vs_mitsuba"]) < sidak_z(1e-3, len(CONVEX["envmaps"]))
        assert ref["mitsuba_spp"] == 64 and ref["mitsuba_noise_rel_rmse"] > 0
        sphere = [r for r in rows if r["scene"] == "sphere" and r["envmap"] == env]
        assert {r["reference"] for r in sphere} == {"exact"}
        for r in sphere:  # resolved by construction, the floor is the reference's own accuracy
            assert r["resolved"] and r["gt_noise_rel_rmse"] == pytest.approx(ref["accuracy"], abs=1e-15)
            assert r["rel_rmse_debiased"] == r["rel_rmse"] and r["rel_sq_noise_stderr"] == 0
            assert r["rel_rmse_upper"] == pytest.approx(r["rel_rmse"] + ref["accuracy"])
        assert {r["reference"] for r in rows if r["scene"] == "torus" and r["envmap"] == env} == {"mitsuba"}
        assert not doc["groups"][f"torus / {env}"]["reference"]["used"]
    summary = (convex.output / "summary.md").read_text()
    assert "## References and ground truths" in summary and "| sphere | studio | exact |" in summary
    page = (convex.output / "report.html").read_text()
    assert "References and ground truths" in page and "z vs Mitsuba" in page


def _progressive(tmp_path, **gt):
    import json

    config = SweepConfig(name="prog", envmaps=("studio",), scenes=("torus",), degrees=(0, 1, 2), samplers=(),
                         windows=("none",), image_degrees=(), perceptual="none",
                         ground_truth=GroundTruthConfig(resolution=16, reference="mitsuba", **gt))
    run_sweep(config, tmp_path, progress=False, write_report=False)
    doc = json.loads((tmp_path / "results.json").read_text())
    return read_csv(tmp_path / "results.csv"), doc["groups"]["torus / studio"]


def test_progressive_gt_stops_at_its_target(tmp_path):
    rows, group = _progressive(tmp_path, spp=8, max_spp=8192)
    prog = group["progressive"]
    spps = [s["spp"] for s in prog["steps"]]
    assert spps == sorted(set(spps)) and spps[0] == 8 and len(spps) >= 2  # 8 spp cannot resolve L2
    assert not prog["budget_exhausted"] and prog["floor"] <= prog["target"]
    smallest = min(r["rel_rmse_debiased"] for r in rows)
    assert prog["target"] == pytest.approx(smallest / 3, rel=1e-9)
    assert all(r["gt_noise_rel_rmse"] == pytest.approx(prog["floor"]) for r in rows)
    assert group["spp"] == prog["spp"] == spps[-1]
    assert all(s["floor"] > s["target"] for s in prog["steps"][:-1])  # refined only while needed


def test_progressive_gt_reports_an_exhausted_budget(tmp_path):
    rows, group = _progressive(tmp_path, spp=8, max_spp=32, target_noise=1e-4)
    prog = group["progressive"]
    assert prog["budget_exhausted"] and prog["spp"] == 32 and prog["floor"] > prog["target"] == 1e-4
    assert [s["spp"] for s in prog["steps"]][-1] == 32


def test_exact_reference_is_cached(convex, tmp_path):
    """A second sweep reads the reference from the cache: the same rows, cache_hit recorded."""
    import json

    again = run_sweep(SweepConfig(**CONVEX), tmp_path, progress=False, write_report=False)
    doc = json.loads((tmp_path / "results.json").read_text())
    assert all(doc["groups"][f"sphere / {env}"]["reference"]["cache_hit"] for env in CONVEX["envmaps"])
    first = {tuple(r[c] for c in IDENTITY): r for r in read_csv(convex.output / "results.csv")}
    for r in read_csv(again.output / "results.csv"):
        if r["reference"] == "exact":
            assert r["rel_rmse"] == first[tuple(r[c] for c in IDENTITY)]["rel_rmse"]


@pytest.mark.parametrize("images", ["shown", "all"])
def test_point_images_are_those_the_report_shows_unless_all(images):
    """report.images: "shown" writes the unwindowed quadrature and the first sampler's first seed only;
    "all" also every quadrature window and every sampler's first seed."""
    from harness.sweep.plan import plan

    config = SweepConfig(**dict(TINY, windows=("none", "hann"), images=images))
    stored = {(u.method, u.window, u.sampler, u.seed) for u in plan(config) if sweep_images.stores_images(u, config)}
    expected = {("quadrature", "none", None, None), ("mc", "none", "uniform", 0)}
    if images == "all":
        expected |= {("quadrature", "hann", None, None), ("mc", "none", "stratified", 0)}
    assert stored == expected
    with pytest.raises(UserError, match="report.images must be one of"):
        from_dict({"report": {"images": "some"}}, "x.toml")


def test_default_images_key_keeps_the_config_hash():
    assert "images" not in SweepConfig(**TINY).to_dict()
    assert SweepConfig(**dict(TINY, images="all")).config_hash() != SweepConfig(**TINY).config_hash()
