"""Bring-your-own SH coefficients: other engines' conventions, converted to ours, and the diagnosis.

Our convention (``harness.conventions``): radiance coefficients
``L_lm = int L(w) Y_lm(w) dw`` of the real, orthonormal basis without the
Condon-Shortley phase, polar axis +Z of Mitsuba's world frame (+Y up), index
``l (l + 1) + m``. Lambertian shading ``albedo / pi * sum Ahat_l L_lm Y_lm(n)``.

The engines' conventions -- ``ours``, ``three.js``, ``babylon``, ``filament``,
``unity`` -- live one module each in :mod:`harness.engines`, with their frame,
basis signs, constants, what is folded in, their file forms and the sources
they were read from. This module reads a brought file
(:func:`load_external`), converts it (:func:`to_ours`, :func:`from_ours`) and,
when the gate fails it, names the likely mistake (:func:`diagnosis_text`): the
parameter-free repairs below first, then the fitted hypotheses of
:mod:`harness.scoring.diagnosis` (any yaw, frames, channel order, scales,
windows, truncation, and each engine's pipeline applied to the map).

Windowing is not a convention: cmgen windows its SH by default (sinc^4,
"auto"), which can move the gate error beyond the ``byo`` allowance on its
own; the diagnosis then names the window and its strength, and
``cmgen --sh-window=no`` (not ``none``, which makes cmgen abort) turns it off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..conventions import SH_CONVENTION, degree_of, sh_lm
from ..errors import UserError

from .. import engines

CONVENTIONS = engines.NAMES
# three.js world direction of a texel = THREEJS_FROM_MITSUBA @ its Mitsuba direction (+90 deg about +Y).
THREEJS_FROM_MITSUBA = engines.FORMATS["three.js"].frame
# cmgen's default output frame (equirect read mirrored, cubemap mirrored back).
FILAMENT_FROM_MITSUBA = engines.FORMATS["filament"].frame
ALLOWED_COUNTS = {"ours": None, "three.js": (9,), "filament": (1, 4, 9), "babylon": (9,), "unity": (9,),
                  "pointar": (9,), "skylibs": None}


def polynomial_constants(n: int) -> np.ndarray:
    """K_i (n,) with Y_i = K_i P_i for the polynomials P of filament's shader (n <= 9)."""
    return engines.base.basis_constants(n)


def _ahat(n: int) -> np.ndarray:
    return engines.base.ahat(n)


def _rotate(values: np.ndarray, matrix) -> np.ndarray:
    """The lighting carried by an orthogonal ``matrix`` (rotation or mirror): f(M^T w)."""
    return engines.transform(values, matrix)


def _variant(convention: str, variant: str | None) -> tuple:
    fmt = engines.get_format(convention)
    variant = variant or fmt.default_variant
    if variant not in fmt.variants:
        raise UserError(f"{fmt.name} has no variant {variant!r}; choose one of {', '.join(fmt.variants)}")
    return fmt, variant


def to_ours(values, convention: str, variant: str | None = None) -> np.ndarray:
    """Coefficients (K, 3) in ``convention`` (its ``variant``, default the first) -> ours."""
    if convention not in CONVENTIONS and convention not in engines._ALIASES:
        raise UserError(f"unknown convention {convention!r}; choose one of {', '.join(CONVENTIONS)}")
    fmt, variant = _variant(convention, variant)
    if not (fmt.name == "unity" and variant == "shader"):
        _check_shape(values, fmt.name)
    return fmt.to_ours(np.asarray(values, dtype=np.float64), variant)


def from_ours(values, convention: str, variant: str | None = None) -> np.ndarray:
    """Inverse of :func:`to_ours`: our coefficients (K, 3) written in ``convention``."""
    if convention not in CONVENTIONS and convention not in engines._ALIASES:
        raise UserError(f"unknown convention {convention!r}; choose one of {', '.join(CONVENTIONS)}")
    fmt, variant = _variant(convention, variant)
    c = _check_shape(values, fmt.name)
    return fmt.from_ours(c, variant)


