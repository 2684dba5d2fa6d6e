"""The hypothesis-testing diagnosis (harness/scoring/diagnosis.py): each mistake is named with its fitted parameter.

Predictions are made independently of the hypothesis that must name them where
possible: the 37 degree yaw is the exact projection of the *rotated map*
(``Environment.with_rotation``), not an SH rotation of the coefficients; the
Babylon.js clamp cases come from Babylon's own code under Node (skipped without
node, failed under CI=true, as tests/test_node_engines.py).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from harness.conventions import rotation_matrix, sh_lm
from harness.engines.base import transform
from harness.envmap import load_environment
from harness.envmap.environment import Environment
from harness.projection import project
from harness.scoring.diagnosis import (BABYLON_MAX_HDRI_VALUE, MODEL_TOLERANCE, diagnose_prediction,
                                       diagnose_predictions, simulate_pipeline)

YAW_TOLERANCE_DEGREES = 2.0  # the requirement for a 37 degree yaw
FIT_PRECISION = 1e-7  # fitted parameters (window cutoffs, yaw) are refined by Brent to about 1e-10: residuals to ~1e-8


@pytest.fixture(scope="module")
def sunset():
    return load_environment("sunset")  # a low sun: every band is non-zero


@pytest.fixture(scope="module")
def truth(sunset):
    return project(sunset, 2).values


def _bands(weights, n=9):
    return np.array([weights[sh_lm(i)[0]] for i in range(n)])[:, None]


def lamp_studio() -> Environment:
    """studio (peak 1.2e2) with three small lamps: 22 texels above Babylon's 4096 clamp, peak 3.4e4.

    An honest stand-in for DESIGN.md 8's held-out indoor HDRI (peak 3.4e4, 22 texels above the clamp),
    on which the lost-energy-at-the-brightest-texel model found nothing: the energy is lost at three spots.
    """
    base = load_environment("studio")
    b = np.array(base.bitmap)
    h, w = b.shape[:2]
    offsets = [(0, 0), (0, 1), (1, 0), (1, 1), (0, -1), (-1, 0), (1, -1), (-1, 1)]
    for (row, col, count), peak in zip([(0.30, 0.20, 8), (0.25, 0.55, 7), (0.40, 0.85, 7)], (3.4e4, 2.0e4, 1.2e4)):
        for k, (dj, di) in enumerate(offsets[:count]):
            b[int(row * h) + dj, int(col * w) + di] = peak * (1 - 0.08 * k) * np.array([1.0, 0.95, 0.85])
    return Environment(b, name="studio-lamps", source="studio + 22 lamp texels (tests/test_scoring_diagnosis.py)")


@pytest.mark.parametrize("degree", [2, 4])
def test_a_37_degree_yaw_is_fitted(sunset, degree):
    truth = project(sunset, degree).values
    yawed = project(sunset.with_rotation(rotation_matrix([0, 1, 0], 37.0)), degree).values
    d = diagnose_prediction(yawed, truth)
    assert d.hypothesis == "yaw", d.text()
    assert abs(d.parameters["yaw_degrees"] - 37.0) <= YAW_TOLERANCE_DEGREES, d.parameters
    assert "37 deg yaw" in d.warning() and "frame mismatch" in d.warning()


def test_a_noisy_yawed_prediction_is_fitted_within_its_noise(sunset, truth):
    """1 % relative Gaussian noise on a 37 degree yaw: still a yaw, within 2 degrees, improvement stated."""
    rng = np.random.default_rng(5)
    yawed = project(sunset.with_rotation(rotation_matrix([0, 1, 0], 37.0)), 2).values
    level = 0.01
    noise = rng.normal(size=yawed.shape) * level * np.linalg.norm(truth) / math.sqrt(yawed.size)
    d = diagnose_prediction(yawed + noise, truth, noise=level)
    assert d.hypothesis == "yaw" and abs(d.parameters["yaw_degrees"] - 37.0) <= YAW_TOLERANCE_DEGREES, d.text()
    assert d.improvement > 2 and 0 < d.explained_fraction < 1
    assert "x better after a" in d.warning()


@pytest.mark.parametrize("name, broken, hypothesis, phrase", [
    ("odd-band flip", lambda c: c * _bands([1, -1, 1]), "odd bands negated", "d -> -d"),
    ("Condon-Shortley", lambda c: c * np.array([1, -1, 1, -1, 1, -1, 1, -1, 1.0])[:, None], "condon-shortley",
     "Condon-Shortley"),
    ("mirror x", lambda c: transform(c, np.diag([-1.0, 1, 1])), "mirror", "u -> 1 - u"),
    ("mirror z", lambda c: transform(c, np.diag([1.0, 1, -1])), "mirror", "u -> 1/2 - u"),
    ("Z-up", lambda c: transform(c, np.array([[1.0, 0, 0], [0, 0, 1], [0, 1, 0]])), "frame", "prediction's +Z"),
    ("BGR", lambda c: c[:, ::-1], "channel order", "RGB -> BGR"),
    ("x pi", lambda c: c * math.pi, "scale", "a factor pi"),
    ("/ 4 pi", lambda c: c / (4 * math.pi), "scale", "a factor 1/(4 pi)"),
    ("exposure", lambda c: c * 0.7, "scale", "global scale of 0.7"),
    ("irradiance", lambda c: c * _bands([math.pi, 2 * math.pi / 3, math.pi / 4]), "band factors", "Ahat_l"),
    ("Hann", lambda c: c * _bands(0.5 * (1 + np.cos(np.pi * np.arange(3) / 3))), "window", "Hann window, cutoff 3"),
    ("truncated", lambda c: c * _bands([1, 1, 0]), "truncation", "degree 1"),
])
def test_each_mistake_is_named_with_its_parameter(truth, name, broken, hypothesis, phrase):
    d = diagnose_prediction(broken(truth), truth)
    assert d.hypothesis == hypothesis and not d.unexplained, f"{name}: {d.text()}"
    assert phrase in d.warning(), f"{name}: {d.warning()}"
    assert d.residual <= FIT_PRECISION * d.given


def test_agreement_within_the_noise_is_none_and_noise_is_unexplained(truth):
    rng = np.random.default_rng(1)
    small = truth + 1e-4 * np.linalg.norm(truth) * rng.normal(size=truth.shape) / math.sqrt(truth.size)
    d = diagnose_prediction(small, truth)
    assert d.hypothesis == "none" and d.warning() == ""
    junk = truth + 0.5 * np.linalg.norm(truth) * rng.normal(size=truth.shape) / math.sqrt(truth.size)
    d = diagnose_prediction(junk, truth)
    assert d.unexplained and d.hypothesis == "unexplained", d.text()
    assert len(d.residual_per_band) == 3
    assert math.isclose(math.sqrt(sum(r * r for r in d.residual_per_band)), d.given, rel_tol=1e-12)
    assert "unexplained" in d.warning() and "per band" in d.warning()


def test_the_lamp_map_is_the_design_notes_case():
    env = lamp_studio()
    assert env.bitmap.max() == pytest.approx(3.4e4)
    assert int(np.sum(np.any(env.bitmap > BABYLON_MAX_HDRI_VALUE, axis=-1))) == 22


@pytest.mark.parametrize("map_name", ["city", "studio-lamps"])
def test_the_babylon_pipeline_is_named_with_its_face_size(map_name):
    """The Babylon port at 256^2 faces, applied to either map, is named (and its face size fitted)."""
    env = load_environment("city") if map_name == "city" else lamp_studio()
    truth = project(env, 2).values
    prediction = simulate_pipeline(env, "babylon", 256, 2)
    assert np.linalg.norm(prediction - truth) / np.linalg.norm(truth) > MODEL_TOLERANCE  # far beyond "none"
    d = diagnose_prediction(prediction, truth, truth_env=env, convention="babylon")
    assert d.hypothesis == "babylon clamp" and d.parameters["face_size"] == 256, d.text()
    assert "4096" in d.warning() and "energy lost" in d.warning()


# ----------------------------------------------------------------------- Babylon.js's own code under Node

ROOT = Path(__file__).resolve().parents[1]


def _node() -> str:
    node = shutil.which("node")
    missing = None
    if node is None:
        missing = "node is not installed (Debian: apt-get install nodejs npm; run.sh does it as root)"
    elif not (ROOT / "node_modules" / "@babylonjs" / "core").is_dir():
        missing = "node_modules lacks @babylonjs/core: run `npm ci` (bash run.sh setup does)"
    if missing:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true but {missing}")
        pytest.skip(missing)
    return node


def _babylon_probe(node, env, size, tmp_path) -> np.ndarray:
    """Babylon's harmonics (default MAX_HDRI_VALUE) converted to ours, via tests/node/engines.mjs."""
    from harness.engines import FORMATS

    path = tmp_path / "equirect.f32"
    np.ascontiguousarray(env.bitmap, np.float32).tofile(path)
    out = subprocess.run([node, str(ROOT / "tests" / "node" / "engines.mjs"), "babylon", str(path), str(env.width),
                          str(env.height), str(size), "clamp"], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    return FORMATS["babylon"].to_ours(np.array(json.loads(out.stdout)["harmonics"]), "harmonics")


@pytest.mark.parametrize("map_name", ["city", "studio-lamps"])
def test_babylons_own_clamp_is_named_on_both_maps(map_name, tmp_path):
    """Babylon 9.37's own ConvertPanoramaToCubemap + ConvertCubeMapToSphericalPolynomial (default clamp at
    4096) on the sunny city and on the lamp map: both named, by the scorer's diagnosis and the gate's line.
    Before the hypotheses the gate said "no known convention mistake explains it" on the lamp map."""
    from harness.gate.external import diagnosis_text

    node = _node()
    env = load_environment("city") if map_name == "city" else lamp_studio()
    truth = project(env, 2).values
    real = _babylon_probe(node, env, 256, tmp_path)
    port = simulate_pipeline(env, "babylon", 256, 2)
    assert np.linalg.norm(port - real) / np.linalg.norm(truth) < 1e-10  # the port is Babylon's arithmetic
    d = diagnose_prediction(real, truth, truth_env=env, convention="babylon")
    assert d.hypothesis == "babylon clamp" and d.parameters["face_size"] == 256, d.text()
    line = diagnosis_text(real, truth, env=env)
    assert "4096" in line and "energy lost at the map's brightest spot" in line, line


# ----------------------------------------------------------------------- sets: one parameter for all predictions

@pytest.fixture(scope="module")
def bundled():
    names = ["city", "courtyard", "forest", "studio", "sunset"]
    envs = [load_environment(n) for n in names]
    return envs, [project(e, 2).values for e in envs]


def test_a_set_shares_its_fitted_yaw(bundled):
    envs, truths = bundled
    yawed = [project(e.with_rotation(rotation_matrix([0, 1, 0], -90.0)), 2).values for e in envs]
    d = diagnose_predictions(yawed, truths)
    assert d.hypothesis == "yaw" and d.n_predictions == 5 and not d.unexplained
    assert abs(d.parameters["yaw_degrees"] + 90.0) <= YAW_TOLERANCE_DEGREES, d.text()


def test_a_yaw_under_an_estimators_own_error_is_a_partial_explanation(bundled):
    """Each prediction 25 % off (its own error, random per map) and all yawed 37 deg: the yaw is named as a
    partial explanation -- it brings them twice as close or more, but not within the noise -- and fitted
    within 4 sigma of the yaw's least-squares uncertainty, sigma = s / |dT(theta) t / dtheta| (s the error's
    per-component standard deviation, the derivative over the pooled, normalised truths)."""
    envs, truths = bundled
    rng = np.random.default_rng(11)
    level = 0.25
    predictions = []
    for t in truths:
        error = rng.normal(size=t.shape)
        predictions.append(transform(t + level * np.linalg.norm(t) * error / np.linalg.norm(error),
                                     rotation_matrix([0, 1, 0], 37.0)))
    d = diagnose_predictions(predictions, truths)
    assert d.unexplained and d.partial and d.hypothesis == "yaw", d.text()
    step = 1e-4  # degrees, for the derivative
    slope = np.concatenate([(transform(t, rotation_matrix([0, 1, 0], 37.0 + step))
                             - transform(t, rotation_matrix([0, 1, 0], 37.0))) / step / np.linalg.norm(t)
                            for t in truths], axis=1)
    sigma = level / math.sqrt(truths[0].size) / np.linalg.norm(slope)  # degrees
    assert abs(d.parameters["yaw_degrees"] - 37.0) <= 4 * sigma, (d.parameters["yaw_degrees"], sigma)
    assert d.improvement >= 2 and "not the whole story" in d.warning()


def test_babylon_on_a_set_of_maps_shares_its_face_size(bundled):
    envs, truths = bundled
    clamped = [simulate_pipeline(e, "babylon", 128, 2) for e in envs]
    d = diagnose_predictions(clamped, truths, truth_envs=envs, convention="babylon")
    assert d.hypothesis == "babylon clamp" and d.parameters["face_size"] == 128, d.text()
    assert "2 of 5 maps exceed it" in d.description
