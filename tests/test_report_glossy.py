"""The report's glossy section (harness.report.glossy) on small hand-made results tables with known answers.

Every expected number below is written into the table by hand (the comment says which rows give it);
the tables, the headline "degree needed" cells and the findings sentence are asserted to state exactly
those numbers, formatted as the report formats errors.
"""

from __future__ import annotations

import re

import pytest

from harness.report.findings import findings
from harness.report.glossy import (DegreeNeeded, best_zonal_method, decomposition_table, degree_needed,
                                   degrees_needed_table, glossy_finding, markdown, material_alpha, materials,
                                   reference_z_table, section)
from harness.report.cells import ErrorCell, format_cell

DEGREES = (0, 1, 2, 4, 8)
# errors against the reference: material -> envmap -> glossy method -> {degree: error}
EXACT_A = {0: 0.60, 1: 0.30, 2: 0.12, 4: 0.04, 8: 0.008}  # within 10 % from 4 (2 swept, 3 not: "3-4"), 5 % from 4
EXACT_B = {0: 0.50, 1: 0.20, 2: 0.09, 4: 0.03, 8: 0.012}  # 10 % from 2, 5 % from 4 ("3-4"), 1 % never: "> 8"
ZONAL_A = {0: 0.60, 1: 0.31, 2: 0.15, 4: 0.11, 8: 0.10}  # the zonal floor: 10 % only at 8 ("5-8")
FROST_A = {0: 0.60, 1: 0.30, 2: 0.13, 4: 0.09, 8: 0.085}  # better at 8 (0.085 < 0.10): the best zonal method
ZONAL_B = {0: 0.50, 1: 0.21, 2: 0.12, 4: 0.10, 8: 0.099}
FROST_B = {0: 0.50, 1: 0.20, 2: 0.10, 4: 0.08, 8: 0.07}  # median at 8 over a, b: frostbite 0.0775 < zonal 0.0995
SPLIT = {"a": 0.25, "b": 0.125}
EXCESS = {0: 0.0, 1: 0.01, 2: 0.05, 4: 0.07, 8: 0.08}  # rel_rmse_vs_sh_exact of every zonal row


def _row(material, envmap, method, degree, error, *, resolved=True, upper=None, excess=None):
    return {"scene": "sphere", "envmap": envmap, "method": "quadrature", "window": "none", "transport": "unshadowed",
            "degree": degree, "material": material, "glossy_method": method, "reference": "exact", "resolved": resolved,
            "rel_rmse_debiased": error if resolved else 0.0, "rel_rmse_upper": upper if upper is not None else error,
            "rel_rmse_vs_sh_exact": excess}


def _curve(material, envmap, method, curve, excess=None):
    return [_row(material, envmap, method, d, e, excess=None if excess is None else excess[d]) for d, e in curve.items()]


def _table():
    rows = []
    for env, exact, zonal, frost in (("a", EXACT_A, ZONAL_A, FROST_A), ("b", EXACT_B, ZONAL_B, FROST_B)):
        rows += _curve("ggx:0.3", env, "sh-exact-brdf", exact)
        rows += _curve("ggx:0.3", env, "zonal", zonal, EXCESS)
        rows += _curve("ggx:0.3", env, "zonal-frostbite", frost, EXCESS)
        rows.append(_row("ggx:0.3", env, "split-sum", None, SPLIT[env]))
    # the mirror: split-sum is the reference's own lookup: unresolved, bound 1e-5 (must never read "0.00 %")
    rows += _curve("mirror", "a", "sh-exact-brdf", {d: 0.9 for d in DEGREES})
    rows += _curve("mirror", "a", "zonal", {d: 0.9 for d in DEGREES}, {d: 1e-9 * d for d in DEGREES})
    rows.append(_row("mirror", "a", "split-sum", None, 1e-5, resolved=False))
    return rows


def test_material_alpha_and_order():
    assert material_alpha("ggx:0.3") == 0.3 and material_alpha("mirror") == 0.0
    assert material_alpha("plastic:0.2") is None and material_alpha("diffuse") is None
    assert materials(_table() + [_row("plastic:0.2", "a", "sh-exact-brdf", 2, 0.5)]) == \
        ["mirror", "ggx:0.3", "plastic:0.2"]


