"""Images for people: tone-mapped previews, error heat maps, mosaics, EXR/PNG files."""

from __future__ import annotations

import functools
import io

import numpy as np

from ..conventions import rec709_luminance
from ..io_utils import atomic_path, write_bytes_atomic

ERROR_SCALE = 0.25  # heat-map full scale: |SH - GT| luminance = 25 % of the GT's mean covered luminance
ERROR_COLORMAP = "inferno"


def to_uint8(display) -> np.ndarray:
    return (np.clip(display, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def preview(image, exposure: float) -> np.ndarray:
    """(H, W, 3) uint8 tone-mapped preview of a linear HDR image: ``to_uint8(tone_map(image, exposure))``.

    Looked up in the 255 radiances where that display value steps (the tone
    curve is increasing): a binary search instead of a power per pixel, twice
    as fast (the sweep writes a preview per image).
    """
    x = np.asarray(image, dtype=np.float64) * exposure
    return np.searchsorted(_preview_steps(), x.ravel(), side="right").astype(np.uint8).reshape(x.shape)


@functools.lru_cache(maxsize=1)
def _preview_steps() -> np.ndarray:
    """(255,) the exposed radiances at which :func:`preview`'s value goes from v - 1 to v (v = 1..255):
    :func:`harness.metrics.tone_map` inverted at ``(v - 0.5) / 255`` (sRGB decode, then Reinhard's inverse)."""
    y = (np.arange(1, 256) - 0.5) / 255.0
    linear = np.where(y <= 12.92 * 0.0031308, y / 12.92, ((y + 0.055) / 1.055) ** 2.4)
    return linear / (1.0 - linear)


def error_heatmap(reference, estimate, mask, scale: float | None = None) -> np.ndarray:
    """(H, W, 3) uint8: |luminance error| / (scale * mean reference luminance), inferno colours."""
    from matplotlib import colormaps

    m = np.asarray(mask, bool)
    lum_ref = rec709_luminance(np.asarray(reference, np.float64))
    err = np.abs(rec709_luminance(np.asarray(estimate, np.float64)) - lum_ref)
    mean = float(lum_ref[m].mean()) if m.any() else 1.0
    norm = err / ((scale or ERROR_SCALE) * (mean if mean > 0 else 1.0))
    rgb = colormaps[ERROR_COLORMAP](np.clip(norm, 0, 1))[..., :3]
    rgb[~m] = 0.0
    return to_uint8(rgb)


def colorbar_png(scale: float = ERROR_SCALE, width: int = 256, height: int = 40) -> bytes:
    """A small PNG legend for :func:`error_heatmap`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(width / 100, height / 100), dpi=100)
    ax.imshow(np.linspace(0, 1, 256)[None, :], cmap=ERROR_COLORMAP, aspect="auto", extent=(0, scale * 100, 0, 1))
    ax.set_yticks([])
    ax.set_xlabel("|SH - GT| / mean GT luminance [%]", fontsize=6)
    ax.tick_params(labelsize=6)
    fig.tight_layout(pad=0.1)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def png_bytes(pixels: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(pixels)).save(buf, format="PNG", compress_level=6)
    return buf.getvalue()


def write_png(path, pixels: np.ndarray) -> None:
    write_bytes_atomic(path, png_bytes(pixels))


def write_exr(path, image: np.ndarray) -> None:
    """Linear float32 RGB EXR (RLE: lossless, within 4 % of ZIP's size on renders, 1.8x faster), written atomically."""
    import OpenEXR

    data = np.ascontiguousarray(np.asarray(image, dtype=np.float32)[..., :3])
    with atomic_path(path) as tmp:
        OpenEXR.File({"compression": OpenEXR.RLE_COMPRESSION, "type": OpenEXR.scanlineimage},
                     {"RGB": data}).write(str(tmp))


MIN_TILE = 128  # tiles smaller than this are enlarged (nearest neighbour): report images are >= 128^2


def mosaic(tiles, *, pad: int = 2, background: int = 255) -> np.ndarray:
    """Grid (rows of equally sized (h, w, 3) uint8 tiles; None leaves a gap) as one image."""
    rows = [list(r) for r in tiles]
    first = next(t for r in rows for t in r if t is not None)
    factor = max(1, -(-MIN_TILE // max(first.shape[:2])))
    if factor > 1:
        rows = [[None if t is None else t.repeat(factor, 0).repeat(factor, 1) for t in r] for r in rows]
        first = next(t for r in rows for t in r if t is not None)
    h, w = first.shape[:2]
    n_cols = max(len(r) for r in rows)
    out = np.full((len(rows) * (h + pad) + pad, n_cols * (w + pad) + pad, 3), background, np.uint8)
    for i, r in enumerate(rows):
        for j, t in enumerate(r):
            if t is not None:
                y, x = pad + i * (h + pad), pad + j * (w + pad)
                out[y : y + h, x : x + w] = t
    return out
