"""Dr.Jit / Mitsuba back-end selection and the libLLVM check.

drjit 1.5's LLVM back-end needs libLLVM >= 17; with 14-16 the process aborts
inside LLVM ("Cannot select ... fminimum") at the first kernel, so the version
is checked here before any kernel is built.
"""

from __future__ import annotations

import contextlib
import functools
import os
import threading

import numpy as np

from .errors import UserError

MIN_LLVM = (17, 0, 0)
VARIANTS = ("auto", "llvm_ad_rgb", "cuda_ad_rgb", "scalar_rgb")
DEFAULT_VARIANT = "auto"

_LLVM_HINT = (
    "install it with `apt-get install libllvm19` (Debian/Ubuntu) or point "
    "DRJIT_LIBLLVM_PATH at a libLLVM.so of version 17 or newer"
)


def check_llvm() -> tuple[int, int, int]:
    """Return the loaded libLLVM version, or raise :class:`UserError`."""
    import drjit as dr

    version = tuple(dr.detail.llvm_version())
    if version[0] < 0:
        raise UserError(f"drjit found no libLLVM shared library; {_LLVM_HINT}")
    if version < MIN_LLVM:
        found = ".".join(map(str, version))
        raise UserError(
            f"drjit loaded libLLVM {found}, but its LLVM back-end needs >= 17 "
            f"(older versions abort the process); {_LLVM_HINT}"
        )
    return version


def cuda_available() -> bool:
    import drjit as dr

    try:
        return bool(dr.has_backend(dr.JitBackend.CUDA))
    except Exception:  # pragma: no cover - no CUDA driver at all
        return False


def resolve_variant(variant: str = DEFAULT_VARIANT) -> str:
    """Map ``auto`` to ``cuda_ad_rgb`` on a GPU, else ``llvm_ad_rgb``; validate."""
    if variant not in VARIANTS:
        raise UserError(f"unknown variant {variant!r}; choose one of {', '.join(VARIANTS)}")
    if variant == "auto":
        return "cuda_ad_rgb" if cuda_available() else "llvm_ad_rgb"
    if variant == "cuda_ad_rgb" and not cuda_available():
        raise UserError(
            "variant cuda_ad_rgb needs an NVIDIA GPU with a CUDA driver, and none was "
            "found; use --variant llvm_ad_rgb (or auto)"
        )
    return variant


THREADS_ENV = "SHBENCH_THREADS"
MAX_THREADS = 1024  # a thread count above this is a typo (the OS refuses to start that many: a traceback)


def _apply_thread_count() -> None:
    """``$SHBENCH_THREADS`` sets Dr.Jit's (and so Mitsuba's) CPU thread pool size."""
    value = os.environ.get(THREADS_ENV)
    if not value:
        return
    try:
        count = int(value)
        if not 1 <= count <= MAX_THREADS:
            raise ValueError
    except ValueError:
        raise UserError(f"{THREADS_ENV} must be an integer in 1..{MAX_THREADS}, got {value!r}") from None
    import drjit as dr

    dr.set_thread_count(count)


@functools.lru_cache(maxsize=None)
def drjit_core_function(name: str, restype, argtypes: tuple):
    """A function of drjit-core's public C API (``jit.h``) by its Itanium-mangled name, through ctypes; or None.

    Dr.Jit's Python layer does not expose every setting of its LLVM back-end;
    these are looked up in the ``libdrjit-core`` that Dr.Jit itself loaded.
    None where the library or the name is missing (another Dr.Jit build): the
    callers then leave Dr.Jit's default in place.
    """
    import ctypes

    import drjit as dr

    try:
        function = getattr(ctypes.CDLL(os.path.join(os.path.dirname(dr.__file__), "libdrjit-core.so")), name)
    except (OSError, AttributeError):
        return None
    function.restype, function.argtypes = restype, list(argtypes)
    return function


LLVM_WIDE_LANES = 16  # float32 lanes: one 64-byte cache line per vector


