"""The glossy section's figures: error against degree per α, and the decomposition per material."""

from __future__ import annotations

import math

import numpy as np

from .cells import error_cell
from .glossy_rows import (EXACT, SPLIT_SUM, _curves, _groups, _label, _rows, _shown, _swept, best_zonal_method,
                          material_alpha, materials)


def _lobe_curves(rows):
    """The single-lobe materials in α order and their colours (viridis, mirror darkest)."""
    from .plots import _plt

    lobes = [m for m in materials(rows) if material_alpha(m) is not None]
    colors = _plt().cm.viridis(np.linspace(0, 0.9, max(len(lobes), 1)))
    return lobes, dict(zip(lobes, colors))


def error_vs_degree_figure(rows) -> bytes | None:
    """Error vs SH degree per envmap (columns), one curve per α: ``sh-exact-brdf`` (top), best zonal (bottom).

    Solid: the scene with the most single-lobe materials (the sphere); dashed: the lobes of other scenes.

    Filled markers where resolved, open ``v`` at the 95 % upper bound where not (:func:`harness.report.plots._curve`);
    dotted levels: each α's split-sum error (an open ``v`` at the right edge when that is a bound).
    """
    from .plots import _add_levels, _curve, _degree_axis, _plt

    rows = _rows(rows)
    lobes, colors = _lobe_curves(rows)
    curves = _curves(rows)
    pairs = list(dict.fromkeys((m, s) for m, s, e in _groups(rows) if m in lobes))
    envmaps = list(dict.fromkeys(e for m, s, e in _groups(rows) if m in lobes))
    if not pairs:
        return None
    counts = {}
    for _, scene in pairs:
        counts[scene] = counts.get(scene, 0) + 1
    main = max(counts, key=counts.get)  # the scene of most lobes (the sphere): solid; the others dashed
    best = {m: best_zonal_method(rows, m) for m in lobes}
    plt = _plt()
    n = len(envmaps)
    fig, axes = plt.subplots(2, n, figsize=(2.9 * n + LEGEND_INCHES + 0.6, 5.6), squeeze=False, sharey=True)
    top = max(_swept(rows))
    any_bound = False
    for j, envmap in enumerate(envmaps):
        for i, which in enumerate((EXACT, "zonal")):
            ax = axes[i, j]
            levels = []
            for material, scene in pairs:
                method = EXACT if which == EXACT else best[material]
                curve = curves.get((material, scene, envmap, method), {})
                points = [dict(r, degree=d) for d, r in curve.items() if d is not None]
                label = (_label(material) + ("" if scene == main else f", {scene}")
                         + ("" if which == EXACT or not method else f" ({method})"))
                if points:
                    _curve(ax, points, "degree", "rel_rmse_debiased", "o-" if scene == main else "s--",
                           color=colors[material], ms=2.5, lw=1.1, label=label)
                    any_bound |= any(r.get("resolved", True) is False for r in points)
                split = curves.get((material, scene, envmap, SPLIT_SUM), {}).get(None)
                cell = _shown(error_cell(split))
                if cell is not None and cell > 0:
                    levels.append((cell, colors[material], 0))
                    if split.get("resolved", True) is False:
                        ax.plot([top], [cell], "v", mfc="none", mec=colors[material], ms=5, ls="none")
                        any_bound = True
            _add_levels(ax, levels)
            title = envmap if i == 0 else ""
            _degree_axis(ax, title, f"{EXACT if which == EXACT else 'best zonal'}\nrel_rmse_debiased"
                         if j == 0 else "")
            if i == 0:
                ax.tick_params(labelbottom=False)
                ax.set_xlabel("")
    axes[0, -1].plot([], [], "k:", lw=0.8, label="split-sum (per α)")
    if any_bound:
        axes[0, -1].plot([], [], "v", mfc="none", mec="k", ls="none", label="unresolved: 95 % upper bound")
    for i in range(2):  # one legend a row, right of its last panel: the zonal row names each α's method
        handles, labels = [], []
        for ax in axes[i]:
            for h, lab in zip(*ax.get_legend_handles_labels()):
                if lab not in labels:
                    handles.append(h)
                    labels.append(lab)
        axes[i, -1].legend(handles, labels, loc="upper left", bbox_to_anchor=(1.03, 1.0), fontsize=6.5,
                           frameon=False)
    fig.suptitle("Glossy error vs SH degree, one curve per α", fontsize=10)
    return _png_right(fig, LEGEND_INCHES)


LEGEND_INCHES = 2.1  # the legends' strip right of the panels ("α = 0.05 (zonal-frostbite)" at 6.5 pt)


def _png_right(fig, legend_inches: float) -> bytes:
    """The figure as a compact PNG (:func:`harness.report.plots.figure_png`), room on the right for legends."""
    width, height = fig.get_size_inches()
    return _finish(fig, left=0.8 / width, right=1 - legend_inches / width, bottom=0.5 / height,
                   top=1 - 0.55 / height, wspace=0.12, hspace=0.3)


