"""shbench gate: passes on a correct pipeline, writes its reports, judges the baseline, refuses bad configs."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from gate_tiny import make_tiny

from harness.cli import main
from harness.errors import UserError
from harness.gate import FAIL, PASS, UNRESOLVED, load_config, run_gate
from harness.gate.rules import sidak_limit, weighted_slope


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, variant):
    return make_tiny(tmp_path_factory.mktemp("gate"))


@pytest.fixture(scope="module")
def tiny_run(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("gate-out")
    return run_gate(load_config(tiny), output=out)


# ------------------------------------------------------------------ a correct pipeline passes


def test_tiny_gate_passes_every_rule(tiny_run):
    assert tiny_run.exit_code == 0, tiny_run.table()
    rules = {c.rule for c in tiny_run.checks}
    assert rules == {"validation", "accuracy", "exact", "noise_budget", "curve.monotone", "curve.mc_slope",
                     "curve.sampler", "regression"}
    assert all(c.status == PASS for c in tiny_run.checks), tiny_run.table()
    # the regression rule compared every metric of the run with the baseline
    # (accuracy L0..L2, exact L0..L4, uniform x3, stratified)
    assert sum(c.rule == "regression" for c in tiny_run.checks) == 3 + 5 + 4
    # the exact reference is itself validated against Mitsuba, and judges every degree asked
    assert [c.subject for c in tiny_run.checks if c.rule == "validation"] == [
        "sphere/city@64x32", "sphere/city@64x32 reference"]
    assert [c.subject for c in tiny_run.checks if c.rule == "exact"] == [
        f"sphere/city@64x32 L{d}" for d in (1, 2, 4)]


def test_exact_limits_are_derived_as_documented(tiny, tiny_run):
    from harness.gate.derive import EXACT_MARGIN, LIMIT_Z, exact_limit

    config = load_config(tiny)
    (x,) = tiny_run.measurements.exact
    assert x.accuracy <= config.exact.resolved_fraction * min(x.errors[d] for d in config.exact.degrees)
    for d in config.exact.degrees:
        limit = config.exact.limits[("sphere", "city@64x32")][d]
        assert limit == exact_limit(x.errors[d], x.accuracy)
        base = x.errors[d] * (1 + EXACT_MARGIN) + LIMIT_Z * x.accuracy
        assert base <= limit <= 1.01 * base
    # --derive-limits prints the same numbers for pasting into the config
    from harness.gate.derive import limits_toml

    text = limits_toml(config, tiny_run.measurements)
    assert "[exact.limits.sphere]" in text
    assert f"4 = {exact_limit(x.errors[4], x.accuracy)}" in text.split("[exact.limits.sphere]")[1]
    # SH converges to the reference: the error never grows with the degree (odd l > 1: Ahat_l = 0, equal)
    assert all(x.errors[b] <= x.errors[a] * (1 + 1e-9) for a, b in zip(x.degrees[:-1], x.degrees[1:]))
    assert x.errors[4] < x.errors[2] < x.errors[1] < x.errors[0]


def test_reports_are_written(tiny_run):
    doc = json.loads((tiny_run.output / "gate.json").read_text())
    assert doc["api_version"] == 1 and doc["kind"] == "shbench.gate"
    assert doc["status"] == "pass" and doc["exit_code"] == 0
    assert doc["summary"] == {"pass": len(tiny_run.checks), "fail": 0, "unresolved": 0}
    assert {"rule", "subject", "measured", "limit", "status", "detail"} <= set(doc["checks"][0])
    assert doc["provenance"]["mitsuba"] and doc["config"]["ground_truth"]["spp"] == 1024
    group = doc["measurements"]["groups"]["sphere/city@64x32"]
    assert group["n_pixels"] > 200 and group["gt_noise_rel_rmse"] > 0
    md = (tiny_run.output / "gate.md").read_text()
    assert md.startswith("# shbench gate (tiny)") and "**PASS:" in md
    assert "| rule | subject | measured | limit | status |" in md
    rows = [line for line in md.splitlines() if line.startswith("| validation")]
    assert rows and all(line.replace("\\|", "").count("|") == 6 for line in rows)  # |z| escaped in cells


def test_limits_are_derived_as_documented(tiny, tiny_run):
    from harness.gate.derive import LIMIT_Z, accuracy_limit

    config = load_config(tiny)
    (q,) = tiny_run.measurements.quadrature
    for d in config.accuracy.degrees:
        e = q.errors[d]
        limit = config.accuracy.limits[("sphere", "city@64x32")][d]
        assert limit == accuracy_limit(e)
        assert e.rel_rmse_debiased + LIMIT_Z * e.rel_stderr <= limit <= 1.01 * (e.rel_rmse_debiased + LIMIT_Z * e.rel_stderr)


def test_cli_prints_the_table_and_exits_0(tiny, tmp_path, capsys):
    assert main(["gate", "--config", str(tiny), "-o", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    header = out.splitlines()[0].split()
    assert header == ["rule", "subject", "measured", "limit", "status"]
    assert "validation" in out and "curve.mc_slope" in out and "PASS:" in out
    assert (tmp_path / "gate.json").is_file() and (tmp_path / "gate.md").is_file()


# ------------------------------------------------------------------ the baseline


def test_tightened_baseline_fails_and_update_baseline_passes(tiny, tmp_path, capsys):
    config_dir = tmp_path / "cfg"
    shutil.copytree(tiny.parent, config_dir, ignore=shutil.ignore_patterns("*.exr", "gate.*"))
    config = config_dir / tiny.name
    baseline = config_dir / "baseline.json"
    doc = json.loads(baseline.read_text())
    name = "accuracy/sphere/city@64x32/L2"
    measured = doc["metrics"][name]["value"]
    doc["metrics"][name] = {"value": 0.5 * measured, "stderr": 1e-9}  # tightened below the measurement
    baseline.write_text(json.dumps(doc))

    assert main(["gate", "--config", str(config), "-o", str(tmp_path / "a"), "--quiet", "--brief"]) == 1
    out = capsys.readouterr().out
    failed = [line for line in out.splitlines() if line.startswith("regression")]
    assert len(failed) == 1 and name in failed[0] and "FAIL" in failed[0]

    assert main(["gate", "--config", str(config), "-o", str(tmp_path / "b"), "--quiet", "--update-baseline"]) == 0
    assert json.loads(baseline.read_text())["metrics"][name]["value"] == pytest.approx(measured)
    assert main(["gate", "--config", str(config), "-o", str(tmp_path / "c"), "--quiet"]) == 0


def test_baseline_of_another_config_fails_with_the_fix(tiny, tmp_path):
    config = load_config(tiny)
    doc = json.loads(config.regression.baseline.read_text())
    doc["config_hash"] = "0123456789abcdef"
    other = tmp_path / "other.json"
    other.write_text(json.dumps(doc))
    result = run_gate(config, baseline=other)
    (check,) = [c for c in result.checks if c.rule == "regression"]
    assert result.exit_code == 1 and check.status == FAIL and "--update-baseline" in check.detail


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(api_version=99), "api_version 99"),
    (lambda d: d.pop("kind"), "not a shbench gate baseline"),
    (lambda d: d.update(metrics={"x": {"value": "a"}}), "'metrics' must map"),
    (lambda d: d.update(metrics={"x": {"value": float("nan"), "stderr": float("nan")}}), "finite numbers"),
    (lambda d: d.update(metrics={"x": {"value": 0.5, "stderr": float("inf")}}), "finite numbers"),
])
def test_bad_baseline_is_a_usage_error(tiny, tmp_path, capsys, edit, message):
    doc = json.loads(load_config(tiny).regression.baseline.read_text())
    edit(doc)
    path = tmp_path / "b.json"
    path.write_text(json.dumps(doc))
    assert main(["gate", "--config", str(tiny), "--baseline", str(path), "-o", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_missing_baseline_is_a_usage_error(tiny, tmp_path, capsys):
    assert main(["gate", "--config", str(tiny), "--baseline", str(tmp_path / "none.json"), "-o", str(tmp_path),
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "--update-baseline" in err and err.count("\n") == 1


# ------------------------------------------------------------------ the noise budget


def test_unresolved_points_are_reported_not_passed(tiny, tmp_path):
    # a budget no GT can meet: every accuracy point within its limit becomes "unresolved"
    text = tiny.read_text().replace('[byo]', '[noise_budget]\nfraction = 0.0001\n\n[byo]')
    path = tmp_path / "strict.toml"
    path.write_text(text)
    shutil.copy(tiny.parent / "baseline.json", tmp_path / "baseline.json")
    result = run_gate(load_config(path), output=tmp_path / "out")
    accuracy = [c for c in result.checks if c.rule in ("accuracy", "noise_budget")]
    assert accuracy and all(c.status == UNRESOLVED for c in accuracy)
    assert "raise ground_truth.spp" in accuracy[0].detail
    assert result.exit_code == 0  # unresolved is not a failure ...
    md = (result.output / "gate.md").read_text()
    assert "unresolved" in md.split("## All checks")[0]  # ... but it is listed with the problems
    # an unresolved point is shown as its one-sided 95 % bound, never as a bare number or 0.00 %
    for c in accuracy:
        if c.rule == "accuracy":
            assert c.display.startswith("< ") and c.display.endswith(" %")
            assert c.display in result.table() and c.display.replace("<", "&lt;") not in md
    assert "0.00 %" not in md and "0.00 %" not in result.table()


def test_an_unresolvable_exact_point_is_shown_as_a_bound(tiny, tmp_path):
    # demand that the reference be a billion times more accurate than the error: no point is resolved
    text = tiny.read_text().replace("max_degree = 4\n", "max_degree = 4\nresolved_fraction = 1e-12\n")
    path = tmp_path / "strict.toml"
    path.write_text(text)
    shutil.copy(tiny.parent / "baseline.json", tmp_path / "baseline.json")
    result = run_gate(load_config(path))
    exact = [c for c in result.checks if c.rule == "exact"]
    assert exact and all(c.status == UNRESOLVED for c in exact)
    assert all(c.display.startswith("< ") and c.display.endswith(" %") for c in exact)
    assert result.exit_code == 0


# ------------------------------------------------------------------ bad configurations exit 2 with one line


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("[curves]", "[curves]\nmc_seedz = 3"), "unknown key 'mc_seedz' in \\[curves\\]"),
    (lambda t: t + "\n[bogus]\nx = 1\n", "unknown key 'bogus' in top level"),
    (lambda t: t.replace("spp = 1024", 'spp = "many"'), "ground_truth.spp must be an integer"),
    (lambda t: t.replace("spp = 1024", "spp = 1023"), "must be even"),
    (lambda t: t.replace("mc_seeds = 16", "mc_seeds = 1.5"), "curves.mc_seeds must be an integer"),
    (lambda t: t.replace('monotone_scenes = ["sphere"]', 'monotone_scenes = "sphere"'),
     "curves.monotone_scenes must be a list of strings"),
    (lambda t: t.replace('envmaps = ["city@64x32"]', 'envmaps = ["city@64x32", "nowhere.exr"]'),
     "envmap 'nowhere.exr' is neither"),
    (lambda t: t.replace('scenes = ["sphere"]\nenvmaps', 'scenes = ["sphere", "no-scene"]\nenvmaps'),
     "scene 'no-scene' is neither"),
    (lambda t: t.replace('2 = ', '3 = '), "unknown degree '3'"),
    (lambda t: t.replace('degrees = [1, 2]', 'degrees = [1, 2, 0]'), "has no limit for degree 0"),
    (lambda t: t.replace('baseline = "baseline.json"', 'baseline = ""'), "must name the baseline file"),
    (lambda t: t.replace("false_alarm_rate = 0.001", "false_alarm_rate = 0"), "false_alarm_rate must be a number > 0"),
    (lambda t: t.replace("[curves]", "[curves]\nslope_range = [-0.4, -0.6]"), "slope_range must be \\[low, high\\]"),
    (lambda t: t.replace('name = "tiny"', 'name = "tiny"\napi_version = 2'), "api_version 2 is not supported"),
    (lambda t: t.replace('degrees = [1, 2]', 'degrees = [1, 2'), "malformed TOML"),
    (lambda t: t.replace('[exact]\nscenes = ["sphere"]', '[exact]\nscenes = ["torus"]'), "not proven convex"),
    (lambda t: t.replace('degrees = [1, 2, 4]', 'degrees = [1, 2, 3]'), "unknown degree '4'"),
])
def test_bad_config_exits_2_with_one_line(tiny, tmp_path, capsys, edit, message):
    path = tmp_path / "bad.toml"
    path.write_text(edit(tiny.read_text()))
    assert main(["gate", "--config", str(path), "-o", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("shbench gate: error: ")
    import re

    assert re.search(message, err), err


def test_missing_config_file_exits_2(tmp_path, capsys):
    assert main(["gate", "--config", str(tmp_path / "none.toml"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "none.toml does not exist" in err and err.count("\n") == 1


def test_envmap_size_must_divide_the_map(tmp_path, variant):
    from harness.gate.config import parse_lighting
    from harness.gate.measure import load_lighting

    with pytest.raises(UserError, match="does not divide"):
        load_lighting(parse_lighting("city@100x50", "test"))
    env = load_lighting(parse_lighting("city@64x32", "test"))
    assert env.bitmap.shape == (32, 64, 3)
    from harness.envmap import load_environment

    full = load_environment("city")
    np.testing.assert_allclose(env.bitmap.astype(np.float64).mean(), full.bitmap.astype(np.float64).mean(), rtol=1e-5)


def test_default_config_is_complete():
    config = load_config()
    assert config.name == "gate" and config.regression.baseline.name == "gate.json"
    assert config.regression.baseline.is_file()
    assert len(config.validation.cases) >= 3 and all(c.scene.label == "sphere" for c in config.validation.cases)
    assert set(config.accuracy.degrees) == {1, 2, 4}
    for scene in config.accuracy.scenes:
        for envmap in config.accuracy.envmaps:
            assert set(config.accuracy.limits[(scene.label, envmap.text)]) == {1, 2, 4}
    assert config.curves.slope_range == (-0.6, -0.4) and config.curves.sampler_samples == 10_000
    # high degrees judged against the exact reference on proven-convex scenes, every accuracy envmap
    assert set(config.exact.degrees) == {1, 2, 4, 8, 16} and config.exact.max_degree >= 16
    assert [s.label for s in config.exact.scenes] == ["sphere"]
    assert {e.text for e in config.exact.envmaps} == {e.text for e in config.accuracy.envmaps}
    for scene in config.exact.scenes:
        for envmap in config.exact.envmaps:
            assert set(config.exact.limits[(scene.label, envmap.text)]) == {1, 2, 4, 8, 16}
    # issue 29: GGX at alpha 0.1, 0.3, 0.7 against the glossy references at L 2, 4, 8, 16, the furnace among them
    assert config.glossy.materials == ("ggx:0.1", "ggx:0.3", "ggx:0.7")
    assert set(config.glossy.degrees) == {2, 4, 8, 16}
    assert "synthetic:constant" in {e.text for e in config.glossy.envmaps}
    assert all(set(per) == {2, 4, 8, 16} for per in config.glossy.limits.values())
    baseline = json.loads(config.regression.baseline.read_text())
    assert baseline["api_version"] == 1 and baseline["config_hash"] == config.config_hash()


# ------------------------------------------------------------------ statistics


def test_sidak_limit():
    assert sidak_limit(0.05, 1) == pytest.approx(1.959964, abs=1e-6)
    assert sidak_limit(1e-3, 1) == pytest.approx(3.290527, abs=1e-6)
    # n tests at the per-test rate 1 - (1 - alpha)^(1/n) keep the family at alpha
    from scipy.stats import norm

    k = sidak_limit(1e-3, 90)
    assert 1 - (1 - 2 * norm.sf(k)) ** 90 == pytest.approx(1e-3, rel=1e-6)
    assert sidak_limit(1e-3, 10) < k < sidak_limit(1e-3, 1000)


def test_weighted_slope_recovers_a_power_law():
    n = np.array([1e2, 1e3, 1e4, 1e5])
    slope, se = weighted_slope(np.log(n), np.log(3.0 * n ** -0.5), np.full(4, 0.1))
    assert slope == pytest.approx(-0.5, abs=1e-12)
    # s.e. of a least-squares slope: sigma / sqrt(sum (x - mean x)^2)
    assert se == pytest.approx(0.1 / math.sqrt(np.sum((np.log(n) - np.log(n).mean()) ** 2)))


def test_noise_standard_error_predicts_a_rerender(tmp_path, variant):
    """The GT-noise standard error of an accuracy point matches the change a re-render (other GT seed) makes."""
    from gate_tiny import TINY_TOML

    errors = []
    for seed in (0, 1, 2):
        path = tmp_path / f"s{seed}.toml"
        path.write_text(TINY_TOML.format(l1=1, l2=1, x1=1, x2=1, x4=1, regression="false").replace(
            "subpixel = 2", f"subpixel = 2\nseed = {seed}"))
        (q,) = run_gate(load_config(path)).measurements.quadrature
        errors.append(q.errors)
    for d in (1, 2):
        values = [e[d].rel_rmse_debiased for e in errors]
        se = np.mean([e[d].rel_stderr for e in errors])
        spread = np.std(values, ddof=1)
        # three draws: the sample s.d. is within a factor ~4 of sigma with 99 % probability
        assert spread < 4 * se, (d, values, se)
