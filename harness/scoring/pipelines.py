"""The engines' documented SH pipelines, simulated on a true map: what an engine would have computed.

Used by the diagnosis (:mod:`harness.scoring.diagnosis`) to test "this probe is that engine's
pipeline applied to the truth": Babylon.js (a line-by-line port of its panorama-to-cube and
``ConvertCubeMapToSphericalPolynomial``, with its 4096 clamp), three.js (point samples at a cube
face size) and Filament's cmgen (nearest-sample resampling), each at a fitted face size.
"""

from __future__ import annotations

import math

import numpy as np

BABYLON_MAX_HDRI_VALUE = 4096.0


_SIMULATIONS: dict = {}


def _cube(size):
    from ..envmap.cubemap import face_directions, texel_solid_angles

    return face_directions(size).reshape(-1, 3), np.tile(texel_solid_angles(size).ravel(), 6)


def _project_samples(directions, radiance, weights, degree):
    from ..sh.basis import sh_basis

    out = np.zeros(((degree + 1) ** 2, radiance.shape[1]))
    for start in range(0, len(directions), 1 << 17):
        sl = slice(start, start + (1 << 17))
        out += sh_basis(directions[sl], degree).T @ (radiance[sl] * weights[sl, None])
    return out


def _nearest(env, directions):
    """One bitmap texel per direction (world frame), pixel-centred as image libraries place them:
    u = (i + 1/2) / W, theta = pi (j + 1/2) / H."""
    from ..conventions import direction_to_uv

    u, v = direction_to_uv(directions @ env.to_world)
    h, w = env.height, env.width
    i = np.mod(np.floor(u * w).astype(np.int64), w)
    j = np.clip(np.floor(v * h).astype(np.int64), 0, h - 1)
    return env.bitmap[j, i].astype(np.float64)


# PanoramaToCubeMapTools.FACE_*: the four corner vectors of each face (Misc/HighDynamicRange/panoramaToCubemap.js)
_BABYLON_PANORAMA_FACES = {
    "left": ((-1, -1, -1), (1, -1, -1), (-1, 1, -1), (1, 1, -1)),
    "right": ((1, -1, 1), (-1, -1, 1), (1, 1, 1), (-1, 1, 1)),
    "front": ((1, -1, -1), (1, -1, 1), (1, 1, -1), (1, 1, 1)),
    "back": ((-1, -1, 1), (-1, -1, -1), (-1, 1, 1), (-1, 1, -1)),
    "down": ((1, 1, -1), (1, 1, 1), (-1, 1, -1), (-1, 1, 1)),
    "up": ((-1, -1, -1), (-1, -1, 1), (1, -1, -1), (1, -1, 1)),
}
# CubeMapToSphericalPolynomialTools._FileFaces: (normal, file x, file y) world axes per face name
_BABYLON_FILE_FACES = {
    "right": ((1, 0, 0), (0, 0, -1), (0, -1, 0)), "left": ((-1, 0, 0), (0, 0, 1), (0, -1, 0)),
    "up": ((0, 1, 0), (1, 0, 0), (0, 0, 1)), "down": ((0, -1, 0), (1, 0, 0), (0, 0, -1)),
    "front": ((0, 0, 1), (1, 0, 0), (0, -1, 0)), "back": ((0, 0, -1), (-1, 0, 0), (0, -1, 0)),
}


