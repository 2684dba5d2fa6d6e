"""summary.md and report.html of a score run, from one list of sections.

Both open with the protocol stated in full, then the per-sphere table of the
set (mean, median, 95 % bootstrap interval of the mean), the diagnosis
warnings, the SH-only findings (error per band, the irradiance error from
l <= 2, odd bands l >= 3 that a Lambertian object cannot see), the Mitsuba
z-test of the references on the validated truths, the references' own
accuracy, and any file that could not be read. An error at or below the
references' resolution is written as a bound (``< 1.2e-07``), never as 0.
report.html is one self-contained file (inline CSS, no script, no external
resource), readable from ``file:``.
"""

from __future__ import annotations

import html
import math
from collections import Counter

import numpy as np

from .metrics import METRICS, format_metric

LABELS = {"rmse": "RMSE", "rel_rmse": "relative RMSE", "si_rmse": "si-RMSE", "angular_error": "angular error",
          "psnr": "PSNR"}
MAX_LISTED = 20
ODD_BAND_WARNING = 0.1  # odd bands l >= 3 wrong by more than this (relative to their truth) are flagged


def _floors(rows) -> dict:
    """Per metric, the largest resolution of the rows (the bound below which a value is not resolved)."""
    if not rows:
        return {m: 0.0 for m in METRICS}
    acc = np.array([r["reference_accuracy"] for r in rows], float)
    rms = np.array([r["truth_rms"] for r in rows], float)
    peak = np.array([r["truth_peak"] for r in rows], float)
    floor_rmse = acc * rms
    with np.errstate(divide="ignore"):
        psnr_cap = np.where(floor_rmse > 0, 20 * np.log10(np.where(floor_rmse > 0, peak / floor_rmse, 1.0)), np.inf)
    return {"rmse": float(floor_rmse.max()), "si_rmse": float(floor_rmse.max()), "rel_rmse": float(acc.max()),
            "angular_error": float(np.degrees(acc.max())), "psnr": float(psnr_cap.min())}


def _cell(value, metric, floor) -> str:
    return format_metric(value, metric, floor=floor)


