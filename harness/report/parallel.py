"""The report's plots rendered on a pool of processes, beside the rest of the page.

matplotlib draws on one core, and a default sweep's report has about 30 large
figures and mosaics. They are independent, so :class:`FigurePool` submits them
to worker processes and the caller collects them by key while it builds the
page. Workers are *forked*: they inherit the report's data (nothing is pickled
but the figures' bytes), and, unlike ``spawn``, never re-import the caller's
main script (a script without a ``__main__`` guard would run again in every
worker). Where fork is unavailable, for small reports, with
``SHBENCH_REPORT_WORKERS=0``, or if a worker dies, figures are drawn in process
-- with the same bytes: a figure is a pure function of the data.
"""

from __future__ import annotations

import os

WORKERS_ENV = "SHBENCH_REPORT_WORKERS"
MIN_POINTS_FOR_POOL = 5000  # below this the figures take a few seconds: not worth the workers' memory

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
    from ..backend import usable_cpus

    return min(usable_cpus(), n_figures, 8)


class FigurePool:
    """Figures (PNG/WebP bytes of ``"module:function"`` of :mod:`harness.report`), by key: ``submit`` now,
    ``result`` later.

    ``shared``: the objects :class:`Shared` arguments name (e.g. the report data).
    Use as a context manager (one pool at a time: the shared objects are
    module state); with ``workers == 0`` every figure is rendered in process
    when it is asked for.
    """

    def __init__(self, shared: dict, workers: int):
        import multiprocessing

        self._jobs, self._futures, self._pool = {}, {}, None
        _init(shared)  # before any fork: the workers inherit it
        if workers > 0 and "fork" in multiprocessing.get_all_start_methods():
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork"))

    def submit(self, key, function: str, *args, **kwargs) -> None:
        self._jobs[key] = (function, args, kwargs)
        if self._pool is not None:
            import warnings

            with warnings.catch_warnings():  # Python >= 3.12 warns of fork beside threads; workers only draw
                warnings.simplefilter("ignore", DeprecationWarning)
                self._futures[key] = self._pool.submit(_render, function, args, kwargs)

    def __contains__(self, key) -> bool:
        return key in self._jobs

    def result(self, key):
        if self._pool is not None:
            from concurrent.futures.process import BrokenProcessPool

            try:
                return self._futures[key].result()
            except BrokenProcessPool:  # a worker died (killed, out of memory): draw the rest here
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
        return _render(*self._jobs[key])

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=exc[0] is not None)
        return False


def drawn(figures, key, function, *args):
    """The figure ``key`` from ``figures`` (a :class:`FigurePool`, or None) if it was submitted there,
    else ``function(*args)`` drawn here: what a page section calls for each of its figures."""
    return figures.result(key) if figures is not None and key in figures else function(*args)
