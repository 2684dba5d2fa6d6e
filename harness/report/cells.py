"""How the report states a number: error cells (a value, or its bound when unresolved) and findings.

Shared by the summary, the findings, the page and the glossy section, so that each of them
imports these from here rather than from one another. No cell ever reads ``0.00 %``
(:func:`harness.metrics.format_error`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..metrics import format_error


@dataclass(frozen=True)
class ErrorCell:
    """A relative error as the report shows it: the value if resolved, else ``< upper``."""

    value: float | None
    upper: float | None = None
    resolved: bool = True

    def __str__(self) -> str:
        return format_error(self.value, self.upper, self.resolved)


def error_cell(row: dict | None, metric: str = "rel_rmse_debiased") -> ErrorCell | None:
    """The display cell of one point (its upper bound when unresolved); None without a row."""
    if row is None:
        return None
    value = row.get(metric)
    if metric != "rel_rmse_debiased":  # other judgements carry no bound of their own
        return ErrorCell(value)
    return ErrorCell(value, row.get("rel_rmse_upper"), row.get("resolved", True) is not False)


def median_cell(rs: list[dict]) -> ErrorCell | None:
    """Median over points (MC seeds): resolved when most of them are; else the median upper bound."""
    if not rs:
        return None
    resolved = sum(1 for r in rs if r.get("resolved", True) is not False) * 2 > len(rs)
    return ErrorCell(_median(r.get("rel_rmse_debiased") for r in rs),
                     _median(r.get("rel_rmse_upper") for r in rs), resolved)


def _median(values):
    """Median of the finite values (None, NaN and inf left out); None if there is none."""
    v = np.asarray([np.nan if x is None else x for x in values] if not isinstance(values, np.ndarray) else values,
                   float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else None


def mc_median_cell(points: dict | None) -> ErrorCell | None:
    """:func:`median_cell` of aggregated MC points (:class:`harness.report.data.McAggregate` arrays)."""
    if points is None or not len(points["resolved"]):
        return None
    resolved = int(points["resolved"].sum()) * 2 > len(points["resolved"])
    return ErrorCell(_median(points["rel_rmse_debiased"]), _median(points["rel_rmse_upper"]), resolved)


def _plain(value):
    return None if value is None else ErrorCell(value)


def format_cell(value) -> str:
    """Text of a table cell: errors via :func:`harness.metrics.format_error` (never ``0.00 %``)."""
    if value is None:
        return "–"
    if isinstance(value, float):
        return format_error(value)
    return str(value)


@dataclass(frozen=True)
class Finding:
    """One sentence of the findings and the numbers it states.

    ``topic``: {"degree", "samplers", "model", "prt", "glossy", "resolution"}; ``numbers``: what the
    sentence says, by name (relative errors as fractions, counts as ints).
    """

    topic: str
    text: str
    numbers: dict = field(default_factory=dict)


@dataclass(frozen=True)
class _Cell:
    """A point as the report shows it: ``shown`` is its error, or its 95 % upper bound when unresolved."""

    shown: float
    resolved: bool


def _cell(value, upper, resolved) -> _Cell | None:
    shown = value if resolved else upper
    if shown is None or not math.isfinite(float(shown)):
        return None
    return _Cell(float(shown), bool(resolved))


def _row_cell(r: dict) -> _Cell | None:
    resolved = r.get("resolved", True) is not False
    return _cell(r.get("rel_rmse_debiased"), r.get("rel_rmse_upper"), resolved)


def _pct(value: float) -> str:
    return format_error(value)


def _num(value: float) -> str:
    return format_error(value).removesuffix(" %")


def _span(cells) -> tuple[str, dict]:
    """The text and numbers of a set of points' errors.

    All resolved: ``lo–hi %`` (min and max). Any unresolved: ``at most hi %`` with hi the largest
    shown number (errors and upper bounds alike) -- true of every point, whereas a lower end
    would not be (an unresolved error may lie anywhere below its bound).
    """
    cells = [c for c in cells if c is not None]
    lo, hi = min(c.shown for c in cells), max(c.shown for c in cells)
    unresolved = sum(not c.resolved for c in cells)
    numbers = {"lo": lo, "hi": hi, "points": len(cells), "unresolved": unresolved}
    if unresolved:
        which = f"all {len(cells)}" if unresolved == len(cells) else f"{unresolved} of {len(cells)}"
        return f"at most {_pct(hi)} ({which} unresolved: upper bounds)", numbers
    if _num(lo) == _num(hi):
        return _pct(hi), numbers
    return f"{_num(lo)}–{_pct(hi)}", numbers
