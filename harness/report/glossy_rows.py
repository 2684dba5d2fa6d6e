"""The material rows of a sweep as the glossy section reads them: materials, groups, curves per method.

Shared by the section's tables (:mod:`harness.report.glossy`) and its figures
(:mod:`harness.report.glossy_figures`).
"""

from __future__ import annotations

import math

import numpy as np

from .cells import ErrorCell, error_cell

THRESHOLDS = (0.01, 0.05, 0.10)  # the headline: degree needed for 1 %, 5 % and 10 %
DECOMPOSITION_DEGREES = (2, 4, 8, 16)  # the engines' nine coefficients, then doublings to the sweep's usual top
IMAGE_DEGREES = (2, 8, 16)  # the degrees the sweep writes glossy images for (harness.sweep.glossy)
ZONAL_METHODS = ("zonal", "zonal-frostbite", "zonal-filament")
EXACT = "sh-exact-brdf"
SPLIT_SUM = "split-sum"
Z_FLAG = 3.0  # |z| above this: the reference and Mitsuba disagree by more than three standard errors
FOCUS_ALPHA = 0.3  # the findings sentence's lobe (the gate's middle α), or the swept α nearest to it
FOCUS_DEGREE = 8  # ... and degree (the sweep's usual top of the diffuse part), or the largest swept below
FOCUS_THRESHOLD = 0.05  # ... and the threshold of its "within on every map from degree d" (the middle one)


def material_alpha(material: str) -> float | None:
    """The GGX α of a single-lobe material (``mirror``: 0); None for any other (``plastic``, ``diffuse``)."""
    from ..errors import UserError
    from ..materials import parse_material

    try:
        parsed = parse_material(material)
    except (UserError, ValueError, TypeError):
        return None
    if parsed.kind == "mirror":
        return 0.0
    return float(parsed.alpha) if parsed.kind == "ggx" and parsed.alpha is not None else None


def _rows(rows) -> list[dict]:
    """The material rows of ``rows`` (a :class:`~harness.report.data.ReportData` or row dicts)."""
    if hasattr(rows, "material_rows"):
        return rows.material_rows
    return [r for r in rows if (r.get("material") or "diffuse") != "diffuse"]


def materials(rows) -> list[str]:
    """The materials of the rows: single lobes by α (mirror first), then the others in order of appearance."""
    names = list(dict.fromkeys(r["material"] for r in _rows(rows)))
    lobes = sorted((m for m in names if material_alpha(m) is not None), key=material_alpha)
    return lobes + [m for m in names if material_alpha(m) is None]


def _label(material: str) -> str:
    alpha = material_alpha(material)
    if material == "mirror":
        return "mirror (α = 0)"
    return f"α = {alpha:g}" if alpha is not None else material


def _groups(rows) -> list[tuple[str, str, str]]:
    """(material, scene, envmap) of every material group, materials in :func:`materials` order."""
    rows = _rows(rows)
    order = {m: i for i, m in enumerate(materials(rows))}
    seen = list(dict.fromkeys((r["material"], r["scene"], r["envmap"]) for r in rows))
    return sorted(seen, key=lambda g: order[g[0]])


def _curves(rows) -> dict:
    """{(material, scene, envmap, glossy_method): {degree: row}} (split-sum: degree None)."""
    out = {}
    for r in _rows(rows):
        degree = r.get("degree")
        degree = None if degree is None or (isinstance(degree, float) and math.isnan(degree)) else int(degree)
        out.setdefault((r["material"], r["scene"], r["envmap"], r.get("glossy_method")), {})[degree] = r
    return out


def _shown(cell: ErrorCell | None) -> float | None:
    """A cell as decisions count it: its value when resolved, else its upper bound (None when neither)."""
    if cell is None:
        return None
    v = cell.value if cell.resolved else cell.upper
    return float(v) if v is not None and math.isfinite(float(v)) else None


def _swept(rows) -> list[int]:
    return sorted({int(r["degree"]) for r in _rows(rows) if r.get("degree") is not None
                   and not (isinstance(r["degree"], float) and math.isnan(r["degree"]))})


def best_zonal_method(rows, material: str) -> str | None:
    """The zonal variant of ``material`` with the smallest median error over its groups at the largest degree.

    Unresolved points count at their upper bound; None when the material has no zonal point. Ties go to
    the first of :data:`ZONAL_METHODS` (the reflection vector before the dominant-direction lerps).
    """
    curves = _curves(rows)
    scores = {}
    for method in ZONAL_METHODS:
        mine = [c for (m, _, _, g), c in curves.items() if m == material and g == method and c]
        if not mine:
            continue
        top = max(d for c in mine for d in c if d is not None)
        shown = [_shown(error_cell(c.get(top))) for c in mine]
        shown = [s for s in shown if s is not None]
        if shown:
            scores[method] = float(np.median(shown))
    return min(scores, key=lambda m: (scores[m], ZONAL_METHODS.index(m))) if scores else None
