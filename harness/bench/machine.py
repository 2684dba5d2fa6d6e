"""The machine a benchmark ran on: description, thread counts, versions, measured rates.

The rates are measured, not taken from a data sheet, with the same tools the
cases use, in the same run (so they see the same contention on a shared
machine):

* ``float32_flops`` - a Dr.Jit kernel of 16 independent FMA chains per lane
  in a loop (no memory traffic), flops = 2 per FMA;
* ``float64_gemm_flops`` - numpy (BLAS) float64 matrix product on every core, the engine
  of the exact quadrature;
* ``bandwidth`` - a Dr.Jit kernel that reads one float32 array and writes
  another (``y = a x``), bytes = read + written, arrays of
  :data:`BANDWIDTH_BYTES` each (as large as the biggest shading case).
"""

from __future__ import annotations

import contextlib
import os
import platform
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np

BANDWIDTH_BYTES = 1920 * 1080 * 3 * 4  # one 1080p RGB float32 image
PEAK_LANES = 1 << 16
PEAK_CHAINS = 16
PEAK_INNER = 8
PEAK_ITERATIONS = 128


@dataclass(frozen=True)
class Rates:
    """Measured machine rates (best of the repeats, i.e. the least disturbed)."""

    float32_flops: float  # [flop/s], Dr.Jit FMA kernel
    float64_gemm_flops: float  # [flop/s], numpy float64 matrix product
    bandwidth: float  # [byte/s], Dr.Jit streaming kernel

    def to_json(self) -> dict:
        return asdict(self)

    def best(self, other: "Rates") -> "Rates":
        """Each rate's better value: rates measured before and after the cases."""
        return Rates(max(self.float32_flops, other.float32_flops),
                     max(self.float64_gemm_flops, other.float64_gemm_flops),
                     max(self.bandwidth, other.bandwidth))


def _seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _best_of(fn, repeats: int) -> float:
    fn()  # warm-up: compilation, page faults
    return min(_seconds(fn) for _ in range(max(1, repeats)))


def measure_rates(repeats: int = 5) -> Rates:
    """Measure :class:`Rates` now (about a second)."""
    import drjit as dr

    from .. import backend

    m = backend.array_types()
    x = dr.arange(m.Float, PEAK_LANES) * (1.0 / PEAK_LANES)
    a = m.Float(np.float32([0.999]))
    b = m.Float(np.float32([1e-3]))
    dr.eval(x, a, b)

    def fma_kernel():
        # A symbolic loop whose body holds PEAK_CHAINS independent FMA chains of
        # PEAK_INNER steps: the body's instructions interleave, so the core sees
        # independent work (one long straight-line chain per accumulator would
        # measure FMA latency, about 3x below throughput).
        start = [x + float(i) for i in range(PEAK_CHAINS)]

        def cond(i, chains):
            return i < PEAK_ITERATIONS

        def body(i, chains):
            chains = list(chains)
            for _ in range(PEAK_INNER):
                chains = [dr.fma(c, a, b) for c in chains]
            return i + 1, chains

        _, chains = dr.while_loop((dr.zeros(m.UInt32, PEAK_LANES), start), cond, body)
        total = chains[0]
        for c in chains[1:]:
            total = total + c
        dr.eval(total)
        dr.sync_thread()

    # the kernel time alone (tracing is not the machine's rate)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        fma_kernel()
        dr.kernel_history()
        for _ in range(repeats):
            fma_kernel()
        history = [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    fma_seconds = min(k["execution_time"] for k in history) * 1e-3
    flops = 2.0 * PEAK_LANES * PEAK_CHAINS * PEAK_INNER * PEAK_ITERATIONS / fma_seconds

    n = 1024
    rng = np.random.default_rng(0)
    p, q = rng.random((n, n)), rng.random((n, n))
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=backend.usable_cpus(), user_api="blas"):  # the machine's rate, every core
        gemm = 2.0 * n**3 / _best_of(lambda: p @ q, repeats)

    count = BANDWIDTH_BYTES // 4
    src = dr.arange(m.Float, count)
    dr.eval(src)
    dr.sync_thread()

    def stream():
        y = src * a
        dr.eval(y)
        dr.sync_thread()

    bandwidth = 2.0 * count * 4 / _best_of(stream, repeats)
    return Rates(float(flops), float(gemm), float(bandwidth))


def cpu_model() -> str:
    with contextlib.suppress(OSError):
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def blas_threads() -> dict:
    """Thread pools of the native libraries numpy and sphericart use (BLAS: 1, harness.backend's pin)."""
    from threadpoolctl import threadpool_info

    return {f"{p.get('user_api')}:{p.get('internal_api')}": p.get("num_threads") for p in threadpool_info()}


@contextlib.contextmanager
def limit_threads(n: int | None):
    """Run with ``n`` threads in Dr.Jit and OpenMP (threadpoolctl); None: leave as is. BLAS stays on one
    thread (:func:`harness.backend.pin_blas_to_one_thread`): the harness never runs it on more."""
    if n is None:
        yield
        return
    import drjit as dr

    before = dr.thread_count()
    dr.set_thread_count(n)
    try:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=n, user_api="openmp"):
            yield
    finally:
        dr.set_thread_count(before)


def machine_info() -> dict:
    """Machine, load and thread counts, for the results file."""
    import drjit as dr

    info = {
        "cpu": cpu_model(),
        "logical_cpus": os.cpu_count(),
        "platform": platform.platform(),
        "drjit_threads": dr.thread_count(),
        "native_threads": blas_threads(),
    }
    with contextlib.suppress(OSError):
        info["load_average"] = list(os.getloadavg())
    return info


def versions() -> dict:
    """Versions of everything that shapes a timing."""
    import drjit as dr
    import mitsuba as mi
    import scipy

    from .. import __version__
    from .baselines import sphericart_available

    out = {
        "shbench": __version__,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "drjit": dr.__version__,
        "mitsuba": mi.__version__,
        "libllvm": ".".join(map(str, dr.detail.llvm_version())),
    }
    if sphericart_available():
        from importlib.metadata import version

        out["sphericart"] = version("sphericart")
    return out