def _check_shape(values, convention: str) -> np.ndarray:
    c = np.asarray(values, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 3:
        raise UserError(f"coefficients must be RGB triplets, shape (K, 3), got shape {c.shape}")
    try:
        degree_of(c.shape[0])
    except ValueError:
        raise UserError(f"{c.shape[0]} coefficients is not (L+1)^2 for any degree L (1, 4, 9, 16, ...)") from None
    allowed = ALLOWED_COUNTS.get(convention)
    if allowed is not None and c.shape[0] not in allowed:
        raise UserError(f"{convention} coefficients come as {' or '.join(map(str, allowed))} RGB triplets, "
                        f"got {c.shape[0]}")
    if not np.all(np.isfinite(c)):
        raise UserError("coefficients contain NaN or infinite values")
    return c


@dataclass(frozen=True)
class ExternalCoefficients:
    """Coefficients brought to the gate, converted to ours.

    Attributes
    ----------
    values : ndarray (K, 3) float64, our convention
    raw : ndarray as read (K, 3), or (7, 4) for Unity's shader vectors
    convention : one of :data:`CONVENTIONS`
    lighting : harness.gate.config.Lighting the coefficients describe (label: the map's file stem)
    source : the file they came from
    variant : the engine's form the file held (e.g. ``shader``, ``polynomial``)
    """

    values: np.ndarray
    raw: np.ndarray
    convention: str
    lighting: object
    source: str
    variant: str = ""

    @property
    def degree(self) -> int:
        return degree_of(self.values.shape[0])


def _numbers(data, path) -> np.ndarray:
    try:
        array = np.asarray(data, dtype=np.float64)
    except (TypeError, ValueError):
        raise UserError(f"{path}: coefficients must be numbers: a list of [r, g, b] triplets or a flat "
                        "list of 3K numbers") from None
    if array.ndim == 1:
        if array.size % 3:
            raise UserError(f"{path}: a flat list needs 3 numbers per coefficient, got {array.size}")
        array = array.reshape(-1, 3)
    if array.ndim != 2 or array.shape[1] != 3:
        raise UserError(f"{path}: coefficients must be [r, g, b] triplets, got an array of shape {array.shape}")
    return array


def _stated_convention(stated, path):
    if stated is None:
        return None
    if stated == SH_CONVENTION or stated == "ours":
        return "ours"
    try:
        return engines.get_format(str(stated)).name
    except UserError:
        raise UserError(f"{path}: unknown convention {stated!r}; this gate reads ours ({SH_CONVENTION!r}), "
                        f"{', '.join(CONVENTIONS[1:])}") from None


def read_coefficients_file(path, convention: str | None = None):
    """(raw values, convention, variant, envmap named in the file or None) of a coefficients file.

    Our JSON (``{"coefficients": ..., "convention": ...}``) states its
    convention; an engine's own file (a three.js ``toArray()`` dump, Babylon's
    9 triplets or polynomial, cmgen's ``sh.txt``, Unity's 27 floats or shader
    vectors) is read by ``convention``'s format, which recognises the variant.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise UserError(f"coefficients file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as error:
        raise UserError(f"cannot read coefficients file {path}: {error}") from None
    if convention is not None and convention not in CONVENTIONS and convention not in engines._ALIASES:
        raise UserError(f"unknown --convention {convention!r}; choose one of {', '.join(CONVENTIONS)}")
    if convention is not None:
        convention = engines.get_format(convention).name
    doc = engines.base.parse_json(text, str(path))
    if isinstance(doc, dict) and "coefficients" in doc:
        named = _stated_convention(doc.get("convention"), path)
        if named is not None and convention is not None and named != convention:
            raise UserError(f"{path} states convention {named!r} but --convention says {convention!r}")
        convention = convention or named
        if convention is None:
            raise UserError(f"{path}: a plain list of coefficients needs --convention ({', '.join(CONVENTIONS)})")
        fmt = engines.get_format(convention)
        variant = doc.get("variant") or fmt.default_variant
        if variant not in fmt.variants:
            raise UserError(f"{path}: {fmt.name} has no variant {variant!r}; one of {', '.join(fmt.variants)}")
        raw = _numbers(doc["coefficients"], path)
        stated = doc.get("degree")
        if stated is not None and (isinstance(stated, bool) or not isinstance(stated, int) or stated < 0
                                   or len(raw) != (stated + 1) ** 2):
            raise UserError(f"{path} states degree {stated!r} but holds {len(raw)} coefficients "
                            "(degree L holds (L + 1)^2)")
        return raw, convention, variant, doc.get("envmap")
    if convention is None:
        if doc is None:  # a text format: cmgen's sh.txt or a Unity asset's sh[ i] lines name themselves
            for name in ("filament", "unity"):
                parsed = engines.FORMATS[name].read(text, str(path))
                if parsed is not None:
                    return parsed.values, name, parsed.variant, parsed.envmap
            raise UserError(f"{path}: neither JSON nor an engine's SH text format (cmgen sh.txt lines "
                            "'(r, g, b); // L00', Unity 'sh[ 0]: v')")
        raise UserError(f"{path}: a plain list of coefficients needs --convention ({', '.join(CONVENTIONS)})")
    if convention == "ours" and isinstance(doc, list):
        return _numbers(doc, path), "ours", "radiance", None
    parsed = engines.FORMATS[convention].read(text, str(path))
    if parsed is None:
        if doc is None:
            raise UserError(f"{path}: not valid JSON, and not {convention}'s own text form")
        raise UserError(f"{path}: not a {convention} coefficients file ({', '.join(engines.FORMATS[convention].variants.values())})")
    return parsed.values, convention, parsed.variant, parsed.envmap


def _stem_label(lighting):
    """The lighting labelled by its file stem (``sunrise@64x32``), not by its full path."""
    from dataclasses import replace

    name = lighting.name
    if name.startswith("synthetic:") or ("/" not in name and not name.endswith(".exr") and ":" not in name):
        return lighting
    stem = Path(name.split(":", 1)[1] if name.startswith("cube:") else name).stem
    text = stem if lighting.size is None else f"{stem}@{lighting.size[0]}x{lighting.size[1]}"
    return replace(lighting, text=text)


def load_external(path, convention: str | None = None, envmap: str | None = None) -> ExternalCoefficients:
    """Read a coefficients file (see :func:`read_coefficients_file`) and convert it to our convention.

    ``envmap`` (a gate lighting name) overrides the file's ``envmap`` field;
    one of them must say which map the coefficients were computed from.
    """
    from .config import _check_envmap, parse_lighting

    raw, convention, variant, file_envmap = read_coefficients_file(path, convention)
    name = envmap or file_envmap
    if not name:
        raise UserError(f"{path}: which envmap are these coefficients of? pass --envmap NAME "
                        "(a bundled name, a file, or NAME@WxH)")
    lighting = _stem_label(_check_envmap(parse_lighting(str(name), "--envmap"), "--envmap", Path.cwd()))
    values = to_ours(raw, convention, variant)
    return ExternalCoefficients(values, raw, convention, lighting, str(path), variant)


# --------------------------------------------------------------------------- diagnosis
#
# A brought probe that fails is compared with our exact projection ``exact``
# of the same lighting after undoing each known mistake (parameter-free
# repairs), and against models of what an engine may legitimately have done
# to it (fitted: a window, energy lost at the brightest spot, a scale).
# Repairs that give the same coefficients cannot be told apart by the data
# and are named together.


def _odd_m_negated(c):
    return c * engines.base.cs_signs(len(c))[:, None]


def _odd_l_negated(c):
    """f(-w): the odd bands change sign (a point reflection, d -> -d)."""
    sign = np.array([(-1.0) ** sh_lm(i)[0] for i in range(len(c))])
    return c * sign[:, None]


def _irradiance_folded(c):
    return c / _ahat(len(c))[:, None]


def _lambertian_folded(c):
    return c * (math.pi / _ahat(len(c)))[:, None]


def _yaw(degrees):
    from ..conventions import rotation_matrix

    return rotation_matrix([0.0, 1.0, 0.0], degrees)


_MIRROR_X = np.diag([-1.0, 1.0, 1.0])
_MIRROR_Z = np.diag([1.0, 1.0, -1.0])
_SWAP_YZ = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
_CHANNELS = "RGB"


def _channel_repair(order):
    inverse = np.argsort(order)
    return lambda c: c[:, inverse]


def _known_mistakes():
    """(repair, mistake, function) for every parameter-free mistake."""
    out = [
        ("negating odd m", "a Condon-Shortley phase (odd m negated)", _odd_m_negated),
        ("negating odd bands", "flipped directions (d -> -d: every odd band negated)", _odd_l_negated),
        ("mirroring x", "mirrored phi (u -> 1 - u)", lambda c: _rotate(c, _MIRROR_X)),
        ("mirroring z", "a mirrored z axis", lambda c: _rotate(c, _MIRROR_Z)),
        ("swapping y and z", "a Z-up frame", lambda c: _rotate(c, _SWAP_YZ)),
    ]
    for degrees, shift in ((90, "u -> u - 1/4"), (-90, "u -> u + 1/4"), (180, "u -> u + 1/2")):
        out.append((f"turning {-degrees:+d} deg about +Y",
                    f"the map turned {degrees:+d} deg about +Y ({shift})" if degrees != 180
                    else f"the map turned half-way about +Y ({shift})",
                    (lambda d: lambda c: _rotate(c, _yaw(-d)))(degrees)))
    for order in ((0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        name = "".join(_CHANNELS[i] for i in order)
        out.append((f"reordering channels {name} -> RGB", f"swapped channels (the file holds {name}, not RGB)",
                    _channel_repair(order)))
    out += [
        ("dividing by pi", "a factor pi too large (Lambert 1/pi missing or inverted)", lambda c: c / math.pi),
        ("multiplying by pi", "a factor 1/pi too many (Lambert 1/pi applied twice)", lambda c: c * math.pi),
        ("multiplying by 4 pi", "an MC estimator without its 4 pi", lambda c: c * 4 * math.pi),
        ("dividing by 4 pi", "4 pi applied twice", lambda c: c / (4 * math.pi)),
        ("dividing band l by Ahat_l", "irradiance coefficients (Ahat_l folded in) given as radiance",
         _irradiance_folded),
        ("dividing band l by Ahat_l / pi", "Lambertian-radiance coefficients (Ahat_l / pi folded in, Babylon's "
         "harmonics) given as radiance", _lambertian_folded),
    ]
    return tuple(out)


KNOWN_MISTAKES = _known_mistakes()


def _distance(c, exact) -> float:
    norm = float(np.linalg.norm(exact))
    return float(np.linalg.norm(np.asarray(c) - exact)) / norm if norm > 0 else math.inf


def _convention_mixups(raw, convention, variant):
    """(repair, mistake, function of the converted values) re-reading the raw numbers in another convention."""
    if raw is None or convention is None:
        return []
    raw = np.asarray(raw, float)
    out = []
    for name, fmt in engines.FORMATS.items():
        for v in fmt.variants:
            if (name, v) == (convention, variant):
                continue
            try:
                repaired = fmt.to_ours(raw, v)
            except (UserError, ValueError, np.linalg.LinAlgError):
                continue
            label = name if v == fmt.default_variant else f"{name}:{v}"
            out.append((f"reading them as {label}",
                        f"{label} coefficients given as {convention} (--convention {name})",
                        (lambda r: lambda c: r)(repaired)))
    return out


def _brightest_direction(env) -> np.ndarray:
    from ..conventions import rec709_luminance, uv_to_direction, row_v, column_u

    lum = rec709_luminance(env.bitmap)
    j, i = np.unravel_index(int(np.argmax(lum)), lum.shape)
    d = uv_to_direction(column_u(env.width)[i], row_v(env.height)[j])
    return env.to_world @ d


def _lost_energy(values, exact, env):
    """Fit ``values ~ exact - Y(p) e`` (energy e (3,) missing at the map's brightest direction p).

    Returns (distance, missing fraction of l00 per channel (3,)), or None without a map.
    """
    if env is None:
        return None
    from ..sh.basis import sh_basis

    y = sh_basis(_brightest_direction(env)[None], degree_of(len(exact)))[0]
    e = (exact - values).T @ y / float(y @ y)
    model = exact - np.outer(y, e)
    missing = e * y[0] / np.where(exact[0] != 0, exact[0], np.inf)
    return float(np.linalg.norm(values - model) / np.linalg.norm(exact)), missing


def diagnose(values, exact, *, raw=None, convention=None, variant=None) -> list[tuple[str, str, float]]:
    """[(repair, mistake, relative coefficient difference after the repair)], best first; no repair included.

    ``values`` are the brought coefficients converted to ours, ``exact`` our
    quadrature of the same lighting at the same degree. With ``raw`` and
    ``convention`` (and ``variant``) the raw numbers are also re-read in every
    other engine convention.
    """
    values, exact = np.asarray(values, float), np.asarray(exact, float)
    results = [("nothing", "none", _distance(values, exact))]
    for repair, mistake, function in list(KNOWN_MISTAKES) + _convention_mixups(raw, convention, variant):
        try:
            results.append((repair, mistake, _distance(function(values), exact)))
        except (UserError, ValueError):
            continue
    return sorted(results, key=lambda r: r[2])


def _luminance(rgb) -> float:
    from ..conventions import rec709_luminance

    return float(rec709_luminance(np.asarray(rgb, float)))


def diagnosis_text(values, exact, *, threshold: float = 0.01, external=None, env=None) -> str:
    """One sentence naming the likely mistake, or how far the coefficients are from the exact ones.

    ``external`` (:class:`ExternalCoefficients`) adds the other-convention
    readings of its raw numbers and, with ``env`` (the lighting, for its
    brightest direction and peak), the lost-energy model.
    """
    values, exact = np.asarray(values, float), np.asarray(exact, float)
    raw = convention = variant = None
    if external is not None:
        raw, convention, variant = external.raw, external.convention, external.variant
    results = diagnose(values, exact, raw=raw, convention=convention, variant=variant)
    given = next(r[2] for r in results if r[0] == "nothing")
    text = f"coefficients differ from the exact projection by {given:.3g} (relative)"
    if given < threshold:
        return text
    best = results[0]
    if best[0] != "nothing" and best[2] < 0.5 * given and best[2] < 0.05:
        same = [r for r in results if r[0] != "nothing" and r[2] <= best[2] + 1e-9 * max(given, 1.0)]
        names = _join([r[1] for r in same])
        tell = "" if len(same) == 1 else "; the coefficients cannot tell these apart"
        return f"{text}; {' or '.join(r[0] for r in same[:2])} brings that to {best[2]:.3g}: looks like {names}{tell}"
    fitted = _fitted(values, exact, given, env, convention)
    tested = _tested(values, exact, env, convention)
    if tested is not None and (fitted is None or tested[0] < fitted[0]):
        return f"{text}; {tested[1]}"
    if fitted is not None:
        return f"{text}; {fitted[1]}"
    if best[0] != "nothing" and best[2] < 0.5 * given:
        return f"{text}; {best[0]} brings that to {best[2]:.3g}: looks like {best[1]}"
    return f"{text}; no known convention mistake explains it"


def _join(names):
    unique = list(dict.fromkeys(names))
    return unique[0] if len(unique) == 1 else ", ".join(unique[:-1]) + " or " + unique[-1]


def _tested(values, exact, env, convention):
    """(residual, phrase) of :func:`harness.scoring.diagnosis.diagnose_prediction` (a fitted yaw, frames,
    the engines' pipelines applied to the map, ...) when it explains the difference, else None."""
    from ..scoring.diagnosis import diagnose_prediction

    diagnosis = diagnose_prediction(values, exact, truth_env=env, convention=convention)
    if diagnosis.unexplained or diagnosis.hypothesis == "none":
        return None
    return diagnosis.residual, f"{diagnosis.text()}: {diagnosis.question}"


def _fitted(values, exact, given, env, convention):
    """(distance, phrase) of the best fitted model (window, lost energy at the brightest texel, scale), or None
    if none explains the difference."""
    from ..scoring.diagnosis import WINDOW_FAMILIES, fit_window

    candidates = []
    for name, weights, parameter, (lo, hi) in WINDOW_FAMILIES:
        p, d = fit_window(values, exact, weights, lo, hi)
        degree = degree_of(len(exact))
        w = weights(np.arange(degree + 1, dtype=float), p)
        bands = ", ".join(f"band {l} x {w[l]:.3g}" for l in range(1, degree + 1))
        candidates.append((d, f"equal to the exact projection windowed by {name}, {parameter} {p:.3g} "
                              f"({bands}): a window, no convention mistake"))
    lost = _lost_energy(values, exact, env)
    if lost is not None:
        d, missing = lost
        share = _luminance(missing * exact[0]) / _luminance(exact[0]) if _luminance(exact[0]) else float(np.mean(missing))
        if share > 0:
            causes = []
            peak = float(env.bitmap.max())
            if convention in (None, "babylon") and peak > 4096:
                causes.append(f"Babylon.js clamps every cube-face texel at 4096 per channel (MAX_HDRI_VALUE; "
                              f"this map peaks at {peak:.4g})")
            if convention in (None, "filament"):
                causes.append("cmgen resamples an equirect with one nearest-pixel sample per cube texel, "
                              "which under-weights a small sun")
            if not causes:
                causes.append("the engine's resampling or a clamp of the brightest texels")
            candidates.append((d, f"band 0 is {100 * share:.3g} % low with the shape right: energy lost at the "
                                  f"map's brightest spot ({100 * share:.3g} % of the total is missing); likely "
                                  f"cause: {' or '.join(causes)}"))
    scale = float(np.sum(values * exact) / np.sum(exact * exact))
    candidates.append((_distance(values, scale * exact), f"a uniform scale of {scale:.4g} (exposure or intensity)"))
    # fits equal to rounding cannot be told apart: the first family listed wins
    d, phrase = min(candidates, key=lambda c: max(c[0], 1e-8 * given))
    if d < 0.5 * given and d < 0.05:
        return d, f"{phrase} (leaves {d:.3g})"
    return None
