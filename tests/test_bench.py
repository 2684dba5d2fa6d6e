"""``shbench bench``: a shrunken --quick run end to end, checking the results file's schema.

Timings are not checked (DESIGN.md section 6: speed belongs in the bench, never in a
timed test); only that every figure the issue asks for is there and well formed.
"""

import json

import numpy as np
import pytest

from harness.bench import SCHEMA, SCHEMA_VERSION, check_results_document, default_cases
from harness.cli import main
from harness.errors import UserError

SCALE = 1 / 16  # every size shrunk 16x: 64 x 32 maps, 120 x 68 images, 6250+ samples


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    path = tmp_path_factory.mktemp("bench") / "bench.json"
    code = main(["bench", "--quick", "--repeats", "2", "--scale", str(SCALE), "--quiet", "-o", str(path)])
    assert code == 0
    return json.loads(path.read_text())


def test_results_file_has_schema_machine_and_versions(results):
    assert check_results_document(results) is results
    assert results["schema"] == SCHEMA and results["schema_version"] == SCHEMA_VERSION
    assert results["machine"]["drjit_threads"] >= 1 and results["machine"]["logical_cpus"] >= 1
    assert "native_threads" in results["machine"]
    for package in ("numpy", "drjit", "mitsuba", "shbench", "python", "libllvm"):
        assert package in results["versions"]
    rates = results["rates"]
    assert all(rates[k] > 0 for k in ("float32_flops", "float64_gemm_flops", "bandwidth"))
    assert results["settings"]["quick"] is True and results["settings"]["repeats"] == 2
    assert results["peak_rss_bytes"] > 0 and results["wall_s"] > 0


def test_every_case_of_the_issue_is_timed_with_its_baselines(results):
    ids = [c["id"] for c in results["cases"]]
    assert ids == [c.id for c in default_cases(scale=SCALE)]
    kinds = {c["kind"] for c in results["cases"]}
    assert kinds == {"quadrature", "mc", "shade", "bruteforce", "reference", "score", "glossy_shade",
                     "glossy_reference"}
    for case in results["cases"]:
        impl = case["implementations"]
        assert "ours" in impl
        expected = {"quadrature": {"numpy"} if case["params"].get("baselines", True) else set(),
                    "mc": {"numpy"}, "shade": {"numpy", "ours_numpy_io"},
                    "bruteforce": {"bruteforce", "ours_with_projection"},
                    "reference": {"bruteforce", "ours_unchecked"}, "score": set(),
                    "glossy_shade": {"diffuse"}, "glossy_reference": set()}[case["kind"]]
        assert expected <= set(impl)
        for name, timing in impl.items():
            assert 1 <= timing["repeats"] == len(timing["seconds"]) <= 2
            assert all(s > 0 for s in timing["seconds"]) and timing["first_call_s"] > 0
            assert min(timing["seconds"]) == timing["min_s"] <= timing["median_s"]
        assert set(case["ratios_to_ours"]) == set(impl) - {"ours"}
        floor = case["floor"]
        assert floor["seconds"] > 0 and floor["bound"] in ("compute", "memory") and floor["formula"]
        assert case["measured_over_floor"] > 0


def test_memory_check_ran_in_a_fresh_process(results):
    memory = results["memory_check"]
    assert memory["ok"] is True, memory
    assert memory["degree"] == 16 and memory["peak_rss_bytes"] >= memory["peak_rss_before_projection_bytes"] > 0
    (first,) = results["first_calls"]  # degree 128 (256 only with --large)
    assert first["degree"] == 128 and first["first_call_s"] > 0 and first["peak_rss_bytes"] > 0
    assert first["time_limit_s"] is None  # the 1 s target applies at full size only


def test_ducc0_runs_paired_where_its_grid_carries_the_degree(results):
    from harness.bench.baselines import ducc0_available

    if not ducc0_available():
        pytest.skip("ducc0 not installed (the bench extra)")
    for case in results["cases"]:
        p = case["params"]
        if case["kind"] != "quadrature" or not p.get("ducc0"):
            assert "ducc0" not in case["implementations"]
            continue
        supported = p["height"] >= p["degree"] + 2 and p["width"] >= 2 * p["degree"] + 1
        assert ("ducc0" in case["implementations"]) == supported, case["id"]
        if supported:
            ours, ducc = case["implementations"]["ours"], case["implementations"]["ducc0"]
            assert ours["repeats"] == ducc["repeats"] and ours["paired"] and ducc["paired"]  # paired rounds
            rounds = np.asarray(ducc["seconds"]) / np.asarray(ours["seconds"])
            assert case["ratios_to_ours"]["ducc0"] == pytest.approx(np.median(rounds), rel=1e-12)
    targets = [t for t in results["targets"] if "ducc0" in t.get("target", "")]
    assert targets and all(t["ratio"] > 0 for t in targets)


