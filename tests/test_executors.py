"""Sweeps on Dask: same answers as in process, failures reported, variants checked."""

import json
import os
import signal
import threading
import time
from collections import Counter

import pytest

from harness.cli import main
from harness.errors import UserError
from harness.sweep import GroundTruthConfig, SweepConfig, run_sweep
from harness.sweep import execute as sweep_execute, run as sweep_run
from harness.sweep.executors import DEFAULT_RETRIES, FAULT_ENV, FAULT_LOG_ENV, DaskExecutor, LocalExecutor, \
    make_executor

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
    real = sweep_execute.prepare_group

    def broken(group, config):
        if group.envmap == "sunset":
            raise RuntimeError("simulated renderer crash")
        return real(group, config)

    monkeypatch.setattr(sweep_execute, "prepare_group", broken)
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

    monkeypatch.setattr(sweep_execute, "prepare_group", broken)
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


def _count_unit_writes(monkeypatch) -> Counter:
    """How often the client writes each unit's record and its part (patched in this, the client, process)."""
    writes = Counter()
    real_json, real_part = sweep_run.write_json_atomic, sweep_run.write_part

    def record(path, obj):
        if path.parent.name == "points":
            writes[("record", path.stem)] += 1
        return real_json(path, obj)

    def part(path, rows):
        writes[("part", path.stem)] += 1
        return real_part(path, rows)

    monkeypatch.setattr(sweep_run, "write_json_atomic", record)
    monkeypatch.setattr(sweep_run, "write_part", part)
    return writes


def _tries(log) -> list[tuple[int, str]]:
    """(worker pid, envmap) of every try of a group task, from the fault log."""
    if not log.is_file():
        return []
    return [(int(pid), envmap) for pid, _, envmap in (line.split() for line in log.read_text().splitlines())]


def test_a_worker_killed_while_it_holds_a_group(local_result, tmp_path, monkeypatch):
    """kill -9 of one of two workers while its group runs: Dask re-runs the group on another worker,
    the sweep completes, every unit is written once, and results.csv is the in-process run's."""
    log = tmp_path / "tries.log"
    monkeypatch.setenv(FAULT_ENV, "delay=2")  # each group task sleeps 2 s first: the kill lands inside it
    monkeypatch.setenv(FAULT_LOG_ENV, str(log))
    writes = _count_unit_writes(monkeypatch)
    config = SweepConfig(**TINY)
    executor = DaskExecutor(n_workers=2, retries=2)
    killed = {}

    def kill_a_busy_worker():
        pids = executor.client.run(os.getpid)  # {worker address: pid}
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            started = _tries(log)
            if started:  # a worker has begun a group's task and sleeps in it
                killed["pid"], killed["envmap"] = started[0]
                assert killed["pid"] in pids.values()
                os.kill(killed["pid"], signal.SIGKILL)
                return
            time.sleep(0.02)

    killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
    try:
        killer.start()
        result = run_sweep(config, tmp_path / "out", progress=False, write_report=False, executor=executor)
        killer.join(timeout=10)
    finally:
        executor.close()
    assert killed, "no worker was killed"
    tries = _tries(log)
    assert len(tries) == 3  # two groups, and the killed one once more ...
    rerun = [pid for pid, envmap in tries[1:] if envmap == killed["envmap"]]
    assert len(rerun) == 1 and rerun[0] != killed["pid"]  # ... by another worker
    assert not result.failures
    units = {u.unit_id for u in sweep_run.plan(config)}
    assert writes == Counter({(kind, uid): 1 for uid in units for kind in ("record", "part")})
    assert (tmp_path / "out" / "results.csv").read_bytes() == (local_result.output / "results.csv").read_bytes()


def test_a_group_failing_on_every_try_is_reported_once(tmp_path, monkeypatch):
    log = tmp_path / "tries.log"
    monkeypatch.setenv(FAULT_ENV, "raise=sunset")
    monkeypatch.setenv(FAULT_LOG_ENV, str(log))
    executor = DaskExecutor(n_workers=1, retries=2)
    try:
        result = run_sweep(SweepConfig(**TINY), tmp_path / "out", progress=False, write_report=False,
                           executor=executor)
    finally:
        executor.close()
    assert Counter(envmap for _, envmap in _tries(log)) == {"sunset": 3, "studio": 1}  # 1 + retries tries
    assert [(f.scene, f.envmap) for f in result.failures] == [("sphere", "sunset")]
    assert "injected fault" in result.failures[0].error
    assert {r["envmap"] for r in result.rows} == {"studio"}
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    assert doc["provenance"]["executor"]["retries"] == 2 and len(doc["failures"]) == 1


def test_retries_default_and_bad_value():
    assert DEFAULT_RETRIES == 2
    with pytest.raises(UserError, match="retries must be >= 0"):
        DaskExecutor(n_workers=1, retries=-1)
