"""Cross-install byte identity (issue 17): a cold sweep and a cold GT give the same bytes on two installs.

Install 1 is this interpreter's (with the optional extras: sphericart,
threadpoolctl, dask, ...), run with one Dr.Jit thread and the BLAS/OpenMP
thread variables set to 1. Install 2 is a fresh virtual environment holding
only shbench's required dependencies (the closure of ``[project]
dependencies`` in pyproject.toml, no extras), run with two Dr.Jit threads and
the thread variables unset. The packages are linked from this interpreter's
site-packages, so both installs run the very same versions and the test
isolates what it is about -- extras and thread settings -- from version
drift, and needs no network (a pip download of the same set took minutes).

The sweep is small but race-revealing: 64^2 GTs at 256 spp (mi.render's film
gave different bytes on 3 of 3 such renders), the exact reference, MC and
quadrature, representations, PRT and rotations.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import sysconfig
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

from test_determinism_probe import EXTRAS, THREAD_VARS, run_probe

ROOT = Path(__file__).resolve().parents[1]

SWEEP = """
name = "determinism"
envmaps = ["city"]
scenes = ["sphere", "donut"]
degrees = [0, 1, 2, 4]
seeds = 2
representations = ["sh-l2", "zh3", "ambient-cube-nnls", "sg6-ls"]
representation_scenes = ["donut"]

[quadrature]
enabled = true
windows = ["none", "hann"]

[mc]
samplers = ["uniform", "importance"]
samples = [1000]
windows = ["none"]

[ground_truth]
spp = 256
max_spp = 256
resolution = 64
subpixel = 2
reference = "auto"

[prt]
scenes = ["donut"]
envmaps = ["city"]
transports = ["shadowed", "interreflected"]
methods = ["quadrature"]
windows = ["none"]
rays = 16
bounces = -1

[rotations]
angles = [90]   # one rotated GT render (each angle is one)
scenes = ["sphere"]
envmaps = ["city"]
degrees = [2]

