"""``report.html``: the page of a results folder, opening with its answer.

First screen: the findings (:mod:`harness.report.findings`, sentences computed from the rows) and
the two mission figures (error vs degree per scene, error vs N per sampler); then a table of
contents and the detail sections, each a ``<details>``. The report's own figures are inline; the
sweep's images are linked from ``images/`` beside the page (lazily loaded); no external URL.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

from ..io_utils import image_stem, write_text_atomic
from ..sweep.results import read_results_json
from . import glossy, plots, representations, seed_section
from .data import load_report_data
from .findings import findings, findings_html
from .page import LEGEND, _figure, _img, _table, legend_style, tile_table
from .parallel import FigurePool, Shared, drawn, worker_count
from .summary import markdown, reference_table, summary_table, transport_table

STYLE = """
body{font-family:system-ui,sans-serif;margin:24px auto;max-width:1500px;color:#222;padding:0 16px}
h1{font-size:1.6em}h2{margin-top:1.6em;border-bottom:1px solid #ddd}
table{border-collapse:collapse;font-size:.85em;margin:8px 0}
td,th{border:1px solid #ccc;padding:3px 7px;text-align:right}th{background:#f3f3f3}
td.l,th.l{text-align:left}img{max-width:100%;image-rendering:pixelated}
figure{margin:12px 0}figcaption{font-size:.85em;color:#555}
.grid{display:flex;gap:18px;flex-wrap:wrap;align-items:flex-start}
details{margin:6px 0}code{background:#f6f6f6;padding:0 3px}
h1{margin:0 0 4px}.meta{margin:0 0 8px;color:#555;font-size:.85em}
.findings{font-size:1.02em;line-height:1.45;margin:6px 0 4px;max-width:1400px}
.mission{gap:12px}.mission figure{margin:4px 0;width:660px}.mission img{width:660px}
.mission figcaption{font-size:.78em}
nav.toc{font-size:.9em;margin:8px 0}nav.toc ol{columns:3;margin:4px 0}
details.section>summary{cursor:pointer}details.section>summary h2{display:inline-block;
margin:.8em 0 .3em;border:0}details.section{border-bottom:1px solid #ddd}
table.tiles td,table.tiles th{padding:1px;border:0;font-size:.8em;vertical-align:middle;text-align:center}
img.tile{display:block;max-width:none}
"""


def _html_figure(inner: str | None, caption: str) -> str:
    if not inner:
        return ""
    return f"<figure>{inner}<figcaption>{html.escape(caption)}</figcaption></figure>"


def _grid_models_envmaps(images: Path, scenes, envmaps, degree: int) -> str | None:
    """Per scene a table of linked tiles (rows = envmaps; GT | SH | error), the scenes side by side."""
    blocks = []
    for scene in scenes:
        rows = [[f"{image_stem(scene, env)}__gt.png", f"{image_stem(scene, env)}__q-none__L{degree}.png",
                 f"{image_stem(scene, env)}__q-none__L{degree}__error.png"] for env in envmaps]
        table = tile_table(images, rows, columns=[f"{scene}: GT", f"SH L{degree}", "error"], row_labels=list(envmaps))
        if table:
            blocks.append(table)
    return f"<div class='grid'>{''.join(blocks)}</div>" if blocks else None


def _grid_samples_degrees(images: Path, scene, env, sampler, window, counts, degrees, error: bool) -> str | None:
    suffix = "__error" if error else ""
    base = image_stem(scene, env)
    rows = [[f"{base}__q-none__L{d}{suffix}.png" for d in degrees]]
    rows += [[f"{base}__mc-{sampler}-{window}-N{n}__L{d}{suffix}.png" for d in degrees] for n in counts]
    return tile_table(images, rows, columns=[f"L{d}" for d in degrees],
                      row_labels=["quadrature"] + [f"N = {n}" for n in counts])


def _grid_transports(images: Path, scene, envmaps, degree: int, main_depth: int, prt_depths: dict,
                     gt_names: dict | None = None) -> str | None:
    """Rows = envmaps; per transport its GT | its image | its error map (missing files leave gaps).

    ``gt_names``: results.json ``figures.gt_images`` ({"scene/envmap": {max_depth: PNG name}}): the
    sweep names its GT images, the report reads the names (no sweep code imported).
    """
    gt_names = gt_names or {}
    rows, columns = [], []
    for transport, depth in [("unshadowed", main_depth)] + list(prt_depths.items()):
        columns += [f"GT ({_depth(depth)})", transport, "error"]
    for env in envmaps:
        base = image_stem(scene, env)
        row = []
        for transport, depth in [("unshadowed", main_depth)] + list(prt_depths.items()):
            tag = "" if transport == "unshadowed" else f"-{transport}"
            row += [gt_names.get(f"{scene}/{env}", {}).get(str(depth)), f"{base}__q-none{tag}__L{degree}.png",
                    f"{base}__q-none{tag}__L{degree}__error.png"]
        rows.append(row)
    return tile_table(images, rows, columns=columns, row_labels=list(envmaps))


PRT_KINDS = ("shadowed", "interreflected")


def _prt_scenes(rows) -> list:
    """The scenes with PRT points, in the order of the transport table."""
    return list(dict.fromkeys(r[0] for r in transport_table(rows)[1]))


def _prt_section(rows, config, images: Path, gt_names: dict | None = None, figures=None) -> str:
    """Unshadowed SH vs shadowed vs interreflected PRT: table, plots, images (empty without PRT points)."""
    header, table = transport_table(rows)
    if not table:
        return ""
    parts = ["<h2>Shadowed and interreflected PRT</h2>",
             f"<p>Precomputed radiance transfer (Sloan et al. 2002): per-pixel transfer vectors estimated by "
             f"ray tracing the scene in Mitsuba ({config.get('prt_rays')} paths per G-buffer sample, "
             f"bounces {config.get('prt_bounces')}), shaded by a dot product with the same lighting coefficients. "
             "Each transport is judged against the ground truth it models: unshadowed SH and shadowed PRT "
             "against <code>max_depth=2</code> (direct light with shadows), interreflected PRT against "
             "<code>max_depth=-1</code> (unlimited bounces). On non-convex shapes the unshadowed error is the "
             "model's error; the PRT noise (the transfer's own Monte Carlo noise, measured from two independent "
             "halves of its rays) is part of the PRT error, like MC projection noise.</p>",
             _table(header, table, left=4)]
    scenes = list(dict.fromkeys(r[0] for r in table))
    degrees = config.get("image_degrees") or []
    main_depth = config["ground_truth"]["max_depth"]
    for scene in scenes:
        parts.append(_figure(drawn(figures, ("transport", scene), plots.transport_comparison, rows, scene),
                             f"{scene}: error vs SH degree of unshadowed SH, shadowed PRT and interreflected PRT, "
                             "each against its own GT (solid; quadrature coefficients, no window); dashed: unshadowed "
                             "and shadowed against the interreflected GT (what ignoring interreflection costs); "
                             "dash-dot: GT noise floors; dotted: the PRT estimate's own noise."))
        found = {}
        for r in rows:
            if r["scene"] == scene and r.get("transport") in PRT_KINDS and r.get("gt_max_depth") is not None:
                found.setdefault(r["transport"], r["gt_max_depth"])
        prt_depths = {t: found[t] for t in PRT_KINDS if t in found}  # transport -> max_depth of its GT
        envmaps = list(dict.fromkeys(r[1] for r in table if r[0] == scene))
        for degree in sorted({degrees[-1]} | ({2} & set(degrees))) if degrees else []:
            grid = _grid_transports(images, scene, envmaps, degree, main_depth, prt_depths, gt_names)
            columns = " | ".join(f"GT ({_depth(d)}) | {t} | error" for t, d in
                                 [("unshadowed", main_depth)] + list(prt_depths.items()))
            parts.append(_html_figure(grid, f"{scene}, degree {degree}: rows = envmaps ({', '.join(envmaps)}); "
                                            f"columns = {columns}."))
    return "\n".join(parts)


def _depth(depth) -> str:
    return f"max_depth {depth}"


def _bench_section(folder: Path) -> str:
    """The ``bench.json`` of the folder, if one was written there (``shbench bench -o DIR/bench.json``)."""
    from ..bench.results import check_results_document, summary_rows
    from ..errors import UserError

    path = folder / "bench.json"
    if not path.is_file():
        return ""
    try:
        doc = check_results_document(json.loads(path.read_text()))
    except (json.JSONDecodeError, UserError) as error:
        return f"<h2>Performance</h2><p>{html.escape(str(path))} is unreadable: {html.escape(str(error))}</p>"
    header, rows = summary_rows(doc)
    body = "<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>"
    for r in rows:
        body += "<tr>" + "".join(f"<td class='{'l' if i == 0 else ''}'>{html.escape(str(v))}</td>"
                                 for i, v in enumerate(r)) + "</tr>"
    machine = doc.get("machine", {})
    from .bench_plots import scaling_plot

    scaling = scaling_plot(doc)
    scaling_html = "" if scaling is None else ("<h3>Cost scaling</h3>" + _img(scaling, "quadrature time vs degree and map size"))
    return (f"<h2>Performance (<code>shbench bench</code>)</h2><p>Median of repeats on {html.escape(str(machine.get('cpu')))}"
            f", {html.escape(str(machine.get('drjit_threads')))} threads; ratios are baseline time / ours; the floor is "
            f"flops and bytes over this machine's measured rates.</p>{body}</table>{scaling_html}")


def build_html(folder, data=None) -> str:
    """The page of a results folder; ``data``: its :class:`~harness.report.data.ReportData` if already read.

    The rows are read in one streaming pass (:func:`~harness.report.data.load_report_data`): the
    quadrature and representation rows are kept, the MC points aggregated per curve point.
    """
    folder = Path(folder)
    data = data if data is not None else load_report_data(folder)
    rows = data.rows  # every row but the MC points (aggregated in data.mc)
    doc = read_results_json(folder / "results.json")
    prov, groups = doc["provenance"], doc.get("groups", {})
    config = prov["config"]
    scenes, envmaps = config["scenes"], config["envmaps"]
    all_scenes = scenes + [s for s in config.get("prt_scenes", []) if s not in scenes]
    images = folder / "images"
    scene_figures = [(scene, kind) for scene in all_scenes for kind in SCENE_FIGURES]
    shared = {"data": data, "rows": rows, "groups": groups, "material_rows": data.material_rows}
    with FigurePool(shared, worker_count(data.n_points, len(scene_figures))) as pool:
        # the sections' slowest figures first (the page is built in order: they are needed first)
        for key, function, args in representations.figure_jobs(rows, images):
            pool.submit(key, function, *(Shared(a) if a == "rows" else a for a in args))
        for key, function, args in glossy.figure_jobs(data):
            pool.submit(key, function, *map(Shared, args))
        for scene in _prt_scenes(rows):
            pool.submit(("transport", scene), "plots:transport_comparison", Shared("rows"), scene)
        for scene, kind in scene_figures:  # the page's largest plots: drawn by workers while the rest is built
            function, args = SCENE_FIGURES[kind]
            pool.submit((scene, kind), function, *map(Shared, args), scene)
        # the MC coefficients' own error depends on the lighting alone: one figure, from the scene with most seeds
        seeds = {scene: _mc_seeds(data, scene) for scene in data.scenes}
        mc_scene = max(seeds, key=seeds.get, default=None)
        if mc_scene is not None and seeds[mc_scene]:
            pool.submit("coefficients", "plots:error_vs_samples", Shared("data"), mc_scene, metric="coeff_rel_error")
        return _page(folder, data, doc, config, scenes, envmaps, all_scenes, images, pool)


# The plots of each scene's section: kind -> (function of harness.report.plots, its arguments before the scene)
SCENE_FIGURES = {"degree": ("plots:error_vs_degree", ("rows", "groups")),
                 "samples": ("plots:error_vs_samples", ("data",)), "windows": ("plots:window_tradeoff", ("rows",))}


def _mc_seeds(data, scene: str) -> int:
    """How many MC points ``scene`` has (its curves' seeds, summed)."""
    return sum(len(data.mc.get(key)["resolved"]) for key in data.mc.keys() if key[0] == scene)


def _opening(data, groups, found) -> str:
    """The first screen: the findings paragraph and the two mission figures."""
    by = {f.topic: f for f in found}
    degree_png = plots.overview_degree(data.rows, groups)
    mc = by.get("samplers")
    samples_png = plots.overview_samples(data, mc.numbers["scene"], mc.numbers["degree"], groups) if mc else None
    exact = sorted({r["scene"] for r in data.rows if r.get("reference") == "exact"})
    figures = []
    if degree_png:
        figures.append(_figure(degree_png, "Error vs SH degree per scene: median over envmaps (band: min–max), "
                                           "unshadowed quadrature without window. Dash-dot: GT noise floor of the "
                                           "path-traced scenes" + (f" ({', '.join(exact)}: judged against the exact "
                                           "reference, no noise floor)" if exact else "") + "; dotted: the "
                                           "Ramamoorthi–Hanrahan truncation bound; open ▽: unresolved, at its 95 % "
                                           "upper bound."))
    if samples_png:
        figures.append(_figure(samples_png, f"Error vs MC sample count N per sampler ({mc.numbers['scene']}, degree "
                                            f"{mc.numbers['degree']}): median over envmaps of the median over seeds "
                                            "(per envmap: the scene's section); dotted: quadrature (N → ∞), median "
                                            "over envmaps; dash-dot: GT "
                                            "noise floor where a path tracer judged; open ▽: unresolved, at its 95 % "
                                            "upper bound."))
    return findings_html(found) + (f"<div class='grid mission'>{''.join(figures)}</div>" if figures else "")


def _slug(title: str) -> str:
    import re

    return "s-" + (re.sub(r"[^a-z0-9]+", "-", re.sub(r"<[^>]+>", "", title).lower()).strip("-") or "section")


OPEN_SECTIONS = ("Summary",)  # the detail sections open on load; the others wait for a click (and load nothing)


def collapsible(body: str) -> tuple[str, str]:
    """(table of contents, body) with every ``<h2>`` section of ``body`` in a ``<details>`` of its own."""
    import re

    pieces = re.split(r"(?=<h2>)", body)
    out, toc, used = [pieces[0]] if not pieces[0].startswith("<h2>") else [], [], set()
    for piece in pieces:
        m = re.match(r"<h2>(.*?)</h2>", piece, re.S)
        if not m:
            continue
        title = m.group(1)
        slug = _slug(title)
        while slug in used:
            slug += "-"
        used.add(slug)
        plain = re.sub(r"<[^>]+>", "", title)
        is_open = " open" if plain in OPEN_SECTIONS else ""
        out.append(f"<details class='section' id='{slug}'{is_open}><summary><h2>{title}</h2></summary>"
                   f"{piece[m.end():]}</details>")
        toc.append(f"<li><a href='#{slug}'>{html.escape(html.unescape(plain))}</a></li>")
    nav = f"<nav class='toc'><b>Contents</b><ol>{''.join(toc)}</ol></nav>" if toc else ""
    return nav, "\n".join(out)


# a link to a section opens it (a closed <details> would hide its target)
TOC_SCRIPT = """
(function () {
  function openTarget() {
    var id = decodeURIComponent(location.hash.slice(1)), el = id && document.getElementById(id);
    if (el && el.tagName === 'DETAILS') { el.open = true; el.scrollIntoView(); }  // the jump came before it opened
  }
  window.addEventListener('hashchange', openTarget);
  openTarget();
})();
"""


def _page(folder, data, doc, config, scenes, envmaps, all_scenes, images, pool) -> str:
    rows = data.rows
    prov, groups = doc["provenance"], doc.get("groups", {})
    found = findings(data)
    head = [f"<!doctype html><html><head><meta charset='utf-8'><title>shbench: {html.escape(config['name'])}</title>"
            f"<style>{STYLE}{seed_section.STYLE}{glossy.STYLE}{legend_style()}</style></head><body>",
            f"<h1>shbench sweep <code>{html.escape(config['name'])}</code></h1>",
            f"<p class='meta'>{data.n_points} points &middot; {len(data.scenes)} scene(s) &times; {len(envmaps)} envmap(s) "
            f"&middot; degrees {min(config['degrees'])}–{max(config['degrees'])} &middot; GT {config['ground_truth']['spp']} "
            f"spp {html.escape(config['ground_truth']['sampler'])}, max_depth {config['ground_truth']['max_depth']}, "
            f"{config['ground_truth']['resolution']}² px &middot; variant {html.escape(str(prov['variant']))} &middot; "
            f"{doc['timings']['total_seconds']:.1f} s &middot; error = noise-debiased relative RMS "
            "(<a href='#s-how-to-read-the-numbers'>how to read it</a>)</p>",
            _opening(data, groups, found)]
    parts = ["<h2>How to read the numbers</h2>",
             "<p>Error = relative RMS error of the SH-shaded image against the Mitsuba path-traced ground truth "
             "over fully covered pixels, <b>noise-debiased</b>: sqrt(max(MSE − σ², 0)) / rms(GT), σ² measured from two "
             "independent half renders. The GT noise floor (σ / rms(GT)) is drawn wherever errors are. "
             "On convex scenes the unshadowed points are judged against the <b>exact reference</b> instead "
             "(deterministic irradiance, no noise floor; its stated accuracy takes the floor's place). "
             "A point whose error is not resolved (debiased z &lt; 3) is shown as its one-sided 95 % upper "
             "bound, <code>&lt; x %</code>, and drawn as an open marker with a downward arrow. The findings above "
             "are computed from the results by <code>harness.report.findings</code> (its docstring states the "
             "rule behind each sentence).</p>"]
    counts = data.unresolved
    per_method = ", ".join(f"{m} {n}" for m, n in counts["per_method"].items()) or "none"
    header, table = summary_table(data, groups)
    parts += ["<h2>Summary</h2>", _table(header, table, left=3),
              f"<p>{counts['total']} of {counts['points']} points unresolved ({html.escape(per_method)}).</p>"]
    header, table = reference_table(groups)
    if table:
        parts += ["<h3>References and ground truths</h3>",
                  "<p>Per group: what judged its unshadowed points, the reference's stated accuracy and its z-test "
                  "against the Mitsuba GT (Mitsuba stays the arbiter), the spp the Mitsuba GT needed to reach its "
                  "target noise floor, and whether <code>ground_truth.max_spp</code> ran out first.</p>",
                  _table(header, table, left=2)]
    parts.append(glossy.section(data, doc, images, pool))  # issue 29: the material axis
    parts.append(_prt_section(rows, config, images, (doc.get("figures") or {}).get("gt_images"), pool))
    parts.append(seed_section.section(folder, doc, rows))  # issue 14: the seed's grid, rotations, samples
    from .representations import section as representations_section  # issue 15: error vs floats per channel

    parts.append(representations_section(rows, config, images, pool))
    for scene in all_scenes:
        parts.append(f"<h2>{html.escape(scene)}</h2>")
        parts.append(_figure(pool.result((scene, "degree")),
                             f"{scene}: quadrature error vs SH degree per envmap, with the GT noise floor and the "
                             "Ramamoorthi–Hanrahan clamped-cosine truncation bound (directional light, relative RMS)."))
        parts.append(_figure(pool.result((scene, "samples")),
                             f"{scene}: MC error vs sample count N, per sampler and degree; the dashed line has "
                             "slope N^-1/2, dotted lines are the quadrature errors (N → ∞)."))
        parts.append(_figure(pool.result((scene, "windows")),
                             f"{scene}: windows – error (top) against the minimum irradiance over the sphere (bottom)."))
    if "coefficients" in pool:
        parts.append("<h2>MC coefficients</h2>")
        parts.append(_figure(pool.result("coefficients"),
                             "Relative L2 error of the MC coefficients against the exact quadrature, per envmap, sampler "
                             "and degree (no GT and no scene involved: the lighting alone)."))
    degrees = config.get("image_degrees") or []
    if degrees:
        parts.append("<h2>Images: GT | SH | error</h2>")
        parts.append(f"<p>Error heat map legend: {LEGEND} &middot; the tiles "
                     "are the sweep's own files (<code>images/</code>, beside this page), loaded when shown.</p>")
        for degree in sorted({degrees[0], degrees[-1]} | ({2} & set(degrees))):
            grid = _grid_models_envmaps(images, scenes, envmaps, degree)
            parts.append(_html_figure(grid, f"Quadrature, degree {degree}: rows = envmaps ({', '.join(envmaps)}); "
                                            f"columns = GT | SH | error for each scene ({', '.join(scenes)})."))
        samplers = config.get("samplers") or []
        if samplers:
            counts = config["samples"]
            window = (config.get("mc_windows") or ["none"])[0]
            parts.append(f"<h3>Samples × degrees ({html.escape(samplers[0])}, seed {config['seeds'][0]})</h3>")
            for scene in scenes:
                for env in envmaps:
                    sh, err = (_grid_samples_degrees(images, scene, env, samplers[0], window, counts, degrees, error)
                               for error in (False, True))
                    if sh is None:
                        continue
                    cap = (f"rows: quadrature, then N = {', '.join(map(str, counts))}; columns: degree "
                           f"{', '.join(map(str, degrees))}")
                    parts.append(f"<details><summary>{html.escape(scene)} / {html.escape(env)}</summary>"
                                 f"<div class='grid'>{_html_figure(sh, 'SH images: ' + cap)}"
                                 f"{_html_figure(err, 'error maps: ' + cap)}</div></details>")
    parts.append(_bench_section(folder))
    p = prov
    parts.append("<h2>Provenance</h2><table>" + "".join(
        f"<tr><th class='l'>{html.escape(k)}</th><td class='l'>{html.escape(str(v))}</td></tr>"
        for k, v in [("shbench", p.get("harness_version")), ("git commit", p.get("git_commit")),
                     ("mitsuba", p.get("mitsuba")), ("drjit", p.get("drjit")), ("libLLVM", p.get("llvm")),
                     ("variant", p.get("variant")), ("machine", p.get("machine")), ("config hash", p.get("config_hash"))])
        + "</table>")
    toc, body = collapsible("\n".join(x for x in parts if x))
    tail = [f"<script>{seed_section.SCRIPT}{TOC_SCRIPT}</script></body></html>"]
    return "\n".join(x for x in head + [toc, body] + tail if x)


def write_report(folder) -> Path:
    """(Re)write ``report.html`` and ``summary.md`` of a results folder."""
    folder = Path(folder)
    doc = read_results_json(folder / "results.json")
    data = load_report_data(folder)
    summary = markdown(data, doc.get("groups", {}), doc["provenance"]["config"]["name"], doc["provenance"],
                       failures=doc.get("failures", []))
    write_text_atomic(folder / "summary.md", summary)
    page = build_html(folder, data)
    write_text_atomic(folder / "report.html", page)
    return folder / "report.html"
