"""Image files of a render: EXR (linear HDR), PNG previews, the side-by-side figure.

Every file is written atomically (``harness.io_utils.atomic_path``: a
temporary file in the same folder, then ``os.replace``).
"""

from __future__ import annotations

import functools
import io

import numpy as np

from ..io_utils import atomic_path, write_bytes_atomic


def write_exr(path, image) -> None:
    """Write a linear float32 EXR: (H, W, 3) as RGB or (H, W, 4) as RGBA.

    RLE-compressed: lossless, within 4 % of ZIP's size on renders and 1.8x
    faster to write (measured on 128^2 renders; a sweep writes hundreds).
    """
    import OpenEXR

    a = np.ascontiguousarray(image, dtype=np.float32)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"EXR image must be (H, W, 3) or (H, W, 4), got {a.shape}")
    header = {"compression": OpenEXR.RLE_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, {"RGBA" if a.shape[2] == 4 else "RGB": a}) as f:
            f.write(str(tmp))


def to_uint8(display) -> np.ndarray:
    """Display values in [0, 1] to uint8, rounding half up (values outside clip)."""
    return (np.clip(display, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def preview(image, exposure: float) -> np.ndarray:
    """(H, W, 3) uint8 sRGB preview of a linear image: ``to_uint8(tone_map(image, exposure))`` (Reinhard).

    Looked up in the 255 radiances where that display value steps (the tone
    curve is increasing): a binary search instead of a power per pixel, twice
    as fast (a sweep writes a preview per image).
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


def png_bytes(pixels: np.ndarray) -> bytes:
    """PNG of (H, W, 3) uint8 pixels, zlib level 1.

    Level 1 against 6 on 300 of the default sweep's 128^2 previews: 1.4 against
    3.1 ms a file, for 6.8 against 5.9 KB (a sweep writes ~1,600 of them).
    """
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(pixels, dtype=np.uint8)).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def write_png(path, pixels: np.ndarray) -> None:
    write_bytes_atomic(path, png_bytes(pixels))


def signed_relative_error(reference, estimate, mask) -> np.ndarray:
    """(H, W) luminance error relative to the mean covered GT luminance, NaN outside ``mask``.

    Relative to the *mean* rather than per pixel, so dark pixels do not blow up.
    """
    from ..conventions import rec709_luminance

    ly = rec709_luminance(np.asarray(reference, dtype=np.float64))
    lx = rec709_luminance(np.asarray(estimate, dtype=np.float64))
    mean = float(ly[mask].mean()) if np.any(mask) else 1.0
    return np.where(mask, (lx - ly) / (mean if mean > 0 else 1.0), np.nan)


def heat_map_rgb(error, limit: float) -> np.ndarray:
    """Diverging colour map (H, W, 3) uint8 of ``error`` in [-limit, limit]; NaN -> black."""
    from matplotlib import colormaps

    norm = np.clip(0.5 + 0.5 * np.nan_to_num(error) / limit, 0.0, 1.0)
    rgb = colormaps["RdBu_r"](norm)[..., :3]
    rgb[np.isnan(error)] = 0.0
    return np.round(rgb * 255).astype(np.uint8)


def error_limit(error) -> float:
    """Symmetric colour-bar limit: the 99th percentile of |error| (at least 1e-6)."""
    finite = np.abs(error[np.isfinite(error)])
    return max(float(np.percentile(finite, 99)) if finite.size else 0.0, 1e-6)


def write_side_by_side(path, reference, estimate, mask, exposure: float, *, title: str = "",
                       labels=("ground truth (Mitsuba)", "SH")) -> None:
    """PNG figure: reference | estimate | signed relative-error heat map with colour bar."""
    from matplotlib.figure import Figure

    error = signed_relative_error(reference, estimate, mask)
    limit = error_limit(error)
    height, width = reference.shape[:2]
    fig = Figure(figsize=(10.8, 3.3 * height / width + 0.9), dpi=110)
    axes = fig.subplots(1, 3)
    axes[0].imshow(preview(reference, exposure), interpolation="nearest")
    axes[1].imshow(preview(estimate, exposure), interpolation="nearest")
    shown = axes[2].imshow(100.0 * error, cmap="RdBu_r", vmin=-100 * limit, vmax=100 * limit,
                           interpolation="nearest")
    axes[2].set_facecolor("black")
    for ax, label in zip(axes, (*labels, "(SH - GT) / mean GT luminance")):
        ax.set_title(label, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    bar = fig.colorbar(shown, ax=axes[2], fraction=0.046, pad=0.04)
    bar.set_label("%", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    write_bytes_atomic(path, buffer.getvalue())
