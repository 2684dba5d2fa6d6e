"""The gate can fail: every deliberately broken pipeline makes it exit 1 with the right rule failing."""

from __future__ import annotations

import importlib

import pytest
from gate_tiny import make_tiny

from harness.cli import main
from harness.gate import FAIL, GLOSSY_MUTATIONS, MUTATIONS, applied, load_config, run_gate


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, variant):
    return make_tiny(tmp_path_factory.mktemp("gate-mutations"))


@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_mutation_fails_the_gate_with_its_rule(tiny, tmp_path, name):
    mutation = MUTATIONS[name]
    result = run_gate(load_config(tiny), output=tmp_path, mutation=name)
    assert result.exit_code == 1, f"{name} passed the gate:\n{result.table()}"
    assert mutation.rule in result.failed_rules(), (
        f"{name} should fail {mutation.rule}, failed {sorted(result.failed_rules())}:\n{result.table()}")
    # a failed image check leaves its error map for a person to look at
    if mutation.rule in ("validation", "accuracy"):
        assert list((tmp_path / "images").glob(f"{mutation.rule}__*.exr"))


@pytest.mark.parametrize("registry", [MUTATIONS, GLOSSY_MUTATIONS], ids=["mutations", "glossy"])
def test_mutations_patch_exactly_one_function_and_restore_it(registry):
    for name, mutation in registry.items():
        module_name, _, attribute = mutation.target.rpartition(".")
        module = importlib.import_module(module_name)
        original = getattr(module, attribute)
        with applied(name) as m:
            assert m is mutation, name
            assert getattr(module, attribute) is not original, name
        assert getattr(module, attribute) is original, name


def test_mutation_is_restored_after_an_error():
    mutation = MUTATIONS["condon-shortley"]
    module_name, _, attribute = mutation.target.rpartition(".")
    module = importlib.import_module(module_name)
    original = getattr(module, attribute)
    with pytest.raises(RuntimeError):
        with applied("condon-shortley"):
            raise RuntimeError("boom")
    assert getattr(module, attribute) is original


def test_hidden_mutate_option(tiny, tmp_path, capsys):
    assert main(["gate", "--config", str(tiny), "-o", str(tmp_path), "--quiet", "--brief",
                 "--mutate", "missing-inv-pi"]) == 1
    out = capsys.readouterr().out
    assert any(line.startswith("accuracy") and "FAIL" in line for line in out.splitlines())
    assert main(["gate", "--config", str(tiny), "-o", str(tmp_path), "--quiet", "--mutate", "nope"]) == 2
    assert "unknown mutation 'nope'" in capsys.readouterr().err
    assert "--mutate" not in _help()


def _help() -> str:
    from harness.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return sub.choices["gate"].format_help()


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_default_gate_catches_every_mutation(variant, tmp_path, name):
    """The shipped configs/gate.toml, not only the tiny one, fails on every mutation."""
    result = run_gate(load_config(), output=tmp_path, mutation=name)
    assert result.exit_code == 1 and MUTATIONS[name].rule in result.failed_rules(), result.table()
    assert all(c.status != FAIL for c in result.checks if c.rule == "noise_budget")


def test_a_failing_run_does_not_update_the_baseline(tiny, tmp_path):
    import shutil

    config_dir = tmp_path / "cfg"
    shutil.copytree(tiny.parent, config_dir, ignore=shutil.ignore_patterns("*.exr", "gate.*", "images"))
    baseline = config_dir / "baseline.json"
    before = baseline.read_bytes()
    result = run_gate(load_config(config_dir / tiny.name), update_baseline=True, mutation="condon-shortley")
    assert result.exit_code == 1 and result.baseline_written is None
    assert baseline.read_bytes() == before
    (check,) = [c for c in result.checks if c.rule == "regression"]
    assert check.status == FAIL and "left as it was" in check.detail
