"""Reading environment maps from disk into one :class:`Environment`.

Accepted inputs (all become a float32 lat-long bitmap in Mitsuba's convention):

* equirectangular OpenEXR (RGB, RGBA - alpha dropped -, Y or separate R/G/B),
  2:1 aspect;
* LDR images (PNG, JPEG, ...): sRGB-decoded to linear unless ``srgb=False``;
* cubemaps: a cross image (horizontal 4:3 or vertical 3:4) named with a
  ``cube:`` prefix or passed to :func:`load_cubemap`, or six face files.

Negative texels: lossy EXR compression (DWAA/DWAB, the default of most HDRIs
in circulation) leaves a few hundred to a few thousand slightly negative
values. Those are set to 0 with a one-line warning (count, most negative
value). "Slightly" is :data:`SMALL_NEGATIVE_FRACTION` of the map's mean
radiance, and the zeroed texels together must hold at most
:data:`SMALL_NEGATIVE_ENERGY` of the integral (see :func:`check_radiance` for
the derivation). NaN, Inf and larger negative values are refused unless
``sanitize=True``, which sets every one of them to 0, also with a warning.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from ..errors import InputValueError, UserError
from ..io_utils import missing_file
from .cubemap import CubeMap, from_cross, to_latlong
from .environment import Environment

EXR_SUFFIXES = (".exr",)
HDR_SUFFIXES = (".hdr", ".rgbe", ".pic")  # Radiance RGBE (Poly Haven, Debevec's probes, Probulator)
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


def _read_hdr(path: Path) -> np.ndarray:
    """Radiance RGBE, decoded by Mitsuba's own reader (linear radiance, no gamma)."""
    import mitsuba as mi

    try:
        bitmap = mi.Bitmap(str(path)).convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, srgb_gamma=False)
    except Exception as error:  # Mitsuba raises RuntimeError on corrupt data
        raise UserError(f"cannot read Radiance HDR {path}: {str(error).splitlines()[-1]}") from None
    return np.array(bitmap, dtype=np.float32)


def _read_ldr(path: Path, srgb: bool) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            if im.mode == "F":  # a float (TIFF) image holds linear values: no sRGB curve, no 8-bit scale
                gray = np.asarray(im, dtype=np.float32)
                return np.repeat(gray[..., None], 3, axis=2)
            if im.mode.startswith("I"):  # 16-bit grey (PNG, TIFF): I;16, I;16B, ..., or I from a 16-bit PNG
                data = np.repeat(np.asarray(im, dtype=np.float64)[..., None] / 65535.0, 3, axis=2)
            else:
                if _is_16_bit_png(path):
                    warnings.warn(f"envmap {path}: a 16-bit colour PNG is read at 8 bits a channel (Pillow); "
                                  "save it as EXR for its full precision", stacklevel=4)
                data = np.asarray(im.convert("RGB"), dtype=np.float64) / 255.0
    except (UnidentifiedImageError, OSError, ValueError) as error:
        raise UserError(f"cannot read image {path}: {error}") from None
    return (srgb_to_linear(data) if srgb else data).astype(np.float32)


def _is_16_bit_png(path: Path) -> bool:
    with open(path, "rb") as f:
        head = f.read(26)
    return head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) == 26 and head[24] == 16


