"""``shbench bench``: timings of projection and shading, side by side with baselines.

One run times every case of :func:`~harness.bench.suite.default_cases` -
exact quadrature (1024 x 512 at degrees 2-128, 4096 x 2048 at 16 and 32, and
with ``large`` at 128 and 256), Monte Carlo projection (1e5 and 1e6 samples,
degree 8), SH shading of 512^2 and 1920 x 1080 G-buffers (degrees 2, 4, 8),
and SH irradiance against the brute-force per-pixel sum over all texels at
128^2 - with plain numpy, sphericart + numpy (at its best thread setting) and,
for the quadrature from degree 8 on, ducc0's ``analysis_2d`` (timed in
paired rounds with ours, as are the shading's numpy and sphericart); the
machine's measured rates and each case's floor; the peak memory of a
4096 x 2048 degree-16 projection and the time and peak memory of a first
degree-128 (and 256) call, each measured in a fresh process; and, with
``scaling``, warm quadrature time against degree and map size with fitted
exponents (:mod:`harness.bench.scaling`). :class:`BenchResult` is the results
file's content (:func:`BenchResult.to_json`); :func:`format_table` prints it.

>>> from harness.bench import run_benchmark, format_table  # doctest: +SKIP
>>> print(format_table(run_benchmark(quick=True)))  # doctest: +SKIP
"""

from __future__ import annotations

import datetime as _dt
import os
import time

from .machine import Rates, limit_threads, machine_info, measure_rates, versions

FIRST_CALL_LIMIT_BYTES = 1 << 30  # issue 16: the first 4096 x 2048 degree-128 call under 1 GiB peak RSS ...
FIRST_CALL_LIMIT_S = 1.0  # ... and under 1 s
from .results import SCHEMA, SCHEMA_VERSION, BenchResult, check_results_document, format_table
from .suite import (FULL_BUDGET_S, FULL_REPEATS, PAIRED_MIN_ROUNDS, PAIRED_MIN_SECONDS, QUICK_BUDGET_S,
                    QUICK_REPEATS, Case, CaseResult, Timing, default_cases, peak_rss_bytes, run_case)


def run_benchmark(*, quick: bool = False, repeats: int | None = None, variant: str = "auto",
                  threads: int | None = None, baselines: bool = True, memory_check: bool = True,
                  scale: float = 1.0, only: str | None = None, large: bool = False, scaling: bool = False,
                  progress=None) -> BenchResult:
    """Run the benchmark and return its results.

    Parameters
    ----------
    quick : bool
        Fewer repeats (:data:`QUICK_REPEATS`) and a smaller time budget per
        implementation (:data:`QUICK_BUDGET_S` s); same cases and sizes.
    repeats : int, optional
        Timed repeats per implementation after the warm-up call (default
        :data:`FULL_REPEATS`, or :data:`QUICK_REPEATS` with ``quick``).
    variant : {"auto", "llvm_ad_rgb", "cuda_ad_rgb"}
        Back-end of the Dr.Jit parts (``harness.backend``).
    threads : int, optional
        Threads for Dr.Jit and OpenMP (BLAS stays on one thread); default: as configured.
    baselines : bool
        Time the numpy / sphericart baselines (and the brute force) too.
    memory_check : bool
        Measure, each in a fresh process, the 4096 x 2048 projection's peak RSS at
        degree 16 and its first-call time and peak RSS at degree 128 (and 256
        with ``large``).
    scale : float
        Multiply every size by this (< 1 only for smoke tests; targets then do not apply).
    only : str, optional
        Run only the cases whose id contains this substring.
    large : bool
        Add the 4096 x 2048 quadrature at degrees 128 and 256 (beside ducc0).
    scaling : bool
        Also measure the cost-scaling table (:mod:`harness.bench.scaling`).
    progress : callable(str), optional
        Called with a line before each timed implementation.
    """
    from .. import backend
    from ..errors import InputValueError
    from .baselines import sphericart_available

    if repeats is not None and repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    if not scale > 0:
        raise ValueError(f"scale must be > 0, got {scale}")
    name = backend.use_variant(variant)
    start = time.perf_counter()
    load_start = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    n_repeats = repeats if repeats is not None else (QUICK_REPEATS if quick else FULL_REPEATS)
    budget = QUICK_BUDGET_S if quick else FULL_BUDGET_S
    use_sphericart = baselines and sphericart_available()
    every_case = default_cases(scale=scale, large=large)
    cases = [c for c in every_case if only is None or only in c.id]
    if not cases:
        raise InputValueError(f"no bench case id contains {only!r}; the ids are: {', '.join(c.id for c in every_case)}")
    notes = []
    if baselines and not use_sphericart:
        notes.append("sphericart not installed (pip install 'shbench[bench]'): its baseline is left out")
    with limit_threads(threads):
        info = machine_info()
        if progress is not None:
            progress("measuring machine rates")
        rates_before = measure_rates()
        results = []
        for case in cases:
            results.append(run_case(case, repeats=n_repeats, budget_s=budget, sphericart=use_sphericart,
                                    baselines=baselines, progress=progress,
                                    paired_min_rounds=PAIRED_MIN_ROUNDS if (repeats is None and not quick) else 0))
        if progress is not None:
            progress("measuring machine rates again")
        # on a shared machine a rate measured once may have been disturbed: keep the better
        rates = rates_before.best(measure_rates())
        scaling_doc = None
        if scaling:
            from .scaling import cost_scaling

            scaling_doc = cost_scaling(repeats=min(n_repeats, 5), progress=progress)
    memory, first_calls = None, []
    if memory_check:
        from .memory import projection_memory

        H4, W4 = max(2, int(round(2048 * scale))), max(1, int(round(4096 * scale)))
        if progress is not None:
            progress(f"memory check: {W4}x{H4} L16 in a fresh process")
        memory = projection_memory(H4, W4, 16)
        for degree in (128, 256) if large else (128,):
            if progress is not None:
                progress(f"first call: {W4}x{H4} L{degree} in a fresh process")
            first_calls.append(projection_memory(H4, W4, degree, limit_bytes=FIRST_CALL_LIMIT_BYTES,
                                                 time_limit_s=FIRST_CALL_LIMIT_S if (degree == 128 and scale == 1.0) else None))
    settings = {"quick": quick, "repeats": n_repeats, "budget_s_per_implementation": budget, "variant": name,
                "threads": threads, "scale": scale, "only": only, "baselines": baselines, "large": large,
                "load_average_start": load_start,
                "load_average_end": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
                "timing": "warm-up call, then median of repeats with gc off; Dr.Jit timed to "
                          "completion (dr.eval + dr.sync_thread); ours with ducc0 (quadrature) and with numpy "
                          "and sphericart (shading) in paired rounds, each timed call right after an untimed "
                          f"one of the same implementation (at least {PAIRED_MIN_ROUNDS} rounds where they fit "
                          f"in {PAIRED_MIN_SECONDS:g} s, full runs), their ratio the median of the rounds' ratios"}
    created = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    return BenchResult(created, settings, info, versions(), rates, results, memory, peak_rss_bytes(),
                       time.perf_counter() - start, notes, first_calls, scaling_doc)


__all__ = ["SCHEMA", "SCHEMA_VERSION", "BenchResult", "Case", "CaseResult", "Rates", "Timing",
           "check_results_document", "default_cases", "format_table", "run_benchmark"]
