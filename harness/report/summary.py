"""The summary table: per (scene, envmap), the headline numbers of a sweep."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np


def _median(values):
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.median(v)) if v else None


def summary_table(rows: list[dict], groups: dict) -> tuple[list[str], list[list]]:
    """(header, rows) of the summary: noise floor, quadrature error per degree, MC at max N."""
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


def format_cell(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{100 * value:.2f} %"
    return str(value)


def markdown(rows: list[dict], groups: dict, title: str, provenance: dict) -> str:
    header, table = summary_table(rows, groups)
    lines = [f"# shbench sweep `{title}`", "",
             "Relative RMS error of the SH-shaded image against the Mitsuba ground truth, "
             "noise-debiased (`rel_rmse_debiased`), over covered pixels; GT noise floor = "
             "`gt_noise_rel_rmse`. A value at or below the floor is not resolved by the GT.", "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for line in table:
        lines.append("| " + " | ".join(format_cell(v) for v in line) + " |")
    p = provenance
    lines += ["", f"{len(rows)} points; shbench {p.get('harness_version')} ({(p.get('git_commit') or 'no git')[:10]}), "
              f"mitsuba {p.get('mitsuba')}, drjit {p.get('drjit')}, variant {p.get('variant')}.", ""]
    return "\n".join(lines)