@pytest.mark.parametrize("curve, threshold, text", [
    ({0: 0.6, 1: 0.3, 2: 0.12, 4: 0.04, 8: 0.008}, 0.05, "3–4"),  # degree 3 not swept: a range
    ({0: 0.6, 1: 0.3, 2: 0.12, 3: 0.07, 4: 0.04}, 0.05, "4"),
    ({0: 0.6, 1: 0.3, 2: 0.12, 4: 0.04, 8: 0.008}, 0.001, "> 8"),  # not reached: the largest swept degree
    ({0: 0.6, 1: 0.04, 2: 0.06, 3: 0.04}, 0.05, "3"),  # within at 1, out again at 2: from 3 on
    ({2: 0.04, 3: 0.03}, 0.05, "≤ 2"),  # within at the smallest swept degree, which is not 0
    ({0: 0.01}, 0.05, "0"),
])
def test_degree_needed(curve, threshold, text):
    assert str(degree_needed({d: ErrorCell(e) for d, e in curve.items()}, threshold)) == text


def test_degree_needed_counts_an_unresolved_point_at_its_bound():
    # degree 4 unresolved with bound 0.06: it may be within 5 % or not, so the degree needed is at most 8
    cells = {2: ErrorCell(0.2), 4: ErrorCell(0.0, 0.06, False), 8: ErrorCell(0.01)}
    assert degree_needed(cells, 0.05) == DegreeNeeded(8, 4, 8, undecided=4)
    assert str(degree_needed(cells, 0.05)) == "≤ 8"
    # ... a bound under the threshold is within
    assert degree_needed(cells, 0.07) == DegreeNeeded(4, 2, 8)
    # ... and an unresolved top degree above it decides nothing: not "> 8"
    top = {2: ErrorCell(0.2), 8: ErrorCell(0.0, 0.018, False)}
    assert str(degree_needed(top, 0.01)) == "unresolved at 8"
    assert degree_needed({}, 0.05) is None


def test_every_map_takes_the_largest_degree_and_a_shown_miss_first():
    from harness.report.glossy import _worst

    exact, at_most = DegreeNeeded(8, 7, 16), DegreeNeeded(8, 7, 16, undecided=7)
    assert _worst([at_most, exact]) is exact and _worst([DegreeNeeded(4, 3, 16), at_most]) is at_most
    miss, open_ = DegreeNeeded(None, None, 16), DegreeNeeded(None, None, 16, undecided=16)
    assert _worst([exact, open_, miss]) is miss and _worst([exact, open_]) is open_


def test_best_zonal_method_is_the_smallest_median_at_the_top_degree():
    # at degree 8: zonal 0.10 (a), 0.099 (b) -> 0.0995; frostbite 0.085, 0.07 -> 0.0775
    assert best_zonal_method(_table(), "ggx:0.3") == "zonal-frostbite"
    assert best_zonal_method(_table(), "mirror") == "zonal"


def test_degrees_needed_table_states_the_known_degrees():
    header, table = degrees_needed_table(_table())
    assert header == ["material", "scene", "envmap", "sh-exact-brdf 1 %", "sh-exact-brdf 5 %", "sh-exact-brdf 10 %",
                      "best zonal", "zonal 1 %", "zonal 5 %", "zonal 10 %", "split-sum error"]
    text = {(line[0], line[2]): [format_cell(v) for v in line[3:]] for line in table}
    # a: sh-exact 1 % at 8 (0.008), 5 % and 10 % from 4 (0.04); frostbite 10 % from 4 (0.09): "3-4"
    assert text[("ggx:0.3", "a")] == ["5–8", "3–4", "3–4", "zonal-frostbite", "> 8", "> 8", "3–4", "25.0 %"]
    # b: 1 % never (0.012 at 8); 5 % from 4; 10 % from 2 (0.09); frostbite 10 % from 2 (0.10 <= 0.10)
    assert text[("ggx:0.3", "b")] == ["> 8", "3–4", "2", "zonal-frostbite", "> 8", "> 8", "2", "12.5 %"]
    # every map: the larger degree, "> 8" where one map never gets there; split-sum over both maps
    assert text[("ggx:0.3", "every map")] == ["> 8", "3–4", "3–4", "zonal-frostbite", "> 8", "> 8", "3–4",
                                              "12.5–25.0 %"]
    # the mirror (one map: no "every map" row); its unresolved split-sum is a bound, never 0.00 %
    assert text[("mirror", "a")] == ["> 8", "> 8", "> 8", "zonal", "> 8", "> 8", "> 8", "< 0.0010 %"]
    assert ("mirror", "every map") not in text


