"""The gate's rules: measurements in, one :class:`Check` per judged quantity out.

Every statistical test of a run shares one family-wise false-alarm rate
``alpha`` (``false_alarm_rate`` in the config): with ``n`` tests, each uses
the Sidak-corrected two-sided limit ``k = Phi^-1(1 - a/2)``,
``a = 1 - (1 - alpha)^(1/n)``, so a correct pipeline fails a run with
probability at most ``alpha`` whatever the number of checks (Mitsuba's own
regression tests use the same correction). ``k`` is printed with each check.

Rules (their limits come from the config; ``configs/gate.toml`` documents
each derivation):

``validation``
    Brute-force irradiance (no SH) against Mitsuba on a convex shape, and the
    exact reference against Mitsuba on every ``[exact]`` group (pixels one
    smooth piece of surface covers): ``|z| <= k`` with ``z`` = noise-debiased
    MSE over its standard error.
``accuracy``
    Quadrature SH ``rel_rmse_debiased`` per (scene, envmap, degree) <= limit.
``exact``
    SH ``rel_rmse`` against the exact reference (convex scenes, degrees up to
    16) per (scene, envmap, degree) <= limit; *resolved* when the reference's
    stated accuracy is at most ``resolved_fraction`` of the error, otherwise
    ``unresolved`` and shown as the bound ``< x %``.
``glossy``
    SH glossy shading (``[glossy]``: convex scenes, GGX materials) against the
    glossy reference per (scene, material, envmap, degree) <= limit, resolved as
    ``exact``; a failure carries the diagnosis of :mod:`harness.gate.glossy`.
    Each glossy reference is validated against Mitsuba (rule ``validation``)
    with its stated accuracy allowed.
``noise_budget``
    A judged error ``e`` is *resolved* when the GT noise floor is at most
    ``fraction * e``; an accuracy (or byo) point within its limit but not
    resolved is reported ``unresolved``, never ``pass``.
``curve.monotone``
    On convex scenes, the error does not grow from degree l to l + 1:
    ``e^2(l+1) - e^2(l) <= k`` standard errors (paired over pixels).
``curve.mc_slope``
    ``uniform`` MC: slope of log RMS coefficient error against log N in the
    range (``-1/2`` is the central-limit exponent, exact in expectation).
``curve.sampler``
    Each variance-reducing sampler no worse than ``uniform`` at N: the
    log-ratio of RMS errors is not above ``k`` standard errors.
``regression``
    See :mod:`harness.gate.baseline`.
``byo``
    External coefficients: ``e <= e_exact + allowance`` at their degree.
``representations``
    Each lighting representation (:mod:`harness.representations.gate`) on the
    accuracy groups: ``rel_rmse_debiased`` <= its derived limit.

Statuses: ``pass``, ``fail``, ``unresolved`` (the measurement cannot decide:
the GT noise or the MC scatter is too large for the limit). The gate exits 1
when any check fails; unresolved checks are reported, not failed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

PASS, FAIL, UNRESOLVED = "pass", "fail", "unresolved"
RULES = ("validation", "accuracy", "exact", "glossy", "noise_budget", "curve.monotone", "curve.mc_slope",
         "curve.sampler", "regression", "byo", "representations")


@dataclass(frozen=True)
class Check:
    """One judged quantity.

    Attributes
    ----------
    rule : one of :data:`RULES`
    subject : what was judged ("sphere/city L2")
    measured : the number compared with the limit (None when there is none)
    limit : the limit as people read it (``"<= 0.029"``, ``"|z| <= 3.9"``)
    status : {"pass", "fail", "unresolved"}
    detail : supporting numbers (z, noise floor, standard errors) or the fix
    display : how ``measured`` is shown when not as a plain number (an
        unresolved error: its bound, ``< 0.31 %``)
    """

    rule: str
    subject: str
    measured: float | None
    limit: str
    status: str
    detail: str = ""
    display: str = ""

    def to_dict(self) -> dict:
        doc = asdict(self)
        if doc["measured"] is not None and not math.isfinite(doc["measured"]):
            doc["measured"] = None
        return doc


def sidak_limit(alpha: float, n_tests: int) -> float:
    """Two-sided normal limit k for ``n_tests`` tests at family-wise false-alarm rate ``alpha``."""
    from scipy.stats import norm

    per_test = -math.expm1(math.log1p(-alpha) / max(1, n_tests))  # 1 - (1 - alpha)^(1/n), no cancellation
    return float(norm.isf(per_test / 2.0))


def weighted_slope(x, y, se) -> tuple[float, float]:
    """Least-squares slope of y on x with weights 1/se^2, and its standard error."""
    x, y, w = np.asarray(x, float), np.asarray(y, float), 1.0 / np.square(np.asarray(se, float))
    xb = np.sum(w * x) / np.sum(w)
    yb = np.sum(w * y) / np.sum(w)
    sxx = np.sum(w * (x - xb) ** 2)
    return float(np.sum(w * (x - xb) * (y - yb)) / sxx), float(1.0 / math.sqrt(sxx))


def _fmt(x: float, digits: int = 4) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:.{digits}g}"


def count_tests(config, measurements, baseline_metrics: int = 0) -> int:
    """Number of z-tests the rules will make (for the Sidak correction)."""
    n = len(measurements.validation) + len(getattr(measurements, "exact", ()))
    n += len(getattr(measurements, "glossy", ()))
    monotone = set(config.curves.monotone_scenes)
    for q in measurements.quadrature:
        if q.group.scene.label in monotone:
            n += len(q.degrees) - 1
    measured_mc = {p.lighting for p in measurements.monte_carlo}
    n += len(measured_mc) * (1 + len(config.curves.samplers))
    return n + baseline_metrics


# --------------------------------------------------------------------------- rules


def _bound(e) -> str:
    """An unresolved GT-judged error as its one-sided 95 % upper bound (``< 0.31 %``)."""
    from ..metrics import error_upper_bound, format_error

    upper = error_upper_bound(e.mse_debiased, e.mse_stderr, e.mean_square)
    return format_error(e.rel_rmse_debiased, float(upper), resolved=False)


def validation_checks(measurements, k: float) -> list[Check]:
    out = []
    for p in measurements.validation:
        e = p.error
        status = PASS if abs(e.z) <= k else FAIL
        detail = (f"z = {e.z:+.2f}; brute force vs Mitsuba rel_rmse {_fmt(e.rel_rmse)}, "
                  f"debiased {_fmt(e.rel_rmse_debiased)}, GT noise floor {_fmt(e.floor)}")
        out.append(Check("validation", p.group.label, abs(e.z), f"|z| <= {k:.2f}", status, detail))
    for p in getattr(measurements, "exact", ()):
        e = p.validation
        status = PASS if abs(e.z) <= k else FAIL
        detail = (f"z = {e.z:+.2f}; exact reference vs Mitsuba rel_rmse {_fmt(e.rel_rmse)}, "
                  f"debiased {_fmt(e.rel_rmse_debiased)}, GT noise floor {_fmt(e.floor)}; "
                  f"reference accuracy {_fmt(p.accuracy, 2)} ({p.method})")
        out.append(Check("validation", f"{p.group.label} reference", abs(e.z), f"|z| <= {k:.2f}", status, detail))
    return out


def exact_checks(config, measurements) -> list[Check]:
    """SH against the exact reference per (scene, envmap, judged degree)."""
    from ..metrics import format_error

    fraction = config.exact.resolved_fraction
    out = []
    for p in getattr(measurements, "exact", ()):
        limits = config.exact.limits[(p.group.scene.label, p.group.lighting.text)]
        for d in config.exact.degrees:
            value = p.errors[d]
            resolved = p.resolved(d, fraction)
            detail = f"reference accuracy {_fmt(p.accuracy, 2)} ({_fmt(p.accuracy / value if value else math.inf, 2)} " \
                     "of the error)"
            display = ""
            if value > limits[d]:
                status = FAIL
            elif not resolved:
                status = UNRESOLVED
                display = format_error(value, p.upper(d), resolved=False)
                detail += f"; above {fraction:g} of the error: the reference cannot vouch for it"
            else:
                status = PASS
            out.append(Check("exact", f"{p.group.label} L{d}", value, f"<= {limits[d]:.4g}", status, detail,
                             display))
    return out


def accuracy_checks(config, measurements) -> list[Check]:
    """Accuracy per (scene, envmap, judged degree) and the noise-budget summary row."""
    fraction = config.noise_budget.fraction
    out, ratios, unresolved = [], [], 0
    for q in measurements.quadrature:
        limits = config.accuracy.limits[(q.group.scene.label, q.group.lighting.text)]
        for d in config.accuracy.degrees:
            e = q.errors[d]
            value = e.rel_rmse_debiased
            ratio = e.floor / value if value > 0 else math.inf
            ratios.append(ratio)
            detail = f"+- {_fmt(e.rel_stderr, 2)}; GT noise floor {_fmt(e.floor)} ({_fmt(ratio, 2)} of the error)"
            if value > limits[d]:
                status = FAIL
            elif ratio > fraction:  # a pass the GT cannot vouch for
                status = UNRESOLVED
                unresolved += 1
                detail += f"; noise floor above {fraction:g} of the error: raise ground_truth.spp"
            else:
                status = PASS
            display = "" if status != UNRESOLVED else _bound(e)
            out.append(Check("accuracy", f"{q.group.label} L{d}", value, f"<= {limits[d]:.4g}", status, detail,
                             display))
    if ratios:
        worst = max(ratios)
        status = PASS if not unresolved else UNRESOLVED
        detail = (f"{len(ratios) - unresolved} of {len(ratios)} accuracy points resolved "
                  "(GT noise floor / error)")
        out.append(Check("noise_budget", "accuracy points", worst, f"<= {fraction:g}", status, detail))
    return out


def monotone_checks(config, measurements, k: float) -> list[Check]:
    out = []
    scenes = set(config.curves.monotone_scenes)
    for q in measurements.quadrature:
        if q.group.scene.label not in scenes:
            continue
        for lower, higher in zip(q.degrees[:-1], q.degrees[1:]):
            diff, se = q.difference(lower, higher)
            z = diff / se if se > 0 else (0.0 if diff <= 0 else math.inf)
            e0, e1 = q.errors[lower].rel_rmse_debiased, q.errors[higher].rel_rmse_debiased
            out.append(Check("curve.monotone", f"{q.group.label} L{lower}->L{higher}", z, f"z <= {k:.2f}",
                             PASS if z <= k else FAIL,
                             f"error {_fmt(e0)} -> {_fmt(e1)} (growth in squared error, paired over pixels)"))
    return out


def mc_slope_checks(config, measurements, k: float) -> list[Check]:
    c = config.curves
    lo, hi = c.slope_range
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    out = []
    for lighting in c.mc_envmaps:
        points = [measurements.mc(lighting.label, "uniform", n) for n in c.uniform_samples]
        rms = np.array([p.rms for p in points])
        se = np.array([p.log_rms_se for p in points])
        if np.any(rms <= 0) or np.any(~np.isfinite(se)) or np.any(se <= 0):
            out.append(Check("curve.mc_slope", f"{lighting.label} uniform", None, f"in [{lo:g}, {hi:g}]",
                             UNRESOLVED, "MC errors vanished or are identical across seeds"))
            continue
        slope, slope_se = weighted_slope(np.log(c.uniform_samples), np.log(rms), se)
        resolved = k * slope_se <= half
        inside = lo <= slope <= hi
        if resolved:
            status = PASS if inside else FAIL
        else:
            status = FAIL if abs(slope - centre) > k * slope_se else UNRESOLVED
        detail = (f"+- {slope_se:.3f} over N = {', '.join(map(str, c.uniform_samples))} "
                  f"({c.mc_seeds} seeds, degree {c.mc_degree}); RMS coefficient error "
                  + " -> ".join(_fmt(r, 3) for r in rms))
        if not resolved:
            detail += f"; k * s.e. = {k * slope_se:.3f} exceeds the half-width {half:g}: add mc_seeds"
        out.append(Check("curve.mc_slope", f"{lighting.label} uniform", slope, f"in [{lo:g}, {hi:g}]", status, detail))
    return out


def sampler_checks(config, measurements, k: float) -> list[Check]:
    c = config.curves
    out = []
    for lighting in c.mc_envmaps:
        uniform = measurements.mc(lighting.label, "uniform", c.sampler_samples)
        for sampler in c.samplers:
            p = measurements.mc(lighting.label, sampler, c.sampler_samples)
            ratio = p.rms / uniform.rms if uniform.rms > 0 else math.inf
            se = math.hypot(p.log_rms_se, uniform.log_rms_se)
            z = math.log(ratio) / se if se > 0 and ratio > 0 else (math.inf if ratio > 1 else 0.0)
            out.append(Check("curve.sampler", f"{lighting.label} {sampler} vs uniform N={c.sampler_samples}",
                             ratio, f"log ratio <= {k:.2f} s.e.", PASS if z <= k else FAIL,
                             f"RMS coefficient error {_fmt(p.rms, 3)} vs uniform {_fmt(uniform.rms, 3)}; "
                             f"log ratio {math.log(ratio):+.3f} +- {se:.3f} (z = {z:+.2f})"))
    return out


def byo_checks(config, measurements) -> list[Check]:
    fraction = config.noise_budget.fraction
    allowance = config.byo.allowance
    out = []
    for p in measurements.external:
        e, exact = p.error.rel_rmse_debiased, p.exact.rel_rmse_debiased
        limit = exact + allowance
        ratio = p.error.floor / e if e > 0 else math.inf
        detail = (f"exact projection at degree {p.degree}: {_fmt(exact)}; allowance {allowance:g}; "
                  f"GT noise floor {_fmt(p.error.floor)}")
        if ratio > fraction and e <= limit:
            status = UNRESOLVED
            detail += f"; noise floor above {fraction:g} of the error: raise ground_truth.spp"
        else:
            status = PASS if e <= limit else FAIL
        out.append(Check("byo", f"{p.group.label} L{p.degree}", e, f"<= {limit:.4g}", status, detail))
    return out


def exit_code(checks) -> int:
    return 1 if any(c.status == FAIL for c in checks) else 0
