"""The report's findings: a few sentences computed from a sweep's results rows.

:func:`findings` reads the rows (dicts, or a :class:`~harness.report.data.ReportData`
whose MC points are aggregated) and returns :class:`Finding` s, each a sentence
and the numbers it states; :func:`findings_html` is the paragraph that opens
``report.html``. Every number of a sentence is one of those numbers, formatted
as the tables format errors (:func:`harness.metrics.format_error`), so the unit
tests assert the sentences' numbers against a synthetic table with known answers.
"""

from __future__ import annotations

import html
import math

from .cells import Finding, _Cell, _cell, _row_cell, _span

FOCUS_DEGREE = 2  # Ramamoorthi & Hanrahan's nine coefficients: the degree engines ship
REFERENCE_SAMPLES = 10_000  # the MC budget the sampler sentence is stated at (10^4: a per-frame probe update)
MC_RATIO = 1.5  # "within 1.5x of quadrature": MC noise adds at most half of the quadrature error again
DOMINANCE = 0.5  # the top-degree error is at least this share of the error at each lower degree >= FOCUS_DEGREE


def _unshadowed(r) -> bool:
    return (r.get("transport") or "unshadowed") == "unshadowed"


def _quadrature(rows, transport="unshadowed") -> list[dict]:
    return [r for r in rows if r["method"] == "quadrature" and r.get("window") == "none"
            and (r.get("transport") or "unshadowed") == transport and r.get("degree") is not None]


def focus_degree(degrees) -> int | None:
    """:data:`FOCUS_DEGREE` if the sweep has it, else the smallest degree above it, else the largest."""
    degrees = sorted(set(degrees))
    if not degrees:
        return None
    above = [d for d in degrees if d >= FOCUS_DEGREE]
    return above[0] if above else degrees[-1]