def test_decomposition_table_states_the_three_parts():
    header, table = decomposition_table(_table())
    assert header == ["material", "scene", "envmap", "(a) split-sum vs ref", "(b) trunc. L2", "(b) trunc. L4",
                      "(b) trunc. L8", "best zonal", "(c) zonal vs exact L2", "(c) zonal vs exact L4",
                      "(c) zonal vs exact L8", "zonal vs ref L8"]  # degree 16 not swept: no column
    a = next(line for line in table if line[:3] == ["ggx:0.3", "sphere", "a"])
    assert [format_cell(v) for v in a[3:]] == ["25.0 %", "12.0 %", "4.00 %", "0.80 %", "zonal-frostbite",
                                               "5.00 %", "7.00 %", "8.00 %", "8.50 %"]
    mirror = next(line for line in table if line[0] == "mirror")
    cells = [format_cell(v) for v in mirror[3:]]
    assert cells[0] == "< 0.0010 %" and cells[5:8] == ["2.0e-07 %", "4.0e-07 %", "8.0e-07 %"]


def test_reference_z_table_flags_large_z():
    groups = {"sphere / a": {"reference": {"used": True, "z_vs_mitsuba": 9.0}},  # diffuse: not listed
              "sphere / a / ggx:0.3": {"reference": {"used": True, "convex": "analytic sphere", "accuracy": 0.001,
                                                     "mitsuba_spp": 64, "mitsuba_noise_rel_rmse": 0.05,
                                                     "z_vs_mitsuba": -1.2}},
              "pokeball / a / plastic:0.2": {"reference": {"used": True, "convex": "analytic sphere",
                                                           "z_vs_mitsuba": 18.3}}}
    header, table = reference_z_table(groups)
    assert [line[0] for line in table] == ["sphere / a / ggx:0.3", "pokeball / a / plastic:0.2"]
    assert [line[-2:] for line in table] == [["-1.20", "no"], ["+18.30", "YES"]]
    assert format_cell(table[0][2]) == "0.10 %"


def test_glossy_finding_states_the_known_numbers():
    f = glossy_finding(_table())
    # ggx:0.3 at degree 8: sh-exact 0.008 (a), 0.012 (b); frostbite 0.085, 0.07; split-sum 0.25, 0.125;
    # sh-exact within 5 % on both maps from degree 4 (2 swept, 3 not: "3-4")
    assert f.text == ("Glossy: on a GGX sphere of α = 0.3 (2 maps), degree 8's error is 0.80–1.20 % with the exact "
                      "BRDF (sh-exact-brdf, the truncation error alone) and 7.00–8.50 % with zonal-frostbite; "
                      "split-sum's is 12.5–25.0 %; sh-exact-brdf is within 5 % on every map from degree 3–4.")
    assert f.numbers["exact"]["lo"] == 0.008 and f.numbers["split_sum"]["hi"] == 0.25
    assert f.numbers["exact_5pct_every_map"] == 4 and f.numbers["best_zonal"] == "zonal-frostbite"
    # a sweep whose lobes miss 0.3 uses the nearest; one without any lobe has no sentence
    assert "α = 0.3" in glossy_finding(_table(), alpha=0.9).text
    assert glossy_finding([r for r in _table() if r["material"] == "mirror"]) is None


def test_findings_put_the_glossy_sentence_before_the_resolution_one():
    diffuse = [{"scene": "sphere", "envmap": "a", "method": "quadrature", "window": "none", "transport": "unshadowed",
                "degree": d, "reference": "exact", "resolved": True, "rel_rmse_debiased": e, "rel_rmse_upper": e,
                "material": "diffuse"} for d, e in ((0, 0.2), (2, 0.05))]
    topics = [f.topic for f in findings(diffuse + _table())]
    assert topics == ["degree", "glossy", "resolution"]
    assert "glossy" not in [f.topic for f in findings(diffuse)]