def test_shading_is_paired_with_the_baselines_its_targets_judge(results):
    shade = [c for c in results["cases"] if c["kind"] == "shade"]
    assert shade
    for case in shade:
        timed = case["implementations"]
        partners = [name for name in ("numpy", "sphericart") if name in timed]
        assert "numpy" in partners and timed["ours"]["paired"] and not timed["ours_numpy_io"]["paired"]
        for name in partners:
            assert timed[name]["paired"] and timed[name]["repeats"] == timed["ours"]["repeats"], (case["id"], name)
            rounds = np.asarray(timed[name]["seconds"]) / np.asarray(timed["ours"]["seconds"])
            assert case["ratios_to_ours"][name] == pytest.approx(np.median(rounds), rel=1e-12)


def test_paired_ratio_is_the_median_of_the_rounds_ratios_and_fast_pairs_get_more_rounds():
    """Round by round both sides see the same load: a ratio of medians can disagree with every round."""
    from harness.bench.suite import CaseResult, Timing, time_paired

    ours = Timing([1.0, 1.0, 3.0, 3.0, 3.0], 1.0, paired=True)  # load: 1, 1, 3, 3, 3
    other = Timing([1.2, 1.2, 1.2, 3.6, 3.6], 1.0, paired=True)  # 1.2x slower in four rounds of five
    case = CaseResult("q", "quadrature", {}, {"ours": ours, "ducc0": other})
    assert case.ratios()["ducc0"] == pytest.approx(1.2)  # the ratio of medians would say 0.4
    unpaired = CaseResult("q", "quadrature", {}, {"ours": ours, "numpy": Timing(other.seconds, 1.0)})
    assert unpaired.ratios()["numpy"] == pytest.approx(1.2 / 3.0)
    assert case.ratio_intervals() == {"ducc0": None} and unpaired.ratio_intervals() == {"numpy": None}  # 5 rounds
    rounds = np.array([1.1, 1.3, 0.9, 1.2, 1.0, 1.25, 1.15, 0.95, 1.05])
    nine = CaseResult("q", "quadrature", {}, {"ours": Timing([2.0] * 9, 1.0, paired=True),
                                              "ducc0": Timing(list(2.0 * rounds), 1.0, paired=True)})
    assert nine.ratio_intervals()["ducc0"] == pytest.approx((0.95, 1.25))  # x_(2), x_(8) of the rounds' ratios
    assert nine.ratio_intervals()["ducc0"][0] <= nine.ratios()["ducc0"] <= nine.ratio_intervals()["ducc0"][1]

    calls = []
    impl = {name: (lambda name=name: calls.append(name)) for name in ("ours", "ducc0", "numpy")}
    timed = time_paired(impl, repeats=3, budget_s=10.0, min_rounds=41)
    assert [len(t.seconds) for t in timed.values()] == [41, 41, 41]
    assert calls[:3] == ["ours", "ducc0", "numpy"]  # the warm-up calls, then each timed call after an untimed one
    pairs = calls[3:]
    assert len(pairs) == 2 * 3 * 41 and pairs[0::2] == pairs[1::2]
    assert pairs[0::2][:6] == ["ours", "ducc0", "numpy", "ducc0", "numpy", "ours"]  # rotating order
    timed = time_paired(impl, repeats=3, budget_s=10.0, min_rounds=41, min_rounds_s=1e-12)
    assert [len(t.seconds) for t in timed.values()] == [3, 3, 3]  # the extra rounds only where they fit


def test_sphericart_thread_setting_is_recorded(results):
    from harness.bench.baselines import sphericart_available

    if not sphericart_available():
        pytest.skip("sphericart not installed (the bench extra)")
    with_sphericart = [c for c in results["cases"] if "sphericart" in c["implementations"]]
    assert with_sphericart
    for case in with_sphericart:
        assert any("best thread setting: BLAS 1, OpenMP" in note for note in case["notes"]), case["id"]


