"""Environment maps made by code, for tests with known answers.

Every map samples a radiance function f(w) (world frame) at the texel
positions of ``harness.conventions``; the environment's radiance is then
Mitsuba's bilinear interpolation of those samples (close to f, not equal).
"""

from __future__ import annotations

import numpy as np

from .. import conventions as cv
from ..conventions import n_coefficients
from ..sh.basis import sh_basis
from .environment import Environment


def texel_directions(height: int, width: int) -> np.ndarray:
    """World directions (H, W, 3) of every texel sample (identity rotation)."""
    U, V = np.meshgrid(cv.column_u(width), cv.row_v(height))
    return cv.uv_to_direction(U, V)


def from_function(function, height: int = 128, width: int | None = None, name="function") -> Environment:
    width = width or 2 * height
    values = np.asarray(function(texel_directions(height, width)), dtype=np.float64)
    if values.shape[-1] != 3:
        values = np.repeat(values[..., None], 3, axis=-1)
    return Environment(values.astype(np.float32), name=name, source=f"synthetic:{name}")


def constant(value=1.0, height: int = 64, width: int | None = None) -> Environment:
    rgb = np.broadcast_to(np.asarray(value, dtype=np.float64), (3,))
    return from_function(lambda d: np.broadcast_to(rgb, d.shape), height, width, name="constant")


def sh_function(l: int, m: int, height: int = 128, width: int | None = None, offset: float = 0.0) -> Environment:
    """Radiance Y_lm(w) + offset (may be negative where offset is small)."""
    index = cv.sh_index(l, m)
    return from_function(
        lambda d: sh_basis(d.reshape(-1, 3), l)[:, index].reshape(d.shape[:-1]) + offset,
        height, width, name=f"Y{l}{m:+d}",
    )


def band_limited_coefficients(degree: int, seed: int = 0) -> np.ndarray:
    """Random coefficients ((L+1)^2, 3): radiance varies by tens of percent, stays >= 20 % of its mean."""
    rng = np.random.default_rng(seed)
    c = rng.normal(size=(n_coefficients(degree), 3)) * 0.3
    c[0] = 2.0 * np.sqrt(4 * np.pi) * (1.0 + 0.2 * rng.random(3))
    from ..sh.windows import fibonacci_sphere

    values = sh_basis(fibonacci_sphere(4096), degree) @ c
    mean = c[0] / np.sqrt(4 * np.pi)
    lift = np.maximum(0.0, 0.2 * mean - values.min(axis=0))  # raise the DC term where the map dips too low
    c[0] += lift * np.sqrt(4 * np.pi)
    return c


def band_limited(degree: int, seed: int = 0, height: int = 128, width: int | None = None):
    """(Environment, coefficients): the map samples sum_i c_i Y_i, exactly degree L."""
    c = band_limited_coefficients(degree, seed)
    env = from_function(
        lambda d: (sh_basis(d.reshape(-1, 3), degree) @ c).reshape(d.shape[:-1] + (3,)),
        height, width, name=f"bandlimited{degree}",
    )
    return env, c


def gradient_sky(height: int = 128, width: int | None = None, zenith=(0.3, 0.5, 1.0), horizon=(1.0, 1.0, 1.0), ground=(0.2, 0.18, 0.15)):
    """Sky brightening from horizon to zenith (+Y), flat ground below."""
    zen, hor, gnd = (np.asarray(c) for c in (zenith, horizon, ground))

    def f(d):
        y = d[..., 1:2]
        t = np.clip(y, 0, 1)
        sky = hor * (1 - t) + zen * t
        return np.where(y >= 0, sky, gnd)

    return from_function(f, height, width, name="gradient-sky")


def sun_disc(direction=(0.3, 0.8, 0.5), angular_radius_deg: float = 3.0, sun_radiance: float = 1000.0,
             sky_radiance: float = 0.5, height: int = 256, width: int | None = None):
    """A constant sky plus a small disc "sun" of given angular radius."""
    s = np.asarray(direction, dtype=np.float64)
    s = s / np.linalg.norm(s)
    cos_r = np.cos(np.radians(angular_radius_deg))

    def f(d):
        inside = (d @ s) >= cos_r
        return np.where(inside[..., None], sun_radiance, sky_radiance) * np.ones(3)

    return from_function(f, height, width, name="sun-disc")


def sunsky(sun_direction=(0.3, 0.5, 0.8), turbidity: float = 3.0, height: int = 128, width: int | None = None):
    """Mitsuba's Hosek-Wilkie ``sunsky`` emitter baked into a lat-long bitmap.

    ``sun_direction`` is in world space (+Y up). The emitter's Z-up local frame
    is mapped to world +Y by its ``to_world``.
    """
    from .. import backend

    backend.ensure_variant()
    import drjit as dr
    import mitsuba as mi

    s = np.asarray(sun_direction, dtype=np.float64)
    s = s / np.linalg.norm(s)
    emitter = mi.load_dict({
        "type": "sunsky",
        "sun_direction": mi.ScalarVector3f(*s),
        "turbidity": turbidity,
        "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90),
    })

    def f(d):
        flat = d.reshape(-1, 3)
        si = dr.zeros(mi.SurfaceInteraction3f, flat.shape[0])
        si.wi = mi.Vector3f(np.ascontiguousarray(-flat.T.astype(np.float32)))
        value = emitter.eval(si)
        return np.asarray(value).T.reshape(d.shape).astype(np.float64)

    return from_function(f, height, width, name="sunsky")