def read_image(path, *, srgb: bool = True) -> np.ndarray:
    """Linear RGB image (H, W, 3) float32 from an EXR, a Radiance HDR or an LDR file."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"envmap file {path} {missing_file(path)}")
    suffix = path.suffix.lower()
    if suffix in EXR_SUFFIXES:
        image = _read_exr(path)
    elif suffix in HDR_SUFFIXES:
        image = _read_hdr(path)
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


MAX_RADIANCE = 1e18  # |texel| above this is refused: float32 squares overflow past 1.8e19

#: A negative texel is "small" (lossy-compression noise, zeroed by default) when
#: ``|v| <= SMALL_NEGATIVE_FRACTION * mean radiance``. Measured on Blender's eight
#: DWAB-compressed CC0 HDRIs (studiolights/world): the most negative value is
#: 9e-6 to 1.7e-2 of the map's mean radiance (night: -3.3e-3 at mean 0.196);
#: 0.05 is three times the worst, while a value of -1 in a map of mean radiance
#: below 20 (every bundled and Blender map: 0.2-1.0) is refused.
SMALL_NEGATIVE_FRACTION = 0.05
#: ... and the zeroed texels together hold at most this fraction of
#: ``int |L| dw`` (any channel). Measured on the same maps: 2e-11 to 2.3e-6. At
#: 1e-4 the zeroing changes every SH coefficient by less than a tenth of the
#: smallest ground-truth noise floor the gate resolves (0.09 %,
#: configs/gate.toml).
SMALL_NEGATIVE_ENERGY = 1e-4


def _texel_weights(image: np.ndarray) -> np.ndarray:
    """Solid angle per row (H,) of a lat-long bitmap (uniform weights for a 1-row or odd image)."""
    from ..conventions import texel_solid_angles

    h, w = image.shape[:2]
    if h >= 2:
        return texel_solid_angles(h, w)
    return np.full(h, 4 * np.pi / max(h * w, 1))


def check_radiance(image: np.ndarray, where: str, *, sanitize: bool) -> np.ndarray:
    """Zero small negative texels; refuse (or, with ``sanitize``, zero) NaN, Inf and large negatives.

    Parameters
    ----------
    image : ndarray (H, W, 3) float32
        Linear RGB radiance, lat-long in Mitsuba's convention (the row
        weights of :func:`harness.conventions.texel_solid_angles` apply).
    where : str
        The map's name for messages.
    sanitize : bool
        Set every NaN, Inf and negative value to 0 (with a warning) instead of
        refusing the map.

    Returns
    -------
    ndarray (H, W, 3) float32, the image itself when nothing had to change.

    Notes
    -----
    A negative channel value ``v`` is small when ``v >= -f * m`` with
    ``f =`` :data:`SMALL_NEGATIVE_FRACTION` and ``m`` the Rec.709 luminance of
    the map's mean radiance over the sphere (negative values counted as 0),
    and all small ones together hold at most :data:`SMALL_NEGATIVE_ENERGY` of
    ``int |L| dw``. Small values are set to 0 by default, with a warning.
    """
    finite = np.isfinite(image)
    peak = float(np.max(np.abs(image), where=finite, initial=0.0))
    if peak > MAX_RADIANCE:
        raise UserError(f"envmap {where} has texels up to {peak:.3g}, beyond {MAX_RADIANCE:g}: float32 images and "
                        "their squared errors overflow; scale the map down (errors are relative, so a scale "
                        "changes no result)")
    negative = finite & (image < 0)
    if finite.all() and not negative.any():
        return image
    rows = _texel_weights(image)
    clean = np.where(finite, image, 0.0).astype(np.float64)
    positive_mean = np.einsum("j,jwc->c", rows, np.maximum(clean, 0.0)) / (4 * np.pi)
    from ..conventions import rec709_luminance

    scale = float(rec709_luminance(positive_mean))
    limit = SMALL_NEGATIVE_FRACTION * scale
    small = negative & (image >= -limit)
    large = negative & ~small
    total = np.einsum("j,jwc->c", rows, np.abs(clean))
    held = np.einsum("j,jwc->c", rows, np.where(small, -clean, 0.0))
    energy = float(np.max(np.divide(held, total, out=np.zeros(3), where=total > 0)))
    by_energy = energy > SMALL_NEGATIVE_ENERGY
    if by_energy:  # too many to be compression noise: treat them all as large
        large = negative
        small = np.zeros_like(negative)
    n_nan = int(np.isnan(image).any(-1).sum())
    n_inf = int(np.isinf(image).any(-1).sum())
    n_large = int(large.any(-1).sum())
    out = image.copy()
    if n_nan or n_inf or n_large:
        if not sanitize:
            worst = f" down to {float(image[large].min()):.3g}" if n_large else ""
            count = int((~finite | large).any(-1).sum())
            rule = (f"the negatives hold {energy:.2g} of the map's |radiance| integral, more than the "
                    f"{SMALL_NEGATIVE_ENERGY:g} that compression noise may" if by_energy else
                    f"mean radiance {scale:.3g}, and only negatives above -{SMALL_NEGATIVE_FRACTION:g} x mean "
                    "are zeroed as compression noise")
            raise UserError(
                f"envmap {where} has {count} invalid texels ({n_nan} NaN, {n_inf} infinite, {n_large} negative"
                f"{worst}; {rule}); fix the file or pass --sanitize (config: sanitize = true) to set them to 0")
        bad = ~finite | negative
        count = int(bad.any(-1).sum())
        out[bad] = 0.0
        warnings.warn(f"envmap {where}: {count} NaN/infinite/negative texels set to 0 (--sanitize; {n_nan} NaN, "
                      f"{n_inf} infinite, {int(negative.any(-1).sum())} negative)", stacklevel=3)
        return out
    count = int(small.any(-1).sum())
    worst = float(image[small].min())
    out[small] = 0.0
    warnings.warn(f"envmap {where}: {count} slightly negative texels (lossy EXR compression; most negative "
                  f"{worst:.3g}, {abs(worst) / scale:.2g} of the mean radiance {scale:.3g}) set to 0",
                  stacklevel=3)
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
