"""Scene specifications: small TOML files, validated into frozen dataclasses.

A scene file names a mesh, a material, a diffuse albedo, a camera and the
rotation of the environment map. Example (``scenes/sphere.toml``)::

    name = "sphere"
    description = "Mitsuba's analytic sphere"
    material = "diffuse"       # default; or "ggx:ALPHA", "roughness:R", "mirror", "plastic:ALPHA"

    [mesh]
    type = "sphere"            # analytic; or uv-sphere, cube, torus, torus-knot, blob, file
    radius = 1.0

    [albedo]
    type = "constant"          # or texture (path = ...), pokeball, checker
    value = [0.8, 0.8, 0.8]

    [camera]
    origin = [0.0, 0.0, 4.0]
    target = [0.0, 0.0, 0.0]
    up = [0.0, 1.0, 0.0]
    fov = 34.0                 # degrees, along fov_axis ("x" by default)
    resolution = [128, 128]    # width, height [pixels]

    [environment]
    rotation_axis = [0.0, 1.0, 0.0]
    rotation_degrees = 0.0

Mesh entries common to every type: ``translate`` (3,), ``rotate_axis`` (3,),
``rotate_degrees``, ``scale`` (uniform). Paths (``mesh.path``,
``albedo.path``) are relative to the scene file. A ``file`` mesh may say
``open = true``: the surface is meant to be open (not watertight), so loading
it does not warn. ``material`` is one string of :mod:`harness.materials`
(:func:`~harness.materials.parse_material`); the white conductors (``ggx``,
``mirror``) ignore the albedo, ``plastic`` puts its coat over it.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..conventions import rotation_matrix
from ..data import data_dir
from ..errors import UserError
from ..materials import DIFFUSE, Material, parse_material

SCENES_DIR = data_dir("scenes")

MESH_TYPES = ("sphere", "uv-sphere", "cube", "torus", "torus-knot", "blob", "file")
ALBEDO_TYPES = ("constant", "texture", "pokeball", "checker")
FOV_AXES = ("x", "y", "diagonal", "smaller", "larger")
MAX_RESOLUTION = 8192

# Parameters each mesh type accepts, with their kind ("float", "int", "vec3",
# "bool", "path") and default.
MESH_PARAMETERS = {
    "sphere": {"radius": ("float", 1.0), "center": ("vec3", (0.0, 0.0, 0.0))},
    "uv-sphere": {"radius": ("float", 1.0), "rings": ("int", 64), "segments": ("int", 128)},
    "cube": {"size": ("float", 2.0)},
    "torus": {"major_radius": ("float", 1.0), "minor_radius": ("float", 0.4),
              "segments": ("int", 128), "sides": ("int", 48)},
    "torus-knot": {"p": ("int", 2), "q": ("int", 3), "radius": ("float", 1.0), "tube_radius": ("float", 0.25),
                   "segments": ("int", 512), "sides": ("int", 32)},
    "blob": {"radius": ("float", 1.0), "amplitude": ("float", 0.35), "frequency": ("int", 5),
             "rings": ("int", 128), "segments": ("int", 256)},
    "file": {"path": ("path", None), "normalize": ("bool", True), "open": ("bool", False)},
}
TRANSFORM_KEYS = ("translate", "rotate_axis", "rotate_degrees", "scale")


@dataclass(frozen=True)
class Transform:
    """Object -> world: ``x_world = translate + scale * R(rotate_axis, rotate_degrees) x``."""

    translate: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotate_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    rotate_degrees: float = 0.0
    scale: float = 1.0

    @property
    def rotation(self) -> np.ndarray:
        return rotation_matrix(self.rotate_axis, self.rotate_degrees)


@dataclass(frozen=True)
class MeshSpec:
    """Which surface to render.

    ``parameters`` holds the type's entries of ``MESH_PARAMETERS`` as a sorted
    tuple of (name, value) pairs (hashable); paths are absolute.
    """

    type: str
    parameters: tuple = ()
    transform: Transform = field(default_factory=Transform)

    def get(self, name: str):
        return dict(self.parameters)[name]


@dataclass(frozen=True)
class AlbedoSpec:
    """Diffuse albedo: ``constant`` (value), ``texture`` (path), ``pokeball``, ``checker`` (squares)."""

    type: str = "constant"
    value: tuple[float, float, float] = (0.8, 0.8, 0.8)
    path: str | None = None
    squares: int = 8


@dataclass(frozen=True)
class CameraSpec:
    """Pinhole camera (Mitsuba ``perspective``), world frame.

    ``fov`` in degrees along ``fov_axis``; ``width`` x ``height`` pixels.
    """

    origin: tuple[float, float, float] = (0.0, 0.0, 4.0)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov: float = 34.0
    fov_axis: str = "x"
    width: int = 128
    height: int = 128


@dataclass(frozen=True)
class SceneSpec:
    """A validated scene file.

    ``environment_rotation`` (axis, degrees) rotates the environment map into
    the world (composed on the left of the Environment's own ``to_world``).
    ``material`` is the surface's :class:`~harness.materials.Material`
    (default ``diffuse``, what every scene was before materials).
    """

    name: str
    mesh: MeshSpec
    albedo: AlbedoSpec = field(default_factory=AlbedoSpec)
    camera: CameraSpec = field(default_factory=CameraSpec)
    environment_rotation_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    environment_rotation_degrees: float = 0.0
    description: str = ""
    source: str = ""
    material: Material = DIFFUSE

    @property
    def environment_rotation(self) -> np.ndarray:
        """(3, 3) rotation applied to the environment, world frame."""
        return rotation_matrix(self.environment_rotation_axis, self.environment_rotation_degrees)

    def with_resolution(self, width: int, height: int | None = None) -> "SceneSpec":
        """Same scene, another film size (``height`` defaults to keep the aspect)."""
        width = _check_resolution(width, "resolution")
        if height is None:
            height = max(1, round(width * self.camera.height / self.camera.width))
        height = _check_resolution(height, "resolution")
        return replace(self, camera=replace(self.camera, width=width, height=height))

    def with_material(self, material) -> "SceneSpec":
        """Same scene with another material (a :class:`Material` or its text, e.g. ``"ggx:0.1"``)."""
        return replace(self, material=parse_material(material))

    def with_environment_rotation(self, axis, degrees: float) -> "SceneSpec":
        return replace(self, environment_rotation_axis=tuple(float(a) for a in axis),
                       environment_rotation_degrees=float(degrees))

    def light(self, env):
        """The Environment as this scene sees it: ``to_world = R_scene @ env.to_world``."""
        if self.environment_rotation_degrees == 0.0:
            return env
        return env.with_rotation(self.environment_rotation @ env.to_world)


# --------------------------------------------------------------------------- loading


# Other names of bundled scenes: alias -> the file's name (the seed paper calls the torus a donut).
SCENE_ALIASES = {"torus": "donut"}


def bundled_scene_names() -> list[str]:
    """Names of the scene files shipped in ``scenes/``, and their aliases (:data:`SCENE_ALIASES`)."""
    files = {p.stem for p in SCENES_DIR.glob("*.toml")}
    return sorted(files | {a for a, target in SCENE_ALIASES.items() if target in files})


def load_scene(name_or_path) -> SceneSpec:
    """A bundled scene by name (or alias: ``torus`` loads ``donut``), or a TOML file by path."""
    spec = str(name_or_path)
    if spec in bundled_scene_names():
        path = SCENES_DIR / f"{SCENE_ALIASES.get(spec, spec)}.toml"
    else:
        path = Path(spec)
        if not path.is_file():
            raise UserError(
                f"scene {spec!r} is neither a bundled scene ({', '.join(bundled_scene_names())}) "
                "nor an existing TOML file"
            )
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8-sig"))  # -sig: a leading BOM is not a statement
    except tomllib.TOMLDecodeError as error:
        raise UserError(f"scene file {path}: invalid TOML: {error}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise UserError(f"scene file {path}: cannot read it: {error}") from None
    return parse_scene(data, source=str(path), base_dir=path.parent, default_name=path.stem)


def parse_scene(data: dict, *, source: str = "<dict>", base_dir: Path | str = ".",
                default_name: str = "scene") -> SceneSpec:
    """Validate a scene mapping (parsed TOML) into a :class:`SceneSpec`.

    Raises
    ------
    UserError
        Naming the file, the table and key, what was expected and what came.
    """
    v = _Validator(source, Path(base_dir))
    v.known(data, "", ("name", "description", "material", "mesh", "albedo", "camera", "environment"))
    name = v.string(data, "", "name", default_name)
    description = v.string(data, "", "description", "")
    material = parse_material(v.string(data, "", "material", "diffuse"), source=f"scene file {source}: material")
    mesh = _parse_mesh(v, v.table(data, "mesh", required=True))
    albedo = _parse_albedo(v, v.table(data, "albedo"))
    camera = _parse_camera(v, v.table(data, "camera"))
    env = v.table(data, "environment")
    v.known(env, "environment", ("rotation_axis", "rotation_degrees"))
    axis = v.vec3(env, "environment", "rotation_axis", (0.0, 1.0, 0.0), nonzero=True)
    degrees = v.number(env, "environment", "rotation_degrees", 0.0)
    if albedo.type == "pokeball" and mesh.type not in ("sphere", "uv-sphere"):
        raise v.error("albedo", "type", "'pokeball' needs the sphere texture layout", albedo.type,
                      "use mesh type 'sphere' or 'uv-sphere'")
    return SceneSpec(name, mesh, albedo, camera, axis, degrees, description, source, material)


def _parse_mesh(v: "_Validator", t: dict) -> MeshSpec:
    kind = v.choice(t, "mesh", "type", MESH_TYPES, None)
    allowed = MESH_PARAMETERS[kind]
    v.known(t, "mesh", ("type",) + tuple(allowed) + TRANSFORM_KEYS)
    params = {}
    for key, (k, default) in allowed.items():
        if k == "float":
            params[key] = v.number(t, "mesh", key, default, positive=True)
        elif k == "int":
            params[key] = v.integer(t, "mesh", key, default, minimum=1)
        elif k == "vec3":
            params[key] = v.vec3(t, "mesh", key, default)
        elif k == "bool":
            params[key] = v.boolean(t, "mesh", key, default)
        elif k == "path":
            params[key] = v.path(t, "mesh", key)
    if kind == "torus" and not params["minor_radius"] < params["major_radius"]:
        raise v.error("mesh", "minor_radius", "a value below major_radius", params["minor_radius"],
                      "make the tube thinner than the ring")
    transform = Transform(
        v.vec3(t, "mesh", "translate", (0.0, 0.0, 0.0)),
        v.vec3(t, "mesh", "rotate_axis", (0.0, 1.0, 0.0), nonzero=True),
        v.number(t, "mesh", "rotate_degrees", 0.0),
        v.number(t, "mesh", "scale", 1.0, positive=True),
    )
    return MeshSpec(kind, tuple(sorted(params.items())), transform)


def _parse_albedo(v: "_Validator", t: dict) -> AlbedoSpec:
    kind = v.choice(t, "albedo", "type", ALBEDO_TYPES, "constant")
    keys = {"constant": ("value",), "texture": ("path",), "pokeball": (), "checker": ("squares",)}[kind]
    v.known(t, "albedo", ("type",) + keys)
    value = (0.8, 0.8, 0.8)
    if kind == "constant":
        value = v.vec3(t, "albedo", "value", value)
        if not all(0.0 <= x <= 1.0 for x in value):
            raise v.error("albedo", "value", "three numbers in [0, 1] (a reflectance)", list(value),
                          "scale the colour into [0, 1]")
    path = v.path(t, "albedo", "path") if kind == "texture" else None
    squares = v.integer(t, "albedo", "squares", 8, minimum=1) if kind == "checker" else 8
    return AlbedoSpec(kind, value, path, squares)


def _parse_camera(v: "_Validator", t: dict) -> CameraSpec:
    v.known(t, "camera", ("origin", "target", "up", "fov", "fov_axis", "resolution"))
    d = CameraSpec()
    origin = v.vec3(t, "camera", "origin", d.origin)
    target = v.vec3(t, "camera", "target", d.target)
    up = v.vec3(t, "camera", "up", d.up, nonzero=True)
    if np.allclose(origin, target):
        raise v.error("camera", "target", "a point different from origin", list(target), "move the target")
    forward = np.subtract(target, origin)
    if np.linalg.norm(np.cross(forward, up)) < 1e-6 * np.linalg.norm(forward) * np.linalg.norm(up):
        raise v.error("camera", "up", "a vector not parallel to the viewing direction", list(up),
                      "pick another up vector")
    fov = v.number(t, "camera", "fov", d.fov, positive=True)
    if not fov < 180.0:
        raise v.error("camera", "fov", "degrees in (0, 180)", fov, "use a smaller field of view")
    fov_axis = v.choice(t, "camera", "fov_axis", FOV_AXES, d.fov_axis)
    res = t.get("resolution", [d.width, d.height])
    if isinstance(res, int) and not isinstance(res, bool):
        res = [res, res]
    if not (isinstance(res, list) and len(res) == 2):
        raise v.error("camera", "resolution", "[width, height] or one integer", res, "e.g. resolution = [128, 128]")
    width, height = (_check_resolution(r, f"{v.source}: [camera] resolution") for r in res)
    return CameraSpec(origin, target, up, fov, fov_axis, width, height)


def _check_resolution(value, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= MAX_RESOLUTION:
        raise UserError(f"{what} must be an integer number of pixels in [1, {MAX_RESOLUTION}], got {value!r}")
    return int(value)


class _Validator:
    """Typed access to TOML tables with messages naming file, table and key."""

    def __init__(self, source: str, base_dir: Path):
        self.source = source
        self.base_dir = base_dir

    def error(self, table, key, expected, got, fix) -> UserError:
        where = f"[{table}] {key}" if table else key
        return UserError(f"scene file {self.source}: {where} must be {expected}, got {got!r}; {fix}")

    def known(self, t: dict, table: str, keys) -> None:
        unknown = sorted(set(t) - set(keys))
        if unknown:
            where = f"[{table}]" if table else "top level"
            raise UserError(f"scene file {self.source}: unknown key(s) {', '.join(unknown)} in {where}; "
                            f"allowed: {', '.join(keys)}")

    def table(self, data: dict, name: str, required: bool = False) -> dict:
        if name not in data:
            if required:
                raise UserError(f"scene file {self.source}: missing table [{name}]")
            return {}
        if not isinstance(data[name], dict):
            raise self.error("", name, "a table", data[name], f"write it as [{name}]")
        return data[name]

    def string(self, t, table, key, default):
        value = t.get(key, default)
        if not isinstance(value, str):
            raise self.error(table, key, "a string", value, "quote it")
        return value

    def choice(self, t, table, key, choices, default):
        if key not in t and default is None:
            raise UserError(f"scene file {self.source}: [{table}] needs {key} = one of {', '.join(choices)}")
        value = t.get(key, default)
        if value not in choices:
            raise self.error(table, key, f"one of {', '.join(choices)}", value, "pick one of those")
        return value

    def number(self, t, table, key, default, positive=False) -> float:
        value = t.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.error(table, key, "a finite number", value, "write a number")
        if positive and value <= 0:
            raise self.error(table, key, "a positive number", value, "use a value > 0")
        return float(value)

    def integer(self, t, table, key, default, minimum=None) -> int:
        value = t.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(table, key, "an integer", value, "write a whole number")
        if minimum is not None and value < minimum:
            raise self.error(table, key, f"an integer >= {minimum}", value, f"use at least {minimum}")
        return int(value)

    def boolean(self, t, table, key, default) -> bool:
        value = t.get(key, default)
        if not isinstance(value, bool):
            raise self.error(table, key, "true or false", value, "write true or false")
        return value

    def vec3(self, t, table, key, default, nonzero=False) -> tuple[float, float, float]:
        value = t.get(key, default)
        ok = isinstance(value, (list, tuple)) and len(value) == 3 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in value)
        if not ok:
            raise self.error(table, key, "three numbers [x, y, z]", value, "e.g. [0.0, 1.0, 0.0]")
        if nonzero and not any(value):
            raise self.error(table, key, "a non-zero vector", value, "give a direction")
        return tuple(float(x) for x in value)

    def path(self, t, table, key) -> str:
        if key not in t:
            raise UserError(f"scene file {self.source}: [{table}] needs {key} = \"FILE\"")
        value = t[key]
        if not isinstance(value, str):
            raise self.error(table, key, "a file path string", value, "quote the path")
        p = Path(value).expanduser()
        if not p.is_absolute():
            p = self.base_dir / p
        if not p.is_file():
            raise self.error(table, key, "an existing file (relative to the scene file)", value,
                             f"no file at {p}")
        return str(p.resolve())
