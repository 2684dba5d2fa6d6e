"""Reading environment maps from disk into one :class:`Environment`.

Accepted inputs (all become a float32 lat-long bitmap in Mitsuba's convention):

* equirectangular OpenEXR (RGB, RGBA - alpha dropped -, Y or separate R/G/B),
  2:1 aspect;
* LDR images (PNG, JPEG, ...): sRGB-decoded to linear unless ``srgb=False``;
* cubemaps: a cross image (horizontal 4:3 or vertical 3:4) named with a
  ``cube:`` prefix or passed to :func:`load_cubemap`, or six face files.

Non-finite or negative texels are refused unless ``sanitize=True``, which
replaces them by 0 and reports the count in a warning.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from ..errors import InputValueError, UserError
from .cubemap import CubeMap, from_cross, to_latlong
from .environment import Environment

EXR_SUFFIXES = (".exr",)
LDR_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tga", ".tif", ".tiff", ".webp")
MAX_TEXELS = 16384 * 8192


def srgb_to_linear(values) -> np.ndarray:
    """IEC 61966-2-1 sRGB decoding of values in [0, 1]."""
    c = np.asarray(values, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _read_exr(path: Path) -> np.ndarray:
    import OpenEXR

    try:
        with OpenEXR.File(str(path)) as f:
            channels = {name: ch.pixels for name, ch in f.channels().items()}
    except Exception as error:  # OpenEXR raises plain exceptions on corrupt data
        raise UserError(f"cannot read EXR {path}: {error}; is the file complete and valid?") from None
    for key in ("RGB", "RGBA"):
        if key in channels:
            return np.asarray(channels[key], dtype=np.float32)[..., :3]
    if all(c in channels for c in "RGB"):
        return np.stack([np.asarray(channels[c], dtype=np.float32) for c in "RGB"], axis=-1)
    if "Y" in channels:
        y = np.asarray(channels["Y"], dtype=np.float32)
        return np.repeat(y[..., None], 3, axis=-1)
    raise UserError(f"EXR {path} has channels {sorted(channels)}; expected RGB, RGBA or Y")


def _read_ldr(path: Path, srgb: bool) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im = im.convert("RGB")
            data = np.asarray(im, dtype=np.float64) / 255.0
    except (UnidentifiedImageError, OSError, ValueError) as error:
        raise UserError(f"cannot read image {path}: {error}") from None
    return (srgb_to_linear(data) if srgb else data).astype(np.float32)


def read_image(path, *, srgb: bool = True) -> np.ndarray:
    """Linear RGB image (H, W, 3) float32 from an EXR or an LDR file."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"envmap file {path} does not exist")
    suffix = path.suffix.lower()
    if suffix in EXR_SUFFIXES:
        image = _read_exr(path)
    elif suffix in LDR_SUFFIXES:
        image = _read_ldr(path, srgb)
    else:
        with open(path, "rb") as f:
            magic = f.read(4)
        if magic == b"\x76\x2f\x31\x01":
            image = _read_exr(path)
        else:
            image = _read_ldr(path, srgb)
    if image.ndim != 3 or image.shape[0] == 0 or image.shape[1] == 0:
        raise UserError(f"envmap {path} is empty (shape {image.shape})")
    if image.shape[0] * image.shape[1] > MAX_TEXELS:
        raise UserError(f"envmap {path} has {image.shape[1]}x{image.shape[0]} texels; the limit is 16384x8192")
    return image


def check_radiance(image: np.ndarray, where: str, *, sanitize: bool) -> np.ndarray:
    """Refuse (or, with ``sanitize``, zero and count) NaN, Inf and negative texels."""
    bad = ~np.isfinite(image) | (image < 0)
    count = int(bad.any(axis=-1).sum())
    if count == 0:
        return image
    if not sanitize:
        n_nan = int(np.isnan(image).any(-1).sum())
        n_inf = int(np.isinf(image).any(-1).sum())
        n_neg = int((image < 0).any(-1).sum())
        raise UserError(
            f"envmap {where} has {count} invalid texels ({n_nan} NaN, {n_inf} infinite, "
            f"{n_neg} negative); fix the file or pass --sanitize to set them to 0"
        )
    warnings.warn(f"envmap {where}: {count} NaN/infinite/negative texels set to 0", stacklevel=3)
    out = image.copy()
    out[bad] = 0.0
    return out


def load_latlong(path, *, srgb: bool = True, sanitize: bool = False, rotation=None, name=None) -> Environment:
    """An :class:`Environment` from an equirectangular image file (2:1)."""
    path = Path(path)
    image = read_image(path, srgb=srgb)
    h, w = image.shape[:2]
    if w != 2 * h:
        raise UserError(
            f"envmap {path} is {w}x{h}, but a lat-long map must be 2:1 (width = 2 x height); "
            "for a cubemap cross use the 'cube:' prefix"
        )
    image = check_radiance(image, str(path), sanitize=sanitize)
    return Environment(image, _rotation(rotation), name or path.stem, str(path))


def load_cubemap(paths, *, srgb: bool = True) -> CubeMap:
    """A :class:`CubeMap` from one cross image or six face files (+X -X +Y -Y +Z -Z)."""
    if isinstance(paths, (str, os.PathLike)):
        return from_cross(read_image(paths, srgb=srgb))
    paths = list(paths)
    if len(paths) != 6:
        raise UserError(f"a cubemap needs 6 face files (+X -X +Y -Y +Z -Z), got {len(paths)}")
    faces = [read_image(p, srgb=srgb) for p in paths]
    shapes = {f.shape for f in faces}
    if len(shapes) != 1:
        raise UserError(f"cubemap faces differ in size: {sorted(s[:2] for s in shapes)}; all six must match")
    n, m = faces[0].shape[:2]
    if n != m:
        raise UserError(f"cubemap faces must be square, got {m}x{n}")
    return CubeMap(np.stack(faces))


def environment_from_cubemap(cube: CubeMap, *, name="cubemap", source="", sanitize=False, rotation=None) -> Environment:
    bitmap = check_radiance(to_latlong(cube), name, sanitize=sanitize)
    return Environment(bitmap, _rotation(rotation), name, source)


def _rotation(rotation):
    if rotation is None:
        return np.eye(3)
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3):
        raise InputValueError(f"rotation must be a 3x3 matrix, got shape {r.shape}")
    return r
