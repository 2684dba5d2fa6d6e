"""skylibs' own SH code (tools3d.spharm.SphericalHarmonic, PyPI skylibs 0.7.7 with pyshtools) against our conversion.

skylibs imports ``scipy.special.sph_harm``, which SciPy 1.17 removed, so it runs
in a venv of its own (``scipy<1.17``; ``bash run.sh test`` makes it at
``.cache/skylibs-venv``, or set ``SHBENCH_SKYLIBS_PYTHON``), through
tests/skylibs/spharm.py, as three.js and Babylon.js run under Node. Without it
these tests skip with the reason; under CI=true they fail instead.

1. A band-limited function sampled at skylibs' Driscoll-Healy nodes (row j at
   theta = pi j / H, column i at u = i / W, Mitsuba's own (u, v) of the image):
   skylibs' coefficients, read by ``--convention skylibs``, are ours exactly
   -- every band, both signs of m, the frame.
2. Bundled maps: skylibs' numbers equal our exact projection of the map *as
   skylibs places its texels* (the half-texel column shift and DH's rows) to a
   tenth of what that placement moves them (0.4-0.6 %, DESIGN.md 8's gap).
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from harness import conventions as cv
from harness.engines import FORMATS
from harness.envmap import load_environment
from harness.envmap.environment import Environment
from harness.projection import project
from harness.sh.basis import sh_basis

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "tests" / "skylibs" / "spharm.py"
ROUNDING = 1e-12  # DH quadrature of a band-limited function is exact: float64 rounding only
PLACEMENT_SHARE = 0.1  # what may remain of the placement effect once it is modelled


@pytest.fixture(scope="module")
def skylibs_python() -> str:
    python = Path(os.environ.get("SHBENCH_SKYLIBS_PYTHON", ROOT / ".cache" / "skylibs-venv" / "bin" / "python"))
    missing = None
    if not python.is_file():
        missing = (f"no skylibs venv at {python}: `bash run.sh test` makes it (pip install skylibs pyshtools "
                   "'scipy<1.17'), or set SHBENCH_SKYLIBS_PYTHON")
    else:
        probe = subprocess.run([str(python), "-c", "import tools3d.spharm"], capture_output=True, text=True)
        if probe.returncode:
            missing = f"{python} cannot import tools3d.spharm: {probe.stderr.strip().splitlines()[-1:]}"
    if missing:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true but {missing}")
        pytest.skip(missing)
    return str(python)


def _skylibs(python, bitmap, degree, tmp_path) -> np.ndarray:
    """skylibs' SphericalHarmonic of ``bitmap`` read as --convention skylibs, converted to ours."""
    path = tmp_path / "bitmap.npy"
    np.save(path, np.asarray(bitmap, np.float64))
    out = subprocess.run([python, str(SCRIPT), str(path), str(degree)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    fmt = FORMATS["skylibs"]
    parsed = fmt.read(json.dumps({"coeffs": json.loads(out.stdout)["coeffs"]}), "skylibs")
    return fmt.to_ours(parsed.values, parsed.variant)


@pytest.mark.parametrize("degree", [1, 2, 4, 7])
def test_skylibs_coefficients_of_a_band_limited_map_are_ours(skylibs_python, tmp_path, degree):
    rng = np.random.default_rng(degree)
    c = rng.normal(size=((degree + 1) ** 2, 3))
    c[0] += 5.0
    h = 2 * (degree + 4)
    i, j = np.meshgrid(np.arange(2 * h), np.arange(h))
    directions = cv.uv_to_direction(i / (2 * h), j / h)  # the DH nodes, in Mitsuba's (u, v) of the image
    bitmap = (sh_basis(directions.reshape(-1, 3), degree) @ c).reshape(h, 2 * h, 3)
    got = _skylibs(skylibs_python, bitmap, degree, tmp_path)
    np.testing.assert_allclose(got, c, rtol=0, atol=ROUNDING * np.abs(c).max() * c.size)


def as_skylibs_places_it(env: Environment) -> Environment:
    """The radiance function skylibs integrates, as our bitmap: its row j at theta = pi j / H (ours at
    pi j / (H - 1)) and its column i at u = i / W (ours at (i + 1/2) / W: a half-texel yaw)."""
    h = env.height
    rows = np.clip(np.arange(h) * h / (h - 1), 0, h - 1)
    lo = np.floor(rows).astype(int)
    hi = np.minimum(lo + 1, h - 1)
    f = (rows - lo)[:, None, None]
    moved = Environment(env.bitmap[lo] * (1 - f) + env.bitmap[hi] * f, env.to_world, env.name)
    return moved.with_rotation(cv.rotation_matrix([0, 1, 0], 180.0 / env.width))


@pytest.mark.parametrize("envmap", ["courtyard", "city"])
def test_skylibs_on_bundled_maps_is_our_projection_up_to_its_texel_placement(skylibs_python, tmp_path, envmap):
    env = load_environment(envmap)
    got = _skylibs(skylibs_python, env.bitmap, 2, tmp_path)
    ours = project(env, 2).values
    placed = project(as_skylibs_places_it(env), 2).values
    shift = np.linalg.norm(placed - ours) / np.linalg.norm(ours)
    assert np.linalg.norm(got - placed) / np.linalg.norm(ours) < PLACEMENT_SHARE * shift
