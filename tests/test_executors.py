"""Sweeps on Dask: same answers as in process, failures reported, variants checked."""

import json

import pytest

from harness.cli import main
from harness.errors import UserError
from harness.sweep import GroundTruthConfig, SweepConfig, run_sweep
from harness.sweep import run as sweep_run
from harness.sweep.executors import DaskExecutor, LocalExecutor, make_executor

TINY = dict(name="dask-tiny", envmaps=("studio", "sunset"), scenes=("sphere",), degrees=(0, 1, 2),
            samplers=("uniform", "sobol"), samples=(100, 1000), seeds=(0, 1), windows=("none",),
            ground_truth=GroundTruthConfig(spp=16, resolution=16), image_degrees=(2,))

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def local_result(tmp_path_factory):
    return run_sweep(SweepConfig(**TINY), tmp_path_factory.mktemp("local"), progress=False)


@pytest.mark.slow
def test_local_and_two_worker_local_cluster_give_identical_tables(local_result, tmp_path):
    executor = DaskExecutor(n_workers=2)
    try:
        assert executor.describe()["workers"] == 2
        run_sweep(SweepConfig(**TINY), tmp_path, progress=False, executor=executor)
    finally:
        executor.close()
    assert (tmp_path / "results.csv").read_bytes() == (local_result.output / "results.csv").read_bytes()
    assert sorted(p.name for p in (tmp_path / "images").iterdir()) == \
        sorted(p.name for p in (local_result.output / "images").iterdir())
    provenance = json.loads((tmp_path / "results.json").read_text())["provenance"]
    assert provenance["executor"]["executor"] == "dask" and provenance["executor"]["workers"] == 2


def test_a_failing_group_is_reported_and_the_rest_complete(tmp_path, monkeypatch):
    real = sweep_run.prepare_group

    def broken(group, config):
        if group.envmap == "sunset":
            raise RuntimeError("simulated renderer crash")
        return real(group, config)

    monkeypatch.setattr(sweep_run, "prepare_group", broken)
    result = run_sweep(SweepConfig(**TINY), tmp_path, progress=False, executor=LocalExecutor())
    doc = json.loads((tmp_path / "results.json").read_text())
    assert len(doc["failures"]) == 1
    failure = doc["failures"][0]
    assert (failure["scene"], failure["envmap"]) == ("sphere", "sunset")
    assert "simulated renderer crash" in failure["error"]
    assert {r["envmap"] for r in result.rows} == {"studio"}
    assert len(result.rows) == 3 * (1 + 2 * 2 * 2)
    assert "sunset" in (tmp_path / "summary.md").read_text()  # the failure is in the summary too


def test_failed_sweep_exits_1_and_names_the_failure(tmp_path, monkeypatch, capsys):
    def broken(group, config):
        raise RuntimeError("boom")

    monkeypatch.setattr(sweep_run, "prepare_group", broken)
    config = tmp_path / "c.toml"
    config.write_text('envmaps = ["studio"]\nscenes = ["sphere"]\ndegrees = [0]\n[mc]\nsamplers = []\n'
                      '[ground_truth]\nspp = 2\nresolution = 8\n')
    assert main(["sweep", str(config), "-o", str(tmp_path / "o"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "1 group failed" in err and "sphere / studio" in err and "boom" in err


def test_cuda_variant_without_gpu_is_a_clear_error(tmp_path, capsys):
    from harness.backend import cuda_available

    if cuda_available():
        pytest.skip("this machine has a GPU")
    config = tmp_path / "c.toml"
    config.write_text('envmaps = ["studio"]\nscenes = ["sphere"]\ndegrees = [0]\n[mc]\nsamplers = []\n')
    assert main(["sweep", str(config), "-o", str(tmp_path / "o"), "--quiet", "--variant", "cuda_ad_rgb"]) == 2
    assert "needs an NVIDIA GPU" in capsys.readouterr().err


def test_executor_choices():
    assert isinstance(make_executor("local"), LocalExecutor)
    with pytest.raises(UserError, match="unknown executor"):
        make_executor("ray")
    with pytest.raises(UserError, match="--scheduler needs --executor dask"):
        make_executor("local", scheduler="tcp://127.0.0.1:1")


def test_unreachable_scheduler_is_a_clear_error():
    with pytest.raises(UserError, match="cannot reach the Dask scheduler"):
        DaskExecutor(scheduler="tcp://127.0.0.1:9")
