"""The report's glossy-materials section, from the rows of a sweep's material axis.

What it reads: the rows whose ``material`` is not ``diffuse``
(:attr:`harness.report.data.ReportData.material_rows`: ``glossy_method``,
``degree``, ``rel_rmse_debiased`` / ``rel_rmse_upper`` / ``resolved`` against
the group's reference, ``rel_rmse_vs_sh_exact``), results.json's material
groups (``reference.z_vs_mitsuba``) and the image files the sweep names
(:mod:`harness.sweep.glossy`), linked from ``images/``; no sweep code.

What it shows, per material (a GGX lobe of Mitsuba's α; ``mirror`` drawn as
α = 0; other materials, e.g. ``plastic``, in the tables only):

* error vs SH degree, one curve per α, for ``sh-exact-brdf`` and for the best
  zonal method (:func:`best_zonal_method`), split-sum as a level per α;
* the decomposition of the glossy error (:func:`decomposition_table`): the
  n = v = r error (split-sum against the reference), the truncation error
  (``sh-exact-brdf`` against the reference) and what the zonal approximation adds
  (zonal against ``sh-exact-brdf``);
* the degree needed for 1 %, 5 % and 10 % (:func:`degree_needed`,
  :func:`degrees_needed_table`), with the split-sum error beside it;
* image grids (rows: materials; GT | reference | zonal | split-sum | sh-exact-brdf,
  and their error maps) and the references' z-test against Mitsuba.

Errors are shown as the other sections show them (:func:`harness.metrics.format_error`):
an unresolved point as ``< x %``, its one-sided 95 % upper bound, and counted at
that bound wherever a decision depends on it.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..metrics import format_error
from .cells import ErrorCell, error_cell, format_cell
from .glossy_figures import error_vs_degree_figure, decomposition_figure  # noqa: F401
from .glossy_rows import (THRESHOLDS, DECOMPOSITION_DEGREES, IMAGE_DEGREES, EXACT, SPLIT_SUM, Z_FLAG, FOCUS_ALPHA, FOCUS_DEGREE, FOCUS_THRESHOLD, _curves, _groups, _label, _rows, _shown, _swept,
                          best_zonal_method, material_alpha, materials)  # noqa: F401

# ------------------------------------------------------------------ degree needed
@dataclass(frozen=True)
class DegreeNeeded:
    """The smallest swept degree from which the error stays within a threshold.

    ``degree``: that degree, None when no swept degree qualifies; ``below``: the swept degree just under it
    (None when it is the smallest swept), so a gap in the swept degrees shows as a range; ``largest``:
    the largest swept degree (the text of "not reached"); ``undecided``: the degree whose unresolved point,
    its upper bound above the threshold, stopped the search (None when a resolved point did): the error
    there may be within, so the degree needed is at most ``degree`` rather than ``degree`` itself.
    """

    degree: int | None
    below: int | None
    largest: int
    undecided: int | None = None

    def __str__(self) -> str:
        if self.undecided is not None:
            return f"unresolved at {self.undecided}" if self.degree is None else f"≤ {self.degree}"
        if self.degree is None:
            return f"> {self.largest}"
        if self.degree == 0 or self.below == self.degree - 1:
            return str(self.degree)
        if self.below is None:
            return f"≤ {self.degree}"
        return f"{self.below + 1}–{self.degree}"


def degree_needed(errors: dict, threshold: float) -> DegreeNeeded | None:
    """The smallest swept degree at which, and at every larger swept degree, the error is <= ``threshold``.

    Parameters
    ----------
    errors : dict
        {degree: :class:`~harness.report.summary.ErrorCell` or None}, the swept degrees of one curve.
        An unresolved cell counts as within when its one-sided 95 % upper bound is; when its bound is
        above the threshold, the point decides nothing and the result says so (``undecided``); a
        missing one counts as not within.
    threshold : float
        Relative error (0.01 = 1 %).

    Returns
    -------
    DegreeNeeded or None
        None for an empty curve.

    Examples
    --------
    >>> from harness.report.cells import ErrorCell
    >>> str(degree_needed({0: ErrorCell(0.5), 2: ErrorCell(0.04), 4: ErrorCell(0.02)}, 0.05))
    '1–2'
    >>> str(degree_needed({0: ErrorCell(0.5), 1: ErrorCell(0.2)}, 0.05))
    '> 1'
    >>> str(degree_needed({0: ErrorCell(0.5), 1: ErrorCell(0.0, 0.08, False), 2: ErrorCell(0.01)}, 0.05))
    '≤ 2'
    """
    degrees = sorted(errors)
    if not degrees:
        return None
    found, undecided = None, None
    for d in reversed(degrees):  # walk down while every degree from here on is within
        cell = errors[d]
        shown = _shown(cell)
        if shown is None or shown > threshold:
            if cell is not None and not cell.resolved and shown is not None:
                undecided = d
            break
        found = d
    below = None
    if found is not None:
        i = degrees.index(found)
        below = degrees[i - 1] if i > 0 else None
    return DegreeNeeded(found, below, degrees[-1], undecided)


def _span_text(cells) -> str | None:
    """A range over envmaps for a table cell: ``lo–hi %`` when all are resolved, ``< hi %`` when all are
    bounds (each error is below its own, so below the largest), ``at most hi %`` when some are."""
    cells = [c for c in cells if c is not None and _shown(c) is not None]
    if not cells:
        return None
    lo, hi = min(_shown(c) for c in cells), max(_shown(c) for c in cells)
    bounds = sum(not c.resolved for c in cells)
    if bounds == len(cells):
        return "< " + format_error(hi)
    if bounds:
        return "at most " + format_error(hi)
    low, high = format_error(lo), format_error(hi)
    return high if low == high else f"{low.removesuffix(' %')}–{high}"


def degrees_needed_table(rows, thresholds=THRESHOLDS) -> tuple[list[str], list[list]]:
    """(header, rows) of the headline table: per material and envmap, the degree needed for each threshold.

    Columns: material, scene, envmap, then :func:`degree_needed` of ``sh-exact-brdf`` per threshold, the
    best zonal method (:func:`best_zonal_method`) and its degree needed per threshold, and the split-sum
    error (one number a group: it has no degree). After the envmaps of each material and scene, an
    ``every map`` row gives the degree at which all of them are within (``> L`` if one is not) and the
    split-sum range.
    Cells: :class:`DegreeNeeded`, :class:`~harness.report.summary.ErrorCell`, text or None (``–``).
    """
    curves = _curves(rows)
    pct = [_threshold_text(t) for t in thresholds]
    header = (["material", "scene", "envmap"] + [f"{EXACT} {p}" for p in pct] + ["best zonal"]
              + [f"zonal {p}" for p in pct] + ["split-sum error"])
    table = []
    by_pair = {}  # (material, scene) -> its envmaps: "every map" pools the maps of one scene
    for material, scene, envmap in _groups(rows):
        by_pair.setdefault((material, scene), []).append(envmap)
    for (material, scene), envmaps in by_pair.items():
        best = best_zonal_method(rows, material)
        lines = []
        for envmap in envmaps:
            exact = curves.get((material, scene, envmap, EXACT), {})
            zonal = curves.get((material, scene, envmap, best), {}) if best else {}
            split = curves.get((material, scene, envmap, SPLIT_SUM), {}).get(None)

            def needed(curve):
                cells = {d: error_cell(r) for d, r in curve.items() if d is not None}
                return [degree_needed(cells, t) if cells else None for t in thresholds]

            lines.append([material, scene, envmap] + needed(exact) + [best] + needed(zonal)
                         + [error_cell(split)])
        table += lines
        if len(lines) > 1:
            every = ([material, scene, "every map"]
                     + [_worst([ln[3 + k] for ln in lines]) for k in range(len(thresholds))] + [best]
                     + [_worst([ln[4 + len(thresholds) + k] for ln in lines]) for k in range(len(thresholds))]
                     + [_span_text(ln[-1] for ln in lines)])
            table.append(every)
    return header, table


def _threshold_text(threshold: float) -> str:
    return f"{100 * threshold:g} %"


def _worst(cells) -> DegreeNeeded | None:
    """The degree at which every curve is within: the largest of theirs.

    A curve that is not within at the largest degree makes it ``> L`` (one shown not within there decides
    before one left unresolved there); among equal degrees an exact one decides before an ``≤`` one (the
    largest is then that degree exactly).
    """
    cells = [c for c in cells if c is not None]
    if not cells:
        return None
    missing = [c for c in cells if c.degree is None]
    if missing:
        return min(missing, key=lambda c: c.undecided is not None)
    return max(cells, key=lambda c: (c.degree, c.undecided is None))


# ------------------------------------------------------------------ decomposition
def decomposition_table(rows, degrees=DECOMPOSITION_DEGREES) -> tuple[list[str], list[list]]:
    """(header, rows): the three parts of the glossy error per material and envmap, at ``degrees`` (those swept).

    (a) ``n = v = r``: split-sum (exact prefiltering, the DFG table) against the reference; (b) truncation:
    ``sh-exact-brdf`` against the reference, per degree; (c) zonal excess: the best zonal method against
    ``sh-exact-brdf`` of the same degree (``rel_rmse_vs_sh_exact``: two deterministic images, no noise and
    no bound), per degree; then the best zonal method's own error against the reference at the largest
    shown degree.
    """
    curves = _curves(rows)
    shown = [d for d in degrees if d in set(_swept(rows))]
    header = (["material", "scene", "envmap", "(a) split-sum vs ref"] + [f"(b) trunc. L{d}" for d in shown]
              + ["best zonal"] + [f"(c) zonal vs exact L{d}" for d in shown]
              + ([f"zonal vs ref L{shown[-1]}"] if shown else []))
    table = []
    for material, scene, envmap in _groups(rows):
        best = best_zonal_method(rows, material)
        exact = curves.get((material, scene, envmap, EXACT), {})
        zonal = curves.get((material, scene, envmap, best), {}) if best else {}
        split = curves.get((material, scene, envmap, SPLIT_SUM), {}).get(None)
        line = [material, scene, envmap, error_cell(split)] + [error_cell(exact.get(d)) for d in shown] + [best]
        line += [_plain(zonal.get(d), "rel_rmse_vs_sh_exact") for d in shown]
        if shown:
            line.append(error_cell(zonal.get(shown[-1])))
        table.append(line)
    return header, table


def _plain(row, metric):
    if row is None or row.get(metric) is None or not math.isfinite(float(row[metric])):
        return None
    return ErrorCell(float(row[metric]))


# ------------------------------------------------------------------ references
def reference_z_table(groups: dict) -> tuple[list[str], list[list]]:
    """(header, rows): the z-test of every material group's reference against Mitsuba, flagged at |z| > 3.

    ``groups``: results.json ``groups``; a material group is one whose label has a third part
    (``scene / envmap / material``). Columns: group, reference kind, its stated accuracy, the Mitsuba GT's
    spp and noise, z, and ``|z| > 3`` (yes: the reference or the GT is wrong beyond noise).
    """
    header = ["group", "reference", "accuracy", "Mitsuba spp", "Mitsuba noise", "z vs Mitsuba", f"|z| > {Z_FLAG:g}"]
    table = []
    for label, g in groups.items():
        if label.count(" / ") < 2:
            continue
        ref = g.get("reference") or {}
        z = ref.get("z_vs_mitsuba")
        used = ref.get("used")
        kind = (ref.get("convex") and f"exact ({ref['convex']})") if used else "mitsuba GT"
        table.append([label, kind or "exact", _plain(ref, "accuracy") if used else None,
                      str(ref.get("mitsuba_spp", g.get("spp", "–"))), _plain(ref, "mitsuba_noise_rel_rmse"),
                      None if z is None else f"{z:+.2f}",
                      None if z is None else ("YES" if abs(z) > Z_FLAG else "no")])
    return header, table


# ------------------------------------------------------------------ the finding
def glossy_finding(rows, *, alpha: float = FOCUS_ALPHA, degree: int = FOCUS_DEGREE):
    """The findings sentence of the glossy part (a :class:`~harness.report.findings.Finding`), or None.

    At the GGX lobe whose α is nearest ``alpha`` (ties: the smaller), on one of its scenes (the one the
    exact reference judged most, i.e. a convex one, else the one of most rows), and the degree ``degree``
    (else the largest swept degree below it, else the smallest swept): the range over the envmaps of the
    ``sh-exact-brdf`` error and of the best zonal method's (:func:`best_zonal_method`), the split-sum
    range, and the degree from which ``sh-exact-brdf`` is within :data:`FOCUS_THRESHOLD` on every map
    (:func:`degree_needed`).
    Ranges as :func:`harness.report.findings.findings` states them (``at most`` with any bound).
    """
    from .cells import Finding, _cell, _span

    rows = _rows(rows)
    lobes = [m for m in materials(rows) if material_alpha(m) not in (None, 0.0)]
    if not lobes:
        return None
    material = min(lobes, key=lambda m: (abs(material_alpha(m) - alpha), material_alpha(m)))
    mine = [r for r in rows if r["material"] == material]
    scenes = list(dict.fromkeys(r["scene"] for r in mine))
    # one scene: the one judged by the exact reference on most rows (a convex one), then the one of most rows
    scene = max(scenes, key=lambda sc: (sum(r["scene"] == sc and r.get("reference") == "exact" for r in mine),
                                        sum(r["scene"] == sc for r in mine), -scenes.index(sc)))
    curves = {k: c for k, c in _curves(rows).items() if k[0] == material and k[1] == scene}
    exact = {k[1:3]: c for k, c in curves.items() if k[3] == EXACT}
    if not exact:
        return None
    swept = sorted({d for c in exact.values() for d in c if d is not None})
    at = max([d for d in swept if d <= degree] or swept[:1])
    best = best_zonal_method(rows, material)

    def span(method):
        wanted = None if method == SPLIT_SUM else at  # split-sum: one point a group, no degree
        points = [c[wanted] for k, c in curves.items() if k[3] == method and wanted in c]
        cells = [_cell(r.get("rel_rmse_debiased"), r.get("rel_rmse_upper"), r.get("resolved", True) is not False)
                 for r in points]
        cells = [c for c in cells if c is not None]
        return _span(cells) if cells else (None, None)

    n_maps = len(exact)
    exact_text, exact_n = span(EXACT)
    text = (f"Glossy: on a GGX {scene} of α = {material_alpha(material):g} ({n_maps} map"
            f"{'' if n_maps == 1 else 's'}), degree {at}'s error is {exact_text} with the exact BRDF "
            f"({EXACT}, the truncation error alone)")
    numbers = {"material": material, "scene": scene, "degree": at, "maps": n_maps, "exact": exact_n,
               "best_zonal": best}
    if best:
        zonal_text, zonal_n = span(best)
        if zonal_text:
            text += f" and {zonal_text} with {best}"
            numbers["zonal"] = zonal_n
    split_text, split_n = span(SPLIT_SUM)
    if split_text:
        text += f"; split-sum's is {split_text}"
        numbers["split_sum"] = split_n
    every = _worst([degree_needed({d: error_cell(r) for d, r in c.items() if d is not None}, FOCUS_THRESHOLD)
                    for c in exact.values()])
    numbers["exact_5pct_every_map"] = None if every is None else every.degree
    within = _threshold_text(FOCUS_THRESHOLD)
    if every is not None:
        text += (f"; no swept degree (up to {every.largest}) is shown to put {EXACT} within {within} on every map"
                 if every.degree is None else f"; {EXACT} is within {within} on every map from degree {every}")
    return Finding("glossy", text + ".", numbers)


# ------------------------------------------------------------------ images
def _tile_cell(images: Path, name: str, caption: str) -> str:
    from .page import tile

    img = tile(images, name, caption)
    return f"<td>{img}<div class='tilelabel'>{html.escape(caption)}</div></td>" if img else "<td></td>"


def _error_caption(row) -> str:
    cell = error_cell(row)
    return "" if cell is None else str(cell)


def image_grid(images: Path, rows, scene_envmap_groups, envmap: str, gt_names: dict,
               hdr: dict | None = None) -> str | None:
    """Rows = materials under ``envmap``; columns GT | reference | zonal L2/L8/L16 | split-sum | sh-exact-brdf
    L8, then the error maps of the shaded columns; each tile captioned with its error against the reference.

    ``hdr``: {EXR name: RGBE WebP} filled with the GTs whose linear EXR the sweep kept (beside the PNG);
    those are shown as HDR tiles that follow the page's exposure slider
    (:func:`harness.report.seed_section.hdr_tile`), the others as their PNG.
    """
    from ..io_utils import image_stem

    curves = _curves(rows)
    degrees = [d for d in IMAGE_DEGREES if d in set(_swept(rows))]
    exact_degree = 8 if 8 in degrees else (degrees[-1] if degrees else None)
    shaded = ([("zonal", d, f"zonal L{d}") for d in degrees] + [(SPLIT_SUM, None, "split-sum")]
              + ([(EXACT, exact_degree, f"{EXACT} L{exact_degree}")] if exact_degree is not None else []))
    head = ("<tr><th></th><th>GT (Mitsuba)</th><th>reference</th>"
            + "".join(f"<th>{html.escape(label)}</th>" for _, _, label in shaded) + "</tr>")
    error_head = "<tr><th></th>" + "".join(f"<th>{html.escape(label)} error</th>" for _, _, label in shaded) + "</tr>"
    body, error_body, any_tile = [], [], False
    for material, scene, env in scene_envmap_groups:
        if env != envmap:
            continue
        stem = f"{image_stem(scene, env)}__{material.replace(':', '-')}"
        gt = (gt_names.get(f"{scene}/{env}") or {}).get(material) or f"{image_stem(scene, env)}__gt-" \
            f"{material.replace(':', '-')}.png"
        gt_cell = _hdr_cell(images, gt, hdr) if hdr is not None else None
        cells = [gt_cell or _tile_cell(images, gt, "GT"), _tile_cell(images, f"{stem}-reference.png", "reference")]
        errors = []
        for method, degree, label in shaded:
            row = curves.get((material, scene, env, method), {}).get(degree)
            name = f"{stem}-{method}" + ("" if degree is None else f"__L{degree}")
            caption = f"{label}: {_error_caption(row)}" if row else label
            cells.append(_tile_cell(images, f"{name}.png", caption))
            errors.append(_tile_cell(images, f"{name}__error.png", caption))
        if any("<img" in c for c in cells + errors):
            any_tile = True
        label = (f"<th class='l'>{html.escape(_label(material))}<br><small>{html.escape(material)}, "
                 f"{html.escape(scene)}</small></th>")
        body.append(f"<tr>{label}{''.join(cells)}</tr>")
        error_body.append(f"<tr>{label}{''.join(errors)}</tr>")
    if not any_tile:
        return None
    # two tables (images, error maps) that sit side by side where the page is wide enough
    return (f"<div class='grid'><table class='tiles glossytiles'>{head}{''.join(body)}</table>"
            f"<table class='tiles glossytiles'>{error_head}{''.join(error_body)}</table></div>")


def _hdr_cell(images: Path, png_name: str, hdr: dict) -> str | None:
    """An HDR tile of the GT's linear EXR (the PNG's name with ``.exr``), or None when the sweep kept none."""
    from .seed_section import _read_exr, hdr_tile, rgbe_webp

    exr = png_name[: -len(".png")] + ".exr" if png_name.endswith(".png") else None
    if exr is None or not (images / exr).is_file():
        return None
    image = np.asarray(_read_exr(images / exr), np.float64)
    lum = image @ np.array([0.2126, 0.7152, 0.0722])
    covered = lum[image.max(axis=-1) > 0]
    exposure = 1.0 / float(covered.mean()) if covered.size and covered.mean() > 0 else 1.0
    hdr[exr] = rgbe_webp(image)
    tile_id = "g-" + "".join(ch if ch.isalnum() else "_" for ch in exr)
    return f"<td>{hdr_tile(tile_id, exr, exr, 'GT (HDR)', 'GT (HDR)', exposure)}</td>"


# ------------------------------------------------------------------ the section
STYLE = (".glossytiles .tilelabel{font-size:.72em;max-width:128px;margin:auto}"
         ".glossy td{white-space:nowrap}")


def section(data, doc: dict, images: Path, figures=None) -> str:
    """The page's "Glossy materials" section ('' without material rows).

    ``data``: the :class:`~harness.report.data.ReportData`; ``doc``: results.json; ``figures``: the page's
    :class:`~harness.report.parallel.FigurePool` (its keys ``("glossy", "degree")`` and
    ``("glossy", "decomposition")``), or None to draw here.
    """
    from .page import LEGEND, _figure, _table
    from .parallel import drawn

    rows = _rows(data)
    if not rows:
        return ""
    groups = doc.get("groups") or {}
    swept = _swept(rows)
    top = max(swept) if swept else None
    parts = ["<h2>Glossy materials</h2>",
             "<p>The material axis of the sweep: Mitsuba's GGX conductor (<code>ggx:α</code>, F = 1, uncorrelated "
             "Smith G), the mirror (drawn as α = 0) and other materials on the sphere and the scenes named, each "
             "lit by the exact projection's coefficients truncated to each degree and shaded by "
             f"<b>{EXACT}</b> (the SH lighting against the exact BRDF: the truncation error alone, the best any SH "
             "method can do), the <b>zonal</b> methods (the lobe's zonal coefficients at the reflection vector, or at "
             "the Frostbite / Filament dominant direction, times the DFG table) and <b>split-sum</b> (the engines' "
             "prefiltered map at the reflection vector times the same DFG table: no SH, no degree). "
             "Error = relative RMS against the group's reference (the deterministic glossy reference on convex "
             "scenes, z-tested against Mitsuba below), noise-debiased; <code>&lt; x %</code> is an unresolved "
             "point's 95 % upper bound. The best zonal method of a material is the one with the smallest median "
             f"error over its envmaps at degree {top}.</p>"]
    parts.append(_figure(drawn(figures, ("glossy", "degree"), error_vs_degree_figure, rows),
                         "Error vs SH degree, one curve per α, per envmap: top sh-exact-brdf, bottom the best zonal "
                         "method of each α (named in the legend); dotted: each α's split-sum error; open ▽: "
                         "unresolved, at its 95 % upper bound."))
    header, table = degrees_needed_table(rows)
    thresholds = ", ".join(_threshold_text(t) for t in THRESHOLDS)
    parts += [f"<h3>Degree needed for {thresholds}</h3>",
              f"<p>Per material and envmap: the smallest swept degree from which the error stays within the "
              f"threshold at every larger swept degree (swept: {_degree_list(swept)}); "
              f"<code>&gt; {top}</code>: not within at degree {top}, the largest swept; a range such as "
              "<code>5–8</code> where the degrees between were not swept. An unresolved point counts as within "
              "when its 95 % upper bound is; one whose bound is above the threshold decides nothing: "
              "<code>≤ d</code> (within from d on, the degree below unresolved) and <code>unresolved at "
              f"{top}</code> (no bound below the threshold). The split-sum error has no degree. <i>every map</i>: "
              "the degree at which all of the material's envmaps are within.</p>",
              f"<div class='glossy'>{_table(header, table, left=3)}</div>"]
    header, table = decomposition_table(rows)
    parts += ["<h3>Decomposition of the glossy error</h3>",
              "<p>(a) the n = v = r error: split-sum (exact prefiltering of the full-resolution map, the DFG table) "
              f"against the reference; (b) the truncation error: {EXACT} against the reference; (c) what the zonal "
              f"approximation adds: the best zonal method against {EXACT} of the same degree (two deterministic "
              "images: no noise, no bound); last, the best zonal method against the reference. All relative to the "
              "reference's RMS.</p>", f"<div class='glossy'>{_table(header, table, left=3)}</div>",
              _figure(drawn(figures, ("glossy", "decomposition"), decomposition_figure, rows),
                      "Per material: truncation (sh-exact-brdf vs reference), the best zonal method vs reference, "
                      "and the zonal excess (zonal vs sh-exact-brdf), median over envmaps with the min–max band; "
                      "dotted: split-sum vs reference (median, band: min–max).")]
    gt_names = (doc.get("figures") or {}).get("material_gt_images") or {}
    envmaps = list(dict.fromkeys(e for _, _, e in _groups(rows)))
    grids, hdr = [], {}
    for k, envmap in enumerate(envmaps):
        grid = image_grid(images, rows, _groups(rows), envmap, gt_names, hdr)
        if grid:
            grids.append(f"<details{' open' if k == 0 else ''}><summary>{html.escape(envmap)}</summary>{grid}"
                         "</details>")
    if grids:
        parts += ["<h3>Images: where the highlights are</h3>",
                  "<p>Rows: materials; columns: the Mitsuba ground truth, the reference that judged the points, "
                  f"zonal at degree {', '.join(str(d) for d in IMAGE_DEGREES if d in swept)}, split-sum and "
                  f"{EXACT}, then their error maps against the reference ({LEGEND}). The sweep writes the glossy "
                  "point images as tone-mapped PNG (no linear copy), so those tiles keep the sweep's exposure; they "
                  "are its files in <code>images/</code>, loaded when shown."
                  + (" The GT tiles are HDR: the slider re-exposes them." if hdr else "") + "</p>"]
        if hdr:
            from .seed_section import EXPOSURE_SLIDER, hdr_store

            parts += [EXPOSURE_SLIDER, hdr_store(hdr)]
        parts += grids
    header, table = reference_z_table(groups)
    if table:
        from ..metrics import VALIDATION_ALPHA, sidak_z

        flagged = sum(1 for line in table if line[-1] == "YES")
        n_exact = sum(1 for g in groups.values() if (g.get("reference") or {}).get("used"))
        parts += ["<h3>The glossy references against Mitsuba</h3>",
                  f"<p>Per material group: the debiased z of the reference against the Mitsuba GT of the same "
                  f"material (Mitsuba stays the arbiter); |z| &gt; {Z_FLAG:g} is flagged: "
                  f"{flagged} of {len(table)} groups (the family-wise limit over the sweep's {n_exact} exact "
                  f"references, as the references table above applies it, is |z| ≤ "
                  f"{sidak_z(VALIDATION_ALPHA, n_exact):.2f}).</p>", _table(header, table, left=2)]
    return "\n".join(p for p in parts if p)


def _degree_list(degrees) -> str:
    degrees = sorted(degrees)
    if degrees and degrees == list(range(degrees[0], degrees[-1] + 1)) and len(degrees) > 2:
        return f"{degrees[0]}–{degrees[-1]}"
    return ", ".join(map(str, degrees))


def figure_jobs(rows) -> list:
    """[(key, "module:function", args)] of the section's figures, for the page's figure pool."""
    if not _rows(rows):
        return []
    return [(("glossy", "degree"), "glossy_figures:error_vs_degree_figure", ("material_rows",)),
            (("glossy", "decomposition"), "glossy_figures:decomposition_figure", ("material_rows",))]


def markdown(data, groups: dict) -> list[str]:
    """summary.md lines of the glossy part ([] without material rows): the headline table, the
    decomposition and the references' z."""
    rows = _rows(data)
    if not rows:
        return []
    lines = []
    for title, intro, (header, table) in [
            ("Glossy materials: degree needed for 1 %, 5 %, 10 %",
             "Smallest swept degree from which the error stays within the threshold (`> L`: not within at the "
             "largest swept degree L); unresolved points at their upper bound; split-sum has no degree.",
             degrees_needed_table(rows)),
            ("Glossy materials: decomposition",
             "(a) split-sum vs reference (n = v = r); (b) sh-exact-brdf vs reference (truncation); (c) best zonal "
             "vs sh-exact-brdf (what the zonal approximation adds).", decomposition_table(rows)),
            ("Glossy references against Mitsuba", f"Debiased z of each reference against its Mitsuba GT; "
             f"|z| > {Z_FLAG:g} flagged.", reference_z_table(groups))]:
        if not table:
            continue
        lines += ["", f"## {title}", "", intro, "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(format_cell(v) for v in line) + " |" for line in table]
    return lines