def _llvm_target_functions():
    """drjit-core's vector width, target CPU and features getters and its ``jit_llvm_set_target``, or None."""
    import ctypes

    functions = (drjit_core_function("_Z21jit_llvm_vector_widthv", ctypes.c_uint32, ()),
                 drjit_core_function("_Z19jit_llvm_target_cpuv", ctypes.c_char_p, ()),
                 drjit_core_function("_Z24jit_llvm_target_featuresv", ctypes.c_char_p, ()),
                 drjit_core_function("_Z19jit_llvm_set_targetPKcS0_j", None,
                                     (ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint32)))
    return None if None in functions else functions


def llvm_vector_width() -> int:
    """The float32 lanes of Dr.Jit's LLVM kernels compiled now (0 where drjit-core's getter is not found)."""
    functions = _llvm_target_functions()
    return int(functions[0]()) if functions else 0


@contextlib.contextmanager
def wide_llvm_vectors(lanes: int = LLVM_WIDE_LANES):
    """Compile the LLVM kernels evaluated inside the block with vectors of at least ``lanes`` lanes.

    Dr.Jit sizes its vectors to the CPU's registers: 8 float32 lanes with
    AVX2. Its kernels write their outputs with non-temporal stores, and a
    vector of 8 floats fills half a cache line, so a kernel with a few
    hundred instructions between its stores (the SH shading) sends
    half-lines to memory. At 16 lanes (two registers an operation: the
    "multiple of the hardware register size" that ``jit_llvm_set_target``
    documents) every store is a whole line: the SH shading runs faster, with
    the same bits (each lane computes alone; figures on the performance page).
    Not for every kernel: the exact reference's was slower at 16 lanes, and
    Mitsuba's ray casts give other bits.
    A CPU whose registers already hold ``lanes`` floats (AVX-512), the CUDA
    back-end and a Dr.Jit build without these functions are left as they are.
    """
    functions = _llvm_target_functions() if not ensure_variant().startswith("cuda") else None
    before = functions[0]() if functions else 0
    if not 0 < before < lanes:
        yield
        return
    _, cpu, features, set_target = functions
    # the c_char_p results are bytes copies: jit_llvm_set_target frees the strings it held
    target = (cpu(), features())
    set_target(*target, lanes)
    try:
        yield
    finally:
        set_target(*target, before)


@functools.lru_cache(maxsize=None)
def _activate(variant: str) -> str:
    if variant.startswith("llvm"):
        check_llvm()
    _apply_thread_count()
    import mitsuba as mi

    mi.set_variant(variant)
    # Mitsuba warns on every stratified render whose spp it rounds up; the
    # harness records the spp really used, so keep stderr for real problems.
    mi.set_log_level(mi.LogLevel.Error)
    return variant


_current: str | None = None


def use_variant(variant: str = DEFAULT_VARIANT) -> str:
    """Activate a Mitsuba variant (checking libLLVM first) and return its name."""
    global _current
    name = resolve_variant(variant)
    if name == "scalar_rgb":
        # Mitsuba renders in scalar mode; the Dr.Jit evaluator still needs a
        # vectorised back-end, which is LLVM on the CPU.
        check_llvm()
    _activate(name)
    _current = name
    return name


def ensure_variant() -> str:
    """The active variant, activating the default one if none is yet."""
    return _current if _current is not None else use_variant(DEFAULT_VARIANT)


def array_types():
    """Dr.Jit array types (Float, UInt32, Array3f) of the evaluator's back-end.

    The evaluator runs on the renderer's back-end: CUDA for ``cuda_*`` variants,
    LLVM otherwise (also for ``scalar_rgb``).
    """
    variant = ensure_variant()
    if variant.startswith("cuda"):
        import drjit.cuda.ad as m
    else:
        import drjit.llvm.ad as m
    return m


BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")