def test_shading_is_judged_against_sphericart_at_its_best(results):
    """Every shading case timed beside sphericart gets the 'ahead of sphericart' target, met iff the ratio is >= 5."""
    shade = [c for c in results["cases"] if c["kind"] == "shade" and "sphericart" in c["implementations"]]
    if not shade:
        pytest.skip("sphericart not installed (the bench extra)")
    targets = {t["case"]: t for t in results["targets"] if "ahead of sphericart" in t.get("target", "")}
    assert set(targets) == {c["id"] for c in shade}
    for c in shade:
        assert targets[c["id"]]["ratio"] == pytest.approx(c["ratios_to_ours"]["sphericart"])
        assert targets[c["id"]]["met"] == (c["ratios_to_ours"]["sphericart"] >= 5.0)


def test_mc_floor_targets_are_listed(results):
    mc = [t for t in results["targets"] if t.get("target") == "within 5x of its floor"]
    assert len(mc) == 2 and all(t["measured_over_floor"] > 0 for t in mc)


def test_cost_scaling_fits_exponents():
    from harness.bench.scaling import cost_scaling, fit_exponent, format_scaling

    assert fit_exponent([1, 2, 4, 8], [3.0, 12.0, 48.0, 192.0]) == pytest.approx(2.0)
    doc = cost_scaling(degrees=(2, 4, 8), sizes=((16, 32), (32, 64), (64, 128)), degree_map=(32, 64),
                       size_degree=4, repeats=1)
    assert doc["vs_degree"]["seconds"] and all(t > 0 for t in doc["vs_size"]["seconds"])
    assert doc["vs_size"]["texels"] == [512, 2048, 8192]
    assert np.isfinite(doc["vs_degree"]["exponent"]) and np.isfinite(doc["vs_size"]["exponent"])
    assert "exponent in texels" in format_scaling(doc)


def test_targets_are_listed_and_scaled_runs_carry_none_of_the_timing_targets(results):
    kinds = [t.get("target") for t in results["targets"]]
    assert ">= 10x faster than numpy" in kinds  # ratios are reported at any scale
    assert not any(c.get("target_s") for c in results["cases"])  # absolute targets only at full size


def test_full_size_cases_carry_the_issue_targets():
    targets = {c.id: c.target_s for c in default_cases() if c.target_s is not None}
    assert targets == {"quadrature/1024x512/L8": 0.010, "quadrature/4096x2048/L32": 1.0,
                       "shade/1920x1080/L4": 0.006, "score/shbench/N400": 120.0, "score/shbench-envmap/N200": 60.0,
                       "glossy-reference/128x128/ggx-0.3": 2.0}


def test_results_reader_refuses_other_files_and_versions():
    with pytest.raises(UserError, match="not a shbench bench results file"):
        check_results_document({"schema": "something-else"})
    with pytest.raises(UserError, match="schema_version 99 is not supported"):
        check_results_document({"schema": SCHEMA, "schema_version": 99})


def test_bad_arguments_are_user_errors(tmp_path, capsys):
    assert main(["bench", "--repeats", "0", "-o", str(tmp_path / "x.json")]) == 2
    assert "--repeats must be >= 1" in capsys.readouterr().err


