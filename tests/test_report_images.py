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


@pytest.mark.parametrize("half", [False, True])
def test_linear_exr_round_trip(tmp_path, half):
    import OpenEXR

    from harness.report.images import write_linear_exr

    image = np.random.default_rng(2).lognormal(0.0, 2.0, (8, 12, 3)).astype(np.float32)
    write_linear_exr(tmp_path / "a.exr", image, half=half)
    with OpenEXR.File(str(tmp_path / "a.exr")) as f:
        back = np.asarray(f.channels()["RGB"].pixels, np.float32)
    # half: round to nearest with 11 significant bits, a relative error of at most 2^-11
    np.testing.assert_allclose(back, image, rtol=2.0 ** -11 if half else 0.0, atol=0.0)


def test_rgbe_webp_holds_the_same_pixels_as_the_png():
    from harness.report.seed_section import decode_rgbe_png, rgbe_png, rgbe_webp

    image = np.random.default_rng(3).lognormal(0.0, 3.0, (16, 24, 3))
    webp = rgbe_webp(image)
    assert webp[:4] == b"RIFF" and webp[8:12] == b"WEBP"
    np.testing.assert_array_equal(decode_rgbe_png(webp), decode_rgbe_png(rgbe_png(image)))


def test_sweep_keeps_linear_copies_of_the_ground_truths_and_quadrature_points_only(tmp_path):
    from harness.sweep.images import linear_copy, write_images

    names = {"sphere__city__gt.exr": "float", "torus-knot__studio__gt-depthinf.exr": "float",
             "sphere__city__q-none__L8.exr": "half", "torus-knot__studio__q-none-shadowed__L4.exr": "half",
             "sphere__city__mc-uniform-none-N100__L2.exr": None, "donut__city__rep-zh3.exr": None,
             "my__gt__scene__city__mc-sobol-none-N1000__L4.exr": None, "a__q-b__city__q-hann__L16.exr": "half",
             "sphere__city__gt-ggx-0.1.exr": "half", "pokeball__city__gt-plastic-0.2.exr": "half",
             "sphere__city__gt-mirror.exr": "half", "sphere__city__ggx-0.1-zonal__L2.exr": None}
    assert {n: linear_copy(n) for n in names} == names
    image = np.random.default_rng(4).lognormal(0.0, 1.0, (8, 8, 3)).astype(np.float32)
    heat = np.zeros((8, 8, 3), np.uint8)
    write_images([(n, image) for n in names] + [("sphere__city__q-none__L8__error.png", heat)], tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [n for n, kind in names.items() if kind] + ["sphere__city__q-none__L8__error.png"])
