"""The gate's TOML configuration, validated into frozen dataclasses.

Every key is checked: an unknown key, a wrong type, an out-of-range value or
a missing file is a :class:`UserError` (one line: file, key, what was
expected, what came), which the CLI turns into exit status 2. The shipped
configuration is ``configs/gate.toml``; its comments give the derivation of
every limit.

Lighting names
--------------
Wherever an envmap is named, ``NAME`` is anything
:func:`harness.envmap.load_environment` accepts (a bundled name, a file,
``synthetic:NAME``), optionally followed by ``@WxH``: the map block-averaged
down to W x H texels (W and H must divide the map's size). A small map is a
lighting of its own -- Mitsuba and the harness both see exactly its bitmap --
and it is where texel-convention mistakes are visible (a (j + 0.5)/H row
shift is 1.4 % of the integral on 64 x 32, invisible on 1024 x 512).

A validation case may add ``rotation_axis`` / ``rotation_degrees``: the
environment rotation of that case (it replaces the scene file's own).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..data import data_dir
from ..errors import UserError

CONFIG_API_VERSION = 1
CONFIGS_DIR = data_dir("configs")
DEFAULT_CONFIG = CONFIGS_DIR / "gate.toml"
GT_SAMPLERS = ("multijitter", "stratified", "ldsampler", "orthogonal", "independent")
GT_VARIANTS = ("auto", "llvm_ad_rgb", "cuda_ad_rgb")
MC_SAMPLERS = ("uniform", "stratified", "sobol", "importance")
_DOWNSAMPLE = re.compile(r"^(?P<name>.+)@(?P<width>\d+)x(?P<height>\d+)$")


@dataclass(frozen=True)
class Lighting:
    """An envmap as the gate names it: ``name`` or ``name@WxH``, plus an optional rotation."""

    name: str  # what load_environment reads (a file path resolved against the config's folder)
    size: tuple[int, int] | None = None  # (width, height) after block averaging
    rotation_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    rotation_degrees: float = 0.0
    text: str = ""  # as written in the config (keys of accuracy.limits)

    @property
    def label(self) -> str:
        text = self.text or (self.name if self.size is None else f"{self.name}@{self.size[0]}x{self.size[1]}")
        if self.rotation_degrees:
            axis = ",".join(f"{a:g}" for a in self.rotation_axis)
            text += f" rot({axis};{self.rotation_degrees:g})"
        return text


def parse_lighting(text: str, where: str) -> Lighting:
    if not isinstance(text, str) or not text:
        raise UserError(f"{where} must be an envmap name (string), got {text!r}")
    match = _DOWNSAMPLE.match(text)
    if match:
        width, height = int(match["width"]), int(match["height"])
        if width < 1 or height < 2:
            raise UserError(f"{where}: {text!r} asks for a {width} x {height} map; use at least 1 x 2")
        return Lighting(match["name"], (width, height), text=text)
    return Lighting(text, text=text)


@dataclass(frozen=True)
class SceneRef:
    """A scene as the config names it (``label``) and what :func:`harness.scene.load_scene` reads."""

    label: str
    source: str


@dataclass(frozen=True)
class GroundTruth:
    """Mitsuba reference settings shared by every group (see :class:`harness.render.GroundTruthSettings`)."""

    spp: int = 4096
    sampler: str = "multijitter"
    max_depth: int = 2
    resolution: int = 32
    seed: int = 0
    subpixel: int = 2
    variant: str = "auto"


@dataclass(frozen=True)
class ValidationCase:
    scene: SceneRef
    lighting: Lighting

    @property
    def label(self) -> str:
        return f"{self.scene.label}/{self.lighting.label}"


@dataclass(frozen=True)
class Validation:
    """Brute force (no SH) against Mitsuba on convex shapes: ``|z|`` within the Sidak k."""

    cases: tuple[ValidationCase, ...] = ()


@dataclass(frozen=True)
class Accuracy:
    """Quadrature SH error per (scene, envmap, degree) against limits; limits[(scene, envmap)][degree]."""

    scenes: tuple[SceneRef, ...] = ()
    envmaps: tuple[Lighting, ...] = ()
    degrees: tuple[int, ...] = (1, 2, 4)
    max_degree: int = 4
    limits: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Exact:
    """SH error against the exact reference on convex scenes, per (scene, envmap, degree) against limits.

    ``resolved_fraction``: a point is resolved when the reference's own stated
    accuracy is at most this fraction of the error it judges.
    """

    scenes: tuple[SceneRef, ...] = ()
    envmaps: tuple[Lighting, ...] = ()
    degrees: tuple[int, ...] = (1, 2, 4, 8, 16)
    max_degree: int = 16
    limits: dict = field(default_factory=dict)
    resolved_fraction: float = 0.01


@dataclass(frozen=True)
class Glossy:
    """SH glossy shading against the convex glossy references, per (scene, material, envmap, degree).

    ``limits[(scene, material)][envmap][degree]``; ``method`` is a key of
    :data:`harness.render.glossy_shading.GLOSSY_METHODS` with an SH transfer
    (:func:`harness.render.glossy_transfer.zonal_transfer`); ``resolved_fraction``
    as :class:`Exact`'s.
    """

    scenes: tuple[SceneRef, ...] = ()
    envmaps: tuple[Lighting, ...] = ()
    materials: tuple[str, ...] = ()
    method: str = "zonal"
    degrees: tuple[int, ...] = (2, 4, 8, 16)
    max_degree: int = 16
    limits: dict = field(default_factory=dict)
    resolved_fraction: float = 0.01


@dataclass(frozen=True)
class Curves:
    """Shape of the error curves (degree; MC sample count; sampler ranking)."""

    monotone_scenes: tuple[str, ...] = ()  # labels of accuracy.scenes
    mc_envmaps: tuple[Lighting, ...] = ()
    mc_degree: int = 2
    mc_seeds: int = 64
    uniform_samples: tuple[int, ...] = (100, 1000, 10_000, 100_000)
    slope_range: tuple[float, float] = (-0.6, -0.4)
    samplers: tuple[str, ...] = ("stratified", "sobol", "importance")
    sampler_samples: int = 10_000


@dataclass(frozen=True)
class Regression:
    enabled: bool = True
    baseline: Path | None = None
    relative_tolerance: float = 0.05


@dataclass(frozen=True)
class NoiseBudget:
    fraction: float = 0.5


@dataclass(frozen=True)
class BringYourOwn:
    scenes: tuple[SceneRef, ...] = (SceneRef("sphere", "sphere"),)
    allowance: float = 0.02


@dataclass(frozen=True)
class GateConfig:
    """A validated gate configuration (``configs/gate.toml`` by default)."""

    name: str = "gate"
    false_alarm_rate: float = 1e-3
    ground_truth: GroundTruth = field(default_factory=GroundTruth)
    validation: Validation = field(default_factory=Validation)
    accuracy: Accuracy = field(default_factory=Accuracy)
    curves: Curves = field(default_factory=Curves)
    regression: Regression = field(default_factory=Regression)
    noise_budget: NoiseBudget = field(default_factory=NoiseBudget)
    byo: BringYourOwn = field(default_factory=BringYourOwn)
    source: str = "<dict>"
    sanitize: bool = False  # zero NaN/Inf/large negative envmap texels instead of refusing (harness.envmap.io)
    exact: Exact = field(default_factory=Exact)
    glossy: Glossy = field(default_factory=Glossy)

    def to_dict(self) -> dict:
        """JSON-able form; scenes and envmaps by their labels as written (machine-independent)."""
        g, a, c = self.ground_truth, self.accuracy, self.curves
        return {
            "name": self.name,
            "false_alarm_rate": self.false_alarm_rate,
            "ground_truth": asdict(g),
            "validation": {"cases": [case.label for case in self.validation.cases]},
            "accuracy": {"scenes": [s.label for s in a.scenes], "envmaps": [e.label for e in a.envmaps],
                         "degrees": list(a.degrees), "max_degree": a.max_degree,
                         "limits": {f"{s}/{e}": {str(d): v for d, v in per.items()}
                                    for (s, e), per in a.limits.items()}},
            "curves": {"monotone_scenes": list(c.monotone_scenes), "mc_envmaps": [e.label for e in c.mc_envmaps],
                       "mc_degree": c.mc_degree, "mc_seeds": c.mc_seeds, "uniform_samples": list(c.uniform_samples),
                       "slope_range": list(c.slope_range), "samplers": list(c.samplers),
                       "sampler_samples": c.sampler_samples},
            "regression": {"enabled": self.regression.enabled,
                           "baseline": str(self.regression.baseline) if self.regression.baseline else None,
                           "relative_tolerance": self.regression.relative_tolerance},
            "noise_budget": {"fraction": self.noise_budget.fraction},
            "exact": {"scenes": [s.label for s in self.exact.scenes], "envmaps": [e.label for e in self.exact.envmaps],
                      "degrees": list(self.exact.degrees), "max_degree": self.exact.max_degree,
                      "resolved_fraction": self.exact.resolved_fraction,
                      "limits": {f"{s}/{e}": {str(d): v for d, v in per.items()}
                                 for (s, e), per in self.exact.limits.items()}},
            "byo": {"scenes": [s.label for s in self.byo.scenes], "allowance": self.byo.allowance},
            "glossy": {"scenes": [s.label for s in self.glossy.scenes],
                       "envmaps": [e.label for e in self.glossy.envmaps], "materials": list(self.glossy.materials),
                       "method": self.glossy.method, "degrees": list(self.glossy.degrees),
                       "max_degree": self.glossy.max_degree, "resolved_fraction": self.glossy.resolved_fraction,
                       "limits": {f"{s}/{m}/{e}": {str(d): v for d, v in per.items()}
                                  for (s, m, e), per in self.glossy.limits.items()}},
            **({"sanitize": True} if self.sanitize else {}),
        }

    def config_hash(self) -> str:
        """Hash of everything that changes a measurement (not the limits, paths or tolerances)."""
        doc = self.to_dict()
        measured = {"ground_truth": doc["ground_truth"], "validation": doc["validation"],
                    "accuracy": {k: v for k, v in doc["accuracy"].items() if k != "limits"},
                    "curves": doc["curves"]}
        if self.exact.scenes:  # configs without [exact] keep their hash
            measured["exact"] = {k: v for k, v in doc["exact"].items() if k not in ("limits", "resolved_fraction")}
        if self.glossy.scenes:  # configs without [glossy] keep their hash
            measured["glossy"] = {k: v for k, v in doc["glossy"].items() if k not in ("limits", "resolved_fraction")}
        return hashlib.sha256(json.dumps(measured, sort_keys=True).encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- parsing


class _Reader:
    """Typed access to one TOML table; every error names the file and the key."""

    def __init__(self, data: dict, table: str, source: str):
        self.data, self.table, self.source = data, table, source
        self.used: set[str] = set()

    def where(self, key: str) -> str:
        return f"{self.source}: {self.table + '.' if self.table else ''}{key}"

    def fail(self, key: str, expected: str, got) -> UserError:
        return UserError(f"{self.where(key)} must be {expected}, got {got!r}")

    def check_keys(self, allowed) -> None:
        unknown = sorted(set(self.data) - set(allowed))
        if unknown:
            where = f"[{self.table}]" if self.table else "top level"
            raise UserError(f"{self.source}: unknown key {unknown[0]!r} in {where}; "
                            f"valid keys: {', '.join(sorted(allowed))}")

    def sub(self, key: str) -> "_Reader":
        value = self.data.get(key, {})
        if not isinstance(value, dict):
            raise self.fail(key, "a table", value)
        return _Reader(value, f"{self.table}.{key}" if self.table else key, self.source)

    def integer(self, key, default, lo=None, hi=None) -> int:
        value = self.data.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, "an integer", value)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.fail(key, f"an integer in [{lo}, {hi if hi is not None else 'inf'}]", value)
        return value

    def number(self, key, default, lo=None, hi=None, open_lo=False) -> float:
        value = self.data.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(key, "a finite number", value)
        if lo is not None and (value < lo or (open_lo and value == lo)):
            raise self.fail(key, f"a number {'>' if open_lo else '>='} {lo}", value)
        if hi is not None and value > hi:
            raise self.fail(key, f"a number <= {hi}", value)
        return float(value)

    def string(self, key, default, choices=None) -> str:
        value = self.data.get(key, default)
        if not isinstance(value, str):
            raise self.fail(key, "a string", value)
        if choices is not None and value not in choices:
            raise self.fail(key, f"one of {', '.join(choices)}", value)
        return value

    def boolean(self, key, default) -> bool:
        value = self.data.get(key, default)
        if not isinstance(value, bool):
            raise self.fail(key, "true or false", value)
        return value

    def strings(self, key, default, choices=None, allow_empty=True) -> tuple[str, ...]:
        value = self.data.get(key, default)
        if isinstance(value, str) or not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise self.fail(key, "a list of strings", value)
        if not allow_empty and not value:
            raise UserError(f"{self.where(key)} must not be empty")
        for v in value:
            if choices is not None and v not in choices:
                raise self.fail(key, f"a list of {', '.join(choices)}", value)
        return tuple(dict.fromkeys(value))

    def integers(self, key, default, lo, hi) -> tuple[int, ...]:
        value = self.data.get(key, default)
        if not isinstance(value, (list, tuple)) or not value:
            raise self.fail(key, "a non-empty list of integers", value)
        for v in value:
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise self.fail(key, f"a list of integers in [{lo}, {hi}]", value)
        return tuple(sorted(set(value)))

    def vec3(self, data: dict, key: str, default, where: str):
        value = data.get(key, default)
        if not (isinstance(value, (list, tuple)) and len(value) == 3 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in value)):
            raise UserError(f"{where}.{key} must be three numbers [x, y, z], got {value!r}")
        if not any(value):
            raise UserError(f"{where}.{key} must be a non-zero axis, got {value!r}")
        return tuple(float(x) for x in value)


def _check_envmap(lighting: Lighting, where: str, base: Path) -> Lighting:
    """Resolve a file path relative to the config file and check it exists."""
    from ..envmap import bundled_names

    name = lighting.name
    if name in bundled_names() or name.startswith("synthetic:"):
        return lighting
    prefix, path_text = ("cube:", name[5:]) if name.startswith("cube:") else ("", name)
    path = Path(path_text).expanduser()
    if not path.is_absolute():
        path = base / path
    if not path.is_file():
        raise UserError(f"{where}: envmap {name!r} is neither a bundled map ({', '.join(bundled_names())}), "
                        f"synthetic:NAME, nor an existing file ({path})")
    return Lighting(prefix + str(path.resolve()), lighting.size, lighting.rotation_axis, lighting.rotation_degrees,
                    lighting.text)


def _check_scene(name: str, where: str, base: Path) -> SceneRef:
    from ..scene import bundled_scene_names

    if name in bundled_scene_names():
        return SceneRef(name, name)
    path = Path(name).expanduser()
    if not path.is_absolute():
        path = base / path
    if not path.is_file():
        raise UserError(f"{where}: scene {name!r} is neither a bundled scene "
                        f"({', '.join(bundled_scene_names())}) nor an existing TOML file ({path})")
    return SceneRef(name, str(path.resolve()))


_TOP = {"api_version", "name", "false_alarm_rate", "ground_truth", "validation", "accuracy", "curves",
        "regression", "noise_budget", "byo", "sanitize", "exact", "glossy"}


def _limit_tables(reader: "_Reader", table: str, scenes, envmap_names, degrees, source: str) -> dict:
    """``{(scene, envmap): {degree: limit}}`` of ``<table>.limits``, every one present and positive."""
    limits = {}
    scene_names = [s.label for s in scenes]
    for scene_name in scene_names:
        per_scene = reader.data.get(scene_name, {})
        if not isinstance(per_scene, dict):
            raise reader.fail(scene_name, "a table of envmaps", per_scene)
        for envmap_name in envmap_names:
            t = per_scene.get(envmap_name)
            where = f"{source}: {table}.limits.{scene_name}.{envmap_name!r}"
            if t is None:
                raise UserError(f"{where} is missing: give a limit for degrees "
                                f"{', '.join(map(str, degrees))}, e.g. {{ {degrees[0]} = 0.05 }}")
            if not isinstance(t, dict):
                raise UserError(f"{where} must be a table {{ degree = limit }}, got {t!r}")
            per_degree = {}
            for key, value in t.items():
                if not key.isdigit() or int(key) not in degrees:
                    raise UserError(f"{where}: unknown degree {key!r}; {table}.degrees are "
                                    f"{', '.join(map(str, degrees))}")
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                        math.isfinite(value) and value > 0):
                    raise UserError(f"{where}.{key} must be a positive number (relative RMS error), got {value!r}")
                per_degree[int(key)] = float(value)
            missing = [d for d in degrees if d not in per_degree]
            if missing:
                raise UserError(f"{where} has no limit for degree {missing[0]}")
            limits[(scene_name, envmap_name)] = per_degree
    for scene_name, per_scene in reader.data.items():
        if scene_name not in scene_names:
            raise UserError(f"{source}: {table}.limits.{scene_name} names a scene not in {table}.scenes")
        if isinstance(per_scene, dict):
            for envmap_name in per_scene:
                if envmap_name not in envmap_names:
                    raise UserError(f"{source}: {table}.limits.{scene_name}.{envmap_name!r} names an envmap "
                                    f"not in {table}.envmaps")
    return limits


def from_dict(doc: dict, source: str = "<dict>", base_dir: Path | str = ".") -> GateConfig:
    """Validate a parsed TOML document into a :class:`GateConfig` (paths relative to ``base_dir``)."""
    base = Path(base_dir)
    top = _Reader(doc, "", source)
    top.check_keys(_TOP)
    version = top.integer("api_version", CONFIG_API_VERSION)
    if version != CONFIG_API_VERSION:
        raise UserError(f"{source}: api_version {version} is not supported; this shbench reads gate configs "
                        f"of api_version {CONFIG_API_VERSION}")
    name = top.string("name", "gate")
    alpha = top.number("false_alarm_rate", 1e-3, lo=0.0, hi=0.5, open_lo=True)

    g = top.sub("ground_truth")
    g.check_keys({"spp", "sampler", "max_depth", "resolution", "seed", "subpixel", "variant"})
    spp = g.integer("spp", 4096, lo=2)
    if spp % 2:
        raise UserError(f"{g.where('spp')} must be even (two independent halves), got {spp}")
    max_depth = g.integer("max_depth", 2, lo=-1)
    if max_depth == 0:
        raise g.fail("max_depth", "-1 (unlimited) or >= 1", 0)
    gt = GroundTruth(spp, g.string("sampler", "multijitter", GT_SAMPLERS), max_depth,
                     g.integer("resolution", 32, lo=4, hi=1024), g.integer("seed", 0, lo=0, hi=2**15 - 1),
                     g.integer("subpixel", 2, lo=1, hi=8), g.string("variant", "auto", GT_VARIANTS))

    v = top.sub("validation")
    v.check_keys({"cases"})
    raw_cases = v.data.get("cases", [])
    if not isinstance(raw_cases, list) or not all(isinstance(c, dict) for c in raw_cases):
        raise v.fail("cases", "a list of tables {scene = ..., envmap = ...}", raw_cases)
    cases = []
    for i, case in enumerate(raw_cases):
        where = f"{source}: validation.cases[{i}]"
        unknown = sorted(set(case) - {"scene", "envmap", "rotation_axis", "rotation_degrees"})
        if unknown:
            raise UserError(f"{where}: unknown key {unknown[0]!r}; valid keys: envmap, rotation_axis, "
                            "rotation_degrees, scene")
        for key in ("scene", "envmap"):
            if not isinstance(case.get(key), str):
                raise UserError(f"{where}.{key} must be a string, got {case.get(key)!r}")
        lighting = parse_lighting(case["envmap"], f"{where}.envmap")
        degrees = case.get("rotation_degrees", 0.0)
        if isinstance(degrees, bool) or not isinstance(degrees, (int, float)) or not math.isfinite(degrees):
            raise UserError(f"{where}.rotation_degrees must be a number, got {degrees!r}")
        axis = v.vec3(case, "rotation_axis", (0.0, 1.0, 0.0), where)
        lighting = Lighting(lighting.name, lighting.size, axis, float(degrees), lighting.text)
        cases.append(ValidationCase(_check_scene(case["scene"], f"{where}.scene", base),
                                    _check_envmap(lighting, f"{where}.envmap", base)))
    validation = Validation(tuple(cases))

    a = top.sub("accuracy")
    a.check_keys({"scenes", "envmaps", "degrees", "max_degree", "limits"})
    scenes = tuple(_check_scene(s, a.where("scenes"), base) for s in a.strings("scenes", []))
    envmap_names = a.strings("envmaps", [])
    envmaps = tuple(_check_envmap(parse_lighting(e, a.where("envmaps")), a.where("envmaps"), base)
                    for e in envmap_names)
    degrees = a.integers("degrees", [1, 2, 4], 0, 32)
    max_degree = a.integer("max_degree", max(degrees), lo=max(degrees), hi=32)
    limits = _limit_tables(a.sub("limits"), "accuracy", scenes, envmap_names, degrees, source)
    accuracy = Accuracy(scenes, envmaps, degrees, max_degree, limits)

    c = top.sub("curves")
    c.check_keys({"monotone_scenes", "mc_envmaps", "mc_degree", "mc_seeds", "uniform_samples", "slope_range",
                  "samplers", "sampler_samples"})
    monotone = c.strings("monotone_scenes", [])
    for label in monotone:
        if label not in [s.label for s in scenes]:
            raise UserError(f"{c.where('monotone_scenes')}: {label!r} is not in accuracy.scenes")
    mc_envmaps = tuple(_check_envmap(parse_lighting(e, c.where("mc_envmaps")), c.where("mc_envmaps"), base)
                       for e in c.strings("mc_envmaps", []))
    slope = c.data.get("slope_range", [-0.6, -0.4])
    if not (isinstance(slope, list) and len(slope) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in slope) and slope[0] < slope[1]):
        raise c.fail("slope_range", "[low, high] with low < high", slope)
    samples = c.integers("uniform_samples", [100, 1000, 10_000, 100_000], 1, 10**8)
    if len(samples) < 2:
        raise c.fail("uniform_samples", "at least two sample counts (a slope needs two points)", list(samples))
    curves = Curves(monotone, mc_envmaps, c.integer("mc_degree", 2, lo=0, hi=16), c.integer("mc_seeds", 64, lo=2),
                    samples, (float(slope[0]), float(slope[1])),
                    c.strings("samplers", ["stratified", "sobol", "importance"],
                              choices=[s for s in MC_SAMPLERS if s != "uniform"]),
                    c.integer("sampler_samples", 10_000, lo=1, hi=10**8))

    r = top.sub("regression")
    r.check_keys({"enabled", "baseline", "relative_tolerance"})
    enabled = r.boolean("enabled", True)
    baseline_text = r.string("baseline", "")
    baseline = None
    if baseline_text:
        baseline = Path(baseline_text).expanduser()
        if not baseline.is_absolute():
            baseline = (base / baseline).resolve()
    if enabled and baseline is None:
        raise UserError(f"{r.where('baseline')} must name the baseline file when the regression rule is "
                        "enabled (or set regression.enabled = false)")
    regression = Regression(enabled, baseline, r.number("relative_tolerance", 0.05, lo=0.0))

    n = top.sub("noise_budget")
    n.check_keys({"fraction"})
    noise = NoiseBudget(n.number("fraction", 0.5, lo=0.0, hi=1.0, open_lo=True))

    b = top.sub("byo")
    b.check_keys({"scenes", "allowance"})
    byo = BringYourOwn(tuple(_check_scene(s, b.where("scenes"), base)
                             for s in b.strings("scenes", ["sphere"], allow_empty=False)),
                       b.number("allowance", 0.02, lo=0.0))
    x = top.sub("exact")
    x.check_keys({"scenes", "envmaps", "degrees", "max_degree", "limits", "resolved_fraction"})
    x_scenes = tuple(_check_scene(s, x.where("scenes"), base) for s in x.strings("scenes", []))
    for scene in x_scenes:
        from ..scene import convex_reason, load_scene

        if convex_reason(load_scene(scene.source)) is None:
            raise UserError(f"{x.where('scenes')}: {scene.label!r} is not proven convex (harness.scene."
                            "convex_reason), so its unshadowed irradiance is not the truth; judge it in "
                            "[accuracy] instead")
    x_names = x.strings("envmaps", [])
    x_envmaps = tuple(_check_envmap(parse_lighting(e, x.where("envmaps")), x.where("envmaps"), base)
                      for e in x_names)
    x_degrees = x.integers("degrees", [1, 2, 4, 8, 16], 0, 64)
    x_max = x.integer("max_degree", max(x_degrees), lo=max(x_degrees), hi=64)
    exact = Exact(x_scenes, x_envmaps, x_degrees, x_max,
                  _limit_tables(x.sub("limits"), "exact", x_scenes, x_names, x_degrees, source),
                  x.number("resolved_fraction", 0.01, lo=0.0, hi=1.0, open_lo=True))
    return GateConfig(name, alpha, gt, validation, accuracy, curves, regression, noise, byo, source,
                      top.boolean("sanitize", False), exact, _glossy(top.sub("glossy"), source, base))


def _glossy(x: "_Reader", source: str, base: Path) -> Glossy:
    """The ``[glossy]`` table: convex scenes only, single-lobe GGX materials, an SH method, its limits."""
    from ..materials import parse_material
    from ..render.glossy_shading import GLOSSY_METHODS
    from ..scene import convex_reason, load_scene

    x.check_keys({"scenes", "envmaps", "materials", "method", "degrees", "max_degree", "limits", "resolved_fraction"})
    scenes = tuple(_check_scene(s, x.where("scenes"), base) for s in x.strings("scenes", []))
    for scene in scenes:
        if convex_reason(load_scene(scene.source)) is None:
            raise UserError(f"{x.where('scenes')}: {scene.label!r} is not proven convex (harness.scene.convex_reason), "
                            "so the glossy reference is not its truth")
    materials = []
    for text in x.strings("materials", []):
        try:
            material = parse_material(text)
        except (UserError, ValueError, TypeError) as error:
            raise UserError(f"{x.where('materials')}: {error}") from None
        if material.kind != "ggx":
            raise UserError(f"{x.where('materials')}: {text!r} is not a single GGX lobe (ggx:ALPHA); the SH glossy "
                            "methods shade those")
        materials.append(text)
    method = x.string("method", "zonal", tuple(name for name, m in GLOSSY_METHODS.items() if m.lighting == "sh"))
    names = x.strings("envmaps", [])
    envmaps = tuple(_check_envmap(parse_lighting(e, x.where("envmaps")), x.where("envmaps"), base) for e in names)
    degrees = x.integers("degrees", [2, 4, 8, 16], 0, 64)
    max_degree = x.integer("max_degree", max(degrees), lo=max(degrees), hi=64)
    # limits per "<scene>/<material>" table, each {envmap = {degree = limit}} as [exact.limits.<scene>]
    keyed = tuple(SceneRef(f"{s.label}/{m}", s.source) for s in scenes for m in materials)
    table = _limit_tables(x.sub("limits"), "glossy", keyed, names, degrees, source)
    limits = {(key.split("/", 1)[0], key.split("/", 1)[1], envmap): per for (key, envmap), per in table.items()}
    return Glossy(scenes, envmaps, tuple(materials), method, degrees, max_degree, limits,
                  x.number("resolved_fraction", 0.01, lo=0.0, hi=1.0, open_lo=True))


def load_config(path=None) -> GateConfig:
    """Read a gate TOML file (default ``configs/gate.toml``)."""
    from ..io_utils import read_toml

    path = Path(path) if path is not None else DEFAULT_CONFIG
    doc = read_toml(path, "gate config")
    return from_dict(doc, str(path), path.resolve().parent)
