"""Diffuse albedo: a constant, an image texture, or a procedural pattern.

Procedural patterns are baked once into a texture over the mesh's (u, v), so
that Mitsuba (ground truth) and the G-buffer read the *same* texture through
the same BSDF (``bsdf.eval_diffuse_reflectance``): the two sides can never see
different albedos.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError
from .meshes import sphere_direction

# Texture resolution of baked patterns: fine enough that the bilinear texture
# filter blurs the pokeball's edges over < 0.4 degrees of the sphere.
DEFAULT_BAKE_RESOLUTION = (512, 1024)


@dataclass(frozen=True, eq=False)
class Albedo:
    """Lambertian albedo in [0, 1] (linear Rec.709 RGB).

    Attributes
    ----------
    value : ndarray (3,) float64 or None
        Constant albedo, when ``texture`` is None.
    texture : ndarray (H, W, 3) float32 or None
        Linear albedo over (u, v); row 0 is v = 0 (Mitsuba's bitmap texture
        convention), bilinear filtering, repeat wrapping.
    description : str
    """

    value: np.ndarray | None = None
    texture: np.ndarray | None = None
    description: str = ""

    def __post_init__(self):
        if (self.value is None) == (self.texture is None):
            raise ValueError("an Albedo has exactly one of value and texture")
        if self.value is not None:
            v = np.asarray(self.value, dtype=np.float64).reshape(3)
            v.setflags(write=False)
            object.__setattr__(self, "value", v)
        else:
            t = np.array(self.texture, dtype=np.float32, order="C")
            if t.ndim != 3 or t.shape[2] != 3:
                raise ValueError(f"texture must be (H, W, 3), got {t.shape}")
            t.setflags(write=False)
            object.__setattr__(self, "texture", t)

    def content_hash(self) -> str:
        h = hashlib.sha256(b"Albedo/1")
        if self.value is not None:
            h.update(b"value" + self.value.tobytes())
        else:
            h.update(b"texture" + str(self.texture.shape).encode() + self.texture.tobytes())
        return h.hexdigest()

    def mitsuba_dict(self) -> dict:
        """The ``reflectance`` entry of a ``diffuse`` BSDF."""
        import mitsuba as mi

        if self.value is not None:
            return {"type": "rgb", "value": [float(x) for x in self.value]}
        return {
            "type": "bitmap",
            "bitmap": mi.Bitmap(np.array(self.texture)),  # mi.Bitmap refuses read-only arrays
            "raw": True,  # data are linear already: no sRGB decoding
            "filter_type": "bilinear",
            "wrap_mode": "repeat",
        }


def pokeball(direction, *, top=(0.80, 0.05, 0.04), bottom=(0.85, 0.85, 0.85), band=(0.03, 0.03, 0.03),
             band_half_width: float = 0.08, button_radius_deg: float = 16.0, button_ring_deg: float = 5.0,
             button_axis=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Poke ball albedo (..., 3) at object-frame unit directions (..., 3), +Y up.

    Red above the equator, white below, a dark band ``|y| < band_half_width``
    and, facing ``button_axis``, a white button inside a dark ring.
    """
    d = np.asarray(direction, dtype=np.float64)
    y = d[..., 1]
    out = np.where((y > 0)[..., None], np.asarray(top, float), np.asarray(bottom, float))
    out = np.where((np.abs(y) < band_half_width)[..., None], np.asarray(band, float), out)
    axis = np.asarray(button_axis, float)
    axis = axis / np.linalg.norm(axis)
    angle = np.degrees(np.arccos(np.clip(d @ axis, -1.0, 1.0)))
    out = np.where((angle < button_radius_deg + button_ring_deg)[..., None], np.asarray(band, float), out)
    out = np.where((angle < button_radius_deg)[..., None], np.asarray(bottom, float), out)
    return out


def checker(u, v, *, squares: int = 8, colors=((0.8, 0.8, 0.8), (0.1, 0.1, 0.1))) -> np.ndarray:
    """Checkerboard albedo (..., 3) over texture coordinates."""
    k = (np.floor(np.asarray(u) * squares) + np.floor(np.asarray(v) * squares)).astype(int) % 2
    c = np.asarray(colors, dtype=np.float64)
    return c[k]


def bake(function_of_uv, resolution=DEFAULT_BAKE_RESOLUTION) -> np.ndarray:
    """Texture (H, W, 3) float32 of ``function_of_uv(u, v)`` at texel centres."""
    h, w = resolution
    u = (np.arange(w) + 0.5) / w
    v = (np.arange(h) + 0.5) / h
    U, V = np.meshgrid(u, v)
    return np.asarray(function_of_uv(U, V), dtype=np.float32)


def bake_on_sphere(function_of_direction, resolution=DEFAULT_BAKE_RESOLUTION) -> np.ndarray:
    """Texture of a function of object-frame direction, in the sphere (u, v) layout."""
    return bake(lambda u, v: function_of_direction(sphere_direction(u, v)), resolution)


def load_texture(path) -> np.ndarray:
    """Linear albedo texture (H, W, 3) from an EXR (linear) or LDR image (sRGB-decoded)."""
    from ..envmap.io import read_image

    path = Path(path)
    if not path.is_file():
        raise UserError(f"albedo texture {path} does not exist; give a path relative to the scene file")
    image = read_image(path, srgb=True)
    if np.any(image < 0) or np.any(image > 1) or not np.all(np.isfinite(image)):
        raise UserError(f"albedo texture {path} has values outside [0, 1]; an albedo is a reflectance")
    return image
