"""Matplotlib figures of a sweep, returned as PNG bytes."""

from __future__ import annotations

import io
import math

import numpy as np

from ..sh.convolution import truncation_bound


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plain_log_labels(fig) -> None:
    """Plain-text tick labels: mathtext labels of log axes cost seconds per figure."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    label = FuncFormatter(lambda v, _: f"{v:g}")
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_scale() == "log":
                axis.set_major_locator(LogLocator(base=10, numticks=6))
                axis.set_major_formatter(label)
                axis.set_minor_locator(NullLocator())


def _png(fig) -> bytes:
    _plain_log_labels(fig)
    # no tight_layout: on grids of log axes it costs seconds per figure
    height = fig.get_size_inches()[1]
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.35 / height + 0.02, top=1 - 0.55 / height,
                        wspace=0.35, hspace=0.45)
    return figure_png(fig)


def figure_png(fig, dpi: int = 90) -> bytes:
    """A figure as a PNG with an adaptive 256-colour palette (line art has few colours: a palette PNG is a
    fraction of an RGB one), quantised from the Agg canvas itself (no intermediate RGB PNG to encode and
    decode again); closes it.

    Fast octree quantisation and zlib level 6 rather than median cut with PNG ``optimize``: about as small,
    several times faster, and a mean colour error of about 1 of 255, invisible on line art
    (docs/performance.md has the measurement).
    """
    from PIL import Image

    fig.set_dpi(dpi)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
    _plt().close(fig)
    small = Image.fromarray(rgb).quantize(colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    out = io.BytesIO()
    small.save(out, format="PNG", compress_level=6)
    return out.getvalue()


def _finite(v):
    return v is not None and isinstance(v, float) and math.isfinite(v) and v > 0


def _unshadowed(r) -> bool:
    """Classic SH shading (rows written before the transport axis have none)."""
    return r.get("transport", "unshadowed") == "unshadowed"


def _resolved(r) -> bool:
    """Rows without the column (older files) count as resolved."""
    return r.get("resolved", True) is not False


def _curve(ax, rs, x: str, metric: str, style: str, label=None, **kw):
    """A curve of ``metric`` against ``x``: filled markers where resolved, open ``v`` markers at the
    one-sided 95 % upper bound (``rel_rmse_upper``) where not; the line joins value-or-bound.

    Returns the line (None when nothing is finite).
    """
    bounded = metric == "rel_rmse_debiased"
    pts = []
    for r in sorted(rs, key=lambda r: r[x]):
        ok = _resolved(r) or not bounded
        y = r[metric] if ok else r.get("rel_rmse_upper")
        if _finite(y):
            pts.append((r[x], y, ok))
    if not pts:
        return None
    (line,) = ax.plot([p[0] for p in pts], [p[1] for p in pts], style, label=label, **kw)
    color = line.get_color()
    open_pts = [(p[0], p[1]) for p in pts if not p[2]]
    if open_pts:
        line.set_markevery([i for i, p in enumerate(pts) if p[2]])
        ax.plot(*zip(*open_pts), "v", mfc="none", mec=color, ms=5, ls="none")
    return line


def _shown_degrees(degrees):
    wanted = [d for d in degrees if d in (0, 1, 2, 4, 8)]
    if max(degrees) not in wanted:
        wanted.append(max(degrees))
    return wanted


def _degree_axis(ax, title: str, metric: str) -> None:
    """Log error axis against SH degree, in the report's style."""
    ax.set_yscale("log")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("SH degree L", fontsize=8)
    ax.set_ylabel(metric, fontsize=8)
    ax.grid(True, alpha=0.25)
    ax.tick_params(labelsize=7)


