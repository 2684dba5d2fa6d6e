"""A benchmark run as data: the results file's schema, and the printed table."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import UserError
from .machine import Rates
from .suite import CaseResult

SCHEMA = "shbench-bench"
SCHEMA_VERSION = 1
SHADE_AHEAD_OF_SPHERICART = 5.0  # issue 16: shading stays 5-10x ahead of sphericart + numpy at its best thread setting
RATIO_TARGETS = (  # (baseline, target, least ratio baseline / ours, case kind or None for every kind)
    ("numpy", ">= 10x faster than numpy", 10.0, None),
    ("ducc0", "at or ahead of ducc0 (ducc0 / ours >= 1)", 1.0, None),
    ("sphericart", f">= {SHADE_AHEAD_OF_SPHERICART:g}x ahead of sphericart at its best", SHADE_AHEAD_OF_SPHERICART,
     "shade"),
    # issue 29: glossy SH shading (1080p, L8) within 2x of diffuse shading at the same size and degree
    ("diffuse", "within 2x of diffuse shading (diffuse / ours >= 0.5)", 0.5, "glossy_shade"),
)


@dataclass
class BenchResult:
    """Everything one ``shbench bench`` run measured."""

    created: str
    settings: dict
    machine: dict
    versions: dict
    rates: Rates
    cases: list[CaseResult]
    memory_check: dict | None = None
    peak_rss_bytes: int = 0
    wall_s: float = 0.0
    notes: list[str] = field(default_factory=list)
    first_calls: list[dict] = field(default_factory=list)  # fresh-process first projections (memory.py)
    scaling: dict | None = None  # cost-scaling table (scaling.py), with --scaling

    def case(self, case_id: str) -> CaseResult:
        for c in self.cases:
            if c.id == case_id:
                return c
        raise KeyError(case_id)

    def targets(self) -> list[dict]:
        """Each target of the issue: case, target, measured median, met."""
        out = []
        for c in self.cases:
            if c.target_s is not None:
                out.append({"case": c.id, "target_s": c.target_s, "median_s": c.ours.median_s,
                            "met": c.ours.median_s <= c.target_s})
        for name, text, threshold, kind in RATIO_TARGETS:
            for c in self.cases:
                if name in c.timings and kind in (None, c.kind):
                    ratio = c.ratios()[name]
                    out.append({"case": c.id, "target": text, "ratio": ratio,
                                "ratio_ci95": c.ratio_intervals()[name], "met": ratio >= threshold})
        for c in self.cases:
            if c.kind == "mc" and c.floor is not None:
                over = c.ours.median_s / c.floor.seconds(self.rates)
                out.append({"case": c.id, "target": "within 5x of its floor", "measured_over_floor": over,
                            "met": over <= 5.0})
        if self.memory_check is not None:
            out.append({"case": "memory: quadrature 4096x2048 L16", "limit_bytes": self.memory_check.get("limit_bytes"),
                        "peak_rss_bytes": self.memory_check.get("peak_rss_bytes"), "met": bool(self.memory_check.get("ok"))})
        for fc in self.first_calls:
            if fc.get("time_limit_s") is not None:
                out.append({"case": f"first call: quadrature {fc['width']}x{fc['height']} L{fc['degree']}",
                            "limit_bytes": fc.get("limit_bytes"), "time_limit_s": fc["time_limit_s"],
                            "peak_rss_bytes": fc.get("peak_rss_bytes"), "first_call_s": fc.get("first_call_s"),
                            "met": bool(fc.get("ok"))})
        return out

    def to_json(self) -> dict:
        return {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "created": self.created,
            "settings": self.settings,
            "machine": self.machine,
            "versions": self.versions,
            "rates": self.rates.to_json(),
            "cases": [c.to_json(self.rates) for c in self.cases],
            "memory_check": self.memory_check,
            "targets": self.targets(),
            "first_calls": list(self.first_calls),
            "scaling": self.scaling,
            "peak_rss_bytes": self.peak_rss_bytes,
            "wall_s": self.wall_s,
            "notes": list(self.notes),
        }


def check_results_document(doc) -> dict:
    """Validate a loaded results file's schema and version; return it.

    Raises :class:`UserError` for another kind of file or a version this
    harness does not know (newer files need a newer shbench).
    """
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise UserError(f"not a shbench bench results file (expected schema {SCHEMA!r})")
    version = doc.get("schema_version")
    if version != SCHEMA_VERSION:
        raise UserError(f"bench results schema_version {version!r} is not supported "
                        f"(this shbench reads version {SCHEMA_VERSION}); re-run `shbench bench`")
    return doc


def _ms(seconds: float) -> str:
    ms = seconds * 1e3
    if ms >= 100:
        return f"{ms:,.0f}"
    if ms >= 10:
        return f"{ms:.1f}"
    return f"{ms:.2f}"


def _ratio(value: float) -> str:
    return f"{value:.2f}" if value < 10 else f"{value:.1f}"  # ducc0's are near 1


def _interval(ci, before: str = "", after: str = "") -> str:
    """``lo-hi`` of a ratio's confidence interval (:meth:`CaseResult.ratio_intervals`), or "" for none."""
    return "" if ci is None else f"{before}{_ratio(ci[0])}-{_ratio(ci[1])}{after}"