def _samples_text(n: int) -> str:
    exponent = round(math.log10(n)) if n > 0 else 0
    if 10 ** exponent == n and exponent >= 2:
        return "10" + str(exponent).translate(str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹"))
    return f"{n:,}"


def _names(items) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _maps(n: int) -> str:
    return f"{n} map" + ("" if n == 1 else "s")


# ------------------------------------------------------------------ the sentences
def _degree_finding(q: list[dict], convex: list[str]) -> Finding | None:
    scenes = convex or list(dict.fromkeys(r["scene"] for r in q))
    mine = [r for r in q if r["scene"] in scenes]
    degree = focus_degree(r["degree"] for r in mine)
    if degree is None:
        return None
    top = max(r["degree"] for r in mine)
    at = {d: [_row_cell(r) for r in mine if r["degree"] == d] for d in (degree, top)}
    if not any(at[degree]):
        return None
    focus_text, focus = _span(at[degree])
    envmaps = len({r["envmap"] for r in mine})
    who = (f"the convex model{'s' if len(scenes) > 1 else ''} ({_names(scenes)}; {_maps(envmaps)})" if convex
           else f"{_names(scenes)} ({_maps(envmaps)})")
    text = f"Degree {degree}'s error is {focus_text} on {who}"
    numbers = {"degree": degree, "scenes": scenes, "envmaps": envmaps, **{f"focus_{k}": v for k, v in focus.items()}}
    if top != degree and any(at[top]):
        top_text, top_numbers = _span(at[top])
        text += f", degree {top}'s {top_text}"
        numbers.update({"top_degree": top, **{f"top_{k}": v for k, v in top_numbers.items()}})
    return Finding("degree", text + ".", numbers)


def _mc_cell(points) -> _Cell | None:
    """The median over seeds (resolved when most seeds are; else the median upper bound)."""
    from .cells import mc_median_cell

    c = mc_median_cell(points)
    return None if c is None else _cell(c.value, c.upper, c.resolved)


def _within(mc: _Cell | None, q: _Cell | None, ratio: float):
    """True / False where the numbers decide ``mc <= ratio * q``; None where a bound leaves it open."""
    if mc is None or q is None:
        return None
    if mc.resolved and q.resolved:
        return mc.shown <= ratio * q.shown
    if not mc.resolved and q.resolved and mc.shown <= ratio * q.shown:
        return True  # the error is below its bound, which is already within
    if mc.resolved and not q.resolved and mc.shown > ratio * q.shown:
        return False  # the quadrature error is below its bound: the ratio is larger still
    return None


def _sampler_finding(data, q: list[dict], convex: list[str], samples: int, ratio: float) -> Finding | None:
    keys = [k for k in data.mc.keys() if k[3] == "none" and k[4] == "unshadowed"]
    if not keys:
        return None
    seeds = {}
    for k in keys:
        seeds[k[0]] = seeds.get(k[0], 0) + len(data.mc.get(k)["resolved"])
    scenes = list(seeds)
    scene = max(scenes, key=lambda s: (s in convex, seeds[s], -scenes.index(s)))
    mine = [k for k in keys if k[0] == scene]
    degree = focus_degree(k[5] for k in mine)
    quad = {r["envmap"]: _row_cell(r) for r in q if r["scene"] == scene and r["degree"] == degree}
    counts = sorted({k[6] for k in mine if k[5] == degree})
    if not quad or not counts:
        return None
    n_ref = max([n for n in counts if n <= samples] or counts[:1])
    samplers = list(dict.fromkeys(k[2] for k in mine))

    def verdicts(sampler, n):  # per envmap with an MC number: within (True / False) or undecided (None)
        mc_cells = {env: _mc_cell(data.mc.get((scene, env, sampler, "none", "unshadowed", degree, n))) for env in quad}
        return {env: _within(mc_cells[env], cell, ratio) for env, cell in quad.items() if mc_cells[env] is not None}

    def score(sampler):
        v = verdicts(sampler, n_ref)
        cells = {env: _mc_cell(data.mc.get((scene, env, sampler, "none", "unshadowed", degree, n_ref))) for env in v}
        ratios = [cells[env].shown / quad[env].shown for env in v
                  if cells[env] is not None and quad[env] is not None and quad[env].shown > 0]
        median = sorted(ratios)[len(ratios) // 2] if ratios else math.inf
        return sum(x is True for x in v.values()), -median

    ranked = sorted(samplers, key=score, reverse=True)
    best, worst = ranked[0], ranked[-1]

    def clause(sampler):
        v = verdicts(sampler, n_ref)
        within, open_ = sum(x is True for x in v.values()), sum(x is None for x in v.values())
        extra = f", {open_} undecided: unresolved" if open_ else ""
        return within, len(v), open_, f"{within} of {len(v)}{extra}"

    within, n_maps, undecided, best_text = clause(best)
    text = (f"At degree {degree} on {scene}, {best} sampling with N = {_samples_text(n_ref)} is within "
            f"{ratio:g}× of quadrature on {best_text.replace(' of ' + str(n_maps), ' of ' + _maps(n_maps), 1)}")
    numbers = {"scene": scene, "degree": degree, "n_samples": n_ref, "best": best, "best_within": within,
               "maps": n_maps, "best_undecided": undecided}
    if worst != best:
        w_within, w_maps, w_undecided, worst_text = clause(worst)
        text += f" ({worst}: {worst_text})"
        numbers.update({"worst": worst, "worst_within": w_within, "worst_undecided": w_undecided})
    every = next((n for n in counts if (v := verdicts(best, n)) and all(x is True for x in v.values())
                  and len(v) == len(quad)), None)
    numbers["best_every_map_from"] = every
    if every is not None and every != n_ref:
        text += f"; it is within on every map from N = {_samples_text(every)}"
    elif every is None:
        text += f"; no N up to {_samples_text(counts[-1])} puts it within on every map"
    return Finding("samplers", text + ".", numbers)


def _depth_word(depths) -> str:
    return "shadows" if set(depths) <= {2} else "shadows and interreflection"


def _model_finding(q: list[dict], convex: list[str]) -> Finding | None:
    others = [s for s in dict.fromkeys(r["scene"] for r in q) if s not in convex]
    dominated, falling, numbers = [], [], {}
    for scene in others:
        mine = [r for r in q if r["scene"] == scene]
        degree = focus_degree(r["degree"] for r in mine)
        top = max(r["degree"] for r in mine)
        if degree is None or top <= degree:
            continue
        band = [r for r in mine if degree <= r["degree"] <= top]
        by_env = {}
        for r in band:
            by_env.setdefault(r["envmap"], {})[r["degree"]] = _row_cell(r)
        shares = []
        for cells in by_env.values():
            t = cells.get(top)
            for d, c in cells.items():
                if t is None or c is None or not (t.resolved and c.resolved) or c.shown <= 0:
                    shares.append(None)  # a bound decides nothing
                elif d != top:
                    shares.append(t.shown / c.shown)
        span_text, span = _span(_row_cell(r) for r in band)
        entry = {"degree": degree, "top_degree": top, "envmaps": len(by_env), **span,
                 "min_share": min((s for s in shares if s is not None), default=None)}
        if shares and all(s is not None and s >= DOMINANCE for s in shares):
            entry["dominated"] = True
            dominated.append((scene, span_text, {r.get("gt_max_depth") for r in band}))
        else:
            entry["dominated"] = False
            falling.append((scene, degree, top, _span(_row_cell(r) for r in band if r["degree"] == degree)[0],
                            _span(_row_cell(r) for r in band if r["degree"] == top)[0]))
        numbers[scene] = entry
    if not numbers:
        return None
    parts = []
    if dominated:
        lows = {numbers[s]["degree"] for s, _, _ in dominated}
        tops = {numbers[s]["top_degree"] for s, _, _ in dominated}
        depths = set().union(*(d for _, _, d in dominated)) - {None}
        degrees = (f"at every degree from {lows.pop()} to {tops.pop()}" if len(lows) == 1 and len(tops) == 1
                   else "at every degree from 2 up")
        items = ", ".join(f"{s} {t}" for s, t, _ in dominated)
        subject = (f"{dominated[0][0]}'s error is" if len(dominated) == 1 else
                   f"the error of {_names([s for s, _, _ in dominated])} is")
        parts.append(f"{subject} dominated by {_depth_word(depths)}, which unshadowed SH leaves out: "
                     f"{degrees}, {items}")
    for scene, lo, top, lo_text, top_text in falling:
        parts.append(f"{scene}'s error falls from {lo_text} at degree {lo} to {top_text} at degree {top}")
    text = "; ".join(parts)
    return Finding("model", text[0].upper() + text[1:] + ".", numbers)


def _prt_finding(rows: list[dict]) -> Finding | None:
    shadowed = _quadrature(rows, "shadowed")
    if not shadowed:
        return None
    parts, numbers = [], {}
    for scene in dict.fromkeys(r["scene"] for r in shadowed):
        mine = [r for r in shadowed if r["scene"] == scene]
        top = max(r["degree"] for r in mine)
        depth = next((r.get("gt_max_depth") for r in mine), None)
        plain = [r for r in _quadrature(rows) if r["scene"] == scene and r["degree"] == top
                 and r.get("gt_max_depth") == depth]
        prt = [r for r in mine if r["degree"] == top]
        if not plain:
            continue
        envmaps = sorted({r["envmap"] for r in prt})
        plain_text, plain_n = _span(_row_cell(r) for r in plain if r["envmap"] in envmaps)
        prt_text, prt_n = _span(_row_cell(r) for r in prt)
        numbers[scene] = {"degree": top, "envmaps": envmaps, "unshadowed": plain_n, "shadowed": prt_n}
        parts.append(f"on {scene} ({', '.join(envmaps)}), shadowed PRT brings the degree-{top} error from "
                     f"{plain_text} (unshadowed SH) to {prt_text}, against the same GT")
    if not parts:
        return None
    text = "; ".join(parts)
    return Finding("prt", text[0].upper() + text[1:] + ".", numbers)


def _resolution_finding(data) -> Finding:
    total, points = data.unresolved["total"], data.n_points
    if total == 0:
        text = f"All {points:,} points are resolved (debiased z ≥ 3 against their reference)."
    elif total == points:
        text = (f"None of the {points:,} points is resolved: every error above is a 95 % upper bound "
                "(a finer ground truth would resolve them).")
    else:
        text = (f"{total:,} of {points:,} points are not resolved (debiased z < 3) and enter every number "
                "above as their 95 % upper bound.")
    return Finding("resolution", text, {"unresolved": total, "points": points})


def findings(rows, *, samples: int = REFERENCE_SAMPLES, ratio: float = MC_RATIO) -> list[Finding]:
    """The findings of a sweep, in the order the report states them.

    ``rows``: results rows (dicts as :func:`harness.sweep.results.read_csv` gives them) or a
    :class:`~harness.report.data.ReportData`. A sentence whose axis the sweep lacks is left out
    (no MC points: no sampler sentence; no model judged against the path tracer: no model
    sentence; no PRT: no PRT sentence); the resolution sentence is always there.

    What each claims, and the rules behind it:

    * Every error is the noise-debiased relative RMS error of the unwindowed quadrature point
      (``rel_rmse_debiased``, ``window = none``, unshadowed SH unless said), **counted at its
      one-sided 95 % upper bound** (``rel_rmse_upper``) when unresolved, as the figures draw it.
      A range over points is ``lo–hi %`` when all are resolved and ``at most hi %`` (with the
      number unresolved) otherwise: a bound caps a point from above only.
    * **degree**: the range over the convex models (the scenes whose unshadowed points the sweep
      judged against the exact reference, which it uses on proven-convex scenes only; every scene
      when none was) and every envmap, at the focus degree (:data:`FOCUS_DEGREE` if swept, else
      the next degree above, else the largest) and at the largest degree.
    * **samplers**: on the scene with the most MC points (a convex one first), at the focus
      degree and the largest N <= ``samples``: per envmap with a finite MC number, the median over seeds of the MC error
      (resolved when most seeds are) against ``ratio`` x the quadrature error. A map counts as
      within only where the numbers decide it (a bound on the MC side below the limit does; a
      bound on the quadrature side leaves the point undecided unless MC is already above it).
      It names the sampler with the most maps within (ties: the smaller median ratio), the one
      with the fewest, and the smallest swept N at which the first is within on every map.
    * **model**: per other scene (judged against the path tracer), over the degrees from the
      focus degree to the largest: *dominated by* what unshadowed SH leaves out (shadows with a
      ``max_depth = 2`` GT, shadows and interreflection with a deeper one) when, on every
      envmap, the largest degree's error is at least :data:`DOMINANCE` of the error at every
      degree from the focus one (so more degrees cannot remove most of it; all resolved), with
      the range over those degrees and envmaps; otherwise the range at the focus degree and at
      the largest.
    * **prt**: per scene with shadowed PRT points, at their largest degree: the unshadowed SH
      range against the same GT (same ``gt_max_depth``, same envmaps) and the shadowed one.
    * **glossy**: the material axis, at one GGX lobe (α nearest 0.3) and degree 8:
      :func:`harness.report.glossy.glossy_finding` states its rule.
    * **resolution**: how many points are unresolved (``resolved`` false), of how many.
    """
    from .data import as_report_data
    from .glossy import glossy_finding

    data = as_report_data(rows)
    q = _quadrature(data.rows)
    convex = list(dict.fromkeys(r["scene"] for r in q if r.get("reference") == "exact"))
    out = [_degree_finding(q, convex), _sampler_finding(data, q, convex, samples, ratio),
           _model_finding(q, convex), _prt_finding(data.rows), glossy_finding(data), _resolution_finding(data)]
    return [f for f in out if f is not None]


def findings_html(items: list[Finding]) -> str:
    """The findings as the page's opening paragraph."""
    if not items:
        return ""
    return "<p class='findings'><b>Findings.</b> " + " ".join(html.escape(f.text) for f in items) + "</p>"
