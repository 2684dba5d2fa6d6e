"""``run_gate``: measure, judge, write ``gate.json`` / ``gate.md``; the Python API of ``shbench gate``."""

from __future__ import annotations

import contextlib
import math
import platform
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..io_utils import write_json_atomic, write_text_atomic
from . import baseline as baseline_module
from . import report, rules
from .config import GateConfig
from .measure import Measurements, run_measurements


@dataclass
class GateResult:
    """What a gate run found.

    Attributes
    ----------
    checks : list of :class:`harness.gate.rules.Check`
    exit_code : 0 when no check failed, else 1
    measurements : :class:`harness.gate.measure.Measurements`
    k : the run's Sidak-corrected z limit
    output : folder with gate.json and gate.md (None when not written)
    seconds : wall time of the run
    """

    checks: list
    exit_code: int
    measurements: Measurements
    k: float
    output: Path | None = None
    seconds: float = 0.0
    baseline_written: Path | None = None

    def failed_rules(self) -> set[str]:
        return {c.rule for c in self.checks if c.status == rules.FAIL}

    def table(self) -> str:
        return report.table(self.checks)


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parents[2],
                             capture_output=True, text=True, timeout=10)
        return (out.stdout.strip() or None) if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def provenance(config: GateConfig) -> dict:
    import os

    import drjit as dr
    import mitsuba as mi

    from .. import __version__, backend

    return {"harness_version": __version__, "git_commit": _git_commit(), "mitsuba": mi.__version__,
            "drjit": dr.__version__, "llvm": ".".join(map(str, dr.detail.llvm_version())),
            "variant": backend.ensure_variant(), "python": sys.version.split()[0],
            "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count()},
            "config_source": _relative(config.source), "config_hash": config.config_hash()}


def _relative(path: str) -> str:
    """``path`` relative to the repository when it is inside it (machine-independent provenance)."""
    root = Path(__file__).resolve().parents[2]
    try:
        return str(Path(path).resolve().relative_to(root))
    except ValueError:
        return path


def _measurement_doc(m: Measurements) -> dict:
    return {
        "groups": {g.label: {"gt_noise_rel_rmse": g.floor, "n_pixels": int(g.mask.sum()),
                             "cache_hit": bool(g.gt.cache_hit), "gt_key": g.gt.key,
                             "render_seconds": g.gt.render_seconds, "seconds": g.seconds}
                   for g in m.groups.values()},
        "validation": {p.group.label: p.error.to_dict() for p in m.validation},
        "quadrature": {p.group.label: {f"L{d}": e.to_dict() for d, e in p.errors.items()} for p in m.quadrature},
        "exact": {p.group.label: p.to_dict() for p in m.exact},
        "glossy": {p.group.label: p.to_dict() for p in m.glossy},
        "monte_carlo": {f"{p.lighting}/{p.sampler}/N{p.n_samples}": p.to_dict() for p in m.monte_carlo},
        "external": {p.group.label: {"degree": p.degree, "coefficients": p.error.to_dict(),
                                     "exact_projection": p.exact.to_dict()} for p in m.external},
        "seconds": m.seconds,
    }


def _write_error_maps(result: GateResult, folder: Path) -> list[str]:
    """EXR of estimate - GT for every failed validation, accuracy and byo check (zero off the mask)."""
    from ..render.output import write_exr

    failed = {(c.rule, c.subject) for c in result.checks if c.status == rules.FAIL}
    m = result.measurements
    written = []

    def save(name: str, group, estimate_masked: np.ndarray):
        image = np.zeros(group.mask.shape + (3,), np.float32)
        image[group.mask] = estimate_masked - group.y
        path = folder / "images" / f"{name}.exr"
        write_exr(path, image)
        written.append(str(path.relative_to(folder)))

    def slug(text: str) -> str:
        return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in text)

    for p in m.validation:
        if ("validation", p.group.label) in failed:
            save(f"validation__{slug(p.group.label)}", p.group, p.image[p.group.mask])
    for q in m.quadrature:
        for d in q.degrees:
            if ("accuracy", f"{q.group.label} L{d}") in failed:
                save(f"accuracy__{slug(q.group.label)}__L{d}", q.group, q.shaded[:, :, d])
    # the exact and the glossy references' points: per degree, and the reference's own validation
    for rule, points, reference in (("exact", m.exact, "reference"), ("glossy", m.glossy, "glossy reference")):
        for p in points:
            for i, d in enumerate(p.degrees):
                if (rule, f"{p.group.label} L{d}") in failed:
                    save(f"{rule}__{slug(p.group.label)}__L{d}", p.group, p.shaded[:, :, i])
            if ("validation", f"{p.group.label} {reference}") in failed:
                save(f"validation__{slug(p.group.label)}__{slug(reference)}", p.group, p.reference)
    for p in m.external:
        if ("byo", f"{p.group.label} L{p.degree}") in failed:
            save(f"byo__{slug(p.group.label)}", p.group, p.image[p.group.mask])
    return written