def _finish(fig, **margins) -> bytes:
    """Plain log labels (2 and 5 as well on axes spanning under two decades, as the opening figures do),
    the margins, and the compact PNG."""
    from matplotlib.ticker import LogLocator

    from .plots import _plain_log_labels, figure_png

    from matplotlib.ticker import MaxNLocator

    _plain_log_labels(fig)
    for ax in fig.axes:
        if ax.get_xscale() == "linear":  # SH degrees are integers
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        lo, hi = ax.get_ylim()
        if ax.get_yscale() == "log" and lo > 0 and math.log10(hi / lo) < 2:
            ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    fig.subplots_adjust(**margins)
    return figure_png(fig)


def decomposition_figure(rows) -> bytes | None:
    """One panel per material and scene: the parts of its error vs degree, median over envmaps, min-max band.

    Solid: the truncation error (``sh-exact-brdf`` against the reference); dashed: the best zonal method
    against the reference; dash-dot: the zonal excess (zonal against ``sh-exact-brdf``, noise-free);
    dotted level: split-sum against the reference (the n = v = r error). An unresolved point enters the
    median at its upper bound and draws an open ``v``.
    """
    from .plots import _add_bands, _degree_axis, _plt

    rows = _rows(rows)
    names = list(dict.fromkeys((m, s) for m, s, _ in _groups(rows)))  # a panel per material and scene
    if not names:
        return None
    curves = _curves(rows)
    plt = _plt()
    n_cols = min(len(names), 4)
    n_rows = math.ceil(len(names) / n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(3.2 * n_cols, 2.7 * n_rows + 0.4), squeeze=False)
    styles = {"trunc": ("tab:blue", "o-", f"(b) truncation: {EXACT} vs ref"),
              "zonal": ("tab:orange", "s--", "best zonal vs ref"),
              "excess": ("tab:green", "^-.", "(c) zonal vs sh-exact-brdf"),
              "split": ("tab:red", ":", "(a) n = v = r: split-sum vs ref")}
    for k, (material, scene) in enumerate(names):
        ax = axes[k // n_cols, k % n_cols]
        best = best_zonal_method(rows, material)
        mine = {key[1:]: c for key, c in curves.items() if key[0] == material and key[1] == scene}
        series = {"trunc": [c for (s, e, g), c in mine.items() if g == EXACT],
                  "zonal": [c for (s, e, g), c in mine.items() if g == best] if best else [],
                  "excess": [c for (s, e, g), c in mine.items() if g == best] if best else []}
        bands, band_colors = [], []
        for part, cs in series.items():
            color, style, label = styles[part]
            by_d = {}
            for c in cs:
                for d, r in c.items():
                    if d is None:
                        continue
                    if part == "excess":
                        v, ok = r.get("rel_rmse_vs_sh_exact"), True
                    else:
                        v, ok = _shown(error_cell(r)), r.get("resolved", True) is not False
                    if v is not None and math.isfinite(v) and v > 0:
                        by_d.setdefault(d, []).append((float(v), ok))
            ds = sorted(by_d)
            if not ds:
                continue
            med = [float(np.median([v for v, _ in by_d[d]])) for d in ds]
            bands.append(list(zip(ds, [min(v for v, _ in by_d[d]) for d in ds]))
                         + list(zip(ds[::-1], [max(v for v, _ in by_d[d]) for d in ds[::-1]])))
            band_colors.append(color)
            ax.plot(ds, med, style, color=color, ms=2.5, lw=1.1, label=label)
            bounds = [(d, max(v for v, ok in by_d[d] if not ok)) for d in ds if any(not ok for _, ok in by_d[d])]
            if bounds:
                ax.plot(*zip(*bounds), "v", mfc="none", mec=color, ms=5, ls="none")
        _add_bands(ax, bands, band_colors, alpha=0.12)
        split_rows = [c.get(None) for (s, e, g), c in mine.items() if g == SPLIT_SUM and c.get(None)]
        splits = [(_shown(error_cell(r)), r.get("resolved", True) is not False) for r in split_rows]
        splits = [(v, ok) for v, ok in splits if v is not None and v > 0]
        if splits:
            color, style, label = styles["split"]
            values = [v for v, _ in splits]
            ax.axhspan(min(values), max(values), color=color, alpha=0.08, lw=0)
            ax.axhline(float(np.median(values)), color=color, ls=":", lw=1.1, label=label)
            bounds = [v for v, ok in splits if not ok]
            if bounds:
                ax.plot([max(_swept(rows))], [max(bounds)], "v", mfc="none", mec=color, ms=5, ls="none")
        _degree_axis(ax, f"{material} ({scene})" + (f"; {best}" if best else ""),
                     "relative RMS" if k % n_cols == 0 else "")
    for k in range(len(names), axes.size):
        axes[k // n_cols, k % n_cols].axis("off")
    handles, labels = [], []
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.suptitle("Decomposition of the glossy error (median over envmaps, band: min–max)", fontsize=10)
    width, height = fig.get_size_inches()
    return _finish(fig, left=0.8 / width, right=0.99, bottom=0.85 / height, top=1 - 0.5 / height,
                   wspace=0.3, hspace=0.5)
