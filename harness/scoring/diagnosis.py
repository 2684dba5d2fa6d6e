"""Which known mistake turns the true SH lighting into a prediction: hypotheses, fitted and tested.

A prediction ``p`` (SH coefficients in our convention, :mod:`harness.conventions`:
radiance, orthonormal real basis without the Condon-Shortley phase, polar axis
+Z of Mitsuba's world frame, +Y up) is compared with the truth ``t`` (the
exact projection of the true lighting, same convention). Each hypothesis is a
family of maps ``H_theta`` that a pipeline may have applied to the truth; its
parameters are fitted to minimise ``||p - H_theta(t)||`` and the best one is
named when its residual lies within the noise:

frame (fitted yaw)
    ``p = T(R_y(theta) F) t`` for every signed axis permutation ``F`` (the 48
    of them: identity, mirror images, up-axis swaps, ``d -> -d``) followed by a
    yaw ``theta`` about +Y fitted on a 0.5 degree grid and refined (the yaw is
    a rotation about the polar axis in a basis whose pole is +Y, so the whole
    grid costs one trigonometric evaluation per coefficient). ``T(M)`` carries
    the lighting by the orthogonal ``M``: ``f(w) -> f(M^T w)``
    (:func:`harness.engines.base.transform`). The Condon-Shortley phase
    (odd ``m`` negated) is the same map as a 180 degree turn about +Z, and the
    odd-band flip is ``F = -I``: both are named as such.
channel order
    the five permutations of RGB.
scale
    a global scale ``s`` (closed form ``<p, t> / <t, t>``), named as pi, 1/pi,
    4 pi or 1/(4 pi) when it is one of those to 1 %; and the per-band factors
    ``Ahat_l`` and ``Ahat_l / pi`` (irradiance or Lambertian radiance given as
    radiance) and their inverses.
window, truncation
    ``p_lm = w_l(c) t_lm`` for cmgen's sinc^4, Hann, Lanczos (cutoff c) and
    Sloan's Laplacian (lambda) windows; and ``p = t`` with the bands above
    ``L'`` zeroed.
engine pipelines (with the true map)
    the documented pipeline of an engine applied to the true bitmap, at a
    fitted cube-face size N: Babylon.js (one nearest texel per cube texel, at
    Babylon's texel placement ``u = i / W``, ``theta = pi j / H``, every texel
    clamped at 4096 per channel, exact texel solid angles rescaled to 4 pi),
    three.js (the bilinear radiance at each cube-texel centre, weighted
    ``4 / |t|^3`` and normalised to 4 pi, as ``LightProbeGenerator``), cmgen
    (one nearest pixel per cube texel, exact texel solid angles); and a clamp
    of the bitmap at a fitted value (LDR clipping, a firefly clamp).

Distances are relative: ``||p - H(t)|| / ||t||`` over all coefficients and
channels. A hypothesis *explains* the prediction when its residual is at most
the tolerance (three times the prediction's relative noise, and never below
:data:`MODEL_TOLERANCE`, the agreement of our simulations with the engines'
own code) and at most half the given distance.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from ..conventions import degree_of, rotation_matrix, sh_lm

#: relative agreement of a modelled pipeline with the real one below which a hypothesis explains a prediction
#: without a stated noise. The Babylon.js pipeline is a port (it agrees with Babylon's own code under Node to 1e-13,
#: tests/test_scoring_diagnosis.py); the three.js and cmgen ones are models of GPU/nearest resampling, and an
#: engine's face size may fall between FACE_SIZES: 2 % of the truth's norm leaves room for both.
MODEL_TOLERANCE = 0.02
#: cube-face sizes tried for the engines' pipelines (texels per side)
FACE_SIZES = (32, 64, 128, 256, 512)
YAW_GRID_DEGREES = 0.5
#: an improvement beyond this is a match to float64 rounding, not a factor worth printing
EXACT_IMPROVEMENT = 1e6
#: residuals below this fraction of the given difference are equal (float64 rounding of the fits)
ROUNDING = 1e-8
#: a hypothesis that brings the predictions this many times closer, though not within the noise, is named as a
#: partial explanation (with ``unexplained`` still True): the issue's "these predictions match 4.1x better after ..."
PARTIAL_IMPROVEMENT = 2.0

_CHANNELS = "RGB"


@dataclass(frozen=True)
class Fit:
    """One fitted hypothesis: ``name``, ``description`` (a phrase), fitted ``parameters``, relative ``residual``."""

    name: str
    description: str
    parameters: dict
    residual: float
    model: np.ndarray = field(repr=False, compare=False, default=None)


@dataclass(frozen=True)
class Diagnosis:
    """The best hypothesis for ``prediction ~ H(truth)`` (:func:`diagnose_prediction`).

    Attributes
    ----------
    hypothesis : str
        The best hypothesis' name (``"yaw"``, ``"frame"``, ``"odd bands negated"``, ``"condon-shortley"``,
        ``"channel order"``, ``"scale"``, ``"band factors"``, ``"window"``, ``"truncation"``,
        ``"babylon clamp"``, ``"three.js sampling"``, ``"cmgen sampling"``, ``"clamp"``), ``"none"`` when
        the prediction already agrees with the truth within the noise, ``"unexplained"`` when no
        hypothesis brings it within the noise.
    description : str
        What the hypothesis says happened, with its fitted parameters.
    parameters : dict
        Fitted parameters (e.g. ``{"yaw_degrees": 37.0}``; ``{"face_size": 256, "clamp": 4096.0}``).
    given : float
        ``||p - t|| / ||t||`` before any hypothesis.
    residual : float
        ``||p - H(t)|| / ||t||`` after the best hypothesis (``given`` when unexplained or none).
    residual_per_band : tuple of float
        The residual's share per band l, ``||p_l - H(t)_l|| / ||t||`` (they add in quadrature to
        ``residual``); of ``p - t`` when unexplained.
    unexplained : bool
        True when no hypothesis explains the difference within the tolerance (``hypothesis`` then is
        ``"unexplained"``, or the best hypothesis when it is a partial explanation, :attr:`partial`).
    noise : float
        The prediction's relative noise that was assumed (``||sigma|| / ||t||``; 0 when none was given).
    tolerance : float
        The residual below which a hypothesis explains the prediction.
    convention : str or None
        The engine convention the prediction came in, when known.
    candidates : tuple of Fit
        Every hypothesis' best fit, best first.
    n_predictions : int
        How many predictions were pooled (:func:`diagnose_predictions`), one parameter for all.
    """

    hypothesis: str
    description: str
    parameters: dict
    given: float
    residual: float
    residual_per_band: tuple
    unexplained: bool
    noise: float
    tolerance: float = MODEL_TOLERANCE
    convention: str | None = None
    candidates: tuple = field(default=(), repr=False)
    n_predictions: int = 1

    @property
    def partial(self) -> bool:
        """A hypothesis improves the match :data:`PARTIAL_IMPROVEMENT` times, yet leaves more than the noise."""
        return self.unexplained and self.hypothesis != "unexplained"

    @property
    def improvement(self) -> float:
        """How many times closer the prediction is to ``H(truth)`` than to the truth (``given / residual``)."""
        if self.hypothesis in ("none", "unexplained"):
            return 1.0
        return self.given / self.residual if self.residual > 0 else math.inf

    @property
    def explained_fraction(self) -> float:
        """Share of the squared difference the hypothesis explains, ``1 - residual^2 / given^2``."""
        if self.given <= 0 or self.hypothesis in ("none", "unexplained"):
            return 0.0
        return 1.0 - (self.residual / self.given) ** 2

    def warning(self) -> str:
        """One line for a report: what the predictions match better after, or that nothing explains them."""
        if self.hypothesis == "none":
            return ""
        bands = ", ".join(f"{r:.3g}" for r in self.residual_per_band)
        if self.partial:
            return (f"these predictions match {self._factor()} after {self.description}: {self.question} "
                    f"(it leaves {self.residual:.3g} relative, beyond the noise: not the whole story; per band "
                    f"l = 0..: {bands})")
        if self.unexplained:
            return (f"unexplained: no tested hypothesis brings the predictions within the noise (they differ "
                    f"by {self.given:.3g} relative; per band l = 0..: {bands})")
        return f"these predictions match {self._factor()} after {self.description}: {self.question}"

    @property
    def question(self) -> str:
        """What the hypothesis suggests went wrong, as a question (empty for ``none``/``unexplained``)."""
        return _QUESTIONS.get(self.hypothesis, "")

    def _factor(self) -> str:
        if self.improvement > EXACT_IMPROVEMENT:
            return "to rounding"
        return f"{self.improvement:.3g}x better"

    def text(self) -> str:
        """A sentence with the numbers: the hypothesis, what it leaves, how much it explains."""
        if self.hypothesis == "none":
            return f"agrees with the truth within the noise ({self.given:.3g} relative, tolerance {self.tolerance:.3g})"
        if self.unexplained and not self.partial:
            return self.warning()
        return (f"{self.description} leaves {self.residual:.3g} of {self.given:.3g} (relative; "
                f"{100 * self.explained_fraction:.4g} % of the squared difference explained; matches "
                f"{self._factor()})")


_QUESTIONS = {
    "yaw": "a frame mismatch (panorama orientation)?",
    "frame": "a frame mismatch (axes or handedness)?",
    "mirror": "a mirrored panorama or a left-handed frame?",
    "odd bands negated": "flipped directions (d -> -d)?",
    "condon-shortley": "a Condon-Shortley sign convention?",
    "channel order": "swapped colour channels?",
    "scale": "a factor or an exposure?",
    "band factors": "Ahat_l folded in (irradiance given as radiance)?",
    "window": "a window (no convention mistake)?",
    "truncation": "truncated bands?",
    "babylon clamp": "Babylon.js's 4096 texel clamp (MAX_HDRI_VALUE)?",
    "three.js sampling": "three.js's cube-face point sampling?",
    "cmgen sampling": "cmgen's nearest-sample resampling?",
    "clamp": "clipped radiance (LDR input or a clamp)?",
}


# --------------------------------------------------------------------------- helpers

def _band_of(n: int) -> np.ndarray:
    return np.array([sh_lm(i)[0] for i in range(n)])


def _relative(a, b, norm) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / norm) if norm > 0 else math.inf


def _check(values, what: str) -> np.ndarray:
    c = np.asarray(values, dtype=np.float64)
    if c.ndim == 1:
        c = c[:, None]
    if c.ndim != 2:
        raise ValueError(f"{what} must have shape (K, C) (K = (L+1)^2 coefficients, C channels), got {c.shape}")
    try:
        degree_of(c.shape[0])
    except ValueError:
        raise ValueError(f"{what}: {c.shape[0]} coefficients is not (L+1)^2 for any degree L") from None
    if not np.all(np.isfinite(c)):
        raise ValueError(f"{what} contain NaN or infinite values")
    return c


def _noise_level(noise, truth) -> float:
    """Relative noise ||sigma|| / ||t|| from a scalar (already relative) or per-coefficient sigma (K, C)."""
    if noise is None:
        return 0.0
    sigma = np.asarray(noise, dtype=np.float64)
    if sigma.ndim == 0:
        if not np.isfinite(sigma) or sigma < 0:
            raise ValueError(f"noise must be a finite relative level >= 0 or per-coefficient sigma (K, C), "
                             f"got {noise!r}")
        return float(sigma)
    sigma = np.broadcast_to(sigma, truth.shape)
    return float(np.sqrt(np.sum(sigma ** 2)) / np.linalg.norm(truth))


# --------------------------------------------------------------------------- frames and a fitted yaw

_Q = rotation_matrix([1.0, 0.0, 0.0], 90.0)  # +Y -> +Z: the yaw about +Y is a turn about the pole there


def _signed_permutations():
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            for row, (col, s) in enumerate(zip(perm, signs)):
                m[row, col] = s
            yield m


def _coset_representatives():
    """One signed permutation per (image of the truth's +Y, handedness): the rest differ from it by a yaw."""
    seen = {}
    for m in _signed_permutations():
        key = (tuple(np.round(m @ [0.0, 1.0, 0.0]).astype(int)), int(round(np.linalg.det(m))))
        if key not in seen or np.trace(m) > np.trace(seen[key]):
            seen[key] = m
    return list(seen.values())


def _z_turn(a, degrees):
    """Coefficients (G, K, C) of f(R_z(theta)^T w) for each theta of ``degrees`` (G,), from a (K, C)."""
    theta = np.radians(np.asarray(degrees, dtype=np.float64))[:, None, None]
    out = np.broadcast_to(a, (theta.shape[0],) + a.shape).copy()
    for i in range(a.shape[0]):
        l, m = sh_lm(i)
        if m <= 0:
            continue
        q = l * (l + 1) - m
        c, s = np.cos(m * theta[:, 0]), np.sin(m * theta[:, 0])
        out[:, i] = a[i] * c - a[q] * s
        out[:, q] = a[i] * s + a[q] * c
    return out


def _fit_yaw(pred, carried, norm):
    """(yaw in degrees, relative residual) of ``pred ~ T(R_y(yaw)) carried``, grid then refinement."""
    from ..engines.base import transform
    from scipy.optimize import minimize_scalar

    b = transform(pred, _Q)
    a = transform(carried, _Q)
    grid = np.arange(0.0, 360.0, YAW_GRID_DEGREES)
    d = np.linalg.norm((_z_turn(a, grid) - b).reshape(len(grid), -1), axis=1)
    k = int(np.argmin(d))

    def dist(deg):
        return float(np.linalg.norm(_z_turn(a, [deg])[0] - b))

    best = minimize_scalar(dist, bounds=(grid[k] - YAW_GRID_DEGREES, grid[k] + YAW_GRID_DEGREES),
                           method="bounded", options={"xatol": 1e-6})
    angle, value = (float(best.x), float(best.fun)) if best.fun <= d[k] else (float(grid[k]), float(d[k]))
    angle = (angle + 180.0) % 360.0 - 180.0
    return angle, value / norm


_AXES = {(1, 0, 0): "+X", (-1, 0, 0): "-X", (0, 1, 0): "+Y", (0, -1, 0): "-Y", (0, 0, 1): "+Z", (0, 0, -1): "-Z"}


def _frame_fit(pred, truth, norm, rep):
    from ..engines.base import transform

    carried = transform(truth, rep)
    yaw, residual = _fit_yaw(pred, carried, norm)
    m = rotation_matrix([0.0, 1.0, 0.0], yaw) @ rep
    model = transform(truth, m)
    up = tuple(np.round(rep @ [0.0, 1.0, 0.0]).astype(int))
    det = int(round(np.linalg.det(rep)))
    params = {"yaw_degrees": yaw, "matrix": np.round(m, 12).tolist()}
    if up == (0, 1, 0) and det == 1:
        return Fit("yaw", f"a {yaw:.3g} deg yaw about +Y (u -> u - {yaw / 360:.4g})", params, residual, model)
    if np.allclose(m, -np.eye(3), atol=2e-3):
        return Fit("odd bands negated", "negating the odd bands (d -> -d, a point reflection)", params, residual,
                   model)
    if np.allclose(m, np.diag([-1.0, -1.0, 1.0]), atol=2e-3):
        return Fit("condon-shortley", "negating odd m (a Condon-Shortley phase; the same as a 180 deg turn "
                   "about +Z)", params, residual, model)
    if up == (0, 1, 0):
        # a reflection across the vertical plane whose normal is the eigenvector of eigenvalue -1
        w, vectors = np.linalg.eigh((m + m.T) / 2)
        normal = vectors[:, int(np.argmin(w))]
        azimuth = math.degrees(math.atan2(normal[0], -normal[2])) % 180.0  # Mitsuba's u of the normal, in degrees
        named = {0.0: " (z -> -z, u -> 1/2 - u)", 90.0: " (x -> -x, u -> 1 - u)"}.get(round(azimuth, 1) % 180.0, "")
        return Fit("mirror", f"a mirror image across the vertical plane whose normal has azimuth {azimuth:.3g} deg"
                   f"{named}", {**params, "normal_azimuth_degrees": azimuth}, residual, model)
    hand = "right-handed" if det == 1 else "mirrored (left-handed)"
    return Fit("frame", f"a {hand} frame change taking the truth's +Y to the prediction's {_AXES[up]} "
               f"(then a {yaw:.3g} deg yaw about +Y; matrix {np.round(m, 3).tolist()})", params, residual, model)


# --------------------------------------------------------------------------- parameter-free and scale

def _channel_fits(pred, truth, norm, channels=3):
    """The five reorderings of each prediction's RGB (columns grouped by ``channels``)."""
    if channels != 3:
        return []
    out = []
    for order in ((0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        name = "".join(_CHANNELS[i] for i in order)
        model = truth.reshape(len(truth), -1, 3)[:, :, list(order)].reshape(truth.shape)
        out.append(Fit("channel order", f"reordering the channels RGB -> {name}", {"order": name},
                       _relative(pred, model, norm), model))
    return out


_NAMED_SCALES = ((math.pi, "pi"), (1 / math.pi, "1/pi"), (4 * math.pi, "4 pi"), (1 / (4 * math.pi), "1/(4 pi)"))


def _scale_fits(pred, truth, norm):
    from ..engines.base import ahat

    s = float(np.sum(pred * truth) / np.sum(truth * truth))
    name = next((label for value, label in _NAMED_SCALES if abs(s / value - 1) < 0.01), None)
    phrase = f"a factor {name} (s = {s:.5g})" if name else f"a global scale of {s:.5g}"
    out = [Fit("scale", phrase, {"scale": s}, _relative(pred, s * truth, norm), s * truth)]
    a = ahat(truth.shape[0])[:, None]
    for factor, phrase in ((a, "folding Ahat_l in (irradiance coefficients)"),
                           (a / math.pi, "folding Ahat_l / pi in (Lambertian radiance, Babylon's harmonics)")):
        with np.errstate(divide="ignore", invalid="ignore"):
            inverse = np.where(factor != 0, 1.0 / factor, 0.0)
        out.append(Fit("band factors", phrase, {"factors": factor[:, 0].tolist()},
                       _relative(pred, factor * truth, norm), factor * truth))
        out.append(Fit("band factors", phrase.replace("folding", "dividing out"), {"factors": inverse[:, 0].tolist()},
                       _relative(pred, inverse * truth, norm), inverse * truth))
    return out


# --------------------------------------------------------------------------- windows and truncation

def _sinc4(l, cutoff):
    x = l / cutoff
    return np.where(x < 1, np.sinc(x) ** 4, 0.0)


def _hann(l, cutoff):
    return np.where(l < cutoff, 0.5 * (1 + np.cos(np.pi * l / cutoff)), 0.0)


def _lanczos(l, cutoff):
    return np.where(l < cutoff, np.sinc(l / cutoff), 0.0)


def _laplacian(l, lam):
    return 1.0 / (1.0 + lam * l * l * (l + 1) ** 2)


#: window families: (name, weights(l, parameter), parameter name, parameter range)
WINDOW_FAMILIES = (
    ("cmgen's sinc^4 window (its default, 'auto')", _sinc4, "cutoff", (1.0, 64.0)),
    ("a Hann window", _hann, "cutoff", (1.0, 64.0)),
    ("a Lanczos window", _lanczos, "cutoff", (1.0, 64.0)),
    ("Sloan's Laplacian window", _laplacian, "lambda", (1e-6, 10.0)),
)


def fit_window(values, exact, weights, lo, hi):
    """(best parameter, relative distance) of ``values ~ w_l(parameter) exact``: a log grid, then a bounded
    Brent search on log(parameter) around the grid's best point."""
    from scipy.optimize import minimize_scalar

    degree = degree_of(len(exact))
    l = _band_of(len(exact)).astype(float)
    norm = float(np.linalg.norm(exact))

    def dist(p):
        return _relative(values, weights(l, p)[:, None] * exact, norm)

    lo = max(lo, degree + 1e-9) if weights is not _laplacian else lo
    grid = np.geomspace(lo, hi, 200)
    d = np.array([dist(p) for p in grid])
    k = int(np.argmin(d))
    a, b = math.log(grid[max(k - 1, 0)]), math.log(grid[min(k + 1, len(grid) - 1)])
    best = minimize_scalar(lambda g: dist(math.exp(g)), bounds=(a, b), method="bounded", options={"xatol": 1e-10})
    if best.fun <= d[k]:
        return float(math.exp(best.x)), float(best.fun)
    return float(grid[k]), float(d[k])


def _window_fits(pred, truth, norm):
    out = []
    degree = degree_of(len(truth))
    if degree == 0:
        return out
    l = _band_of(len(truth)).astype(float)
    for name, weights, parameter, (lo, hi) in WINDOW_FAMILIES:
        p, d = fit_window(pred, truth, weights, lo, hi)
        w = weights(np.arange(degree + 1, dtype=float), p)
        bands = ", ".join(f"band {k} x {w[k]:.3g}" for k in range(1, degree + 1))
        out.append(Fit("window", f"{name}, {parameter} {p:.3g} ({bands})", {"family": name, parameter: p},
                       d, weights(l, p)[:, None] * truth))
    for kept in range(degree):
        model = np.where((l <= kept)[:, None], truth, 0.0)
        out.append(Fit("truncation", f"truncation to degree {kept} (bands above {kept} zero)", {"degree": kept},
                       _relative(pred, model, norm), model))
    return out


from .pipelines import BABYLON_MAX_HDRI_VALUE, _exact, simulate_pipeline  # noqa: E402


def _pipeline_fits(pred, truth, norm, maps, convention):
    """Engine pipelines applied to each true map, additively: ``t_i + (pipeline(map_i) - exact(map_i)) / |t_i|``.

    ``maps`` are (environment, truth norm) per prediction; one face size is fitted for the whole set.
    """
    degree = degree_of(len(truth))
    out = []
    peaks = [float(np.max(env.bitmap)) for env, _ in maps]
    engines = [("cmgen", "cmgen sampling", "cmgen's equirect -> cube resampling (one nearest pixel per texel)")]
    if degree <= 2:  # three.js and Babylon.js keep 9 coefficients
        engines += [("three.js", "three.js sampling",
                     "three.js's cube faces (one bilinear sample per texel, LightProbeGenerator weights)")]
        if max(peaks) > BABYLON_MAX_HDRI_VALUE:
            where = (f"this map peaks at {peaks[0]:.3g}" if len(maps) == 1 else
                     f"{sum(p > BABYLON_MAX_HDRI_VALUE for p in peaks)} of {len(maps)} maps exceed it")
            engines.insert(0, ("babylon", "babylon clamp",
                               f"Babylon.js's pipeline: nearest-texel cube faces, every texel clamped at 4096 per "
                               f"channel (MAX_HDRI_VALUE; {where})"))

    def model_of(engine, size):
        parts = [(simulate_pipeline(env, engine, size, degree) - _exact(env, degree)) / scale for env, scale in maps]
        return truth + np.concatenate(parts, axis=1)

    for engine, name, phrase in engines:
        best = None
        for size in FACE_SIZES:
            model = model_of(engine, size)
            d = _relative(pred, model, norm)
            if best is None or d < best[0]:
                best = (d, size, model)
        d, size, model = best
        params = {"engine": engine, "face_size": size}
        if engine == "babylon":
            params["clamp"] = BABYLON_MAX_HDRI_VALUE
            above = sum(int(np.sum(np.any(env.bitmap > BABYLON_MAX_HDRI_VALUE, axis=-1))) for env, _ in maps)
            lost = 1.0 - float(np.sum(model[0]) / np.sum(truth[0]))
            phrase_full = (f"{phrase}, at {size}^2 faces ({above} bitmap texels above the clamp; band 0 "
                           f"{100 * lost:.3g} % low: energy lost at the map's brightest spots)")
        else:
            phrase_full = f"{phrase} at {size}^2 faces"
        out.append(Fit(name, phrase_full, params, d, model))
    out.append(_clamp_fit(pred, truth, norm, maps))
    return out


def _clamp_fit(pred, truth, norm, maps):
    """Every map's radiance clipped at one fitted value c (a log grid between the smallest median and the
    largest peak, then a bounded Brent search on log c), applied additively as the pipelines are."""
    from ..envmap.environment import Environment
    from ..projection import project
    from scipy.optimize import minimize_scalar

    degree = degree_of(len(truth))
    peak = max(float(np.max(env.bitmap)) for env, _ in maps)
    low = max(min(float(np.median(env.bitmap)) for env, _ in maps), peak * 1e-6, 1e-12)

    def model(log_c):
        parts = []
        for env, scale in maps:
            clipped = Environment(np.minimum(env.bitmap, np.exp(log_c)), env.to_world, env.name)
            parts.append((project(clipped, degree).values - _exact(env, degree)) / scale)
        return truth + np.concatenate(parts, axis=1)

    grid = np.linspace(math.log(low), math.log(peak), 24)
    d = [_relative(pred, model(g), norm) for g in grid]
    k = int(np.argmin(d))
    best = minimize_scalar(lambda g: _relative(pred, model(g), norm),
                           bounds=(grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]), method="bounded",
                           options={"xatol": 1e-4})
    g = float(best.x) if best.fun <= d[k] else float(grid[k])
    c = math.exp(g)
    m = model(g)
    return Fit("clamp", f"the map's radiance clipped at {c:.4g} per channel (peak {peak:.4g})", {"clamp": c},
               _relative(pred, m, norm), m)


# --------------------------------------------------------------------------- the diagnosis

def fit_hypotheses(prediction, truth, *, maps=None, convention=None, channels: int = 3) -> list[Fit]:
    """Every hypothesis' best fit, best first (see the module docstring for the families).

    ``prediction`` and ``truth`` are (K, channels N) -- N predictions side by side, each scaled by its
    truth's norm; ``maps``, when known, the (environment, truth norm) of each.
    """
    norm = float(np.linalg.norm(truth))
    fits = [_frame_fit(prediction, truth, norm, rep) for rep in _coset_representatives()]
    fits += _channel_fits(prediction, truth, norm, channels)
    fits += _scale_fits(prediction, truth, norm)
    fits += _window_fits(prediction, truth, norm)
    if maps:
        fits += _pipeline_fits(prediction, truth, norm, maps, convention)
    preferred = {"babylon": "babylon clamp", "three.js": "three.js sampling", "filament": "cmgen sampling"}
    first = preferred.get(convention)
    # residuals equal to rounding cannot be told apart: the convention's own engine first, then the order above
    floor = ROUNDING * float(np.linalg.norm(prediction - truth)) / norm if norm > 0 else 0.0
    return sorted(fits, key=lambda f: (max(f.residual, floor), f.name != first))


def _per_band(difference, norm, n):
    bands = _band_of(n)
    return tuple(float(np.linalg.norm(difference[bands == l]) / norm) for l in range(int(bands.max()) + 1))


def diagnose_predictions(predictions, truths, *, truth_envs=None, convention=None, noise=None) -> Diagnosis:
    """One diagnosis of a set of predictions: each hypothesis' parameters are shared by the whole set.

    A systematic mistake (a frame, a factor, an engine's pipeline) is the same for every prediction
    of a set; fitting one parameter for all of them keeps a free yaw or frame from fitting one
    prediction's own error. Each prediction is scaled by its truth's norm, so every map weighs the same.

    Parameters
    ----------
    predictions : sequence of array_like (K_i, C)
        Predicted radiance coefficients, our convention (see :func:`diagnose_prediction`).
    truths : sequence of array_like (K'_i, C)
        The exact projections of the true lighting, same order. The common degree of all is compared.
    truth_envs : sequence of harness.envmap.Environment, optional
        The true maps, same order (for the engines' pipelines and the fitted clamp).
    convention : str, optional
    noise : float or sequence, optional
        The predictions' relative noise (one level for all, or one per prediction: a level or a
        (K, C) sigma array each).

    Returns
    -------
    Diagnosis
        As :func:`diagnose_prediction`; ``n_predictions`` says how many were pooled.
    """
    preds = [_check(p, "predictions") for p in predictions]
    truth_list = [_check(t, "truths") for t in truths]
    if not preds or len(preds) != len(truth_list):
        raise ValueError(f"need as many truths as predictions (and at least one), got {len(preds)} and "
                         f"{len(truth_list)}")
    if truth_envs is not None and len(truth_envs) != len(preds):
        raise ValueError(f"truth_envs has {len(truth_envs)} maps for {len(preds)} predictions")
    channels = preds[0].shape[1]
    if any(p.shape[1] != channels for p in preds + truth_list):
        raise ValueError("every prediction and truth needs the same number of channels")
    n = min(len(a) for a in preds + truth_list)
    scales = [float(np.linalg.norm(t[:n])) for t in truth_list]
    if min(scales) == 0:
        raise ValueError("a truth is all zero: there is no lighting to compare with")
    pred = np.concatenate([p[:n] / s for p, s in zip(preds, scales)], axis=1)
    truth = np.concatenate([t[:n] / s for t, s in zip(truth_list, scales)], axis=1)
    norm = float(np.linalg.norm(truth))
    if noise is None:
        level = 0.0
    elif np.ndim(noise) == 0:
        level = _noise_level(noise, truth)
    else:
        items = list(noise) if len(preds) > 1 else [noise]
        level = float(np.sqrt(np.mean([_noise_level(x if np.ndim(x) == 0 else np.asarray(x)[:n], t[:n]) ** 2
                                       for x, t in zip(items, truth_list)])))
    tolerance = max(3.0 * level, MODEL_TOLERANCE)
    given = _relative(pred, truth, norm)
    common = dict(noise=level, tolerance=tolerance, convention=convention, n_predictions=len(preds))
    if given <= tolerance:
        return Diagnosis("none", "no mistake", {}, given, given, _per_band(pred - truth, norm, n), False, **common)
    maps = list(zip(truth_envs, scales)) if truth_envs is not None else None
    fits = fit_hypotheses(pred, truth, maps=maps, convention=convention, channels=channels)
    best = fits[0]
    bands = _per_band(pred - best.model, norm, n)
    if best.residual <= tolerance and best.residual <= 0.5 * given:
        return Diagnosis(best.name, best.description, best.parameters, given, best.residual, bands, False,
                         candidates=tuple(fits), **common)
    if best.residual <= given / PARTIAL_IMPROVEMENT:
        return Diagnosis(best.name, best.description, best.parameters, given, best.residual, bands, True,
                         candidates=tuple(fits), **common)
    return Diagnosis("unexplained", "no tested hypothesis", {}, given, given, _per_band(pred - truth, norm, n), True,
                     candidates=tuple(fits), **common)


def diagnose_prediction(prediction_coefficients, truth_coefficients, *, truth_env=None, convention=None,
                        noise=None) -> Diagnosis:
    """Name the mistake that turns the truth into the prediction, with its fitted parameters.

    Parameters
    ----------
    prediction_coefficients : array_like (K, C) float
        The predicted SH radiance coefficients, already converted to our convention
        (:mod:`harness.conventions`: orthonormal real basis without Condon-Shortley phase, polar
        axis +Z of Mitsuba's world frame, +Y up). C is 3 for RGB.
    truth_coefficients : array_like (K', C) float
        The exact projection of the true lighting, same convention. Only the first
        ``min(K, K')`` coefficients (the common degree) are compared.
    truth_env : harness.envmap.Environment, optional
        The true lighting's bitmap: enables the engines' pipelines and the fitted clamp, which
        need the map itself, not only its coefficients.
    convention : str, optional
        The engine convention the prediction came in (``babylon``, ``three.js``, ``filament``, ...):
        its own engine's pipeline is preferred when several explain equally well.
    noise : float or array_like (K, C), optional
        The prediction's noise: a relative level ``||sigma|| / ||t||``, or the per-coefficient
        standard deviations in the coefficients' units. ``None``: noise-free, and the tolerance is
        :data:`MODEL_TOLERANCE`.

    Returns
    -------
    Diagnosis
        ``unexplained`` False: the best hypothesis, its residual within ``max(3 noise,
        MODEL_TOLERANCE)`` and at most half the given difference; ``"none"`` when the given
        difference already is. ``unexplained`` True: ``hypothesis`` is ``"unexplained"``, or the best
        hypothesis when it still brings the prediction :data:`PARTIAL_IMPROVEMENT` times closer (a
        partial explanation: :attr:`Diagnosis.partial`); the residual per band either way.

    Examples
    --------
    >>> from harness.envmap import load_environment
    >>> from harness.projection import project
    >>> from harness.engines.base import transform
    >>> t = project(load_environment("sunset"), 2).values
    >>> d = diagnose_prediction(transform(t, rotation_matrix([0, 1, 0], 37.0)), t)
    >>> d.hypothesis, round(d.parameters["yaw_degrees"], 3)
    ('yaw', 37.0)
    """
    return diagnose_predictions([prediction_coefficients], [truth_coefficients],
                                truth_envs=None if truth_env is None else [truth_env], convention=convention,
                                noise=None if noise is None else [noise])


__all__ = ["Diagnosis", "Fit", "FACE_SIZES", "MODEL_TOLERANCE", "PARTIAL_IMPROVEMENT", "WINDOW_FAMILIES",
           "diagnose_prediction", "diagnose_predictions", "fit_hypotheses", "fit_window", "simulate_pipeline"]
