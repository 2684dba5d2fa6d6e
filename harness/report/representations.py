"""Report section for the ``representations`` axis: error vs floats per channel, tables, image grids.

The headline figure, per scene and envmap: the error of every representation
against the floats per colour channel it stores, one marker per
representation (colour = family), the SH degrees of the quadrature points
(no window) joined as a curve at (L + 1)^2 floats, all judged against the same
reference (exact on convex scenes, else the noise-floored Mitsuba GT); open
``v`` markers are one-sided 95 % upper bounds of unresolved points.
"""

from __future__ import annotations

import html
import math
from pathlib import Path

from ..io_utils import image_stem
from . import plots

FAMILY_STYLE = {"sh": ("k", "o"), "geomerics": ("tab:orange", "D"), "zh3": ("tab:red", "s"),
                "ambient-cube": ("tab:green", "^"), "ambient-dice": ("tab:purple", "p"), "sg": ("tab:blue", "*"),
                "other": ("tab:gray", "x")}
METRIC = "rel_rmse_debiased"


def _rep_rows(rows, scene=None):
    return [r for r in rows if r.get("method") == "representation" and (scene is None or r["scene"] == scene)]


def _family(name: str) -> str:
    from ..representations import get_representation, representation_names

    return get_representation(name).family if name in representation_names() else "other"


def _value(r):
    """(y, resolved) drawn for a row: the debiased error, or its upper bound when unresolved."""
    ok = plots._resolved(r)
    y = r.get(METRIC) if ok else r.get("rel_rmse_upper")
    return (y, ok) if plots._finite(y) else (None, ok)