def sections(result) -> list:
    """[(kind, ...)]: ("h1"|"h2"|"p"|"pre", text) and ("table", header, rows)."""
    out = [("h1", f"Lighting scores: protocol {result.protocol.name}")]
    out.append(("pre", result.protocol.describe()))
    n_pred = len({(r["truth"], r["prediction"]) for r in result.rows})
    out.append(("p", f"{n_pred} predictions of {len(result.truths)} ground truths, "
                     f"{len(result.protocol.spheres)} spheres each; scored in {result.seconds:.1f} s "
                     f"({result.executor.get('executor', 'local')} executor)."))
    summary = result.summary()
    for s in result.protocol.spheres:
        rows = [r for r in result.rows if r["sphere"] == s.name]
        floors = _floors(rows)
        table = []
        for m in METRICS:
            v = summary[s.name][m]
            interval = ("n/a" if v.low is None else
                        f"[{_cell(v.low, m, floors[m])}, {_cell(v.high, m, floors[m])}]")
            table.append([LABELS[m], _cell(v.mean, m, floors[m]), _cell(v.median, m, floors[m]), interval])
        out.append(("h2", f"Sphere `{s.name}` ({s.label}; {s.text()})"))
        out.append(("table", ["metric", "mean", "median", "95 % interval of the mean"], table))
    out.append(("h2", "Per prediction"))
    listed = sorted({(r["truth"], r["prediction"]) for r in result.rows})[:MAX_LISTED * 5]
    by_key = {(r["truth"], r["prediction"], r["sphere"]): r for r in result.rows}
    table = []
    for truth, prediction in listed:
        cells = [prediction, truth]
        for s in result.protocol.spheres:
            r = by_key.get((truth, prediction, s.name))
            if r is None:
                cells += ["n/a"] * 3
                continue
            f = _floors([r])
            cells += [_cell(r[m], m, f[m]) for m in ("rel_rmse", "si_rmse", "angular_error")]
        table.append(cells)
    out.append(("table", ["prediction", "truth"] + [f"{s.name} {LABELS[m]}" for s in result.protocol.spheres
                                                    for m in ("rel_rmse", "si_rmse", "angular_error")], table))
    if len(listed) < len({(r["truth"], r["prediction"]) for r in result.rows}):
        out.append(("p", "... results.csv lists every prediction."))
    if result.diagnoses:
        out.append(("h2", "Diagnosis (SH predictions)"))
        counts = Counter(d["hypothesis"] for d in result.diagnoses)
        out.append(("p", f"{len(result.diagnoses)} of {result.sh_predictions} SH predictions diagnosed"
                         + (" (an evenly spread sample)" if len(result.diagnoses) < result.sh_predictions else "")
                         + " by harness.scoring.diagnosis.diagnose_prediction (the truth's exact projection and map)."))
        out.append(("p", "Hypotheses named (a warning, never a change to the score): "
                         + ", ".join(f"{k}: {v}" for k, v in counts.most_common()) + "."))
        warned = [d for d in result.diagnoses if d.get("warning")]
        if warned:
            out.append(("table", ["prediction", "warning"],
                        [[d["prediction"], d["warning"]] for d in warned[:MAX_LISTED]]))
            if len(warned) > MAX_LISTED:
                out.append(("p", f"... and {len(warned) - MAX_LISTED} more (score.json lists them all)."))
    sh_rows = [r for r in result.rows if r["kind"] == "sh" and r["sphere"] == result.protocol.spheres[0].name]
    if sh_rows:
        out.append(("h2", "SH predictions: what a Lambertian object can reveal"))
        irr = [r["irradiance_l2_rel_rmse"] for r in sh_rows]
        out.append(("p", "Irradiance error from bands l ≤ 2 alone (the diffuse sphere's relative RMSE, prediction "
                         "against the truth's exact projection, both truncated to l ≤ 2): mean "
                         f"{format_metric(float(np.nanmean(irr)), 'rel_rmse', floor=1.2e-7)}, median "
                         f"{format_metric(float(np.nanmedian(irr)), 'rel_rmse', floor=1.2e-7)}."))
        by_band = {}
        for b in result.bands:
            by_band.setdefault(b["l"], []).append(b["rel_error"])
        out.append(("table", ["band l", "mean relative error", "median", "visible to a Lambertian object"],
                    [[str(l), format_metric(float(np.nanmean(v)), "rel_rmse"),
                      format_metric(float(np.nanmedian(v)), "rel_rmse"),
                      "yes" if (l <= 2 or l % 2 == 0) else "no (Â_l = 0)"] for l, v in sorted(by_band.items())]))

        odd = [r for r in sh_rows if r["odd_high_rel_error"] is not None
               and math.isfinite(r["odd_high_rel_error"]) and r["odd_high_rel_error"] > ODD_BAND_WARNING]
        if odd:
            worst = max(odd, key=lambda r: r["odd_high_rel_error"])
            out.append(("p", f"{len(odd)} prediction(s) have their odd bands l ≥ 3 wrong by more than "
                             f"{100 * ODD_BAND_WARNING:g} % (worst: {worst['prediction']}, "
                             f"{100 * worst['odd_high_rel_error']:.3g} %). Those bands are invisible to a "
                             "Lambertian object (Â_l = 0 for odd l ≥ 3): the diffuse sphere's error cannot show "
                             "them, the glossy and mirror spheres do."))
    checked = [t for t in result.truths if t.get("validation")]
    if checked:
        out.append(("h2", "Mitsuba validates the references (z-test)"))
        out.append(("p", "Each sphere's noise-free reference against Mitsuba's path tracing of the same scene; z is "
                         "the debiased z of the squared difference against Mitsuba's noise (|z| < 3: they agree "
                         "within it)."))
        table = []
        for t in checked:
            for name, v in t["validation"].items():
                table.append([t["truth"], name, f"{v['z']:+.2f}", format_metric(v["rel_rmse"], "rel_rmse"),
                              format_metric(v["noise_rel_rmse"], "rel_rmse"),
                              format_metric(v["reference_accuracy"], "rel_rmse"),
                              f"{v['spp']} × {v['passes']}", str(v["pixels"])])
        out.append(("table", ["truth", "sphere", "z", "rel. difference", "Mitsuba noise", "reference accuracy",
                              "spp × passes", "pixels"], table))
        crossed = [(t["truth"], name, v) for t in checked for name, v in t["validation"].items()
                   if "transfer_rel_diff" in v]
        if crossed:
            out.append(("p", "Where the truth's image came from a texel transfer (one matrix product for every map "
                             "of its size), the per-map reference that Mitsuba judged above against it:"))
            out.append(("table", ["truth", "sphere", "rel. difference", "transfer accuracy", "reference accuracy"],
                        [[truth, name, format_metric(v["transfer_rel_diff"], "rel_rmse"),
                          format_metric(v["transfer_accuracy"], "rel_rmse"),
                          format_metric(v["per_map_reference_accuracy"], "rel_rmse")] for truth, name, v in crossed]))
    out.append(("h2", "References"))
    table = []
    for t in result.truths:
        for name, v in t["spheres"].items():
            table.append([t["truth"], name, v["method"], format_metric(v["accuracy"], "rel_rmse"),
                          "yes" if v["cache_hit"] else "no"])
    out.append(("table", ["truth", "sphere", "method", "stated accuracy (relative RMS)", "cached"], table))
    counts = Counter()
    for t in result.truths:
        for name, by_method in t.get("prediction_methods", {}).items():
            for method, n in by_method.items():
                counts[(name, method)] += n
    if counts:
        out.append(("p", "The predictions' images, by how they were made:"))
        out.append(("table", ["sphere", "method", "predictions"],
                    [[name, method, str(n)] for (name, method), n in sorted(counts.items())]))
    problems = ([f"unreadable: {e}" for e in result.errors] + [f"failed: {f}" for f in result.failures]
                + [f"matches no truth: {u}" for u in result.unmatched])
    if problems:
        out.append(("h2", "Not scored"))
        out.append(("table", ["file", ], [[p] for p in problems[:MAX_LISTED * 5]]))
    return out


