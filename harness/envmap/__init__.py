"""Environment maps: loading, cubemaps, synthetic maps, the bundled HDRIs."""

from __future__ import annotations

import contextlib
import contextvars
from dataclasses import dataclass
from pathlib import Path

from ..data import data_dir
from ..errors import UserError
from .cubemap import CubeMap
from .environment import Environment, bilinear_lookup
from .io import environment_from_cubemap, load_cubemap, load_latlong, read_image, srgb_to_linear

BUNDLED_DIR = data_dir("envmaps")
SYNTHETIC_NAMES = ("constant", "gradient-sky", "sun-disc", "sunsky")


_SANITIZE = contextvars.ContextVar("shbench_sanitize", default=False)


@contextlib.contextmanager
def sanitizing(enabled: bool = True):
    """Within the block, :func:`load_environment` calls that pass no ``sanitize`` use ``enabled``.

    For a command whose loads happen deep inside (the gate); code that
    ships work to other processes passes ``sanitize=`` explicitly instead.
    """
    token = _SANITIZE.set(bool(enabled))
    try:
        yield
    finally:
        _SANITIZE.reset(token)


def bundled_names() -> list[str]:
    """Names of the bundled HDRIs (``envmaps/*.exr``)."""
    return sorted(p.stem for p in BUNDLED_DIR.glob("*.exr"))


def load_environment(name_or_path, *, rotation=None, sanitize: bool | None = None, srgb: bool = True) -> Environment:
    """An Environment from a bundled name, a ``synthetic:NAME``, a file, or ``cube:FILE``.

    ``rotation`` (3, 3) is the emitter's ``to_world`` (local -> world).
    ``sanitize``: set NaN, Inf and large negative texels to 0 instead of
    refusing the map (small negative ones, lossy-compression noise, are
    always zeroed; :func:`harness.envmap.io.check_radiance`); None: the
    :func:`sanitizing` context's choice (default False).
    """
    if sanitize is None:
        sanitize = _SANITIZE.get()
    spec = str(name_or_path)
    if not spec.strip():
        raise UserError(f"an envmap name is empty; give a bundled name ({', '.join(bundled_names())}), "
                        "synthetic:NAME or a file")
    if spec.startswith("synthetic:"):
        from . import synthetic

        kind = spec.split(":", 1)[1]
        makers = {
            "constant": synthetic.constant,
            "gradient-sky": synthetic.gradient_sky,
            "sun-disc": synthetic.sun_disc,
            "sunsky": synthetic.sunsky,
        }
        if kind not in makers:
            raise UserError(f"unknown synthetic envmap {kind!r}; choose one of {', '.join(makers)}")
        env = makers[kind]()
        return env if rotation is None else env.with_rotation(rotation)
    if spec.startswith("cube:"):
        path = spec.split(":", 1)[1]
        cube = load_cubemap(path, srgb=srgb)
        return environment_from_cubemap(cube, name=Path(path).stem, source=path, sanitize=sanitize, rotation=rotation)
    if spec in bundled_names():
        return load_latlong(BUNDLED_DIR / f"{spec}.exr", rotation=rotation, sanitize=sanitize, name=spec)
    path = Path(spec)
    if path.suffix == "" and not path.exists():
        valid = ", ".join(bundled_names() + [f"synthetic:{n}" for n in SYNTHETIC_NAMES])
        raise UserError(f"unknown envmap {spec!r}; give a file path or one of: {valid}")
    return load_latlong(path, rotation=rotation, sanitize=sanitize, srgb=srgb)


@dataclass(frozen=True)
class EnvmapSummary:
    name: str
    width: int
    height: int
    peak: float
    mean_radiance: float

    @classmethod
    def of(cls, env: Environment) -> "EnvmapSummary":
        from ..conventions import rec709_luminance

        lum = rec709_luminance(env.bitmap)
        mean = float(rec709_luminance(env.mean_radiance()))
        return cls(env.name, env.width, env.height, float(lum.max()), mean)


__all__ = [
    "BUNDLED_DIR",
    "CubeMap",
    "Environment",
    "EnvmapSummary",
    "bilinear_lookup",
    "bundled_names",
    "environment_from_cubemap",
    "load_cubemap",
    "load_environment",
    "load_latlong",
    "sanitizing",
    "read_image",
    "srgb_to_linear",
]
