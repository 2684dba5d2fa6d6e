"""The release artefacts: an sdist and a wheel that pass ``twine check``, carry the licences and the
bundled data, and install (from the sdist, not the checkout) into a fresh venv that runs from any folder.

The fast tests check the single version source and the citation file; the slow ones build.
"""

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import tomllib
import zipfile
from pathlib import Path

import pytest

import harness

ROOT = Path(__file__).resolve().parents[1]
COPY = ("harness", "envmaps", "scenes", "configs", "tests/baselines", "pyproject.toml", "setup.py",
        "MANIFEST.in", "README.md", "LICENSE", "THIRD_PARTY.md", "CHANGELOG.md", "CITATION.cff")
DATA_FOLDERS = ("envmaps", "scenes", "configs", "tests/baselines")  # = setup.py's, = harness.data.DATA_FOLDERS
LICENCE_FILES = ("LICENSE", "THIRD_PARTY.md")  # = pyproject's license-files
PACKAGE_DATA = ("harness/representations/paper_probulator_results.json",)  # read at run time, beside the code
SKIP = shutil.ignore_patterns("__pycache__", "*.pyc", "_data", ".*")
VERSION = harness.__version__


# --------------------------------------------------------------------------- one version source (fast)

def test_the_version_has_one_source():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in project["project"], "pyproject.toml must not repeat the version"
    assert "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "harness.__version__"}
    # setuptools reads the attribute without importing harness (which needs numpy, drjit, ...) only when
    # it is a plain literal assignment
    assert re.search(r'^__version__ = "[0-9]+\.[0-9]+\.[0-9]+[^"]*"$', (ROOT / "harness/__init__.py").read_text(),
                     re.MULTILINE)


def test_version_flag_prints_the_package_version(capsys):
    from harness.cli import main

    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out == f"shbench {VERSION}\n"


def test_changelog_and_citation_name_the_version():
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert "## [Unreleased]" in changelog
    assert re.search(rf"^## \[{re.escape(VERSION)}\] - \d{{4}}-\d{{2}}-\d{{2}}$", changelog, re.MULTILINE), \
        f"CHANGELOG.md has no section for {VERSION}"
    citation = (ROOT / "CITATION.cff").read_text()
    assert re.search(r'^cff-version: 1\.2\.0$', citation, re.MULTILINE)
    assert re.search(rf'^version: "{re.escape(VERSION)}"$', citation, re.MULTILINE), \
        f"CITATION.cff's version is not {VERSION}"


def test_citation_is_valid_cff():
    """``cffconvert --validate`` (not a dependency: skipped where it is not installed)."""
    cffconvert = shutil.which("cffconvert", path=str(Path(sys.executable).parent)) or shutil.which("cffconvert")
    if cffconvert is None:
        pytest.skip("cffconvert is not installed (pip install cffconvert)")
    out = subprocess.run([cffconvert, "--validate", "-i", str(ROOT / "CITATION.cff")], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


# --------------------------------------------------------------------------- built distributions (slow)

@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A copy of the checkout's distributed files (the build writes build/ and *.egg-info beside them)."""
    base = tmp_path_factory.mktemp("release")
    src = base / "src"
    for item in COPY:
        origin, target = ROOT / item, src / item
        target.parent.mkdir(parents=True, exist_ok=True)
        if origin.is_dir():
            shutil.copytree(origin, target, ignore=SKIP)
        else:
            shutil.copy2(origin, target)
    return src


@pytest.fixture(scope="module")
def distributions(source):
    """``python -m build``: the sdist, then the wheel built from that sdist (so the sdist must be complete)."""
    if importlib.util.find_spec("build") is None:
        pytest.fail("the 'build' package is missing: pip install -e '.[test]'")
    dist = source.parent / "dist"
    out = subprocess.run([sys.executable, "-m", "build", "--outdir", str(dist), str(source)],
                         capture_output=True, text=True, timeout=900)
    if out.returncode != 0:
        pytest.fail(f"python -m build failed:\n{out.stdout[-4000:]}\n{out.stderr[-4000:]}")
    sdists, wheels = sorted(dist.glob("*.tar.gz")), sorted(dist.glob("*.whl"))
    assert [p.name for p in sdists] == [f"shbench-{VERSION}.tar.gz"], sdists
    assert [p.name for p in wheels] == [f"shbench-{VERSION}-py3-none-any.whl"], wheels
    return sdists[0], wheels[0]


def _data_files(source):
    """Repository-relative paths of every bundled data file of the copied checkout."""
    return sorted(str(p.relative_to(source)) for folder in DATA_FOLDERS for p in (source / folder).rglob("*")
                  if p.is_file())


@pytest.mark.slow
def test_distributions_pass_twine_and_carry_licences_and_data(distributions, source):
    sdist, wheel = distributions
    if importlib.util.find_spec("twine") is None:
        pytest.fail("the 'twine' package is missing: pip install -e '.[test]'")
    check = subprocess.run([sys.executable, "-m", "twine", "check", "--strict", str(sdist), str(wheel)],
                           capture_output=True, text=True, timeout=300)
    assert check.returncode == 0, check.stdout + check.stderr

    data = _data_files(source)
    assert any(p.endswith(".exr") for p in data) and "scenes/suzanne.ply" in data and "tests/baselines/gate.json" in data
    top = f"shbench-{VERSION}/"
    with tarfile.open(sdist) as tar:
        in_sdist = {name.removeprefix(top) for name in tar.getnames()}
    missing = sorted({*LICENCE_FILES, "CHANGELOG.md", "CITATION.cff", "setup.py", *PACKAGE_DATA, *data} - in_sdist)
    assert not missing, f"the sdist lacks {missing} (MANIFEST.in)"

    with zipfile.ZipFile(wheel) as whl:
        in_wheel = set(whl.namelist())
        metadata = whl.read(f"shbench-{VERSION}.dist-info/METADATA").decode()
    info = f"shbench-{VERSION}.dist-info/licenses/"
    expected = {info + name for name in LICENCE_FILES} | {"harness/_data/" + p for p in data} | set(PACKAGE_DATA)
    missing = sorted(expected - in_wheel)
    assert not missing, f"the wheel lacks {missing}"
    assert f"\nVersion: {VERSION}\n" in metadata
    assert "\nLicense-Expression: BSD-3-Clause\n" in metadata
    for name in LICENCE_FILES:
        assert f"\nLicense-File: {name}\n" in metadata


@pytest.fixture(scope="module")
def installed(distributions):
    """A fresh venv with shbench pip-installed (not editable) from the sdist.

    The dependencies come from the running interpreter's site-packages through a
    .pth path line (which does not run that folder's own .pth files, so the
    editable install there stays invisible): nothing is downloaded but the
    build backend that pip builds the sdist with (setuptools, usually from pip's cache).
    """
    sdist, _ = distributions
    venv = sdist.parent.parent / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True).stdout.strip()
    Path(purelib, "_shbench_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    out = subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", str(sdist)],
                         capture_output=True, text=True, timeout=900)
    if out.returncode != 0:
        pytest.fail(f"pip install of the sdist failed:\n{out.stdout}\n{out.stderr}")
    return venv


