"""The gate's glossy rules (issue 29): a correct pipeline passes, and every glossy mutation fails and is named."""

from __future__ import annotations

import importlib
import re

import numpy as np
import pytest
from gate_tiny import GLOSSY_TOML, make_tiny_glossy

from harness.errors import UserError
from harness.gate import FAIL, GLOSSY_MUTATIONS, PASS, load_config, run_gate
from harness.gate.glossy import MISTAKES, diagnose, furnace_albedo


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, variant):
    return make_tiny_glossy(tmp_path_factory.mktemp("gate-glossy"))


@pytest.fixture(scope="module")
def tiny_run(tiny):
    return run_gate(load_config(tiny))


def test_tiny_glossy_gate_passes(tiny_run):
    assert tiny_run.exit_code == 0, tiny_run.table()
    assert {c.rule for c in tiny_run.checks} == {"validation", "glossy"}
    assert all(c.status == PASS for c in tiny_run.checks), tiny_run.table()
    groups = [f"sphere/{e} ggx:{a}" for a in ("0.1", "0.3", "0.7") for e in ("city@64x32", "synthetic:constant")]
    assert [c.subject for c in tiny_run.checks if c.rule == "validation"] == [f"{g} glossy reference" for g in groups]
    assert [c.subject for c in tiny_run.checks if c.rule == "glossy"] == [f"{g} L{d}" for g in groups for d in (2, 4)]


def test_glossy_limits_are_derived_as_documented(tiny, tiny_run):
    from harness.gate.derive import exact_limit

    config = load_config(tiny)
    for p in tiny_run.measurements.glossy:
        limits = config.glossy.limits[("sphere", p.material, p.group.lighting.text)]
        for d in config.glossy.degrees:
            assert limits[d] == exact_limit(p.errors[d], p.accuracy)
            assert p.accuracy <= config.glossy.resolved_fraction * p.errors[d]


def test_the_furnace_is_the_dfg_tables_error_alone(tiny_run):
    """Under a constant map every degree gives the same image: band 0 times the pipeline's DFG albedo."""
    furnace = [p for p in tiny_run.measurements.glossy if p.group.lighting.text == "synthetic:constant"]
    assert len(furnace) == 3
    for p in furnace:
        errors = np.array(list(p.errors.values()))
        assert np.ptp(errors) <= 1e-6 * errors.max()
        # the 32 x 32 table's bilinear lookup (tests/test_dfg.py bounds it by 2.1e-3 for mu >= 0.1)
        assert errors.max() < 2.1e-3 and p.accuracy <= 1e-6


def test_furnace_albedo_against_the_exact_quadrature():
    from harness.materials.dfg import directional_albedo

    mu = np.concatenate([np.linspace(-0.1, 1.0, 57), np.geomspace(1e-3, 0.05, 20)])
    for alpha in (0.1, 0.7):
        albedo, accuracy = furnace_albedo(mu, alpha)
        exact = np.zeros_like(mu)
        exact[mu > 0] = directional_albedo(mu[mu > 0], alpha)
        rel = np.sqrt(np.mean((albedo - exact) ** 2) / np.mean(exact ** 2))
        assert rel <= accuracy and accuracy < 1e-7, (alpha, rel, accuracy)


def test_a_correct_pipeline_is_diagnosed_as_such(tiny_run):
    ranked = diagnose(tiny_run.measurements.glossy)
    assert ranked[0][0] == "none" and ranked[0][1] < 1e-5, ranked
    assert {name for name, _ in ranked} == {"none", *MISTAKES}


@pytest.mark.parametrize("name", sorted(GLOSSY_MUTATIONS))
def test_glossy_mutation_fails_the_gate_and_is_named(tiny, tmp_path, name):
    mutation = GLOSSY_MUTATIONS[name]
    module_name, _, attribute = mutation.target.rpartition(".")
    module = importlib.import_module(module_name)
    original = getattr(module, attribute)
    result = run_gate(load_config(tiny), output=tmp_path, mutation=name)
    assert result.exit_code == 1, f"{name} passed the gate:\n{result.table()}"
    assert mutation.rule in result.failed_rules(), result.table()
    failed = [c for c in result.checks if c.rule == "glossy" and c.status == FAIL]
    for check in failed:
        named = re.search(r"looks like (.*) \(that mistake reproduces them to ([0-9.e+-]+)\)", check.detail)
        assert named, check.detail
        assert named.group(1) == MISTAKES[mutation.diagnosis], check.detail
        assert float(named.group(2)) < 1e-5, check.detail
    assert list((tmp_path / "images").glob("glossy__*.exr"))
    assert getattr(module, attribute) is original  # restored before the rules and their diagnosis ran


@pytest.mark.parametrize("edit, message", [
    (('scenes = ["sphere"]', 'scenes = ["torus"]'), "not proven convex"),
    (('"ggx:0.7"]', '"plastic:0.2"]'), "not a single GGX lobe"),
    (("", ""), None),  # the config as written has no limits
    (('max_degree = 4', 'max_degree = 4\nmethod = "split-sum"'), "must be one of"),
])
def test_bad_glossy_configs_are_refused(tmp_path, edit, message):
    path = tmp_path / "bad.toml"
    path.write_text(GLOSSY_TOML.replace(*edit))
    if message is None:  # no limits at all: the first missing one is named
        message = r"glossy.limits.sphere/ggx:0.1.'city@64x32' is missing"
    with pytest.raises(UserError, match=message):
        load_config(path)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(GLOSSY_MUTATIONS))
def test_default_gate_catches_every_glossy_mutation(variant, tmp_path, name):
    """The shipped configs/gate.toml's [glossy] section (its groups and limits alone) fails on every glossy
    mutation, with the mistake named."""
    from dataclasses import replace

    from harness.gate.config import Accuracy, Curves, Exact, Regression, Validation

    config = replace(load_config(), validation=Validation(), accuracy=Accuracy(), exact=Exact(), curves=Curves(),
                     regression=Regression(enabled=False))
    mutation = GLOSSY_MUTATIONS[name]
    result = run_gate(config, output=tmp_path, mutation=name)
    assert result.exit_code == 1 and "glossy" in result.failed_rules(), result.table()
    failed = [c for c in result.checks if c.rule == "glossy" and c.status == FAIL]
    assert failed and all(f"looks like {MISTAKES[mutation.diagnosis]} (" in c.detail for c in failed)


def test_the_cli_prints_the_glossy_diagnosis(tiny, tmp_path, capsys):
    from harness.cli import main

    assert main(["gate", "--config", str(tiny), "-o", str(tmp_path), "--quiet", "--brief",
                 "--mutate", "glossy-phong-lobe"]) == 1
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("glossy diagnosis: ")]
    assert len(lines) == 1 and f"looks like {MISTAKES['phong-lobe']}" in lines[0]
