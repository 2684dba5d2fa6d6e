"""Cubemaps: face layout, conversion to the lat-long bitmap, exact texel solid angles.

Faces follow the OpenGL convention in the world frame (+Y up): order
+X, -X, +Y, -Y, +Z, -Z; each face image is stored top row first, and for a
direction with major axis ``ma`` the face coordinates are ``(sc, tc) / |ma|`` with::

    +X: (-z, -y)   -X: (+z, -y)   +Y: (+x, +z)
    -Y: (+x, -z)   +Z: (+x, -y)   -Z: (-x, -y)

``s = (sc/|ma| + 1)/2`` runs left to right and ``t = (tc/|ma| + 1)/2`` top to
bottom. Cross layouts (3:4 vertical, 4:3 horizontal) use the usual
arrangement: horizontal ``[. +Y . .; -X +Z +X -Z; . -Y . .]``; vertical
``[. +Y .; -X +Z +X; . -Y .; . -Z .]`` with -Z rotated by 180 degrees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import conventions as cv
from ..errors import InputValueError

FACE_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z")


@dataclass(frozen=True, eq=False)
class CubeMap:
    """faces (6, N, N, 3) float32 linear radiance, order +X -X +Y -Y +Z -Z."""

    faces: np.ndarray

    def __post_init__(self):
        f = np.asarray(self.faces, dtype=np.float32)
        if f.ndim != 4 or f.shape[0] != 6 or f.shape[1] != f.shape[2] or f.shape[3] != 3:
            raise InputValueError(f"cubemap faces must have shape (6, N, N, 3), got {f.shape}")
        object.__setattr__(self, "faces", f)

    @property
    def size(self) -> int:
        return self.faces.shape[1]


def face_directions(size: int) -> np.ndarray:
    """Unit directions (6, N, N, 3) of every texel centre."""
    s = (np.arange(size) + 0.5) / size * 2 - 1
    sc, tc = np.meshgrid(s, s)  # sc along columns, tc along rows
    one = np.ones_like(sc)
    dirs = np.stack(
        [
            np.stack([one, -tc, -sc], -1),
            np.stack([-one, -tc, sc], -1),
            np.stack([sc, one, tc], -1),
            np.stack([sc, -one, -tc], -1),
            np.stack([sc, -tc, one], -1),
            np.stack([-sc, -tc, -one], -1),
        ]
    )
    return dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)


def texel_solid_angles(size: int) -> np.ndarray:
    """Exact solid angle (N, N) of each texel of a cube face (same on every face).

    Uses the area element's antiderivative atan(xy / sqrt(x^2 + y^2 + 1)).
    """
    edges = np.linspace(-1.0, 1.0, size + 1)

    def area(x, y):
        return np.arctan2(x * y, np.sqrt(x * x + y * y + 1.0))

    X, Y = np.meshgrid(edges, edges)
    a = area(X, Y)
    return a[1:, 1:] - a[:-1, 1:] - a[1:, :-1] + a[:-1, :-1]


def lookup(cubemap: CubeMap, directions) -> np.ndarray:
    """Bilinear (within a face, clamped at edges) radiance (..., 3) at directions."""
    d = np.asarray(directions, dtype=np.float64)
    ax = np.abs(d)
    major = np.argmax(ax, axis=-1)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    face = np.where(major == 0, np.where(x > 0, 0, 1), np.where(major == 1, np.where(y > 0, 2, 3), np.where(z > 0, 4, 5)))
    ma = np.choose(major, [ax[..., 0], ax[..., 1], ax[..., 2]])
    sc = np.choose(face, [-z, z, x, x, x, -x])
    tc = np.choose(face, [-y, -y, z, -z, -y, -y])
    n = cubemap.size
    col = ((sc / ma + 1) / 2) * n - 0.5
    row = ((tc / ma + 1) / 2) * n - 0.5
    c0 = np.clip(np.floor(col).astype(np.int64), 0, n - 1)
    r0 = np.clip(np.floor(row).astype(np.int64), 0, n - 1)
    c1 = np.minimum(c0 + 1, n - 1)
    r1 = np.minimum(r0 + 1, n - 1)
    fc = np.clip(col - c0, 0, 1)[..., None]
    fr = np.clip(row - r0, 0, 1)[..., None]
    f = cubemap.faces.astype(np.float64)
    top = f[face, r0, c0] * (1 - fc) + f[face, r0, c1] * fc
    bottom = f[face, r1, c0] * (1 - fc) + f[face, r1, c1] * fc
    return top * (1 - fr) + bottom * fr


def to_latlong(cubemap: CubeMap, height: int | None = None) -> np.ndarray:
    """Resample to a lat-long bitmap (H, 2H, 3) float32 in Mitsuba's convention.

    Default H = 2 N (the texel pitch of the cube face at the equator).
    Each lat-long sample is the cubemap's bilinear value at its direction.
    """
    height = height or 2 * cubemap.size
    width = 2 * height
    U, V = np.meshgrid(cv.column_u(width), cv.row_v(height))
    return lookup(cubemap, cv.uv_to_direction(U, V)).astype(np.float32)


def from_cross(image: np.ndarray) -> CubeMap:
    """Split a horizontal (4:3) or vertical (3:4) cross image into faces."""
    h, w = image.shape[:2]
    if w * 3 == h * 4:
        n = w // 4
        cells = {"+y": (0, 1), "-x": (1, 0), "+z": (1, 1), "+x": (1, 2), "-z": (1, 3), "-y": (2, 1)}
        flip = ()
    elif w * 4 == h * 3:
        n = w // 3
        cells = {"+y": (0, 1), "-x": (1, 0), "+z": (1, 1), "+x": (1, 2), "-y": (2, 1), "-z": (3, 1)}
        flip = ("-z",)
    else:
        raise InputValueError(
            f"cross cubemap must be 4:3 (horizontal) or 3:4 (vertical), got {w}x{h}; "
            "pass six face files instead"
        )
    faces = []
    for name in FACE_NAMES:
        r, c = cells[name]
        face = image[r * n : (r + 1) * n, c * n : (c + 1) * n]
        faces.append(face[::-1, ::-1] if name in flip else face)
    return CubeMap(np.stack(faces))


def to_cross(cubemap: CubeMap, layout: str = "horizontal") -> np.ndarray:
    """Inverse of :func:`from_cross` (unused cells are zero)."""
    n = cubemap.size
    if layout == "horizontal":
        out = np.zeros((3 * n, 4 * n, 3), np.float32)
        cells = {"+y": (0, 1), "-x": (1, 0), "+z": (1, 1), "+x": (1, 2), "-z": (1, 3), "-y": (2, 1)}
        flip = ()
    elif layout == "vertical":
        out = np.zeros((4 * n, 3 * n, 3), np.float32)
        cells = {"+y": (0, 1), "-x": (1, 0), "+z": (1, 1), "+x": (1, 2), "-y": (2, 1), "-z": (3, 1)}
        flip = ("-z",)
    else:
        raise ValueError(f"layout must be 'horizontal' or 'vertical', got {layout!r}")
    for k, name in enumerate(FACE_NAMES):
        r, c = cells[name]
        face = cubemap.faces[k]
        out[r * n : (r + 1) * n, c * n : (c + 1) * n] = face[::-1, ::-1] if name in flip else face
    return out


def from_function(function, size: int) -> CubeMap:
    """Cubemap whose texels sample ``function(directions (..., 3)) -> (..., 3)``."""
    return CubeMap(np.asarray(function(face_directions(size)), dtype=np.float32))
