"""The one radiance function both sides of the comparison see."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from .. import conventions as cv
from ..errors import InputValueError


def _identity() -> np.ndarray:
    return np.eye(3)


@dataclass(frozen=True, eq=False)
class Environment:
    """Distant lighting as Mitsuba's ``envmap`` emitter sees it.

    Attributes
    ----------
    bitmap : ndarray (H, W, 3) float32
        Linear RGB radiance [W m^-2 sr^-1], lat-long in Mitsuba's convention
        (``harness.conventions``): row 0 is the +Y pole, column i at u=(i+.5)/W.
    to_world : ndarray (3, 3) float64
        Rotation from the emitter's local frame to the world frame.
    name : str
        Short label used in reports.
    source : str
        Where the bitmap came from (a path, or how it was synthesised).
    """

    bitmap: np.ndarray
    to_world: np.ndarray = field(default_factory=_identity)
    name: str = "environment"
    source: str = ""

    def __post_init__(self):
        bitmap = np.array(self.bitmap, dtype=np.float32, order="C", copy=True)
        if bitmap.ndim != 3 or bitmap.shape[2] != 3:
            raise InputValueError(f"envmap {self.name}: bitmap must have shape (H, W, 3), got {bitmap.shape}")
        if bitmap.shape[0] < 2 or bitmap.shape[1] < 1:
            raise InputValueError(f"envmap {self.name}: {bitmap.shape[1]} x {bitmap.shape[0]} texels is too small "
                                  "(a lat-long map needs at least 2 rows)")
        rot = np.array(self.to_world, dtype=np.float64, copy=True)
        if rot.shape != (3, 3) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6):
            raise InputValueError("to_world must be a 3x3 rotation matrix")
        bitmap.setflags(write=False)
        rot.setflags(write=False)  # both private and read-only: the content hash is computed once
        object.__setattr__(self, "bitmap", bitmap)
        object.__setattr__(self, "to_world", rot)

    @property
    def height(self) -> int:
        return self.bitmap.shape[0]

    @property
    def width(self) -> int:
        return self.bitmap.shape[1]

    def with_rotation(self, to_world: np.ndarray) -> "Environment":
        return Environment(self.bitmap, to_world, self.name, self.source)

    def mitsuba_bitmap(self):
        """A ``mitsuba.Bitmap`` of exactly this bitmap (for the ``envmap`` emitter)."""
        import mitsuba as mi

        return mi.Bitmap(np.array(self.bitmap))

    def mitsuba_to_world(self):
        """``to_world`` as a ``mitsuba.ScalarTransform4f``."""
        import mitsuba as mi

        matrix = np.eye(4)
        matrix[:3, :3] = self.to_world
        return mi.ScalarTransform4f(matrix.tolist())

    def content_hash(self) -> str:
        """SHA-256 of the bitmap bytes, its shape and the rotation (computed once: both are read-only copies)."""
        cached = self.__dict__.get("_content_hash")
        if cached is None:
            h = hashlib.sha256()
            h.update(str(self.bitmap.shape).encode())
            h.update(self.bitmap.data)
            h.update(np.round(self.to_world, 12).tobytes())
            cached = h.hexdigest()
            object.__setattr__(self, "_content_hash", cached)
        return cached

    def integral(self) -> np.ndarray:
        """Exact  int L dw  (3,) of the bilinear radiance function [W m^-2]."""
        w = cv.texel_solid_angles(self.height, self.width)
        return np.einsum("j,jwc->c", w, self.bitmap.astype(np.float64))

    def mean_radiance(self) -> np.ndarray:
        return self.integral() / (4.0 * np.pi)

    def eval(self, directions) -> np.ndarray:
        """Radiance (N, 3) float64 at world directions (N, 3) — numpy reference.

        Bilinear in (u, v), periodic in u, clamped in v, exactly as Mitsuba.
        """
        d_local = np.asarray(directions, dtype=np.float64) @ self.to_world
        u, v = cv.direction_to_uv(d_local)
        return bilinear_lookup(self.bitmap, u, v)


def bilinear_lookup(bitmap: np.ndarray, u, v) -> np.ndarray:
    """Mitsuba's bilinear envmap lookup of ``bitmap`` (H, W, C) at (u, v)."""
    height, width = bitmap.shape[:2]
    x = np.asarray(u, dtype=np.float64) * width - 0.5
    y = np.clip(np.asarray(v, dtype=np.float64) * (height - 1), 0.0, height - 1)
    x0 = np.floor(x)
    fx = x - x0
    i0 = np.mod(x0.astype(np.int64), width)
    i1 = np.mod(i0 + 1, width)
    j0 = np.minimum(np.floor(y).astype(np.int64), height - 2)
    fy = y - j0
    j1 = j0 + 1
    b = bitmap.astype(np.float64)
    fx = fx[..., None]
    fy = fy[..., None]
    top = b[j0, i0] * (1 - fx) + b[j0, i1] * fx
    bottom = b[j1, i0] * (1 - fx) + b[j1, i1] * fx
    return top * (1 - fy) + bottom * fy


def require_light(env: Environment, name: str, fix: str) -> Environment:
    """``env``, or a one-line :class:`UserError` where no texel is above 0 (every relative error is undefined)."""
    if not np.any(env.bitmap > 0):
        raise InputValueError(f"envmap {name} has no light (no texel above 0): every error relative to its ground "
                              f"truth is undefined; {fix}")
    return env