def test_only_that_matches_no_case_is_a_user_error_before_any_timing(tmp_path, capsys):
    """A typo in --only fails at once with the case ids, not after a minute of setup with an empty table."""
    out = tmp_path / "x.json"
    assert main(["bench", "--only", "quadrature/1024x512/L9999", "--quiet", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no bench case id contains 'quadrature/1024x512/L9999'" in err and "quadrature/1024x512/L8" in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_sweep_report_shows_the_bench(results, tmp_path):
    """A bench.json beside a sweep's results appears in its report.html as a table of every case."""
    from harness.report import write_report
    from harness.sweep import GroundTruthConfig, SweepConfig, run_sweep

    out = tmp_path / "sweep"
    run_sweep(SweepConfig(envmaps=("studio",), scenes=("sphere",), degrees=(0, 1), samplers=(), windows=("none",),
                          ground_truth=GroundTruthConfig(spp=4, resolution=8), image_degrees=(1,)),
              out, progress=False, write_report=False)
    (out / "bench.json").write_text(json.dumps(results))
    page = write_report(out).read_text()
    assert "Performance (<code>shbench bench</code>)" in page
    for case in results["cases"]:
        assert f">{case['id']}<" in page


def test_report_plots_the_cost_scaling_when_bench_json_has_it():
    from harness.bench.scaling import cost_scaling
    from harness.report.bench_plots import scaling_plot

    assert scaling_plot({"cases": []}) is None
    doc = {"scaling": cost_scaling(degrees=(2, 4), sizes=((16, 32), (32, 64)), degree_map=(16, 32), size_degree=2,
                                   repeats=1)}
    assert scaling_plot(doc)[:8] == b"\x89PNG\r\n\x1a\n"


def test_median_interval_is_the_sign_test_interval_and_covers_the_median():
    import math

    from harness.bench.suite import median_interval

    def coverage(n, k):  # P(x_(k) <= median <= x_(n+1-k)) for a continuous distribution, from the binomial sum
        return 1.0 - 2.0 * sum(math.comb(n, i) for i in range(k)) / 2.0 ** n

    assert median_interval(np.arange(5.0)) is None  # n = 5: even (min, max) covers only 93.75 %
    assert median_interval(np.arange(6.0)[::-1]) == (0.0, 5.0)  # 96.9 %
    for n in (9, 41, 100):
        values = np.random.default_rng(n).normal(size=n)
        k = max(k for k in range(1, n // 2 + 1) if coverage(n, k) >= 0.95)
        ordered = np.sort(values)
        assert median_interval(values) == (ordered[k - 1], ordered[n - k])
    assert median_interval(np.arange(9.0)) == (1.0, 7.0)  # n = 9: x_(2), x_(8), 96.1 %

    rng = np.random.default_rng(7)
    draws = rng.lognormal(size=(4000, 41))  # true median 1
    hits = [lo <= 1.0 <= hi for lo, hi in map(median_interval, draws)]
    assert 0.95 <= np.mean(hits) <= 0.985  # 41 rounds: exact coverage 97.2 %


def test_paired_ratios_carry_their_confidence_interval(results):
    for case in results["cases"]:
        timed, intervals = case["implementations"], case["ratio_ci95_to_ours"]
        assert set(intervals) == set(timed) - {"ours"}
        for name, ci in intervals.items():
            if not timed[name]["paired"]:
                assert ci is None
            elif ci is not None:
                assert ci[0] <= case["ratios_to_ours"][name] <= ci[1]
    ratio_targets = [t for t in results["targets"] if "ratio" in t]
    assert ratio_targets and all("ratio_ci95" in t for t in ratio_targets)


def test_printed_targets_count_and_list_the_relative_and_missed_ones():
    from harness.bench.results import _target_lines

    targets = [{"case": "a", "target": "at or ahead of ducc0 (ducc0 / ours >= 1)", "ratio": 0.8, "met": False},
               {"case": "b", "target": ">= 10x faster than numpy", "ratio": 30.0, "met": True},
               {"case": "c", "target": ">= 10x faster than numpy", "ratio": 3.0, "met": False},
               {"case": "d", "target": "within 5x of its floor", "measured_over_floor": 4.0, "met": True},
               {"case": "e", "target_s": 0.01, "median_s": 0.02, "met": False}]
    lines = _target_lines(targets)
    assert lines[0] == "targets: 2 of 5 met"
    listed = [line.split()[0] for line in lines[1:]]
    assert listed == ["a", "c", "d"]  # b met and not relative: left out; e is a time target (the table's column)
    assert "ratio 0.80 MISSED" in lines[1] and "4.0x its floor met" in lines[3]
    targets[0]["ratio_ci95"] = (0.75, 0.9)
    assert "ratio 0.80 (95% CI 0.75-0.90) MISSED" in _target_lines(targets)[1]


def test_glossy_cases_pair_glossy_with_diffuse_shading_and_time_the_reference(results):
    """Issue 29: glossy SH shading beside diffuse (paired, judged 'within 2x'), the glossy reference by itself."""
    cases = {c["kind"]: c for c in results["cases"] if c["kind"].startswith("glossy")}
    shade, reference = cases["glossy_shade"], cases["glossy_reference"]
    assert shade["params"]["degree"] == 8 and shade["params"]["method"] == "zonal"
    assert shade["implementations"]["ours"]["paired"] and shade["implementations"]["diffuse"]["paired"]
    (target,) = [t for t in results["targets"] if t["case"] == shade["id"]]
    assert target["ratio"] == pytest.approx(shade["ratios_to_ours"]["diffuse"])
    assert target["met"] == (target["ratio"] >= 0.5) and "ratio_ci95" in target
    assert reference["params"]["subpixel"] == 2 and "cold Python cache" in reference["notes"][0]


def test_time_callable_keeps_its_least_repeats_past_the_budget():
    from harness.bench.suite import time_callable

    slow = time_callable(lambda: sum(range(20000)), repeats=5, budget_s=1e-9, min_repeats=3)
    assert len(slow.seconds) == 3 and not slow.first_call_only
    assert time_callable(lambda: None, repeats=5, budget_s=1e-9).first_call_only