def error_vs_floats(rows, scene: str) -> bytes | None:
    """Error vs floats per channel, one panel per envmap of ``scene``."""
    reps = _rep_rows(rows, scene)
    if not reps:
        return None
    plt = plots._plt()
    envmaps = list(dict.fromkeys(r["envmap"] for r in reps))
    n_cols = min(3, len(envmaps))
    n_rows = math.ceil(len(envmaps) / n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(5.2 * n_cols, 3.9 * n_rows), squeeze=False)
    names = list(dict.fromkeys(r["representation"] for r in reps))
    markers = {}
    for k, env in enumerate(envmaps):
        ax = axes[k // n_cols, k % n_cols]
        sh = [dict(r, floats_per_channel=(r["degree"] + 1) ** 2) for r in rows
              if r.get("method") == "quadrature" and r["scene"] == scene and r["envmap"] == env
              and r["window"] == "none" and plots._unshadowed(r)]
        if sh:
            plots._curve(ax, sh, "floats_per_channel", METRIC, "-", label="SH (quadrature), L = 0, 1, ...",
                         color="0.55", lw=1.2, marker=".", ms=4)
        for r in (r for r in reps if r["envmap"] == env):
            y, ok = _value(r)
            if y is None:
                continue
            family = _family(r["representation"])
            color, marker = FAMILY_STYLE.get(family, FAMILY_STYLE["other"])
            index = names.index(r["representation"])
            # members of a family share colour and marker; fill and size tell them apart
            fill = color if ok and index % 2 == 0 else "none"
            ax.plot([r["floats_per_channel"] * (1 + 0.04 * (index % 5 - 2))], [y], marker if ok else "v", mfc=fill,
                    mec=color, ms=7, ls="none")
            markers[r["representation"]] = (color, marker, fill)
        floor = [r["gt_noise_rel_rmse"] for r in reps if r["envmap"] == env and plots._finite(r.get("gt_noise_rel_rmse"))]
        shown = [v for v in (_value(r)[0] for r in reps if r["envmap"] == env) if v is not None]
        if floor and shown and max(floor) > min(shown) / 100:  # an exact reference's ~1e-10 would only stretch the axis
            ax.axhline(max(floor), color="0.3", ls=":", lw=1)
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")

        ax.set_title(f"{scene} / {env}", fontsize=9)
        ax.set_xlabel("floats per colour channel", fontsize=8)
        ax.set_ylabel(METRIC, fontsize=8)
        ax.grid(True, alpha=0.25)
        ax.tick_params(labelsize=7)
    for k in range(len(envmaps), axes.size):
        axes[k // n_cols, k % n_cols].axis("off")
    handles = [plt.Line2D([], [], color="0.55", marker=".", label="SH degrees (quadrature)")]
    handles += [plt.Line2D([], [], ls="none", marker=m, mfc=f, mec=c, ms=6, label=n) for n, (c, m, f) in markers.items()]
    handles.append(plt.Line2D([], [], color="0.3", ls=":", label="reference accuracy / GT noise floor"))
    legend_rows = math.ceil(len(handles) / 6)
    fig.legend(handles=handles, fontsize=6.5, loc="lower center", ncol=min(6, len(handles)), frameon=False)
    fig.suptitle(f"{scene}: irradiance representations, error vs storage", fontsize=10)
    height = fig.get_size_inches()[1]
    # room for the legend under the panels (plots._png would reset the margins)
    plots._plain_log_labels(fig)
    ticks = sorted({int(r["floats_per_channel"]) for r in reps} | {1, 4, 9, 16, 25})
    for ax in axes.flat[: len(envmaps)]:  # storage sizes as ticks (after the log-label pass, which resets them)
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.xaxis.set_minor_locator(plt.NullLocator())
    fig.subplots_adjust(left=0.08, right=0.98, top=1 - 0.55 / height,
                        bottom=(0.45 + 0.16 * legend_rows) / height + 0.02, wspace=0.3, hspace=0.5)
    return plots.figure_png(fig)


def representation_table(rows) -> tuple[list, list]:
    """Header and rows: representation, floats, then error per (scene, envmap), then min E / mean E."""
    reps = _rep_rows(rows)
    groups = list(dict.fromkeys((r["scene"], r["envmap"]) for r in reps))
    names = list(dict.fromkeys(r["representation"] for r in reps))
    by = {(r["representation"], r["scene"], r["envmap"]): r for r in reps}
    header = ["representation", "floats / channel"] + [f"{s} / {e}" for s, e in groups] + ["min E / mean E"]
    table = []
    for n in names:
        line = [n, next(r["floats_per_channel"] for r in reps if r["representation"] == n)]
        for g in groups:
            r = by.get((n, *g))
            line.append(_display(r))
        mins = [by[(n, *g)].get("sphere_min_irradiance_rel") for g in groups if (n, *g) in by]
        mins = [m for m in mins if m is not None]
        line.append(f"{min(mins):.3f}" if mins else "")
        table.append(line)
    return header, table


def _display(r) -> str:
    if r is None:
        return ""
    from ..metrics import format_error

    return format_error(r.get(METRIC), r.get("rel_rmse_upper"), plots._resolved(r))


def figure_jobs(rows, images: Path) -> list:
    """[(key, "module:function", args)] of this section's figures, for :class:`harness.report.parallel.FigurePool`.

    ``"rows"`` in args names the report's shared rows.
    """
    reps = _rep_rows(rows)
    jobs = []
    for scene in dict.fromkeys(r["scene"] for r in reps):
        jobs.append((("floats", scene), "representations:error_vs_floats", ("rows", scene)))
    return jobs


def images_grid(images: Path, base: str, names) -> str | None:
    """GT, then each representation's image over its error map: linked tiles (``images/``), wrapping."""
    from .page import tile_table

    cells = [tile_table(images, [[f"{base}__gt.png"], [None]], columns=["GT"])]
    cells += [tile_table(images, [[f"{base}__rep-{n}.png"], [f"{base}__rep-{n}__error.png"]], columns=[n])
              for n in names]
    if all(c is None for c in cells):
        return None
    return "<div class='grid'>" + "".join(c for c in cells if c) + "</div>"


def section(rows, config: dict, images: Path, figures=None) -> str:
    """HTML of the representations section ('' when the sweep has none).

    ``figures``: a :class:`harness.report.parallel.FigurePool` holding :func:`figure_jobs` (else drawn here).
    """
    from .page import LEGEND, _figure, _table
    from .parallel import drawn

    reps = _rep_rows(rows)
    if not reps:
        return ""
    parts = ["<h2>Representations at equal storage</h2>",
             "<p>Every representation of <code>representations</code> (<code>harness.representations</code>: SH, "
             "Geomerics non-linear L1, ZH3, ambient cube, ambient dice, spherical Gaussians) fitted to the same "
             "lighting, shaded at the same G-buffer normals and judged against the same reference as the SH points. "
             "x = floats stored per colour channel; the grey curve joins the quadrature SH degrees at (L+1)² floats. "
             "min E / mean E is the lowest irradiance over the sphere relative to its mean (below 0: negative, "
             "ringing).</p>"]
    header, table = representation_table(rows)
    parts.append(_table(header, table, left=1))
    for scene in dict.fromkeys(r["scene"] for r in reps):
        parts.append(_figure(drawn(figures, ("floats", scene), error_vs_floats, rows, scene),
                             f"{scene}: error vs floats per channel, per envmap."))
    names = list(dict.fromkeys(r["representation"] for r in reps))
    parts.append(f"<h3>Images per representation</h3><p>Columns: GT, then {html.escape(', '.join(names))}; "
                 f"error maps below each (legend {LEGEND}).</p>")
    for scene in dict.fromkeys(r["scene"] for r in reps):
        for env in dict.fromkeys(r["envmap"] for r in reps if r["scene"] == scene):
            base = image_stem(scene, env)
            grid = images_grid(images, base, tuple(names))
            if grid is None:
                continue
            parts.append(f"<details><summary>{html.escape(scene)} / {html.escape(env)}</summary>"
                         f"<figure>{grid}<figcaption>{html.escape(base)}</figcaption></figure></details>")
    return "\n".join(parts)
