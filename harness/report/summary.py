"""The summary table: per (scene, envmap), the headline numbers of a sweep."""

from __future__ import annotations

from collections import defaultdict

from ..metrics import VALIDATION_ALPHA, sidak_z
from .cells import ErrorCell, _plain, error_cell, format_cell, mc_median_cell  # noqa: F401  (re-exported)


def reference_label(group: dict) -> str:
    """What judged a group's unshadowed points: ``exact`` or ``mitsuba <spp> spp``."""
    ref = group.get("reference") or {}
    if ref.get("used"):
        return "exact"
    spp = (group.get("progressive") or {}).get("spp") or group.get("spp")
    return f"mitsuba {spp} spp" if spp else "mitsuba"


def _unshadowed(r) -> bool:
    return r.get("transport", "unshadowed") == "unshadowed"


def summary_table(rows, groups: dict) -> tuple[list[str], list[list]]:
    """(header, rows) of the summary: noise floor, quadrature error per degree, MC at max N (unshadowed SH).

    ``rows``: a list of row dicts or a :class:`harness.report.data.ReportData` (MC points aggregated).
    """
    from .data import as_report_data

    data = as_report_data(rows)
    rows = [r for r in data.rows if _unshadowed(r)]
    mc_keys = [k for k in data.mc.keys() if k[4] == "unshadowed"]
    degrees = sorted({r["degree"] for r in rows if r["degree"] is not None} | {k[5] for k in mc_keys})
    shown = [d for d in degrees if d in (0, 1, 2, 4, 8, 12, 16)] or degrees
    samplers = list(dict.fromkeys(k[2] for k in mc_keys))
    n_max = max((k[6] for k in mc_keys), default=None)
    l_max = max(degrees, default=None)  # None: no point at all (every group of the sweep failed)
    header = ["scene", "envmap", "reference", "GT noise floor"] + [f"quadrature L={d}" for d in shown]
    header += [f"{s} N={n_max} L={l_max} (median)" for s in samplers]
    by_group = {g: [] for g in data.groups}
    for r in rows:
        by_group.setdefault((r["scene"], r["envmap"]), []).append(r)
    table = []
    for (scene, envmap), rs in by_group.items():
        info = groups.get(f"{scene} / {envmap}", {})
        floor = info.get("gt_noise_rel_rmse")
        line = [scene, envmap, reference_label(info), None if floor is None else ErrorCell(floor)]
        for d in shown:
            q = [r for r in rs if r["method"] == "quadrature" and r["window"] == "none" and r["degree"] == d]
            line.append(error_cell(q[0]) if q else None)
        for s in samplers:
            line.append(mc_median_cell(data.mc.get((scene, envmap, s, "none", "unshadowed", l_max, n_max))))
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
    shown = [d for d in degrees if d in (0, 1, 2, 4, 6, 8, 12, 16)] or degrees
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
            line = [scene, envmap, transport, str(top.get("gt_max_depth")), _plain(top.get("gt_noise_rel_rmse")),
                    _plain(top.get("transfer_noise_rel_rmse"))]
            line += [error_cell(rs.get(d)) for d in shown]
            table.append(line)
        if inter:  # the cross-judgement: the models without interreflection against the interreflected GT
            depth, floor = inter[0].get("gt_max_depth"), inter[0].get("gt_noise_rel_rmse")
            for transport in ("unshadowed", "shadowed"):
                rs = {r["degree"]: r for r in mine if r.get("transport", "unshadowed") == transport}
                if rs and depth != next(iter(rs.values())).get("gt_max_depth"):
                    top = rs.get(max(degrees), next(iter(rs.values())))
                    line = [scene, envmap, transport, str(depth), _plain(floor), _plain(top.get("transfer_noise_rel_rmse"))]
                    line += [error_cell(rs.get(d), "interreflected_gt_rel_rmse_debiased") for d in shown]
                    table.append(line)
    return header, table


def unresolved_counts(rows: list[dict]) -> dict:
    """Unresolved points: ``{"total", "points", "quadrature", "per_method": {method: n}}`` (results.json)."""
    per_method = defaultdict(int)
    total = 0
    for r in rows:
        if r.get("resolved", True) is False:
            per_method[r["method"]] += 1
            total += 1
    return {"total": total, "points": len(rows), "quadrature": per_method.get("quadrature", 0),
            "per_method": dict(per_method)}


