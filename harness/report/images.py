"""Images for people: tone-mapped previews, error heat maps, mosaics, EXR/PNG files."""

from __future__ import annotations

import io

import numpy as np

from ..conventions import rec709_luminance
from ..render.output import png_bytes, preview, to_uint8, write_exr, write_png  # noqa: F401 -- the images' writers

ERROR_SCALE = 0.25  # heat-map full scale: |SH - GT| luminance = 25 % of the GT's mean covered luminance
ERROR_COLORMAP = "inferno"


ERROR_LEVELS = 255  # heat-map colours: with the black outside the mask, 256 -- one palette PNG, lossless


def error_heatmap(reference, estimate, mask, scale: float | None = None) -> np.ndarray:
    """(H, W, 3) uint8: |luminance error| / (scale * mean reference luminance), inferno colours.

    :data:`ERROR_LEVELS` colours of the map and black outside ``mask``: at most 256 colours, so
    :func:`compact_png_bytes` stores it as a palette PNG without loss (measured 2x smaller than RGB).
    """
    from matplotlib import colormaps

    m = np.asarray(mask, bool)
    lum_ref = rec709_luminance(np.asarray(reference, np.float64))
    err = np.abs(rec709_luminance(np.asarray(estimate, np.float64)) - lum_ref)
    mean = float(lum_ref[m].mean()) if m.any() else 1.0
    norm = err / ((scale or ERROR_SCALE) * (mean if mean > 0 else 1.0))
    rgb = colormaps[ERROR_COLORMAP].resampled(ERROR_LEVELS)(np.clip(norm, 0, 1))[..., :3]
    rgb[~m] = 0.0
    return to_uint8(rgb)


PNG_LEVEL = 6  # zlib level of compact_png_bytes: on 150 default-sweep previews 5.3 KB at 2.7 ms, level 1 6.5 KB
# at 1.6 ms, level 9 4.9 KB at 21 ms


def write_linear_exr(path, image, *, half: bool) -> None:
    """A linear image, (H, W, 3) as RGB or (H, W, 4) as RGBA, as a ZIP-compressed EXR: float32, or half
    (float16) when ``half``.

    Half keeps 11 significant bits (relative rounding error <= 2^-11 = 0.049 %, measured 0.021 % RMS on
    a 128^2 SH image): 4x smaller than float32 with ZIP (16 KB against 65 KB), and far below a Mitsuba
    GT's noise (0.4-2 %), the image it would be compared with. ZIP against RLE: 20 % smaller in float32.
    """
    import OpenEXR

    from ..io_utils import atomic_path

    a = np.ascontiguousarray(image, dtype=np.float16 if half else np.float32)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"EXR image must be (H, W, 3) or (H, W, 4), got {a.shape}")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, {"RGBA" if a.shape[2] == 4 else "RGB": a}) as f:
            f.write(str(tmp))


def compact_png_bytes(pixels: np.ndarray) -> bytes:
    """PNG of (H, W, 3) uint8 pixels, lossless: a palette PNG when they hold at most 256 colours (error
    heat maps), else RGB; zlib level :data:`PNG_LEVEL`."""
    from PIL import Image

    a = np.ascontiguousarray(pixels, dtype=np.uint8)
    key = (a[..., 0].astype(np.uint32) << 16) | (a[..., 1].astype(np.uint32) << 8) | a[..., 2]
    colours, index = np.unique(key.ravel(), return_inverse=True)
    if len(colours) <= 256:
        image = Image.fromarray(index.reshape(key.shape).astype(np.uint8), "P")
        image.putpalette(np.stack([colours >> 16, (colours >> 8) & 255, colours & 255], 1).astype(np.uint8).ravel().tolist())
    else:
        image = Image.fromarray(a)
    buf = io.BytesIO()
    image.save(buf, format="PNG", compress_level=PNG_LEVEL)
    return buf.getvalue()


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