def _babylon(env, size, degree, clamp):
    """Babylon.js 9.37's ``ConvertPanoramaToCubemap`` (no supersampling, invertY) then
    ``ConvertCubeMapToSphericalPolynomial``, ported line by line; radiance SH in Babylon's world,
    carried back to Mitsuba's frame. Agrees with Babylon's own code under Node to 1e-13."""
    from ..engines.babylon import FRAME
    from ..engines.base import transform
    from ..sh.basis import sh_basis

    if not np.allclose(env.to_world, np.eye(3)):
        raise ValueError("the Babylon.js pipeline reads the bitmap as it is: pass an environment without to_world")
    bitmap = env.bitmap
    h, w = bitmap.shape[:2]
    x, y = np.meshgrid(np.arange(size), np.arange(size))
    centres = -1 + (np.arange(size) + 0.5) * 2 / size
    fu, fv = np.meshgrid(centres, centres)
    half = 1.0 / size

    def area(a, b):
        return np.arctan2(a * b, np.sqrt(a * a + b * b + 1))

    solid = area(fu - half, fv - half) - area(fu - half, fv + half) - area(fu + half, fv - half) \
        + area(fu + half, fv + half)
    out = np.zeros(((degree + 1) ** 2, 3))
    for name, corners in _BABYLON_PANORAMA_FACES.items():
        f = np.array(corners, dtype=np.float64)
        xv1 = f[0] + (f[1] - f[0]) * (x / size)[..., None]  # the face is sampled at texel corners, as Babylon does
        xv2 = f[2] + (f[3] - f[2]) * (x / size)[..., None]
        v = xv1 + (xv2 - xv1) * (y / size)[..., None]
        v /= np.linalg.norm(v, axis=-1, keepdims=True)
        theta = np.arctan2(v[..., 2], v[..., 0])
        phi = np.arccos(np.clip(v[..., 1], -1.0, 1.0))
        px = np.clip(np.round((theta / math.pi * 0.5 + 0.5) * w).astype(np.int64), 0, w - 1)
        py = np.clip(np.round(phi / math.pi * h).astype(np.int64), 0, h - 1)
        face = np.clip(bitmap[h - py - 1, px].astype(np.float64), 0.0, clamp)
        normal, file_x, file_y = (np.array(a, dtype=np.float64) for a in _BABYLON_FILE_FACES[name])
        d = file_x * fu[..., None] + file_y * fv[..., None] + normal
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        out += sh_basis(d.reshape(-1, 3), degree).T @ (face.reshape(-1, 3) * solid.reshape(-1, 1))
    out *= 4 * math.pi / (6 * solid.sum())
    return transform(out, FRAME.T)


def simulate_pipeline(env, engine: str, size: int, degree: int, *, clamp: float | None = None) -> np.ndarray:
    """Our coefficients ((degree+1)^2, 3) of what ``engine``'s documented pipeline makes of ``env``.

    Parameters
    ----------
    env : harness.envmap.Environment
        The true lighting (Mitsuba's convention).
    engine : {"babylon", "three.js", "cmgen"}
        ``babylon``: ``PanoramaToCubeMapTools`` (one nearest texel per cube texel, sampled at the
        texel corners) then ``ConvertCubeMapToSphericalPolynomial`` (texels clamped at ``clamp``,
        default 4096 per channel; exact texel solid angles rescaled to 4 pi), ported line by line.
        ``three.js``: the bilinear radiance at each cube-texel centre,
        ``LightProbeGenerator.fromCubeTexture``'s weights ``4 / |t|^3`` normalised to 4 pi (the faces as a GPU renders them, modelled by Mitsuba's bilinear lookup).
        ``cmgen``: one pixel-centred nearest sample per cube texel, exact solid angles (a model of
        ``equirectangularToCubemap``, not a port).
    size : int
        Cube-face size in texels.
    degree : int
        Degree of the returned coefficients.
    clamp : float, optional
        Babylon's ``MAX_HDRI_VALUE``; ``None`` means its default, 4096.

    Returns
    -------
    ndarray ((degree+1)^2, 3) float64, our convention (the engine's own frame and constants undone).
    """
    key = (env.content_hash(), engine, size, degree, clamp)  # by content: an id may be reused after a free
    if key in _SIMULATIONS:
        return _SIMULATIONS[key]
    if engine == "babylon":
        out = _babylon(env, size, degree, BABYLON_MAX_HDRI_VALUE if clamp is None else clamp)
        _SIMULATIONS[key] = out
        return out
    dirs, solid = _cube(size)
    if engine == "three.js":
        s = (np.arange(size) + 0.5) / size * 2 - 1
        sc, tc = np.meshgrid(s, s)
        length_sq = sc * sc + tc * tc + 1.0
        w = np.tile((4.0 / (np.sqrt(length_sq) * length_sq)).ravel(), 6)
        weights = w * (4 * math.pi / w.sum())
        radiance = env.eval(dirs)
    elif engine == "cmgen":
        radiance = _nearest(env, dirs)
        weights = solid
    else:
        raise ValueError(f"unknown engine pipeline {engine!r}; choose babylon, three.js or cmgen")
    out = _project_samples(dirs, radiance, weights, degree)
    if len(_SIMULATIONS) > 256:
        _SIMULATIONS.clear()
    _SIMULATIONS[key] = out
    return out


def _exact(env, degree):
    """Our exact projection of ``env`` (cached beside the simulations)."""
    from ..projection import project

    key = (env.content_hash(), "exact", degree)
    if key not in _SIMULATIONS:
        _SIMULATIONS[key] = project(env, degree).values
    return _SIMULATIONS[key]
