"""The report's findings (harness.report.findings) on small synthetic results tables with known answers.

Every expected number below is written into the table by hand (the comment says which rows give it),
and the sentences are asserted to state exactly those numbers, formatted as the tables format errors.
"""

from __future__ import annotations

import re

import pytest

from harness.report.findings import MC_RATIO, findings, findings_html, focus_degree

# quadrature errors (rel_rmse_debiased), per scene -> envmap -> degree
CONVEX = {"a": {0: 0.20, 2: 0.05, 4: 0.01}, "b": {0: 0.30, 2: 0.08, 4: 0.02}}
MONKEY = {"a": {0: 0.40, 2: 0.20, 4: 0.19}, "b": {0: 0.50, 2: 0.30, 4: 0.28}}  # top / degree 2 >= 0.93
BLOB = {"a": {0: 0.40, 2: 0.20, 4: 0.05}, "b": {0: 0.50, 2: 0.30, 4: 0.06}}  # falls with degree: 0.2-0.25
# MC medians over 3 seeds at degree 2 on "ball": sampler -> N -> envmap -> the 3 seeds' errors
MC = {"importance": {100: {"a": (0.06, 0.07, 0.09), "b": (0.15, 0.20, 0.25)},
                     10000: {"a": (0.05, 0.06, 0.07), "b": (0.09, 0.10, 0.11)}},
      "uniform": {100: {"a": (0.5, 0.6, 0.7), "b": (0.5, 0.6, 0.7)},
                  10000: {"a": (0.1, 0.2, 0.3), "b": (0.09, 0.10, 0.11)}}}


def _q(scene, envmap, degree, error, *, reference="mitsuba", transport="unshadowed", resolved=True, depth=2):
    return {"scene": scene, "envmap": envmap, "method": "quadrature", "sampler": None, "n_samples": None,
            "seed": None, "window": "none", "transport": transport, "degree": degree, "reference": reference,
            "gt_max_depth": depth, "resolved": resolved, "rel_rmse_debiased": error if resolved else 0.0,
            "rel_rmse_upper": error}


def _mc(scene, envmap, sampler, n, degree, seed, error, resolved=True):
    return {"scene": scene, "envmap": envmap, "method": "mc", "sampler": sampler, "n_samples": n, "seed": seed,
            "window": "none", "transport": "unshadowed", "degree": degree, "reference": "exact",
            "resolved": resolved, "rel_rmse_debiased": error if resolved else 0.0, "rel_rmse_upper": error,
            "coeff_rel_error": 0.01}


def _table(errors, scene, **kw):
    return [_q(scene, env, d, e, **kw) for env, by in errors.items() for d, e in by.items()]


def _mc_rows(scene="ball", resolved=True):
    return [_mc(scene, env, s, n, 2, seed, e, resolved) for s, by_n in MC.items() for n, by_env in by_n.items()
            for env, errs in by_env.items() for seed, e in enumerate(errs)]


def _full():
    return (_table(CONVEX, "ball", reference="exact") + _table(MONKEY, "monkey") + _mc_rows())


def _by_topic(rows, **kw):
    return {f.topic: f for f in findings(rows, **kw)}


def test_full_table_states_the_known_numbers():
    out = _by_topic(_full())
    assert list(out) == ["degree", "samplers", "model", "resolution"]
    degree = out["degree"]
    # degree 2 of "ball": 0.05 (a) and 0.08 (b); degree 4: 0.01 and 0.02
    assert degree.text == ("Degree 2's error is 5.00–8.00 % on the convex model (ball; 2 maps), "
                           "degree 4's 1.00–2.00 %.")
    assert degree.numbers["focus_lo"] == 0.05 and degree.numbers["focus_hi"] == 0.08
    assert degree.numbers["scenes"] == ["ball"]
    # importance at 10^4: medians 0.06 (a, ratio 1.2) and 0.10 (b, 1.25): 2 of 2 within 1.5x;
    # uniform: 0.2 (a, 4x) and 0.10 (b): 1 of 2; importance at N = 100: b's 0.20 is 2.5x -> every map from 10^4
    samplers = out["samplers"]
    assert samplers.text == ("At degree 2 on ball, importance sampling with N = 10⁴ is within 1.5× of quadrature "
                             "on 2 of 2 maps (uniform: 1 of 2).")
    assert (samplers.numbers["best"], samplers.numbers["best_within"], samplers.numbers["worst_within"]) == \
        ("importance", 2, 1)
    assert samplers.numbers["best_every_map_from"] == 10000
    # monkey: degree 4 / degree 2 = 0.95 (a) and 0.933 (b) >= 0.5; range over degrees 2-4: 0.19-0.30
    model = out["model"]
    assert model.text == ("Monkey's error is dominated by shadows, which unshadowed SH leaves out: "
                          "at every degree from 2 to 4, monkey 19.0–30.0 %.")
    assert model.numbers["monkey"]["dominated"] is True
    assert model.numbers["monkey"]["min_share"] == pytest.approx(0.28 / 0.30)
    # 12 quadrature + 2 samplers x 2 N x 2 maps x 3 seeds = 24 MC rows, all resolved
    assert out["resolution"].text == "All 36 points are resolved (debiased z ≥ 3 against their reference)."
    paragraph = findings_html(list(out.values()))
    assert paragraph.startswith("<p class='findings'>") and "10⁴" in paragraph