def _finish_grid(axes, used: int, n_cols: int) -> None:
    """Blank the unused cells of a subplot grid; legend in the first."""
    for k in range(used, axes.size):
        axes[k // n_cols, k % n_cols].axis("off")
    axes[0, 0].legend(fontsize=6)


def _add_bands(ax, bands, colors, alpha: float = 0.2) -> None:
    """Filled polygons (spread bands) as one collection: one artist per panel, not one per curve."""
    if not bands:
        return
    from matplotlib.collections import PolyCollection

    ax.add_collection(PolyCollection(bands, facecolors=colors, edgecolors="none", alpha=alpha), autolim=True)


def _add_levels(ax, levels) -> None:
    """Dotted horizontal lines [(y, colour, an x on the curve)] across the panel, as one collection
    (``axhline`` per line costs an autoscale each); their y values count for the axis limits."""
    if not levels:
        return
    ax.update_datalim([(x, y) for y, _, x in levels])
    ax.hlines([y for y, _, _ in levels], 0, 1, transform=ax.get_yaxis_transform(), colors=[c for _, c, _ in levels],
              linestyles=":", linewidths=0.8)


def mc_series(data, scene: str, metric: str = "rel_rmse_debiased") -> tuple[dict, dict]:
    """The MC curves of ``scene`` (window none, unshadowed) from aggregated points.

    Returns ``series`` {(envmap, sampler, degree): {N: finite positive values over seeds}} -- a point's
    one-sided 95 % upper bound where ``metric`` is the debiased error and the point is unresolved -- and
    ``unresolved`` {(envmap, sampler, degree): {N: how many of those values are bounds}}.
    """
    series, unresolved = {}, {}
    for key in data.mc.keys():
        s, envmap, sampler, window, transport, degree, n = key
        if s != scene or window != "none" or transport != "unshadowed":
            continue
        p = data.mc.get(key)
        bounded = ~p["resolved"] if metric == "rel_rmse_debiased" else np.zeros(len(p["resolved"]), bool)
        value = np.where(bounded, p["rel_rmse_upper"], p[metric])
        keep = np.isfinite(value) & (value > 0)
        if keep.any():
            series.setdefault((envmap, sampler, degree), {})[n] = value[keep]
            unresolved.setdefault((envmap, sampler, degree), {})[n] = int((bounded & keep).sum())
    return series, unresolved


def error_vs_samples(rows, scene: str, metric: str = "rel_rmse_debiased") -> bytes | None:
    """Log-log error vs N: rows = envmaps, columns = samplers, a line per degree (median, min-max band).

    ``rows``: row dicts or a :class:`harness.report.data.ReportData`; the MC points are aggregated per
    (envmap, sampler, degree, N) first, so the figure's size does not grow with the seeds.
    """
    from .data import as_report_data

    data = as_report_data(rows)
    rows = data.rows
    series, unresolved = mc_series(data, scene, metric)
    if not series:
        return None
    mc = [{"envmap": k[0], "sampler": k[1], "degree": k[2]} for k in series]
    plt = _plt()
    envmaps = list(dict.fromkeys(r["envmap"] for r in mc))
    samplers = list(dict.fromkeys(r["sampler"] for r in mc))
    degrees = _shown_degrees(sorted({r["degree"] for r in mc}))
    quad = {(r["envmap"], r["degree"]): r[metric] for r in rows
            if r["method"] == "quadrature" and r["scene"] == scene and r["window"] == "none" and _unshadowed(r)}
    # one x range for every panel, set once: sharex=True re-limits all panels at each panel's autoscale
    ns_all = [n for by_n in series.values() for n in by_n]
    lo, hi = math.log10(min(ns_all)), math.log10(max(ns_all))
    pad = 0.05 * (hi - lo) if hi > lo else 0.5
    fig, axes = plt.subplots(len(envmaps), len(samplers), figsize=(3.1 * len(samplers), 2.5 * len(envmaps)),
                             squeeze=False)
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(degrees)))
    for i, env in enumerate(envmaps):
        for j, sampler in enumerate(samplers):
            ax = axes[i, j]
            bands, band_colors, levels = [], [], []
            for color, degree in zip(colors, degrees):
                by_n = series.get((env, sampler, degree))
                if not by_n:
                    continue
                ns = sorted(by_n)
                med = [np.median(by_n[n]) for n in ns]
                # the min-max band over seeds: one polygon (all of the panel's bands are one collection)
                bands.append(list(zip(ns, [min(by_n[n]) for n in ns])) + list(zip(ns[::-1], [max(by_n[n]) for n in ns[::-1]])))
                band_colors.append(color)
                solid = [k for k, n in enumerate(ns) if 2 * unresolved[(env, sampler, degree)][n] < len(by_n[n])]
                ax.plot(ns, med, "o-", color=color, ms=3, lw=1.2, label=f"L={degree}", markevery=solid)
                bounds = [(n, m) for k, (n, m) in enumerate(zip(ns, med)) if k not in solid]
                if bounds:  # most seeds unresolved: the median of their upper bounds, open marker
                    ax.plot(*zip(*bounds), "v", mfc="none", mec=color, ms=5, ls="none")
                if _finite(quad.get((env, degree))):
                    levels.append((quad[(env, degree)], color, ns[0]))
                if degree == degrees[-1] and len(ns) > 1:
                    ref = med[0] * (np.array(ns, float) / ns[0]) ** -0.5
                    ax.plot(ns, ref, "k--", lw=0.8, label="N^-1/2" if (i, j) == (0, 0) else None)
            _add_bands(ax, bands, band_colors)
            _add_levels(ax, levels)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlim(10 ** (lo - pad), 10 ** (hi + pad))
            ax.grid(True, alpha=0.25)
            if i == 0:
                ax.set_title(sampler, fontsize=9)
            if j == 0:
                ax.set_ylabel(f"{env}\n{metric}", fontsize=8)
            if i == len(envmaps) - 1:
                ax.set_xlabel("MC samples N", fontsize=8)
            ax.tick_params(labelsize=7, labelbottom=i == len(envmaps) - 1)
    axes[0, 0].legend(fontsize=6, loc="upper right")
    fig.suptitle(f"{scene}: error vs sample count (median and min-max over seeds; dotted: quadrature)", fontsize=10)
    return _png(fig)