def summary_markdown(result) -> str:
    lines = []
    for item in sections(result):
        kind = item[0]
        if kind == "h1":
            lines += [f"# {item[1]}", ""]
        elif kind == "h2":
            lines += [f"## {item[1]}", ""]
        elif kind == "p":
            lines += [item[1], ""]
        elif kind == "pre":
            lines += [item[1], ""]
        elif kind == "table":
            header, rows = item[1], item[2]
            lines.append("| " + " | ".join(header) + " |")
            lines.append("|" + "|".join("---" for _ in header) + "|")
            for row in rows:
                lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |")
            lines.append("")
    return "\n".join(lines)


_CSS = ("body{font-family:system-ui,sans-serif;max-width:70em;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:0.25em 0.6em;"
        "text-align:left}th{background:#f3f3f3}.protocol{background:#f8f8f0;border:1px solid #ddc;padding:0.8em;"
        "white-space:pre-wrap}code{background:#f3f3f3}")


def _inline(text: str) -> str:
    """Escape, then `code` spans."""
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def report_html(result) -> str:
    body = []
    for item in sections(result):
        kind = item[0]
        if kind in ("h1", "h2"):
            body.append(f"<{kind}>{_inline(item[1])}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{_inline(item[1])}</p>")
        elif kind == "pre":
            body.append(f'<div class="protocol">{_inline(item[1])}</div>')
        elif kind == "table":
            head = "".join(f"<th>{_inline(h)}</th>" for h in item[1])
            rows = "".join("<tr>" + "".join(f"<td>{_inline(str(c))}</td>" for c in row) + "</tr>" for row in item[2])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
    title = html.escape(f"shbench score: {result.protocol.name}")
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>"
            f"<style>{_CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")