def test_a_model_whose_error_falls_with_degree_is_not_called_dominated():
    out = _by_topic(_table(CONVEX, "ball", reference="exact") + _table(BLOB, "blob"))
    # blob: degree 2 gives 0.20 and 0.30; degree 4 gives 0.05 and 0.06 (shares 0.25 and 0.2 < 0.5)
    assert out["model"].text == "Blob's error falls from 20.0–30.0 % at degree 2 to 5.00–6.00 % at degree 4."
    assert out["model"].numbers["blob"]["dominated"] is False
    assert "samplers" not in out  # no MC points: no sampler sentence


def test_sampler_limit_is_the_largest_count_within_the_budget():
    # with a budget of 100 samples the sentence is stated at N = 100: importance 0.07 (a, 1.4x) within,
    # 0.20 (b, 2.5x) not; uniform 0.6 on both: 0 of 2
    out = _by_topic(_full(), samples=100)
    assert out["samplers"].text == ("At degree 2 on ball, importance sampling with N = 10² is within 1.5× of "
                                    "quadrature on 1 of 2 maps (uniform: 0 of 2); it is within on every map "
                                    "from N = 10⁴.")


def test_unresolved_points_are_upper_bounds_never_zero():
    rows = (_table(CONVEX, "ball", reference="exact", resolved=False) + _table(MONKEY, "monkey", resolved=False)
            + _mc_rows(resolved=False))
    out = _by_topic(rows)
    text = " ".join(f.text for f in out.values())
    assert not re.search(r"(?<![\d.])0(\.0+)? %", text)  # never a zero error
    # degree 2's bounds are 0.05 and 0.08: "at most 8.00 %", not a range with a lower end
    assert out["degree"].text.startswith("Degree 2's error is at most 8.00 % (all 2 unresolved: upper bounds)")
    # MC bounds at 10^4 (medians 0.06 and 0.10) are below 1.5x of quadrature bounds only if the quadrature were
    # resolved: with both sides bounds nothing is decided
    assert out["samplers"].numbers["best_within"] == 0 and out["samplers"].numbers["best_undecided"] == 2
    assert "on 0 of 2 maps, 2 undecided: unresolved (uniform: 0 of 2, 2 undecided: unresolved)" in out["samplers"].text
    assert out["model"].numbers["monkey"]["dominated"] is False  # bounds decide nothing
    assert out["resolution"].text.startswith("None of the 36 points is resolved")


def test_one_scene_without_mc_and_without_convex_models():
    out = _by_topic(_table(MONKEY, "monkey"))
    # no exact reference: the degree sentence covers every scene, named as such
    assert out["degree"].text == "Degree 2's error is 20.0–30.0 % on monkey (2 maps), degree 4's 19.0–28.0 %."
    assert list(out) == ["degree", "model", "resolution"]


def test_only_convex_models_and_partly_unresolved():
    rows = _table(CONVEX, "ball", reference="exact")
    rows[-1] = _q("ball", "b", 4, 0.02, reference="exact", resolved=False)  # b at degree 4: bound 0.02
    out = _by_topic(rows)
    assert list(out) == ["degree", "resolution"]
    assert out["degree"].text.endswith("degree 4's at most 2.00 % (1 of 2 unresolved: upper bounds).")
    assert out["resolution"].text == ("1 of 6 points are not resolved (debiased z < 3) and enter every number "
                                      "above as their 95 % upper bound.")


def test_prt_sentence_compares_against_the_same_ground_truth():
    rows = _table(MONKEY, "knot") + [
        _q("knot", "a", 2, 0.10, transport="shadowed"), _q("knot", "a", 4, 0.04, transport="shadowed"),
        _q("knot", "a", 4, 0.03, transport="interreflected", depth=-1)]
    out = _by_topic(rows)
    # unshadowed knot / a at degree 4 = 0.19 against the max_depth 2 GT; shadowed 0.04
    assert out["prt"].text == ("On knot (a), shadowed PRT brings the degree-4 error from 19.0 % (unshadowed SH) "
                               "to 4.00 %, against the same GT.")


def test_no_rows_at_all():
    assert [f.topic for f in findings([])] == ["resolution"]


@pytest.mark.parametrize("degrees, expected", [((0, 1, 2, 8), 2), ((0, 1, 3, 8), 3), ((0, 1), 1), ((), None)])
def test_focus_degree(degrees, expected):
    assert focus_degree(degrees) == expected


def test_ratio_is_a_parameter():
    # at 3x, uniform's 0.2 against 0.05 (4x) is still out, 0.10 against 0.08 in: 1 of 2 as at 1.5x
    out = _by_topic(_full(), ratio=3.0)
    assert "within 3× of quadrature on 2 of 2 maps (uniform: 1 of 2)" in out["samplers"].text
    assert MC_RATIO == 1.5


def test_a_sampler_without_finite_errors_counts_no_map():
    rows = [r for r in _full() if not (r["method"] == "mc" and r["sampler"] == "uniform" and r["envmap"] == "a")]
    rows += [_mc("ball", "a", "uniform", n, 2, seed, float("nan")) for n in (100, 10000) for seed in range(3)]
    out = _by_topic(rows)
    # uniform on map a has no number: only b counts (0.10 against 0.08: within)
    assert out["samplers"].numbers["worst"] == "uniform" and out["samplers"].numbers["worst_within"] == 1
    assert "(uniform: 1 of 1)" in out["samplers"].text
