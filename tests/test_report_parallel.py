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