[report]
image_degrees = [2]
perceptual = "none"
"""


def _required_closure() -> list[metadata.Distribution]:
    """The installed distributions shbench needs without extras (pyproject's dependencies, recursively)."""
    from packaging.requirements import Requirement

    todo = list(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"])
    seen: dict[str, metadata.Distribution] = {}
    while todo:
        req = Requirement(todo.pop())
        if req.marker is not None and not req.marker.evaluate({"extra": ""}):
            continue
        key = re.sub(r"[-_.]+", "-", req.name).lower()
        if key in seen:
            continue
        seen[key] = dist = metadata.distribution(req.name)
        todo.extend(dist.requires or [])
    return list(seen.values())


def make_bare_install(folder: Path) -> Path:
    """A venv at ``folder`` with only the required dependencies (linked from this install); its python."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True, timeout=120)
    python = folder / "bin" / "python"
    target = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                 capture_output=True, text=True, check=True).stdout.strip())
    source = Path(sysconfig.get_paths()["purelib"])
    for dist in _required_closure():
        tops = {Path(str(f)).parts[0] for f in dist.files or () if not str(f).startswith("..")}
        for top in tops - {"__pycache__"}:
            if (source / top).exists() and not (target / top).exists():
                (target / top).symlink_to(source / top)
    return python


@pytest.fixture(scope="module")
def bare_python(tmp_path_factory):
    python = make_bare_install(tmp_path_factory.mktemp("bare") / "venv")
    probe = "import importlib.util as u; print(' '.join(m for m in %r if u.find_spec(m)))" % (EXTRAS,)
    found = subprocess.run([str(python), "-c", probe], capture_output=True, text=True, check=True).stdout.split()
    assert found == [], f"the bare install sees extras: {found}"
    return str(python)


def _env(changes: dict, cache: Path) -> dict:
    # GIT_DIR pinned: the provenance's git commit is an input, and a checkout shared with other work
    # can move HEAD between the two sweeps (then results.parquet's metadata would differ, rightly)
    env = dict(os.environ, SHBENCH_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT), GIT_DIR=str(cache / "no-git"))
    for name in THREAD_VARS:
        env.pop(name, None)
    env.update({k: str(v) for k, v in changes.items()})
    return env


INSTALL_1 = {"SHBENCH_THREADS": 1, "OPENBLAS_NUM_THREADS": 1, "OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1}
INSTALL_2 = {"SHBENCH_THREADS": 2}


def _cold_sweep(python: str, changes: dict, folder: Path) -> Path:
    config = folder / "sweep.toml"
    folder.mkdir(parents=True)
    config.write_text(SWEEP)
    out = folder / "out"
    result = subprocess.run([python, "-m", "harness", "sweep", str(config), "-o", str(out), "--quiet"], cwd=ROOT,
                            env=_env(changes, folder / "cache"), capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    return out


def _without_timings(csv_text: str) -> list[list[str]]:
    """Rows of a CSV without its wall-time columns (``*_seconds``), which differ by design."""
    import csv
    import io

    rows = list(csv.reader(io.StringIO(csv_text)))
    keep = [i for i, name in enumerate(rows[0]) if not name.endswith("seconds")]
    return [[row[i] for i in keep] for row in rows]


def _parquet_difference(a: Path, b: Path) -> str:
    """What differs between two results.parquet files: the rows, or which provenance keys."""
    import json

    import pyarrow.parquet as pq

    ta, tb = pq.read_table(a), pq.read_table(b)
    pa_, pb_ = (json.loads((t.schema.metadata or {}).get(b"shbench.provenance", b"{}")) for t in (ta, tb))
    keys = sorted(k for k in set(pa_) | set(pb_) if pa_.get(k) != pb_.get(k))
    return f"results.parquet differs: rows equal {ta.equals(tb)}, provenance keys differing {keys}"


@pytest.mark.slow
def test_cold_sweep_is_the_same_bytes_on_two_installs_and_thread_settings(bare_python, tmp_path):
    one = _cold_sweep(sys.executable, INSTALL_1, tmp_path / "one")
    two = _cold_sweep(bare_python, INSTALL_2, tmp_path / "two")
    assert (one / "results.csv").read_bytes() == (two / "results.csv").read_bytes()
    assert len((one / "results.csv").read_text().splitlines()) > 50
    if (one / "results.parquet").exists() or (two / "results.parquet").exists():
        a, b = (one / "results.parquet").read_bytes(), (two / "results.parquet").read_bytes()
        assert a == b, _parquet_difference(one / "results.parquet", two / "results.parquet")
    assert _without_timings((one / "rotations.csv").read_text()) == _without_timings((two / "rotations.csv").read_text())


@pytest.mark.slow
def test_every_stage_is_the_same_bytes_on_two_installs(bare_python):
    """The stage probe of test_determinism (GT, G-buffer, projection, shading, rotation, PRT) on both installs."""
    one = run_probe(INSTALL_1)
    two = run_probe(INSTALL_2, python=bare_python)
    assert two["extras"] == [] and one["threads"] == 1 and two["threads"] == 2
    assert [k for k in one if k not in ("threads", "extras") and one[k] != two[k]] == []


@pytest.mark.slow
def test_cold_gt_render_is_the_same_bytes_on_two_installs(bare_python, tmp_path):
    """``shbench render --no-cache`` (sphere, city, 64^2, 256 spp, subpixel 2): every EXR byte for byte."""
    outputs = []
    for python, changes, name in ((sys.executable, INSTALL_1, "one"), (bare_python, INSTALL_2, "two")):
        out = tmp_path / name
        result = subprocess.run([python, "-m", "harness", "render", "--scene", "sphere", "--envmap", "city",
                                 "--resolution", "64", "--spp", "256", "--subpixel", "2", "--degree", "2",
                                 "--no-cache", "-o", str(out)], cwd=ROOT, env=_env(changes, tmp_path / "cache"),
                                capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, result.stderr[-3000:]
        outputs.append(out)
    images = sorted(p.name for p in outputs[0].glob("*.exr"))
    assert "gt.exr" in images and images == sorted(p.name for p in outputs[1].glob("*.exr"))
    for name in images:  # the GT, the SH image and their error images
        assert (outputs[0] / name).read_bytes() == (outputs[1] / name).read_bytes(), name
