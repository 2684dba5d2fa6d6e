"""``shbench project`` / ``envmaps`` and the libLLVM check, as a user runs them."""

import glob
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from reference import brute_force_projection

from harness.cli import main
from harness.conventions import SH_CONVENTION

SHBENCH = [sys.executable, "-m", "harness.cli"]


def test_project_prints_json(capsys):
    assert main(["project", "studio", "--degree", "2"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["degree"] == 2 and doc["method"] == "quadrature" and doc["convention"] == SH_CONVENTION
    assert np.asarray(doc["coefficients"]).shape == (9, 3)


def test_project_writes_file_and_matches_independent_quadrature(tmp_path):
    from harness.envmap import load_environment

    out = tmp_path / "c.json"
    assert main(["project", "sunset", "--degree", "3", "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    ref = brute_force_projection(load_environment("sunset"), 3, gauss_points=2)
    np.testing.assert_allclose(doc["coefficients"], ref, rtol=0, atol=1e-4 * np.abs(ref).max())


def test_project_mc(tmp_path, capsys):
    assert main(["project", "studio", "--degree", "1", "--method", "mc", "--sampler", "sobol", "--samples", "500", "--seed", "3"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert (doc["sampler"], doc["samples"], doc["seed"]) == ("sobol", 500, 3)


@pytest.mark.parametrize("argv,message", [
    (["project", "nosuch", "--degree", "2"], "unknown envmap 'nosuch'"),
    (["project", "city", "--degree", "-3"], "degree must be in"),
    (["project", "city", "--degree", "2", "--method", "mc", "--samples", "0"], "samples must be"),
])
def test_project_user_errors_are_one_line(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_envmaps_listing(capsys):
    assert main(["envmaps"]) == 0
    out = capsys.readouterr().out
    for name in ("city", "courtyard", "forest", "studio", "sunset"):
        assert name in out
    assert "1024x512" in out


def _run_with_llvm(path):
    env = dict(os.environ, DRJIT_LIBLLVM_PATH=path)
    return subprocess.run(SHBENCH + ["project", "studio", "--degree", "1", "--method", "mc", "--samples", "10"],
                          env=env, capture_output=True, text=True, timeout=120)


def test_missing_libllvm_is_a_clear_error(tmp_path):
    result = _run_with_llvm(str(tmp_path / "libLLVM-missing.so"))
    assert result.returncode == 2
    assert "found no libLLVM" in result.stderr and "apt-get install libllvm19" in result.stderr
    assert "Traceback" not in result.stderr


OLD_LLVM = sorted(glob.glob("/usr/lib/*/libLLVM-1[56].so*"))  # 14 is refused by drjit itself


@pytest.mark.skipif(not OLD_LLVM, reason="no libLLVM 15-16 on this machine to provoke the abort")
def test_too_old_libllvm_is_refused_before_any_kernel():
    result = _run_with_llvm(OLD_LLVM[0])
    assert result.returncode == 2, result.stderr
    assert "needs >= 17" in result.stderr and "Traceback" not in result.stderr
