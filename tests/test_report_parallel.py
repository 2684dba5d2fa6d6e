"""The report's figures drawn on worker processes (harness.report.parallel): the same bytes as in process."""

import pytest

from harness.errors import UserError
from harness.report import parallel
from harness.report.data import ReportData

from test_report_data import _rows


def _figures(workers):
    data = ReportData.from_rows(_rows(seeds=3))
    shared = {"data": data, "rows": data.rows, "groups": {}}
    with parallel.FigurePool(shared, workers) as pool:
        pool.submit("samples", "plots:error_vs_samples", parallel.Shared("data"), "sphere")
        pool.submit("coefficients", "plots:error_vs_samples", parallel.Shared("data"), "sphere",
                    metric="coeff_rel_error")
        pool.submit("degree", "plots:error_vs_degree", parallel.Shared("rows"), parallel.Shared("groups"), "sphere")
        return {key: pool.result(key) for key in ("samples", "coefficients", "degree")}


def test_figures_from_worker_processes_are_the_bytes_of_the_in_process_ones():
    inline, pooled = _figures(0), _figures(2)
    assert all(inline[k] and inline[k].startswith(b"\x89PNG") for k in inline)
    assert inline["samples"] != inline["coefficients"]  # the keyword argument reached the worker
    assert pooled == inline


def test_worker_count(monkeypatch):
    monkeypatch.delenv(parallel.WORKERS_ENV, raising=False)
    assert parallel.worker_count(100, 20) == 0  # a small report: starting workers costs more than it saves
    assert 1 <= parallel.worker_count(10**5, 20) <= 8
    monkeypatch.setenv(parallel.WORKERS_ENV, "3")
    assert parallel.worker_count(100, 20) == 3
    monkeypatch.setenv(parallel.WORKERS_ENV, "many")
    with pytest.raises(UserError, match="whole number"):
        parallel.worker_count(100, 20)


def test_a_worker_that_dies_leaves_its_figures_to_the_caller(monkeypatch):
    import os

    from harness.report import plots

    parent, real = os.getpid(), plots.error_vs_samples

    def dies_in_a_worker(*args, **kwargs):
        if os.getpid() != parent:
            os._exit(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(plots, "error_vs_samples", dies_in_a_worker)  # forked workers inherit the patch
    assert _figures(2) == _figures(0)


def test_a_script_without_a_main_guard_runs_once(tmp_path):
    """Workers are forked, not spawned: the caller's script is not run again in each of them."""
    import subprocess
    import sys
    from pathlib import Path

    log = tmp_path / "runs.txt"
    script = tmp_path / "report_script.py"
    script.write_text(
        "import sys\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        f"open({str(log)!r}, 'a').write('run\\n')\n"
        "from test_report_parallel import _figures\n"
        "print(len(_figures(2)))\n")
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "3" and log.read_text() == "run\n"
