"""The report's plots rendered on a pool of processes, beside the rest of the page.

matplotlib draws on one core, and a default sweep's report has about 20 large
multi-panel figures. They are independent, so :class:`FigurePool` submits them
to ``spawn``-started worker processes (each holds one copy of the report's data)
and the caller collects them by key once the rest of the page is built. Small
reports (or ``SHBENCH_REPORT_WORKERS=0``) render in process, with the same
bytes: a figure is a pure function of the data.
"""

from __future__ import annotations

import os

WORKERS_ENV = "SHBENCH_REPORT_WORKERS"
MIN_POINTS_FOR_POOL = 5000  # below this the figures take less time than starting a worker (~1.5 s)

_SHARED: dict = {}


class Shared:
    """An argument that names an object of the shared data (sent once per worker, not per figure)."""

    def __init__(self, name: str):
        self.name = name


def _init(shared: dict) -> None:
    _SHARED.clear()
    _SHARED.update(shared)


def _render(function: str, args: tuple, kwargs: dict):
    """Call ``function``, ``"module:name"`` of :mod:`harness.report` (e.g. ``"plots:error_vs_samples"``)."""
    import importlib

    module, _, name = function.partition(":")
    resolved = [_SHARED[a.name] if isinstance(a, Shared) else a for a in args]
    return getattr(importlib.import_module(f"{__package__}.{module}"), name)(*resolved, **kwargs)


def worker_count(n_points: int, n_figures: int) -> int:
    """Processes to use: ``$SHBENCH_REPORT_WORKERS`` if set, else the CPUs (0: render in process)."""
    value = os.environ.get(WORKERS_ENV)
    if value is not None:
        try:
            return max(0, int(value))
        except ValueError:
            from ..errors import UserError

            raise UserError(f"{WORKERS_ENV} must be a whole number, got {value!r}") from None
    if n_points < MIN_POINTS_FOR_POOL or n_figures < 2:
        return 0
    return min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1),
               n_figures, 8)


class FigurePool:
    """Figures (PNG/WebP bytes of ``"module:function"`` of :mod:`harness.report`), by key: ``submit`` now,
    ``result`` later.

    ``shared``: the objects :class:`Shared` arguments name (e.g. the report data).
    Use as a context manager; with ``workers == 0`` every figure is rendered in
    process when it is asked for.
    """

    def __init__(self, shared: dict, workers: int):
        self._shared, self._jobs, self._futures, self._pool = shared, {}, {}, None
        if workers > 0:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_init, initargs=(shared,))

    def submit(self, key, function: str, *args, **kwargs) -> None:
        self._jobs[key] = (function, args, kwargs)
        if self._pool is not None:
            self._futures[key] = self._pool.submit(_render, function, args, kwargs)

    def __contains__(self, key) -> bool:
        return key in self._jobs

    def result(self, key):
        if self._pool is not None:
            return self._futures[key].result()
        function, args, kwargs = self._jobs[key]
        _init(self._shared)
        return _render(function, args, kwargs)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=exc[0] is not None)
        return False