def reference_table(groups: dict) -> tuple[list[str], list[list]]:
    """(header, rows): per group, what judged it, the Mitsuba GT's spp and floor, and the reference check.

    ``z vs Mitsuba`` is the debiased z of the exact reference against the
    Mitsuba GT, ``agrees`` whether |z| is within the two-sided Sidak limit at
    family-wise rate :data:`~harness.metrics.VALIDATION_ALPHA` over the
    sweep's exact groups (Mitsuba agrees with the reference); ``budget out``
    says the progressive GT stopped at ``max_spp`` before its target floor.
    """
    header = ["group", "reference", "reference accuracy", "z vs Mitsuba", "agrees", "Mitsuba GT spp",
              "GT noise floor", "target floor", "budget out"]
    n_exact = sum(1 for g in groups.values() if (g.get("reference") or {}).get("used"))
    z_limit = sidak_z(VALIDATION_ALPHA, n_exact)
    table = []
    for label, g in groups.items():
        ref = g.get("reference") or {}
        prog = g.get("progressive") or {}
        floor = prog.get("floor", ref.get("mitsuba_noise_rel_rmse", g.get("gt_noise_rel_rmse")))
        z = ref.get("z_vs_mitsuba")
        table.append([label, "exact" if ref.get("used") else "mitsuba",
                      _plain(ref.get("accuracy")) if ref.get("used") else None,
                      None if z is None else f"{z:+.2f}",
                      None if z is None else (f"yes (|z| ≤ {z_limit:.2f})" if abs(z) <= z_limit else
                                              f"NO (|z| > {z_limit:.2f})"),
                      str(prog.get("spp", g.get("spp", "–"))), _plain(floor),
                      _plain(prog.get("target")), ("yes" if prog.get("budget_exhausted") else "no") if prog else "–"])
    return header, table


def markdown(rows, groups: dict, title: str, provenance: dict, failures=()) -> str:
    """summary.md; ``rows``: row dicts or a :class:`harness.report.data.ReportData`."""
    from .data import as_report_data

    data = as_report_data(rows)
    rows = data.rows  # the rows of the other methods (quadrature, representations); MC points aggregated
    header, table = summary_table(data, groups)
    lines = [f"# shbench sweep `{title}`", "",
             "Relative RMS error of the SH-shaded image against its reference, over covered pixels: the "
             "exact unshadowed-irradiance reference on convex scenes (`reference` = exact; the floor column is "
             "then its own accuracy), else the Mitsuba ground truth, noise-debiased (`rel_rmse_debiased`; "
             "GT noise floor = `gt_noise_rel_rmse`). `< x %` marks a point whose error is not resolved "
             "(debiased z < 3): x is its one-sided 95 % upper bound.", "",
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
    header, table = reference_table(groups)
    if table:
        lines += ["", "## References and ground truths", "",
                  "Exact reference: deterministic unshadowed irradiance of a convex scene (no noise; its accuracy "
                  "stated), validated against the Mitsuba GT by a z-test. Mitsuba GT: rendered progressively until "
                  "its noise floor is at most the target (1/3 of the smallest quadrature error to resolve, or "
                  "`ground_truth.target_noise`), up to `ground_truth.max_spp`.", "",
                  "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for line in table:
            lines.append("| " + " | ".join(format_cell(v) for v in line) + " |")
    from .glossy import markdown as glossy_markdown

    lines += glossy_markdown(data, groups)
    if failures:
        lines += ["", f"**{len(failures)} group(s) failed** (no rows; see results.json):", ""]
        lines += [f"- {f['scene']} / {f['envmap']}: {f['error']}" for f in failures]
    counts = data.unresolved
    lines += ["", f"{counts['total']} of {data.n_points} points unresolved ({counts['quadrature']} quadrature)."]
    p = provenance
    lines += ["", f"{data.n_points} points; shbench {p.get('harness_version')} ({(p.get('git_commit') or 'no git')[:10]}), "
              f"mitsuba {p.get('mitsuba')}, drjit {p.get('drjit')}, variant {p.get('variant')}.", ""]
    return "\n".join(lines)