def run_gate(config: GateConfig, *, output=None, baseline=None, update_baseline: bool = False,
             external=None, mutation: str | None = None, progress=None) -> GateResult:
    """Run the gate.

    Parameters
    ----------
    config : GateConfig
    output : folder for gate.json, gate.md and the error maps of failures (None: write nothing)
    baseline : regression baseline file (default: the config's ``regression.baseline``)
    update_baseline : rewrite the baseline from this run (deliberately) instead of checking against it
    external : :class:`harness.gate.external.ExternalCoefficients` -- judge these instead of our projection
    mutation : name in :data:`harness.gate.mutations.MUTATIONS` to run under (demonstration)
    progress : callable(str) told what is being measured

    Returns
    -------
    GateResult (``exit_code`` 1 when any check failed)
    """
    from .mutations import applied

    start = time.perf_counter()
    if update_baseline and not config.regression.enabled:
        raise UserError(f"{config.source}: regression.enabled is false, so there is no baseline to update")
    if external is not None and update_baseline:
        raise UserError("--update-baseline judges the harness's own pipeline; it cannot be combined with "
                        "--coefficients")
    regression = config.regression.enabled and external is None
    baseline_path = Path(baseline) if baseline is not None else config.regression.baseline
    stored = None
    if regression and not update_baseline:
        if baseline_path is None:
            raise UserError("no regression baseline: pass --baseline FILE or set regression.baseline")
        stored = baseline_module.read_baseline(baseline_path)  # before the long part: a bad file fails fast
    with applied(mutation) if mutation else contextlib.nullcontext():
        measurements = run_measurements(config, external=external, progress=progress)
        # issue 15: every representation of configs/gate-representations.toml on the accuracy groups
        from ..representations import gate as representation_gate

        representation_limits = representation_gate.read_limits(representation_gate.limits_path(config)) \
            if external is None else {}
        representation_points = representation_gate.measure(
            [q.group for q in measurements.quadrature], representation_limits["names"]) \
            if representation_limits.get("names") else []
        exact_external = None
        if external is not None:
            from ..projection import project
            from .measure import load_lighting

            exact_external = project(load_lighting(external.lighting), external.degree).values

    n_regression = len(baseline_module.metrics_of(measurements)) if stored is not None else 0
    k = rules.sidak_limit(config.false_alarm_rate, rules.count_tests(config, measurements, n_regression))
    checks = rules.validation_checks(measurements, k)
    if external is None:
        from . import glossy

        checks += glossy.validation_checks(measurements, k)
        checks += rules.accuracy_checks(config, measurements)
        checks += rules.exact_checks(config, measurements)
        checks += glossy.glossy_checks(config, measurements)  # after the mutation: the diagnosis uses the library
        checks += representation_gate.checks(representation_points, representation_limits)
        checks += rules.monotone_checks(config, measurements, k)
        checks += rules.mc_slope_checks(config, measurements, k)
        checks += rules.sampler_checks(config, measurements, k)
    else:
        from .external import diagnosis_text

        note = diagnosis_text(external.values, exact_external, external=external,
                              env=load_lighting(external.lighting))
        checks += [rules.Check(c.rule, c.subject, c.measured, c.limit, c.status,
                               f"{c.detail}; {note}") for c in rules.byo_checks(config, measurements)]
    written = None
    if regression:
        if update_baseline and rules.exit_code(checks):
            # a baseline records a pipeline that passes every other rule, never a broken one
            checks.append(rules.Check("regression", "baseline", None, "updated", rules.FAIL,
                                      f"{baseline_path} left as it was: other rules fail in this run"))
        elif update_baseline:
            written = baseline_module.write_baseline(baseline_path, config, measurements, provenance(config))
            checks.append(rules.Check("regression", "baseline", None, "updated", rules.PASS,
                                      f"rewrote {baseline_path} with {len(baseline_module.metrics_of(measurements))} "
                                      "metrics from this run"))
        else:
            checks += baseline_module.regression_checks(config, measurements, stored, k, str(baseline_path))

    result = GateResult(checks, rules.exit_code(checks), measurements, k, None, 0.0, written)
    result.seconds = time.perf_counter() - start
    if output is not None:
        out = Path(output)
        maps = _write_error_maps(result, out)
        context = {"config": f"{_relative(config.source)} ({config.config_hash()})", "k (Sidak)": f"{k:.3f}",
                   "false alarm rate": f"{config.false_alarm_rate:g}",
                   "ground truth": f"{config.ground_truth.spp} spp, {config.ground_truth.resolution} px, "
                                   f"{config.ground_truth.sampler}",
                   "seconds": f"{result.seconds:.1f}"}
        if mutation:
            context["mutation"] = mutation
        if external is not None:
            context["coefficients"] = f"{external.source} ({external.convention}, {external.lighting.label})"
        if maps:
            context["error maps"] = ", ".join(maps)
        doc = report.document(checks, exit_code=result.exit_code, k=k, seconds=result.seconds,
                              mutation=mutation, config=config.to_dict(), provenance=provenance(config),
                              measurements=_measurement_doc(measurements), error_maps=maps,
                              baseline={"path": str(baseline_path) if baseline_path else None,
                                        "updated": written is not None, "checked": stored is not None})
        write_json_atomic(out / "gate.json", _finite(doc))
        write_text_atomic(out / "gate.md", report.markdown(checks, title=f"shbench gate ({config.name})",
                                                           context=context))
        result.output = out
    return result


def _finite(value):
    """JSON cannot hold NaN or infinity: map them to None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return _finite(value.item())
    return value
