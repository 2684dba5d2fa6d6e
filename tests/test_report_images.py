"""The report's image files: error heat maps fit a palette, compact PNGs are lossless."""

from __future__ import annotations

import io

import numpy as np
import pytest

from harness.report.images import ERROR_LEVELS, compact_png_bytes, error_heatmap


def _decode(data: bytes):
    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        return im.mode, np.asarray(im.convert("RGB"))


def test_error_heatmap_has_at_most_256_colours_and_is_stored_as_a_palette_png():
    rng = np.random.default_rng(0)
    reference = rng.lognormal(0.0, 1.0, (64, 64, 3))
    estimate = reference * rng.lognormal(0.0, 0.5, (64, 64, 3))  # errors across the whole colour scale
    mask = np.ones((64, 64), bool)
    mask[:8] = False
    heat = error_heatmap(reference, estimate, mask)
    colours = np.unique(heat.reshape(-1, 3), axis=0)
    assert len(colours) <= ERROR_LEVELS + 1  # the map's levels and the black outside the mask
    assert len(colours) > ERROR_LEVELS // 2  # the scale is used, not collapsed
    mode, back = _decode(compact_png_bytes(heat))
    assert mode == "P" and np.array_equal(back, heat)


@pytest.mark.parametrize("shape", [(32, 32, 3), (128, 96, 3)])  # > 256 pixels of random colours
def test_compact_png_of_many_colours_is_lossless_rgb(shape):
    pixels = np.random.default_rng(1).integers(0, 256, shape, dtype=np.uint8)
    mode, back = _decode(compact_png_bytes(pixels))
    assert mode == "RGB" and np.array_equal(back, pixels)