def test_section_and_markdown_never_print_zero_percent(tmp_path):
    page = section(_table_data(), {"groups": {}}, tmp_path)
    assert "<h2>Glossy materials</h2>" in page and "Degree needed for 1 %, 5 %, 10 %" in page
    assert not re.search(r"\b0\.0+ %", page)
    lines = "\n".join(markdown(_table_data(), {}))
    assert "## Glossy materials: degree needed" in lines and "< 0.0010 %" in lines
    assert not re.search(r"\b0\.0+ %", lines)
    assert section(_table_data([]), {"groups": {}}, tmp_path) == "" and markdown(_table_data([]), {}) == []


def _table_data(rows=None):
    from harness.report.data import ReportData

    return ReportData.from_rows(_table() if rows is None else rows)


def test_every_map_range_of_bounds_is_a_bound():
    rows = _table()
    rows += _curve("mirror", "b", "sh-exact-brdf", {d: 0.9 for d in DEGREES})
    rows.append(_row("mirror", "b", "split-sum", None, 3e-5, resolved=False))
    _, table = degrees_needed_table(rows)
    every = next(line for line in table if line[0] == "mirror" and line[2] == "every map")
    assert every[-1] == "< 0.0030 %"  # both bounds: below the larger one
    rows[-1] = _row("mirror", "b", "split-sum", None, 3e-5)
    _, table = degrees_needed_table(rows)
    assert next(line for line in table if line[0] == "mirror" and line[2] == "every map")[-1] == "at most 0.0030 %"


def test_image_grid_links_the_sweep_files_and_uses_a_kept_gt_exr(tmp_path):
    import numpy as np

    from harness.report.images import write_linear_exr
    from harness.report.page import IMAGES_URL

    images = tmp_path / "images"
    images.mkdir()
    from PIL import Image

    for name in ("sphere__a__gt-ggx-0.3.png", "sphere__a__ggx-0.3-zonal__L2.png", "sphere__a__ggx-0.3-split-sum.png"):
        Image.new("RGB", (16, 16)).save(images / name)
    page = section(_table_data(), {"groups": {}}, images)
    assert f'src="{IMAGES_URL}/sphere__a__ggx-0.3-zonal__L2.png"' in page and 'loading="lazy"' in page
    assert "zonal L2: 15.0 %" in page  # the tile's caption: ZONAL_A at degree 2
    assert "canvas" not in page and "exposure-slider" not in page  # no linear GT: no HDR tile
    write_linear_exr(images / "sphere__a__gt-ggx-0.3.exr", np.full((16, 16, 3), 0.5, np.float32), half=False)
    page = section(_table_data(), {"groups": {}}, images)
    assert page.count("<canvas class=\"hdr\"") == 1 and "exposure-slider" in page and "SHBENCH_HDR" in page


def _with_donut():
    """The table plus ggx:0.3 on a non-convex "donut" judged by Mitsuba on two maps (errors 0.5 / 0.4 at 8)."""
    rows = _table()
    for env, top in (("a", 0.5), ("b", 0.4)):
        donut = [dict(r, scene="donut", reference="mitsuba") for r in
                 _curve("ggx:0.3", env, "sh-exact-brdf", {0: 0.9, 2: 0.7, 8: top})]
        rows += donut
    return rows


def test_a_second_scene_gets_its_own_every_map_row_and_stays_out_of_the_finding():
    _, table = degrees_needed_table(_with_donut())
    every = {(line[0], line[1]): line for line in table if line[2] == "every map"}
    assert set(every) == {("ggx:0.3", "sphere"), ("ggx:0.3", "donut")}
    assert format_cell(every[("ggx:0.3", "sphere")][4]) == "3–4"  # the sphere's 5 % as before, not the donut's
    assert format_cell(every[("ggx:0.3", "donut")][4]) == "> 8"
    f = glossy_finding(_with_donut())
    assert f.numbers["scene"] == "sphere" and f.numbers["maps"] == 2 and "0.80–1.20 %" in f.text


def test_figures_draw_one_or_two_scenes():
    from harness.report.glossy import decomposition_figure, error_vs_degree_figure

    for rows in (_table(), _with_donut()):
        for figure in (error_vs_degree_figure, decomposition_figure):
            png = figure(rows)
            assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert error_vs_degree_figure([]) is None and decomposition_figure([]) is None