def error_vs_degree(rows, groups: dict, scene: str, metric: str = "rel_rmse_debiased") -> bytes | None:
    """Error vs degree per envmap: quadrature per window, best MC, GT noise floor, R&H bound."""
    q = [r for r in rows if r["method"] == "quadrature" and r["scene"] == scene and _unshadowed(r)]
    if not q:
        return None
    plt = _plt()
    envmaps = list(dict.fromkeys(r["envmap"] for r in q))
    windows = list(dict.fromkeys(r["window"] for r in q))
    n_cols = min(len(envmaps), 5)
    n_rows = math.ceil(len(envmaps) / n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(3.2 * n_cols, 2.8 * n_rows), squeeze=False)
    for k, env in enumerate(envmaps):
        ax = axes[k // n_cols, k % n_cols]
        for window in windows:
            _curve(ax, [r for r in q if r["envmap"] == env and r["window"] == window], "degree", metric,
                   "o-" if window == "none" else ".--", ms=3, lw=1.2 if window == "none" else 0.9,
                   label=f"quadrature ({window})" if window != "none" else "quadrature")
        degrees = sorted({r["degree"] for r in q})
        bound = [truncation_bound(d) for d in degrees]
        ax.plot(degrees, bound, "k:", lw=1, label="R&H clamped-cosine bound")
        info = groups.get(f"{scene} / {env}", {})
        floor = info.get("gt_noise_rel_rmse")
        exact = (info.get("reference") or {}).get("used")
        if floor:
            ax.axhline(floor, color="tab:red", lw=1, ls="-.",
                       label="exact reference accuracy" if exact else "GT noise floor")
        if any(not _resolved(r) for r in q if r["envmap"] == env):
            ax.plot([], [], "v", mfc="none", mec="k", ls="none", label="unresolved: 95 % upper bound")
        _degree_axis(ax, env, metric)
    _finish_grid(axes, len(envmaps), n_cols)
    fig.suptitle(f"{scene}: error vs SH degree", fontsize=10)
    return _png(fig)


def window_tradeoff(rows, scene: str) -> bytes | None:
    """Per envmap: error and min irradiance vs degree for each window."""
    q = [r for r in rows if r["method"] == "quadrature" and r["scene"] == scene and _unshadowed(r)]
    windows = list(dict.fromkeys(r["window"] for r in q))
    if len(windows) < 2:
        return None
    plt = _plt()
    envmaps = list(dict.fromkeys(r["envmap"] for r in q))
    fig, axes = plt.subplots(2, len(envmaps), figsize=(3.0 * len(envmaps), 5.0), squeeze=False, sharex=True)
    for k, env in enumerate(envmaps):
        for window in windows:
            pts = sorted((r["degree"], r["rel_rmse_debiased"], r["sphere_min_irradiance_rel"])
                         for r in q if r["envmap"] == env and r["window"] == window)
            if not pts:
                continue
            d, e, m = zip(*pts)
            axes[0, k].plot(d, e, ".-", lw=1, label=window)
            axes[1, k].plot(d, m, ".-", lw=1, label=window)
        axes[0, k].set_yscale("log")
        axes[0, k].set_title(env, fontsize=9)
        axes[1, k].axhline(0, color="k", lw=0.6)
        axes[1, k].set_xlabel("SH degree L", fontsize=8)
        for ax in axes[:, k]:
            ax.grid(True, alpha=0.25)
            ax.tick_params(labelsize=7)
    axes[0, 0].set_ylabel("rel_rmse_debiased", fontsize=8)
    axes[1, 0].set_ylabel("min E / mean E (sphere)", fontsize=8)
    axes[0, 0].legend(fontsize=6)
    fig.suptitle(f"{scene}: windowing - error cost vs ringing (negative irradiance)", fontsize=10)
    return _png(fig)


TRANSPORT_STYLE = {"unshadowed": ("tab:gray", "o-"), "shadowed": ("tab:blue", "s-"),
                   "interreflected": ("tab:orange", "^-")}


def _depth_label(depth) -> str:
    return "max_depth -1" if depth == -1 else f"max_depth {depth}"


def transport_comparison(rows, scene: str, metric: str = "rel_rmse_debiased") -> bytes | None:
    """Unshadowed SH vs shadowed vs interreflected PRT: error vs degree per envmap (quadrature, no window).

    Each transport is judged against its own ground truth (``gt_max_depth``,
    solid); dashed: unshadowed and shadowed against the interreflected GT;
    dash-dot: the GTs' noise floors; dotted: the PRT estimate's own Monte
    Carlo noise (``transfer_noise_rel_rmse``).
    """
    q = [r for r in rows if r["method"] == "quadrature" and r["scene"] == scene and r["window"] == "none"]
    prt_envmaps = list(dict.fromkeys(r["envmap"] for r in q if not _unshadowed(r)))
    if not prt_envmaps:
        return None
    plt = _plt()
    n_cols = min(len(prt_envmaps), 5)
    n_rows = math.ceil(len(prt_envmaps) / n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(max(3.4 * n_cols, 6.4), 3.0 * n_rows), squeeze=False)
    for k, env in enumerate(prt_envmaps):
        ax = axes[k // n_cols, k % n_cols]
        mine = [r for r in q if r["envmap"] == env]
        floors = {}
        for transport, (color, style) in TRANSPORT_STYLE.items():
            mine_t = [r for r in mine if r.get("transport", "unshadowed") == transport]
            pts = sorted((r["degree"], r[metric], r.get("gt_max_depth"), r.get("transfer_noise_rel_rmse"))
                         for r in mine_t)
            pts = [p for p in pts if _finite(p[1]) or _finite(p[3])]
            if not pts:
                continue
            depth = pts[0][2]
            _curve(ax, mine_t, "degree", metric, style, color=color, ms=3, lw=1.2,
                   label=f"{transport} (vs GT {_depth_label(depth)})")
            noise = [(p[0], p[3]) for p in pts if _finite(p[3])]
            if noise:
                ax.plot(*zip(*noise), ":", color=color, lw=0.9)
            if transport != "interreflected":  # the same points against the interreflected GT
                cross = sorted((r["degree"], r.get("interreflected_gt_rel_rmse_debiased")) for r in mine
                               if r.get("transport", "unshadowed") == transport)
                cross_depth = next((r.get("gt_max_depth") for r in mine if r.get("transport") == "interreflected"), None)
                cross = [p for p in cross if _finite(p[1])]
                if cross and cross_depth is not None and cross_depth != depth:
                    ax.plot(*zip(*cross), "--", color=color, lw=0.9, alpha=0.8,
                            label=f"{transport} (vs GT {_depth_label(cross_depth)})")
            floor = next((r["gt_noise_rel_rmse"] for r in mine if r.get("gt_max_depth") == depth
                          and _finite(r.get("gt_noise_rel_rmse"))), None)
            if floor:
                floors[depth] = floor
        for depth, floor in floors.items():
            ax.axhline(floor, color="tab:red" if depth == 2 else "tab:purple", lw=0.9, ls="-.",
                       label=f"GT noise floor ({_depth_label(depth)})")
        _degree_axis(ax, env, metric)
    _finish_grid(axes, len(prt_envmaps), n_cols)
    fig.suptitle(f"{scene}: unshadowed SH vs shadowed vs interreflected PRT", fontsize=10)
    return _png(fig)


# ------------------------------------------------------------------ the page's opening figures
OVERVIEW_SIZE = (6.6, 3.7)  # inches at OVERVIEW_DPI: 660 x 370 px, two side by side on a 1400 px screen
OVERVIEW_DPI = 100


def _shown(r) -> float | None:
    """A point as the figures draw it: its error, or its one-sided 95 % upper bound when unresolved."""
    y = r.get("rel_rmse_debiased") if _resolved(r) else r.get("rel_rmse_upper")
    return float(y) if _finite(y) else None


def _overview_png(fig) -> bytes:
    _plain_log_labels(fig)
    from matplotlib.ticker import LogLocator

    for ax in fig.axes:  # under two decades, decades alone leave one or two labels: add 2 and 5
        lo, hi = ax.get_ylim()
        if ax.get_yscale() == "log" and lo > 0 and math.log10(hi / lo) < 2:
            ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    fig.subplots_adjust(left=0.11, right=0.73, bottom=0.14, top=0.90)
    return figure_png(fig, dpi=OVERVIEW_DPI)


def overview_degree(rows, groups: dict) -> bytes | None:
    """Error vs SH degree, one curve per scene: median over envmaps (line), min-max over envmaps (band).

    Unshadowed quadrature without window. An unresolved point counts at its upper bound and draws an
    open ``v`` at the largest such bound of its degree; dash-dot: each path-traced scene's median GT
    noise floor; dotted: the Ramamoorthi-Hanrahan clamped-cosine truncation bound.
    """
    q = [r for r in rows if r["method"] == "quadrature" and r.get("window") == "none" and _unshadowed(r)
         and r.get("degree") is not None]
    if not q:
        return None
    plt = _plt()
    scenes = list(dict.fromkeys(r["scene"] for r in q))
    fig, ax = plt.subplots(figsize=OVERVIEW_SIZE)
    colors = plt.cm.tab10(np.arange(len(scenes)) % 10)
    degrees = sorted({r["degree"] for r in q})
    for color, scene in zip(colors, scenes):
        mine = [r for r in q if r["scene"] == scene]
        by_d = {}
        for r in mine:
            y = _shown(r)
            if y is not None:
                by_d.setdefault(r["degree"], []).append((y, _resolved(r)))
        ds = sorted(by_d)
        if not ds:
            continue
        med = [float(np.median([y for y, _ in by_d[d]])) for d in ds]
        _add_bands(ax, [list(zip(ds, [min(y for y, _ in by_d[d]) for d in ds]))
                        + list(zip(ds[::-1], [max(y for y, _ in by_d[d]) for d in ds[::-1]]))], [color], alpha=0.1)
        exact = all(r.get("reference") == "exact" for r in mine)
        ax.plot(ds, med, "o-", color=color, ms=3, lw=1.3, label=scene + (" (exact ref.)" if exact else ""))
        bounds = [(d, max(y for y, ok in by_d[d] if not ok)) for d in ds if any(not ok for _, ok in by_d[d])]
        if bounds:
            ax.plot(*zip(*bounds), "v", mfc="none", mec=color, ms=6, ls="none")
        floors = [(groups.get(f"{scene} / {env}") or {}).get("gt_noise_rel_rmse")
                  for env in dict.fromkeys(r["envmap"] for r in mine)]
        floors = [f for f in floors if _finite(f)]
        if floors and not exact:
            ax.axhline(float(np.median(floors)), color=color, lw=0.9, ls="-.")
    ax.plot(degrees, [truncation_bound(d) for d in degrees], "k:", lw=1, label="R&H truncation bound")
    ax.plot([], [], "k-.", lw=0.9, label="GT noise floor (median)")
    if any(not _resolved(r) for r in q):
        ax.plot([], [], "v", mfc="none", mec="k", ls="none", label="unresolved: 95 % upper bound")
    _degree_axis(ax, "Error vs SH degree per scene (quadrature; band: min-max over envmaps)", "rel_rmse_debiased")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    return _overview_png(fig)


def overview_samples(data, scene: str, degree: int, groups: dict) -> bytes | None:
    """Error vs MC sample count N on ``scene`` at ``degree``, one curve per sampler.

    Per sampler and N: the median over seeds per envmap (a point counts at its upper bound when most
    seeds are unresolved: open ``v``), then the median over envmaps (the per-envmap curves are in the
    scene's own section); black
    dotted: the quadrature error (N -> infinity), median over envmaps; dash-dot: the median GT noise
    floor when a path tracer judged the scene; dashed: slope N^-1/2.
    """
    from .cells import mc_median_cell

    keys = [k for k in data.mc.keys() if k[0] == scene and k[3] == "none" and k[4] == "unshadowed" and k[5] == degree]
    if not keys:
        return None
    plt = _plt()
    samplers = list(dict.fromkeys(k[2] for k in keys))
    fig, ax = plt.subplots(figsize=OVERVIEW_SIZE)
    colors = plt.cm.tab10(np.arange(len(samplers)) % 10)
    counts = sorted({k[6] for k in keys})
    starts = []
    for color, sampler in zip(colors, samplers):
        by_n = {}
        for k in keys:
            if k[2] != sampler:
                continue
            cell = mc_median_cell(data.mc.get(k))
            y = None if cell is None else (cell.value if cell.resolved else cell.upper)
            if _finite(y):
                by_n.setdefault(k[6], []).append((y, cell.resolved))
        ns = sorted(by_n)
        if not ns:
            continue
        med = [float(np.median([y for y, _ in by_n[n]])) for n in ns]  # no band: four overlapping ones hide the lines
        ax.plot(ns, med, "o-", color=color, ms=3, lw=1.3, label=sampler)
        starts.append((ns[0], med[0]))
        bounds = [(n, max(y for y, ok in by_n[n] if not ok)) for n in ns if any(not ok for _, ok in by_n[n])]
        if bounds:
            ax.plot(*zip(*bounds), "v", mfc="none", mec=color, ms=6, ls="none")
    quad = [_shown(r) for r in data.rows if r["method"] == "quadrature" and r["scene"] == scene
            and r.get("window") == "none" and _unshadowed(r) and r.get("degree") == degree]
    quad = [y for y in quad if y is not None]
    if quad:
        ax.axhline(float(np.median(quad)), color="k", lw=1.1, ls=":", label="quadrature (N → ∞)")
    envmaps = list(dict.fromkeys(k[1] for k in keys))
    infos = [groups.get(f"{scene} / {env}") or {} for env in envmaps]
    floors = [i.get("gt_noise_rel_rmse") for i in infos if not (i.get("reference") or {}).get("used")]
    floors = [f for f in floors if _finite(f)]
    if floors:
        ax.axhline(float(np.median(floors)), color="tab:red", lw=0.9, ls="-.", label="GT noise floor (median)")
    if len(counts) > 1 and starts:  # through the highest curve's first point
        n0, y0 = max(starts, key=lambda p: p[1])
        ns = np.array([n for n in counts if n >= n0], float)
        ax.plot(ns, y0 * (ns / n0) ** -0.5, "k--", lw=0.8, label="N^-1/2")
    if any(not p["resolved"].all() for p in (data.mc.get(k) for k in keys)):
        ax.plot([], [], "v", mfc="none", mec="k", ls="none", label="unresolved: 95 % upper bound")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("MC samples N", fontsize=8)
    ax.set_ylabel("rel_rmse_debiased", fontsize=8)
    ax.set_title(f"Error vs N per sampler ({scene}, degree {degree}; median over envmaps)", fontsize=9)
    ax.grid(True, alpha=0.25)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    return _overview_png(fig)