def pin_blas_to_one_thread() -> None:
    """BLAS on one thread in this process, whatever the thread variables say (called when ``harness`` is imported).

    A multi-threaded BLAS product is not the same bits as a one-threaded one on
    every CPU (OpenBLAS 0.3.31 with Haswell kernels gave other bits on two
    threads than on one for 20 of 112 float64 product shapes, the
    quadrature's Legendre-Fourier table at L = 64 among them; performance
    page). The harness promises the same bytes on any thread setting, so
    BLAS never splits a product; the parallelism is Dr.Jit's thread pool and
    the quadrature's row chunks and column classes and the J product (:func:`run_parallel`, a
    split that depends on the work's shape alone). The libraries loaded now
    (numpy's BLAS, loaded with this module) are limited through threadpoolctl,
    and the thread variables are set to 1 for those loaded later (scipy's
    OpenBLAS) and for child processes.
    """
    from threadpoolctl import threadpool_limits

    for name in BLAS_THREAD_VARIABLES:
        os.environ[name] = "1"
    threadpool_limits(limits=1, user_api="blas")


def worker_threads() -> int:
    """Threads for the numpy work shbench splits itself (the quadrature's row chunks and column classes, the
    SH rotation's J product): ``$SHBENCH_THREADS`` or the CPUs this process may use. Every such split is
    fixed by the work's shape (the quadrature) or computes each piece alone, one product per J part (the J
    product), so the result's bits never depend on this number."""
    value = os.environ.get(THREADS_ENV, "")
    if value.isdigit() and int(value) > 0:
        return int(value)
    return usable_cpus()


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


_POOLS: dict = {}
_POOLS_LOCK = threading.Lock()
_POOL_WORKER = threading.local()


def _mark_pool_worker() -> None:
    _POOL_WORKER.active = True


def _forget_pools() -> None:
    """In a forked child: it inherits the pools' objects but not their threads, and the lock maybe held."""
    global _POOLS_LOCK
    _POOLS.clear()
    _POOLS_LOCK = threading.Lock()


os.register_at_fork(after_in_child=_forget_pools)


def _pool(threads: int):
    """The process's persistent pool of ``threads`` worker threads (made on first use, kept).

    A fresh ``ThreadPoolExecutor`` per call starts its threads every call: on
    this 2-vCPU machine that made two workers slower than one for the
    quadrature's row stage (1024 x 512, L128: 5.8-6.1 against 5.2-5.3 ms),
    while a kept pool gives 2.7-3.8 ms.
    """
    from concurrent.futures import ThreadPoolExecutor

    with _POOLS_LOCK:
        pool = _POOLS.get(threads)
        if pool is None:
            pool = _POOLS[threads] = ThreadPoolExecutor(threads, thread_name_prefix="shbench-worker",
                                                        initializer=_mark_pool_worker)
        return pool


def run_parallel(function, items, threads: int) -> None:
    """``function(item)`` for every item, on up to ``threads`` Python threads (numpy and BLAS release the
    GIL); the calls must write disjoint outputs. One thread, or a call from inside a worker (no nested
    waits on the same pool): in order, in this thread. The first exception is raised here."""
    items = list(items)
    threads = min(threads, len(items))
    if threads <= 1 or getattr(_POOL_WORKER, "active", False):
        for item in items:
            function(item)
        return
    for _ in _pool(threads).map(function, items):
        pass


def aligned_empty(shape, dtype, alignment: int = 64) -> np.ndarray:
    """An uninitialised C-contiguous array whose data starts on an ``alignment``-byte boundary."""
    size = int(np.prod(shape))
    itemsize = np.dtype(dtype).itemsize
    raw = np.empty(size + alignment // itemsize, dtype=dtype)
    offset = (-raw.ctypes.data % alignment) // itemsize
    return raw[offset:offset + size].reshape(shape)


def aligned(values, dtype=None, alignment: int = 64) -> np.ndarray:
    """``values`` as a C-contiguous, ``alignment``-byte aligned array of ``dtype`` (its own if None), copied unless it already is.

    Dr.Jit maps numpy memory without copying and specialises kernels on whether
    it is aligned: unaligned inputs compile a second kernel (0.3-0.8 s each for
    the exact reference's, on every map whose tables happened to land
    elsewhere) and record a second frozen function.
    """
    values = np.asarray(values)
    dtype = values.dtype if dtype is None else np.dtype(dtype)
    if (values.dtype == dtype and values.flags.c_contiguous and values.ctypes.data % alignment == 0):
        return values
    out = aligned_empty(values.shape, dtype, alignment)
    out[...] = values
    return out
