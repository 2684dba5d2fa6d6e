"""How the accuracy limits of ``configs/gate.toml`` are derived from a measurement.

``limit = e + LIMIT_Z * s``, rounded up to three significant digits, where
``e`` is the noise-debiased relative RMS error of quadrature SH against
Mitsuba measured on a trusted commit and ``s`` its standard error as
:mod:`harness.metrics` computes it (the spread of the per-pixel debiased
squared errors over sqrt(pixels), propagated to the relative RMS). With
``LIMIT_Z = 4`` a correct pipeline re-measured with another GT seed, another
Mitsuba variant or another pixel sample exceeds its limit with probability
about 3e-5 (one-sided normal tail), while any real loss of accuracy larger
than 4 standard errors -- typically 5-10 % of the error -- fails.

``shbench gate --derive-limits`` prints the ``[accuracy.limits]`` tables
for the current configuration from the run it has just made; paste them
into the config after reviewing the change (never to make a failing gate
pass without understanding why it failed).
"""

from __future__ import annotations

import math

LIMIT_Z = 4.0
# Exact-reference limits: the SH error against the exact reference is deterministic; it moves
# only by float rounding of the G-buffer and the transfer (float32 vs float64 shading agreed to 5
# digits at L16) and by the reference's own accuracy (<= 1e-8 on the gate's maps). A 1 % margin
# keeps a correct pipeline far inside the limit and fails any loss of accuracy beyond 1 %.
EXACT_MARGIN = 0.01


def round_up(value: float, digits: int = 3) -> float:
    """``value`` rounded up to ``digits`` significant digits."""
    if value <= 0 or not math.isfinite(value):
        return value
    exponent = math.floor(math.log10(value)) - digits + 1
    scale = 10.0 ** exponent
    return round(math.ceil(value / scale - 1e-9) * scale, max(0, -exponent))


def accuracy_limit(error_point, z: float = LIMIT_Z) -> float:
    return round_up(error_point.rel_rmse_debiased + z * error_point.rel_stderr)


def exact_limit(error: float, accuracy: float, margin: float = EXACT_MARGIN) -> float:
    """``round_up(e (1 + margin) + 4 a)``: e the SH error against the exact reference, a its stated accuracy."""
    return round_up(error * (1.0 + margin) + LIMIT_Z * accuracy)


def limits_toml(config, measurements, z: float = LIMIT_Z) -> str:
    """The ``[accuracy.limits.<scene>]`` tables for ``config`` from ``measurements``."""
    by_scene: dict[str, list[str]] = {}
    for q in measurements.quadrature:
        cells = ", ".join(f"{d} = {accuracy_limit(q.errors[d], z)}" for d in config.accuracy.degrees)
        measured = ", ".join(f"{q.errors[d].rel_rmse_debiased:.4g} +- {q.errors[d].rel_stderr:.2g}"
                             for d in config.accuracy.degrees)
        key = q.group.lighting.text
        key = key if key.replace("-", "").replace("_", "").isalnum() else f'"{key}"'
        by_scene.setdefault(q.group.scene.label, []).append(f"{key} = {{ {cells} }}  # measured {measured}")
    out = []
    for scene, lines in by_scene.items():
        out.append(f"[accuracy.limits.{scene}]")
        out += lines
        out.append("")
    exact: dict[str, list[str]] = {}
    for p in getattr(measurements, "exact", ()):
        degrees = config.exact.degrees
        cells = ", ".join(f"{d} = {exact_limit(p.errors[d], p.accuracy)}" for d in degrees)
        measured = ", ".join(f"{p.errors[d]:.5g}" for d in degrees)
        key = p.group.lighting.text
        key = key if key.replace("-", "").replace("_", "").isalnum() else f'"{key}"'
        exact.setdefault(p.group.scene.label, []).append(
            f"{key} = {{ {cells} }}  # measured {measured}; reference accuracy {p.accuracy:.1e}")
    for scene, lines in exact.items():
        out.append(f"[exact.limits.{scene}]")
        out += lines
        out.append("")
    glossy: dict[str, list[str]] = {}
    for p in getattr(measurements, "glossy", ()):  # derived as the exact limits: deterministic errors
        degrees = config.glossy.degrees
        cells = ", ".join(f"{d} = {exact_limit(p.errors[d], p.accuracy)}" for d in degrees)
        measured = ", ".join(f"{p.errors[d]:.5g}" for d in degrees)
        key = p.group.lighting.text
        key = key if key.replace("-", "").replace("_", "").isalnum() else f'"{key}"'
        glossy.setdefault(f'"{p.group.scene.label}/{p.material}"', []).append(
            f"{key} = {{ {cells} }}  # measured {measured}; reference accuracy {p.accuracy:.1e}")
    for table, lines in glossy.items():
        out.append(f"[glossy.limits.{table}]")
        out += lines
        out.append("")
    return "\n".join(out)
