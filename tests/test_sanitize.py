"""Negative texels: lossy-compression noise is zeroed with a warning, real damage is refused."""

import subprocess
import sys
import warnings

import numpy as np
import OpenEXR
import pytest

from harness.envmap import load_environment, sanitizing
from harness.envmap.io import SMALL_NEGATIVE_ENERGY, SMALL_NEGATIVE_FRACTION, check_radiance
from harness.errors import UserError


def write_exr(path, rgb, compression=OpenEXR.DWAB_COMPRESSION):
    header = {"compression": compression, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"RGB": np.asarray(rgb, np.float32)}).write(str(path))
    return path


@pytest.fixture
def sky(rng):
    """A smooth 64 x 128 map, mean radiance about 0.5, nothing near 0."""
    v = np.linspace(0, 1, 64)[:, None, None]
    u = np.linspace(0, 1, 128)[None, :, None]
    return (0.3 + 0.4 * (1 - v) + 0.05 * np.sin(2 * np.pi * u) * np.ones(3)).astype(np.float32)


def dwab_like(sky, rng, count=300, value=-3e-3):
    """``count`` channel values of ``value``, as Blender's DWAB HDRIs carry (DESIGN.md section 7)."""
    image = sky.copy()
    flat = rng.choice(image.size, count, replace=False)
    image.reshape(-1)[flat] = value
    return image, flat


def test_dwab_like_map_loads_with_one_warning(tmp_path, sky, rng):
    image, flat = dwab_like(sky, rng)
    path = write_exr(tmp_path / "dwab.exr", image)
    with pytest.warns(UserWarning) as caught:
        env = load_environment(path)
    messages = [str(w.message) for w in caught]
    assert len(messages) == 1
    texels = len(np.unique(flat // 3))
    assert f"{texels} slightly negative texels" in messages[0] and "-0.003" in messages[0]
    assert (env.bitmap >= 0).all()
    assert (env.bitmap.reshape(-1)[flat] == 0).all()
    keep = np.ones(image.size, bool)
    keep[flat] = False
    read_back = OpenEXR.File(str(path)).channels()["RGB"].pixels.reshape(-1)  # DWAB is lossy: compare with the file
    np.testing.assert_array_equal(env.bitmap.reshape(-1)[keep], read_back[keep])


def test_minus_one_texels_are_refused_unless_sanitize(tmp_path, sky):
    image = sky.copy()
    image[10, 20:23, 1] = -1.0
    path = write_exr(tmp_path / "broken.exr", image, OpenEXR.ZIP_COMPRESSION)
    with pytest.raises(UserError, match=r"3 invalid texels \(0 NaN, 0 infinite, 3 negative down to -1;.*--sanitize"):
        load_environment(path)
    with pytest.warns(UserWarning, match="3 NaN/infinite/negative texels set to 0"):
        env = load_environment(path, sanitize=True)
    assert (env.bitmap[10, 20:23, 1] == 0).all()
    with sanitizing(True), pytest.warns(UserWarning, match="set to 0"):  # the gate's way in
        load_environment(path)


def test_threshold_is_relative_to_mean_radiance(sky):
    """The same -0.01 is noise in a bright map and damage in a dark one."""
    bright, dark = sky.copy(), sky * 0.01  # mean ~0.5 and ~0.005
    for image in (bright, dark):
        image[5, 5, 0] = -0.01
    with pytest.warns(UserWarning, match="1 slightly negative"):
        check_radiance(bright, "bright", sanitize=False)
    # 0.01 > 0.05 x 0.005: refused
    with pytest.raises(UserError, match="1 negative down to -0.01"):
        check_radiance(dark, "dark", sanitize=False)
    # just inside and just outside the limit
    from harness.conventions import rec709_luminance, texel_solid_angles

    w = texel_solid_angles(*sky.shape[:2])
    m = float(rec709_luminance(np.einsum("j,jwc->c", w, sky.astype(np.float64)) / (4 * np.pi)))
    for factor, ok in ((0.99, True), (1.01, False)):
        image = sky.copy()
        image[30, 7, 2] = -factor * SMALL_NEGATIVE_FRACTION * m
        if ok:
            with warnings.catch_warnings(record=True):
                warnings.simplefilter("always")
                assert check_radiance(image, "x", sanitize=False)[30, 7, 2] == 0
        else:
            with pytest.raises(UserError):
                check_radiance(image, "x", sanitize=False)


def test_many_small_negatives_are_not_compression_noise(sky):
    """Each value small, but together more than SMALL_NEGATIVE_ENERGY of the integral: refused."""
    image = sky.copy()
    image[:, ::4, 0] = -0.01  # a quarter of the red channel at -2 % of the mean
    with pytest.raises(UserError, match="invalid texels.*the negatives hold .* of the map's .radiance. integral"):
        check_radiance(image, "striped", sanitize=False)
    assert SMALL_NEGATIVE_ENERGY < 0.25 * 0.02


def test_clean_map_is_untouched(sky):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_radiance(sky, "clean", sanitize=False) is sky


def test_cli_prints_one_warning_line(tmp_path, sky, rng):
    image, _ = dwab_like(sky, rng)
    path = write_exr(tmp_path / "dwab.exr", image)
    out = subprocess.run([sys.executable, "-m", "harness", "project", str(path), "-L", "1"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stderr.startswith("shbench: warning: envmap") and out.stderr.count("\n") == 1
    assert "slightly negative texels" in out.stderr


def test_sanitize_config_keys():
    from harness.gate.config import from_dict as gate_from_dict
    from harness.sweep.config import from_dict as sweep_from_dict

    assert sweep_from_dict({"sanitize": True}).sanitize is True
    assert sweep_from_dict({}).sanitize is False
    with pytest.raises(UserError, match="sanitize must be true or false"):
        sweep_from_dict({"sanitize": "yes"})
    assert gate_from_dict({"sanitize": True, "regression": {"enabled": False}}).sanitize is True
    with pytest.raises(UserError, match="sanitize"):
        gate_from_dict({"sanitize": 1, "regression": {"enabled": False}})


@pytest.mark.parametrize("command", ["render", "sweep", "gate", "project"])
def test_every_envmap_command_has_sanitize(command):
    from harness.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    assert any("--sanitize" in a.option_strings for a in sub._actions)
