"""The regression rule's stored baseline (``tests/baselines/gate.json`` by default).

A baseline holds, for every regression metric of a gate run, its value and
standard error; it is versioned (``api_version``), names the gate
configuration it was measured with (``config_hash``: ground truth, cases,
degrees, MC settings -- not the limits), and is only ever written by
``shbench gate --update-baseline``.

A metric *regresses* when it is worse than the baseline by more than the
relative tolerance **and** by more than ``k`` combined standard errors (the
run's Sidak limit), as asv requires both a factor and a significant
difference: the factor keeps a negligible change from failing CI, the
significance test keeps the noise of a re-render (another GT seed, another
Mitsuba variant) from failing it.

Metrics (lower is better for all):

* ``accuracy/<scene>/<envmap>/L<d>`` -- quadrature SH ``rel_rmse_debiased``
  at every degree 0..max (not only the judged ones);
* ``exact/<scene>/<envmap>/L<d>`` -- SH error against the exact reference at every
  degree 0..max (deterministic; its standard error is the reference's accuracy);
* ``glossy/<scene>/<envmap> <material>/L<d>`` -- SH glossy error against the glossy
  reference at every degree 0..max (deterministic; its standard error is the reference's accuracy);
* ``mc/<envmap>/<sampler>/N<n>`` -- RMS relative coefficient error of MC
  projection over the seeds.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from ..errors import UserError
from ..io_utils import write_json_atomic
from .rules import FAIL, PASS, UNRESOLVED, Check

BASELINE_API_VERSION = 1
KIND = "shbench.gate-baseline"


def metrics_of(measurements) -> dict:
    """{metric: {"value", "stderr"}} of a run (see module docstring)."""
    out = {}
    for q in measurements.quadrature:
        for d, e in q.errors.items():
            out[f"accuracy/{q.group.label}/L{d}"] = {"value": e.rel_rmse_debiased, "stderr": e.rel_stderr}
    for p in getattr(measurements, "exact", ()):
        for d, e in p.errors.items():  # deterministic: uncertain only by the reference's own accuracy
            out[f"exact/{p.group.label}/L{d}"] = {"value": e, "stderr": p.accuracy}
    for p in getattr(measurements, "glossy", ()):
        for d, e in p.errors.items():
            out[f"glossy/{p.group.label}/L{d}"] = {"value": e, "stderr": p.accuracy}
    for p in measurements.monte_carlo:
        out[f"mc/{p.lighting}/{p.sampler}/N{p.n_samples}"] = {"value": p.rms, "stderr": p.rms * p.log_rms_se}
    return out


def read_baseline(path) -> dict:
    """A validated baseline document; :class:`UserError` for a missing, malformed or foreign file."""
    from ..io_utils import read_json

    path = Path(path)
    doc = read_json(path, "baseline", "write it with `shbench gate --update-baseline`")
    if not isinstance(doc, dict) or doc.get("kind") != KIND:
        raise UserError(f"{path} is not a shbench gate baseline (kind {KIND!r} missing)")
    version = doc.get("api_version")
    if version != BASELINE_API_VERSION:
        raise UserError(f"baseline {path} has api_version {version!r}; this shbench reads version "
                        f"{BASELINE_API_VERSION}; regenerate it with --update-baseline")
    metrics = doc.get("metrics")
    if not isinstance(metrics, dict) or not all(
            isinstance(m, dict) and all(isinstance(m.get(k), (int, float)) and not isinstance(m.get(k), bool)
                                        and math.isfinite(m[k]) for k in ("value", "stderr"))
            for m in metrics.values()):
        raise UserError(f"baseline {path}: 'metrics' must map names to {{value, stderr}} finite numbers")
    return doc


def write_baseline(path, config, measurements, provenance: dict) -> Path:
    path = Path(path)
    write_json_atomic(path, {
        "api_version": BASELINE_API_VERSION,
        "kind": KIND,
        "config_hash": config.config_hash(),
        "config": config.name,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "provenance": provenance,
        "metrics": metrics_of(measurements),
    })
    return path


def regression_checks(config, measurements, baseline: dict, k: float, source: str) -> list[Check]:
    tolerance = config.regression.relative_tolerance
    if baseline.get("config_hash") != config.config_hash():
        return [Check("regression", "baseline", None, "same gate configuration", FAIL,
                      f"{source} was recorded for gate configuration {baseline.get('config_hash')}, this run is "
                      f"{config.config_hash()}; review the change and run `shbench gate --update-baseline`")]
    stored = baseline["metrics"]
    current = metrics_of(measurements)
    out = []
    for name, now in current.items():
        if name not in stored:
            out.append(Check("regression", name, now["value"], "in the baseline", UNRESOLVED,
                             f"no baseline value in {source}; run --update-baseline"))
            continue
        base = stored[name]
        delta = now["value"] - base["value"]
        se = math.hypot(now["stderr"], base["stderr"])
        significant = delta > k * se
        too_large = delta > tolerance * abs(base["value"])
        status = FAIL if significant and too_large else PASS
        z = delta / se if se > 0 else (math.inf if delta > 0 else 0.0)
        out.append(Check("regression", name, now["value"], f"<= {base['value'] * (1 + tolerance):.4g}", status,
                         f"baseline {base['value']:.4g} +- {base['stderr']:.2g}; change {delta:+.3g} "
                         f"(z = {z:+.2f}; fails only beyond both {tolerance:g} relative and {k:.2f} s.e.)"))
    for name in stored:
        if name not in current:
            out.append(Check("regression", name, None, "measured", FAIL,
                             f"in {source} but not measured; run --update-baseline after reviewing"))
    return out