def run(venv, args, cwd):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    return subprocess.run([str(venv / "bin" / "shbench"), *args], cwd=cwd, capture_output=True, text=True,
                          env=env, timeout=900)


def _harness_version(path):
    """The ``harness_version`` of a JSON file's ``provenance``."""
    return json.loads(Path(path).read_text())["provenance"]["harness_version"]


def _python(venv, code, cwd):
    return subprocess.run([str(venv / "bin" / "python"), "-c", code], cwd=cwd, capture_output=True, text=True)


@pytest.mark.slow
def test_sdist_install_carries_the_data_and_runs_anywhere(installed, tmp_path):
    venv = installed
    where = _python(venv, "import harness, harness.data as d, importlib.metadata as m;"
                          "print(harness.__file__); print(d.data_root()); print(m.version('shbench'))", tmp_path)
    assert where.returncode == 0, where.stderr
    package, data_root, metadata_version = where.stdout.split()
    assert str(ROOT) not in package, "the test must exercise the installed copy, not the checkout"
    assert data_root.endswith(os.path.join("harness", "_data"))
    assert metadata_version == VERSION

    version = run(venv, ["--version"], tmp_path)
    assert (version.returncode, version.stdout) == (0, f"shbench {VERSION}\n"), version.stderr
    module = subprocess.run([str(venv / "bin" / "python"), "-m", "harness", "--version"], cwd=tmp_path,
                            capture_output=True, text=True)
    assert (module.returncode, module.stdout) == (0, f"shbench {VERSION}\n"), module.stderr

    listing = run(venv, ["envmaps"], tmp_path)
    assert listing.returncode == 0, listing.stderr
    for name in ("city", "courtyard", "forest", "studio", "sunset"):
        assert name in listing.stdout
    project = run(venv, ["project", "city", "-L", "1", "-o", "city.json"], tmp_path)
    assert project.returncode == 0, project.stderr
    assert (tmp_path / "city.json").is_file()
    render = run(venv, ["render", "--scene", "sphere", "--envmap", "studio", "-L", "1", "--spp", "8",
                        "--resolution", "8"], tmp_path)
    assert render.returncode == 0, render.stderr
    assert (tmp_path / "reports" / "render").is_dir(), "default output goes under the current folder"
    # the default configs load (the gate's regression baseline resolves inside the package)
    configs = _python(venv, "from harness.gate import load_config; from harness.sweep import load_config as s;"
                            "c = load_config(); print(c.regression.baseline.is_file()); s()", tmp_path)
    assert configs.returncode == 0 and configs.stdout.strip() == "True", configs.stderr
    # Probulator's numbers ship beside the code that reads them
    probulator = _python(venv, "from harness.representations.paper_probulator import load_results;"
                               "print(sorted(load_results())[0])", tmp_path)
    assert probulator.returncode == 0, probulator.stderr

    sweep = run(venv, ["sweep", "--quick", "--quiet"], tmp_path)
    assert sweep.returncode == 0, sweep.stderr[-4000:]
    results = tmp_path / "reports" / "latest" / "results.json"
    assert (tmp_path / "reports" / "latest" / "report.html").is_file()
    assert _harness_version(results) == VERSION

    gate = run(venv, ["gate", "--quiet"], tmp_path)
    assert gate.returncode == 0, gate.stdout[-4000:] + gate.stderr[-4000:]
    assert (tmp_path / "reports" / "gate" / "gate.json").is_file()
    assert _harness_version(tmp_path / "reports" / "gate" / "gate.json") == VERSION
