"""The summary table: per (scene, envmap), the headline numbers of a sweep."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np


def _median(values):
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.median(v)) if v else None


def _unshadowed(r) -> bool:
    return r.get("transport", "unshadowed") == "unshadowed"


def summary_table(rows: list[dict], groups: dict) -> tuple[list[str], list[list]]:
    """(header, rows) of the summary: noise floor, quadrature error per degree, MC at max N (unshadowed SH)."""
    rows = [r for r in rows if _unshadowed(r)]
    degrees = sorted({r["degree"] for r in rows})
    shown = [d for d in degrees if d in (0, 1, 2, 4, 8)] or degrees
    samplers = list(dict.fromkeys(r["sampler"] for r in rows if r["method"] == "mc"))
    n_max = max((r["n_samples"] for r in rows if r["method"] == "mc"), default=None)
    l_max = max(degrees)
    header = ["scene", "envmap", "GT noise floor"] + [f"quadrature L={d}" for d in shown]
    header += [f"{s} N={n_max} L={l_max} (median)" for s in samplers]
    by_group = defaultdict(list)
    for r in rows:
        by_group[(r["scene"], r["envmap"])].append(r)
    table = []
    for (scene, envmap), rs in by_group.items():
        floor = groups.get(f"{scene} / {envmap}", {}).get("gt_noise_rel_rmse")
        line = [scene, envmap, floor]
        for d in shown:
            q = [r["rel_rmse_debiased"] for r in rs if r["method"] == "quadrature" and r["window"] == "none" and r["degree"] == d]
            line.append(q[0] if q else None)
        for s in samplers:
            line.append(_median(r["rel_rmse_debiased"] for r in rs if r["method"] == "mc" and r["sampler"] == s
                                and r["n_samples"] == n_max and r["degree"] == l_max and r["window"] == "none"))
        table.append(line)
    return header, table


def transport_table(rows: list[dict]) -> tuple[list[str], list[list]]:
    """(header, rows): per PRT group, transport and judging GT, the quadrature error per degree.

    Empty when the sweep has no PRT points. A transport's own GT first; in
    groups with interreflection, unshadowed and shadowed also against the
    interreflected GT (``interreflected_gt_rel_rmse_debiased``). Columns:
    scene, envmap, transport, the GT's max_depth, its noise floor, the PRT
    noise at the highest degree, then ``rel_rmse_debiased`` per shown degree.
    """
    q = [r for r in rows if r["method"] == "quadrature" and r["window"] == "none"]
    groups = list(dict.fromkeys((r["scene"], r["envmap"]) for r in q if not _unshadowed(r)))
    if not groups:
        return [], []
    degrees = sorted({r["degree"] for r in q})
    shown = [d for d in degrees if d in (0, 1, 2, 4, 6, 8)] or degrees
    header = ["scene", "envmap", "transport", "GT max_depth", "GT noise floor", f"PRT noise L={max(degrees)}"]
    header += [f"L={d}" for d in shown]
    table = []
    for scene, envmap in groups:
        mine = [r for r in q if r["scene"] == scene and r["envmap"] == envmap]
        inter = [r for r in mine if r.get("transport") == "interreflected"]
        for transport in ("unshadowed", "shadowed", "interreflected"):
            rs = {r["degree"]: r for r in mine if r.get("transport", "unshadowed") == transport}
            if not rs:
                continue
            top = rs.get(max(degrees), next(iter(rs.values())))
            line = [scene, envmap, transport, str(top.get("gt_max_depth")), top.get("gt_noise_rel_rmse"),
                    top.get("transfer_noise_rel_rmse")]
            line += [rs[d]["rel_rmse_debiased"] if d in rs else None for d in shown]
            table.append(line)
        if inter:  # the cross-judgement: the models without interreflection against the interreflected GT
            depth, floor = inter[0].get("gt_max_depth"), inter[0].get("gt_noise_rel_rmse")
            for transport in ("unshadowed", "shadowed"):
                rs = {r["degree"]: r for r in mine if r.get("transport", "unshadowed") == transport}
                if rs and depth != next(iter(rs.values())).get("gt_max_depth"):
                    top = rs.get(max(degrees), next(iter(rs.values())))
                    line = [scene, envmap, transport, str(depth), floor, top.get("transfer_noise_rel_rmse")]
                    line += [rs[d].get("interreflected_gt_rel_rmse_debiased") if d in rs else None for d in shown]
                    table.append(line)
    return header, table


def format_cell(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{100 * value:.2f} %"
    return str(value)


def markdown(rows: list[dict], groups: dict, title: str, provenance: dict, failures=()) -> str:
    header, table = summary_table(rows, groups)
    lines = [f"# shbench sweep `{title}`", "",
             "Relative RMS error of the SH-shaded image against the Mitsuba ground truth, "
             "noise-debiased (`rel_rmse_debiased`), over covered pixels; GT noise floor = "
             "`gt_noise_rel_rmse`. A value at or below the floor is not resolved by the GT.", "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for line in table:
        lines.append("| " + " | ".join(format_cell(v) for v in line) + " |")
    header, table = transport_table(rows)
    if table:
        lines += ["", "## Shadowed and interreflected PRT", "",
                  "Quadrature coefficients, no window; each transport judged against the ground truth of its "
                  "`max_depth` (2: direct light with shadows, -1: unlimited interreflection).", "",
                  "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for line in table:
            lines.append("| " + " | ".join(format_cell(v) for v in line) + " |")
    if failures:
        lines += ["", f"**{len(failures)} group(s) failed** (no rows; see results.json):", ""]
        lines += [f"- {f['scene']} / {f['envmap']}: {f['error']}" for f in failures]
    p = provenance
    lines += ["", f"{len(rows)} points; shbench {p.get('harness_version')} ({(p.get('git_commit') or 'no git')[:10]}), "
              f"mitsuba {p.get('mitsuba')}, drjit {p.get('drjit')}, variant {p.get('variant')}.", ""]
    return "\n".join(lines)