def _target_lines(targets: list[dict]) -> list[str]:
    """'targets: n of m met', then each relative target (ducc0, sphericart, floor) and every missed ratio target
    (the time targets show in the table's target column)."""
    lines = [f"targets: {sum(t['met'] for t in targets)} of {len(targets)} met"]
    for t in targets:
        if "target" not in t:
            continue
        relative = any(word in t["target"] for word in ("ducc0", "sphericart", "floor", "diffuse"))
        if t["met"] and not relative:
            continue
        value = (f"{t['measured_over_floor']:.1f}x its floor" if "measured_over_floor" in t else
                 f"ratio {t['ratio']:.2f}{_interval(t.get('ratio_ci95'), ' (95% CI ', ')')}")
        lines.append(f"  {t['case']:<34} {t['target']}: {value} {'met' if t['met'] else 'MISSED'}")
    return lines


def format_table(result: BenchResult) -> str:
    """Fixed-width table: one line per implementation, times in ms, ratios to ours."""
    head = (f"{'case':<34} {'implementation':<21} {'median ms':>10} {'min ms':>9} {'n':>3} "
            f"{'x ours':>8} {'95% CI':>11} {'floor ms':>9} {'/floor':>7}  target")
    lines = [head, "-" * len(head)]
    for c in result.cases:
        ratios, intervals = c.ratios(), c.ratio_intervals()
        floor_s = c.floor.seconds(result.rates) if c.floor is not None else None
        for i, (name, t) in enumerate(c.timings.items()):
            label = c.id if i == 0 else ""
            if name == "ours":
                ratio = ci = ""
                floor = _ms(floor_s) if floor_s is not None else ""
                over = f"{t.median_s / floor_s:.1f}" if floor_s else ""
                target = ""
                if c.target_s is not None:
                    ok = "met" if t.median_s <= c.target_s else "MISSED"
                    target = f"<= {_ms(c.target_s)} ms {ok}"
            else:
                ratio, ci = f"{_ratio(ratios[name])}x", _interval(intervals[name])
                floor = over = target = ""
            lines.append(f"{label:<34} {name:<21} {_ms(t.median_s):>10} {_ms(t.min_s):>9} {len(t.seconds):>3} "
                         f"{ratio:>8} {ci:>11} {floor:>9} {over:>7}  {target}")
    r = result.rates
    lines.append("")
    lines.append(f"machine: {result.machine.get('cpu')}, {result.machine.get('drjit_threads')} Dr.Jit threads, "
                 f"variant {result.settings.get('variant')}; load average at start "
                 f"{result.settings.get('load_average_start')}")
    lines.append(f"measured rates: float32 {r.float32_flops / 1e9:.0f} GFLOP/s (Dr.Jit FMA), "
                 f"float64 GEMM {r.float64_gemm_flops / 1e9:.0f} GFLOP/s (numpy), "
                 f"stream {r.bandwidth / 1e9:.0f} GB/s (Dr.Jit)")
    lines.extend(_target_lines(result.targets()))
    if result.memory_check is not None:
        mc = result.memory_check
        if "peak_rss_bytes" in mc:
            lines.append(f"memory: quadrature {mc['width']}x{mc['height']} L{mc['degree']} in a fresh process: "
                         f"peak RSS {mc['peak_rss_bytes'] / 2**20:.0f} MiB (the projection allocates at most "
                         f"{mc['projection_allocated_peak_bytes'] / 2**20:.0f} MiB; "
                         f"limit {mc['limit_bytes'] / 2**30:.0f} GiB) {'ok' if mc['ok'] else 'OVER'}")
        else:
            lines.append(f"memory check failed: {mc.get('error')}")
    for fc in result.first_calls:
        if "first_call_s" in fc:
            limit = "" if fc.get("time_limit_s") is None else \
                f" (limits {fc['time_limit_s']:g} s, {fc['limit_bytes'] / 2**30:.0f} GiB: {'met' if fc['ok'] else 'MISSED'})"
            lines.append(f"first call: quadrature {fc['width']}x{fc['height']} L{fc['degree']} in a fresh process: "
                         f"{fc['first_call_s']:.2f} s, peak RSS {fc['peak_rss_bytes'] / 2**20:.0f} MiB{limit}")
        else:
            lines.append(f"first call L{fc.get('degree')} failed: {fc.get('error')}")
    if result.scaling is not None:
        from .scaling import format_scaling

        lines.append(format_scaling(result.scaling))
    lines.append(f"peak RSS of this run: {result.peak_rss_bytes / 2**20:.0f} MiB; wall time {result.wall_s:.0f} s")
    return "\n".join(lines)


def summary_rows(doc: dict) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of a results document for the HTML report: medians, ratios, floors, targets."""
    header = ["case", "ours ms", "numpy ms (ratio, 95% CI)", "sphericart ms (ratio, 95% CI)",
              "ducc0 ms (ratio, 95% CI)", "floor ms", "ours / floor", "target"]
    rows = []
    for case in doc.get("cases", []):
        impl = case.get("implementations", {})
        ratios = case.get("ratios_to_ours", {})
        intervals = case.get("ratio_ci95_to_ours", {})
        ours = impl.get("ours", {}).get("median_s")
        if ours is None:
            continue

        def other(name):
            t = impl.get(name, {}).get("median_s")
            if t is None:
                return ""
            r = ratios.get(name, float("nan"))
            ratio = f"{r:.2f}x" if r < 10 else f"{r:.0f}x"
            return f"{_ms(t)} ({ratio}{_interval(intervals.get(name), ', ')})"

        floor = (case.get("floor") or {}).get("seconds")
        target = case.get("target_s")
        met = "" if target is None else f"<= {_ms(target)} ms: {'met' if ours <= target else 'missed'}"
        rows.append([case["id"], _ms(ours), other("numpy"), other("sphericart"), other("ducc0"),
                     _ms(floor) if floor else "", f"{ours / floor:.1f}" if floor else "", met])
    return header, rows
