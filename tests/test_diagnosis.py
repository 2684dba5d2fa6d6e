"""The gate's diagnosis names the mistake: one test per known case, and the line printed on stdout."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from harness.cli import main
from harness.conventions import rotation_matrix, sh_lm
from harness.envmap import load_environment
from harness.gate.external import ExternalCoefficients, _brightest_direction, diagnosis_text, from_ours
from harness.projection import project
from harness.sh.basis import sh_basis


@pytest.fixture(scope="module")
def env():
    return load_environment("sunset")  # a low sun: every band is non-zero


@pytest.fixture(scope="module")
def exact(env):
    return project(env, 2).values


def _bands(weights):
    return np.array([weights[sh_lm(i)[0]] for i in range(9)])[:, None]


def _yawed(c, degrees):
    from harness.engines.base import transform

    return transform(c, rotation_matrix([0, 1, 0], degrees))


@pytest.mark.parametrize("name, broken, named", [
    ("odd-band flip", lambda c: c * _bands([1, -1, 1]), "flipped directions (d -> -d"),
    ("yaw +90", lambda c: _yawed(c, 90), "the map turned +90 deg about +Y (u -> u - 1/4)"),
    ("yaw -90", lambda c: _yawed(c, -90), "the map turned -90 deg about +Y (u -> u + 1/4)"),
    ("yaw 180", lambda c: _yawed(c, 180), "the map turned half-way"),
    ("BGR", lambda c: c[:, ::-1], "swapped channels (the file holds BGR"),
    ("GRB", lambda c: c[:, [1, 0, 2]], "swapped channels (the file holds GRB"),
    ("pi too large", lambda c: c * math.pi, "a factor pi too large"),
    ("1/pi too many", lambda c: c / math.pi, "a factor 1/pi too many"),
    ("Condon-Shortley", lambda c: c * np.array([1, -1, 1, -1, 1, -1, 1, -1, 1.0])[:, None], "Condon-Shortley"),
])
def test_each_mistake_is_named(env, exact, name, broken, named):
    text = diagnosis_text(broken(exact), exact, env=env)
    assert named in text, f"{name}: {text}"
    assert "brings that to" in text


@pytest.mark.parametrize("family, weights, named, parameter", [
    ("hann", lambda l: 0.5 * (1 + np.cos(np.pi * l / 3)), "a Hann window, cutoff 3", None),
    ("lanczos", lambda l: np.sinc(l / 4), "a Lanczos window, cutoff 4", None),
    ("sinc4", lambda l: np.sinc(l / 7.5) ** 4, "cmgen's sinc^4 window", 7.5),
])
def test_windows_are_named_with_their_strength(env, exact, family, weights, named, parameter):
    windowed = exact * _bands(weights(np.arange(3.0)))
    text = diagnosis_text(windowed, exact, env=env)
    assert named in text and "no convention mistake" in text, text
    if parameter is not None:
        assert f"cutoff {parameter:.3g}" in text, text


def test_lost_energy_at_the_sun_is_named_with_the_missing_fraction(env, exact):
    """Band 0 low, the shape right: 25 % of l00 removed at the brightest texel (what a clamp does)."""
    y = sh_basis(_brightest_direction(env)[None], 2)[0]
    clamped = exact - np.outer(y, 0.25 * exact[0] / y[0])
    text = diagnosis_text(clamped, exact, env=env)
    assert "band 0 is 25 % low" in text and "energy lost" in text, text
    assert "4096" in text and "cmgen" in text  # sunset peaks above 4096: both engines' causes are possible
    filament = ExternalCoefficients(clamped, from_ours(clamped, "filament"), "filament", None, "x", "shader")
    text = diagnosis_text(clamped, exact, env=env, external=filament)
    assert "cmgen" in text and "4096" not in text, text


def test_yaw_and_a_convention_mixup_are_named_together_when_the_data_cannot_tell(env, exact):
    """three.js numbers read as ours are exactly our coefficients yawed by +90 degrees: both are named."""
    three = from_ours(exact, "three.js")
    brought = ExternalCoefficients(three, three, "ours", None, "x", "radiance")
    text = diagnosis_text(three, exact, env=env, external=brought)
    assert "the map turned +90 deg" in text and "three.js coefficients given as ours" in text, text
    assert "cannot tell these apart" in text


def test_a_convention_mixup_without_a_yaw_twin_is_named_alone(env, exact):
    """Babylon harmonics read as three.js: a mirror, Condon-Shortley signs and Ahat/pi -- no yaw explains it."""
    from harness.gate.external import to_ours

    babylon = from_ours(exact, "babylon")

    converted = to_ours(babylon, "three.js")
    brought = ExternalCoefficients(converted, babylon, "three.js", None, "x", "toArray")
    text = diagnosis_text(converted, exact, env=env, external=brought)
    assert "babylon coefficients given as three.js" in text and "turned" not in text, text


def test_correct_coefficients_get_no_diagnosis(env, exact):
    assert diagnosis_text(exact, exact, env=env).endswith("by 0 (relative)")


def test_gate_prints_the_diagnosis_on_stdout(tmp_path, capsys, variant):
    from gate_tiny import make_tiny

    tiny = make_tiny(tmp_path)
    exact = project(load_environment("sunset"), 2).values
    probe = tmp_path / "probe.json"
    probe.write_text(json.dumps((exact * _bands([1, -1, 1])).tolist()))
    code = main(["gate", "--config", str(tiny), "-o", str(tmp_path / "o"), "--quiet", "--coefficients", str(probe),
                 "--convention", "ours", "--envmap", "sunset@64x32"])
    out = capsys.readouterr().out
    assert code == 1
    line = next(l for l in out.splitlines() if l.startswith("diagnosis"))
    assert line.startswith("diagnosis (sunset@64x32, ours):") and "flipped directions" in line, out
    assert "gate error" in out and "exact projection" in out


def test_a_yaw_by_any_angle_is_fitted_by_the_gate(env, exact):
    """No parameter-free repair undoes a 37 degree yaw: the hypothesis-testing diagnosis fits it."""
    yawed = project(env.with_rotation(rotation_matrix([0, 1, 0], 37.0)), 2).values
    text = diagnosis_text(yawed, exact, env=env)
    assert "a 37 deg yaw about +Y" in text and "frame mismatch" in text, text
