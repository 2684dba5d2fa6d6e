"""The benchmark cases, how they are timed, and the floor of each.

Every case times *ours* and, side by side in the same run, its baselines
(:mod:`harness.bench.baselines`). Each implementation is called once to warm
up (kernel compilation, caches such as the quadrature's column weights; that
first call is recorded as ``first_call_s``), then timed ``repeats`` times
with the garbage collector off; the figure is the median. Slow baselines get
fewer repeats, so that each implementation stays within its time budget; one
whose warm-up call alone exceeds the budget (the brute force) is timed by
that call. Where a target judges a ratio, ours and the baseline run in paired
rounds instead (:func:`time_paired`, :data:`PAIRED_WITH_OURS`). Dr.Jit work
is timed to completion: every timed callable ends with ``dr.eval()`` and
``dr.sync_thread()`` (the LLVM back-end runs kernels asynchronously; without
the sync a kernel "takes" a tenth of a millisecond).

The floor of a case is ``max(flops / float32_flops-or-float64_gemm_flops,
bytes / bandwidth)`` with the machine's rates measured in the same run
(:mod:`harness.bench.machine`); the flop and byte counts are stated per case
in ``floor.formula``. They count the arithmetic the algorithm must do and the
bytes it must move once, so ``measured / floor`` says how far an
implementation is from what this machine could do with that algorithm.
"""

from __future__ import annotations

import gc
import math
import resource
import time
from dataclasses import dataclass, field

import numpy as np

from .. import conventions as cv
from .cases import Case, Floor
from .machine import Rates

FULL_REPEATS = 9
QUICK_REPEATS = 3
FULL_BUDGET_S = 12.0  # per implementation and case, after the warm-up call
QUICK_BUDGET_S = 2.0
ENVMAP = "city"  # bundled 1024 x 512 HDRI with a small sun (peak ~3.4e4)


@dataclass
class Timing:
    """Seconds of one implementation on one case.

    ``first_call_only``: the warm-up call alone took longer than the budget, so
    it is the one figure (it includes any kernel compilation: an upper bound).
    """

    seconds: list[float]
    first_call_s: float
    first_call_only: bool = False
    paired: bool = False  # timed in rounds beside ours (:func:`time_paired`): seconds[i] is round i

    @property
    def median_s(self) -> float:
        return float(np.median(self.seconds))

    @property
    def min_s(self) -> float:
        return float(np.min(self.seconds))

    def to_json(self) -> dict:
        return {"median_s": self.median_s, "min_s": self.min_s, "repeats": len(self.seconds),
                "seconds": list(self.seconds), "first_call_s": self.first_call_s,
                "first_call_only": self.first_call_only, "paired": self.paired}


def median_interval(values, confidence: float = 0.95) -> tuple[float, float] | None:
    """Distribution-free confidence interval of the median of ``values``: ``(x_(k), x_(n+1-k))``.

    ``x_(i)`` are the sorted values and k the largest order with coverage
    ``1 - 2 P(B <= k - 1) >= confidence``, B ~ Binomial(n, 1/2) (the sign-test
    interval: Conover, *Practical Nonparametric Statistics*, 3rd ed., 3.2).
    None where n is too small for any such interval (n < 6 at 95 %).
    """
    from scipy.stats import binom

    x = np.sort(np.asarray(values, dtype=np.float64))
    n = x.size
    k = 0
    while k + 1 <= n // 2 and 1.0 - 2.0 * binom.cdf(k, n, 0.5) >= confidence:
        k += 1
    return None if k == 0 else (float(x[k - 1]), float(x[n - k]))


@dataclass
class CaseResult:
    """One case: its implementations' timings, floor and target."""

    id: str
    kind: str
    params: dict
    timings: dict[str, Timing]
    floor: Floor | None = None
    target_s: float | None = None
    notes: list[str] = field(default_factory=list)
    peak_rss_after_bytes: int = 0

    @property
    def ours(self) -> Timing:
        return self.timings["ours"]

    def ratios(self) -> dict[str, float]:
        """implementation / ours, > 1 means ours is faster: for one timed in rounds beside ours
        (:func:`time_paired`) the median of the rounds' ratios, else median / median.

        Within a round both ran under the same machine load, so a round's ratio
        cancels the load's drift, which a ratio of medians keeps whenever one side's
        slow rounds outnumber the other's.
        """
        ours = self.ours
        out = {}
        for name, t in self.timings.items():
            if name == "ours":
                continue
            if t.paired and ours.paired and len(t.seconds) == len(ours.seconds):
                out[name] = float(np.median(np.asarray(t.seconds) / np.asarray(ours.seconds)))
            else:
                out[name] = t.median_s / ours.median_s
        return out

    def ratio_intervals(self) -> dict[str, tuple[float, float] | None]:
        """95 % confidence interval of each paired ratio's median (:func:`median_interval` over the rounds' ratios);
        None for an implementation not timed in rounds beside ours, or too few rounds."""
        ours = self.ours
        out = {}
        for name, t in self.timings.items():
            if name != "ours":
                paired = t.paired and ours.paired and len(t.seconds) == len(ours.seconds)
                out[name] = median_interval(np.asarray(t.seconds) / np.asarray(ours.seconds)) if paired else None
        return out

    def to_json(self, rates: Rates) -> dict:
        doc = {"id": self.id, "kind": self.kind, "params": self.params,
               "implementations": {name: t.to_json() for name, t in self.timings.items()},
               "ratios_to_ours": self.ratios(),
               "ratio_ci95_to_ours": {name: None if ci is None else list(ci)
                                      for name, ci in self.ratio_intervals().items()}}
        if self.floor is not None:
            floor_s = self.floor.seconds(rates)
            doc["floor"] = self.floor.to_json(rates)
            doc["measured_over_floor"] = self.ours.median_s / floor_s
        if self.target_s is not None:
            doc["target_s"] = self.target_s
            doc["target_met"] = self.ours.median_s <= self.target_s
        doc["peak_rss_after_bytes"] = self.peak_rss_after_bytes
        doc["notes"] = list(self.notes)
        return doc


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far (Linux reports KiB)."""
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


def time_callable(fn, *, repeats: int, budget_s: float, min_repeats: int = 1) -> Timing:
    """Warm-up call, then up to ``repeats`` timed calls within ``budget_s`` (at least ``min_repeats`` of them)."""
    gc.collect()
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    least = min(repeats, max(1, int(min_repeats)))
    if first >= budget_s and least <= 1:
        return Timing([first], first, first_call_only=True)
    n = max(least, min(repeats, int(budget_s / max(first, 1e-9))))
    seconds = []
    enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(n):
            t0 = time.perf_counter()
            fn()
            seconds.append(time.perf_counter() - t0)
    finally:
        if enabled:
            gc.enable()
    return Timing(seconds, first)


# ---------------------------------------------------------------------- inputs
def _environment(height: int, width: int):
    """The bundled HDRI at (height, width): as is, or repeated/strided to another size."""
    from ..envmap import Environment, load_environment

    env = load_environment(ENVMAP)
    if (env.height, env.width) == (height, width):
        return env
    rows = np.linspace(0, env.height - 1, height).round().astype(int)
    cols = (np.arange(width) * env.width) // width
    return Environment(env.bitmap[rows][:, cols], env.to_world, f"{ENVMAP}@{width}x{height}", env.source)


def _normals(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    return np.ascontiguousarray(d / np.linalg.norm(d, axis=1, keepdims=True), dtype=np.float32)


def _albedo(n: int, seed: int = 2) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.2, 0.9, (n, 3)).astype(np.float32)


def _array3f(m, values: np.ndarray):
    import drjit as dr

    rows = np.ascontiguousarray(values.T)
    out = m.Array3f(m.Float(rows[0].copy()), m.Float(rows[1].copy()), m.Float(rows[2].copy()))
    dr.eval(out)
    dr.sync_thread()
    return out


# ----------------------------------------------------------------------- cases
def default_cases(*, scale: float = 1.0, large: bool = False) -> list[Case]:
    """The bench's cases; ``scale`` < 1 shrinks every size (smoke tests only).

    ``large`` adds the 4096 x 2048 quadrature at degrees 128 and 256 beside
    ducc0 (a few seconds per call on 2 cores; ``shbench bench --large``).
    """

    def px(n: int) -> int:
        return max(4, int(round(n * scale)))

    def count(n: int) -> int:
        return max(256, int(round(n * scale)))

    full = scale == 1.0
    cases = []
    H, W = px(512), px(1024)
    for degree in (2, 4, 8, 16, 32, 128):
        # the texel-rule baselines build the whole basis at every texel: only up to degree 16
        cases.append(Case(f"quadrature/{W}x{H}/L{degree}", "quadrature",
                          {"height": H, "width": W, "degree": degree, "baselines": degree <= 16, "ducc0": degree >= 8},
                          0.010 if (degree == 8 and full) else None))
    H4, W4 = px(2048), px(4096)
    for degree in (16, 32) + ((128, 256) if large else ()):
        cases.append(Case(f"quadrature/{W4}x{H4}/L{degree}", "quadrature",
                          {"height": H4, "width": W4, "degree": degree, "baselines": False, "ducc0": degree >= 32},
                          1.0 if (degree == 32 and full) else None))
    for n in (count(10**5), count(10**6)):
        cases.append(Case(f"mc/{W}x{H}/L8/N{n}", "mc",
                          {"height": H, "width": W, "degree": 8, "n_samples": n, "sampler": "uniform", "seed": 0}))
    for (w, h) in ((px(512), px(512)), (px(1920), px(1080))):
        for degree in (2, 4, 8):
            cases.append(Case(f"shade/{w}x{h}/L{degree}", "shade", {"width": w, "height": h, "degree": degree},
                              0.006 if (full and (w, h) == (1920, 1080) and degree == 4) else None))
    b = px(128)
    cases.append(Case(f"irradiance/{b}x{b}/L2-vs-bruteforce", "bruteforce",
                      {"width": b, "height": b, "degree": 2, "envmap_height": H, "envmap_width": W}))
    cases.append(Case(f"reference/{b}x{b}/exact-vs-bruteforce", "reference",
                      {"width": b, "height": b, "envmap_height": H, "envmap_width": W}))
    n_score = 400 if full else 20  # shbench score: SH predictions on three spheres (harness.scoring.bench)
    cases.append(Case(f"score/shbench/N{n_score}", "score",
                      {"n_predictions": n_score, "truth_size": None if full else [px(1024), px(512)]},
                      600.0 * n_score / 2000 if full else None))
    n_maps = 200 if full else 4  # envmap predictions at 256 x 128: texel transfers (24 or more of a size)
    cases.append(Case(f"score/shbench-envmap/N{n_maps}", "score",
                      {"n_predictions": n_maps, "kind": "envmap", "map_size": [px(256), px(128)],
                       "truth_size": None if full else [px(1024), px(512)]},
                      600.0 * n_maps / 2000 if full else None))
    from .glossy import glossy_cases  # issue 29: glossy SH shading beside diffuse, and the glossy reference

    cases += glossy_cases(px, full)
    return cases


def _sphericart(impl: dict, notes: list, fn):
    """Add sphericart at its best thread setting (BLAS 1 thread; OpenMP 1 or 2, measured now) to ``impl``."""
    from . import baselines

    setting, tried = baselines.best_thread_setting(fn)
    impl["sphericart"] = baselines.with_threads(fn, setting)
    notes.append(f"sphericart at its best thread setting: BLAS {setting['blas']}, OpenMP {setting['openmp']} "
                 f"(tried, median s: {', '.join(f'{k} {v:.4g}' for k, v in tried.items())})")


def _quadrature_case(case: Case, sphericart: bool):
    from ..projection.quadrature import project_latlong
    from . import baselines

    p = case.params
    env = _environment(p["height"], p["width"])
    L, H, W, C = p["degree"], p["height"], p["width"], 3
    impl = {"ours": lambda: project_latlong(env.bitmap, L, env.to_world)}
    notes = ["ours: the exact integral of the bilinear map (float64)"]
    if p.get("baselines", True):
        impl["numpy"] = lambda: baselines.project_texels(env, L)
        notes.append("numpy/sphericart: the texel rule (basis at every texel, built every call)")
        if sphericart:
            basis = baselines.SphericartBasis(L)
            _sphericart(impl, notes, lambda: baselines.project_texels(env, L, basis=lambda d, _L: basis(d)))
    if p.get("ducc0") and baselines.ducc0_available():
        ducc = baselines.Ducc0Projection(env.bitmap, L)
        if ducc.supported:
            impl["ducc0"] = ducc
            notes.append(f"ducc0: sht.analysis_2d, CC geometry (the map's own rows), {baselines.DUCC0_THREADS} "
                         "threads, float64 channel-major copy made once outside the timing; paired rounds")
        else:
            notes.append(f"ducc0 left out: its CC grid needs H >= L + 2 and W >= 2L + 1 (H = {H}, W = {W})")
    fft = _uses_fft(W, L)
    row_flops = 2.0 * H * W * C * 2.5 * math.log2(max(W, 2)) if fft else 2.0 * H * W * C * 2 * (L + 1)
    floor = Floor(flops=row_flops + 2.0 * H * C * (L + 1) * (L + 2),
                  bytes=4.0 * H * W * C, flop_rate="float64_gemm_flops",
                  formula=("row FFT 2 H W C 2.5 log2 W" if fft else "row DFT 2 H W C 2(L+1)")
                  + " + column sums 2 H C (L+1)(L+2) flops (float64); the float32 map read once")
    return impl, floor, notes


def _uses_fft(width: int, degree: int) -> bool:
    from ..projection.quadrature import _use_fft

    return _use_fft(width, degree)


def _mc_case(case: Case, sphericart: bool):
    from ..projection.montecarlo import project_mc
    from . import baselines

    p = case.params
    env = _environment(p["height"], p["width"])
    L, n, seed = p["degree"], p["n_samples"], p["seed"]
    K = cv.n_coefficients(L)
    impl = {"ours": lambda: project_mc(env, L, "uniform", [n], seed)}
    impl["numpy"] = lambda: baselines.project_mc_uniform(env, L, n, seed)
    notes = ["same random numbers in all three (numpy PCG64, uniform)"]
    if sphericart:
        basis = baselines.SphericartBasis(L)
        _sphericart(impl, notes, lambda: baselines.project_mc_uniform(env, L, n, seed, basis=lambda d, _L: basis(d)))
    floor = Floor(flops=n * (2.0 * 3 * K + 3.0 * K + 60.0), bytes=16.0 * n, flop_rate="float32_flops",
                  formula="per sample: 2*3K accumulate + 3K basis + ~60 mapping/lookup flops; "
                          "16 bytes of random numbers (numpy's RNG itself not counted)")
    return impl, floor, notes


def _shade_case(case: Case, sphericart: bool):
    from .. import backend
    from ..projection.quadrature import project_latlong
    from ..sh.evaluate import eval_wide, shade_lambertian, shade_lambertian_dr
    from . import baselines

    p = case.params
    m = backend.array_types()
    L, n = p["degree"], p["width"] * p["height"]
    K = cv.n_coefficients(L)
    env = _environment(512, 1024)
    coefficients = project_latlong(env.bitmap, L, env.to_world)
    normals, albedo = _normals(n), _albedo(n)
    normals_dr, albedo_dr = _array3f(m, normals), _array3f(m, albedo)
    impl = {
        "ours": lambda: eval_wide(shade_lambertian_dr(normals_dr, coefficients, albedo_dr)),
        "ours_numpy_io": lambda: shade_lambertian(normals, coefficients, albedo),
        "numpy": lambda: baselines.shade(normals, coefficients, albedo),
    }
    notes = ["ours: normals and albedo already in Dr.Jit (a G-buffer), Array3f out, evaluated by "
             f"harness.sh.evaluate.eval_wide ({backend.llvm_vector_width()} lanes natively); "
             "ours_numpy_io: numpy (N,3) in and out; numpy/sphericart: float32 basis"]
    if sphericart:
        basis = baselines.SphericartBasis(L)
        _sphericart(impl, notes, lambda: baselines.shade(normals, coefficients, albedo,
                                                         basis=lambda d, _L, dtype: basis(d, dtype)))
    floor = Floor(flops=n * (2.0 * 3 * K + 3.0 * K + 9.0), bytes=4.0 * 9 * n, flop_rate="float32_flops",
                  formula="per pixel: 2*3K dot products + 3K basis + 9 albedo flops; "
                          "normals and albedo read, RGB written, float32")
    return impl, floor, notes


def _bruteforce_case(case: Case, sphericart: bool):
    from ..projection.quadrature import project_latlong
    from ..render.bruteforce import bruteforce_irradiance, texel_quadrature
    from ..sh.evaluate import irradiance

    p = case.params
    L, n = p["degree"], p["width"] * p["height"]
    K = cv.n_coefficients(L)
    env = _environment(p["envmap_height"], p["envmap_width"])
    coefficients = project_latlong(env.bitmap, L, env.to_world)
    normals = _normals(n)
    quadrature = texel_quadrature(env, subdivisions=0)
    impl = {
        "ours": lambda: irradiance(normals, coefficients),
        "ours_with_projection": lambda: irradiance(normals, project_latlong(env.bitmap, L, env.to_world)),
        "bruteforce": lambda: bruteforce_irradiance(quadrature, normals),
    }
    floor = Floor(flops=n * (2.0 * 3 * K + 3.0 * K), bytes=4.0 * 6 * n, flop_rate="float32_flops",
                  formula="per pixel: 2*3K dot products + 3K basis flops; normals read, RGB written")
    notes = [f"bruteforce: sum over all {quadrature.size} non-black texels per pixel "
             "(harness.render.bruteforce, Dr.Jit); numpy normals in and out for both"]
    return impl, floor, notes


def _reference_case(case: Case, sphericart: bool):
    from ..render.bruteforce import bruteforce_irradiance, texel_quadrature
    from ..render import reference
    from ..render.reference import CHECK_NORMALS, DEFAULT_NODES, exact_irradiance, reference_irradiance

    p = case.params
    n = p["width"] * p["height"]
    H = p["envmap_height"]
    env = _environment(H, p["envmap_width"])
    normals = _normals(n)
    quadrature = texel_quadrature(env, subdivisions=0)

    def fresh(fn):
        def call():
            reference._IRRADIANCE.clear()  # the memo by content would answer every repeat
            return fn()
        return call

    impl = {
        "ours": fresh(lambda: reference_irradiance(env, normals)),
        "ours_unchecked": fresh(lambda: exact_irradiance(env, normals)),
        "bruteforce": lambda: bruteforce_irradiance(quadrature, normals),
    }
    # ~64 % of the theta range of a random normal needs the arc (the rest is closed form);
    # per theta node 2 rows x 2 arc ends x 15 float64 gathers and ~400 flops
    flops = n * 0.64 * (H + 1) * DEFAULT_NODES * 400.0
    floor = Floor(flops=flops, bytes=8.0 * 15 * H * p["envmap_width"], flop_rate="float32_flops",
                  formula="per normal: 0.64 (H + 1) theta segments x nodes x ~400 flops (float64 counted as "
                          "float32: a lower bound); the float64 row tables (15 per texel) read once")
    notes = ["ours: harness.render.reference.reference_irradiance as the sweep calls it: exact in phi, "
             f"{DEFAULT_NODES}-point Gauss-Legendre in theta, with its accuracy check (2x nodes on "
             f"{CHECK_NORMALS} normals; "
             "nodes doubled while the stated accuracy exceeds TARGET_ACCURACY); ours_unchecked: one rule, no check; "
             "the irradiance memo is cleared before every call, the per-map tables (like the brute force's "
             "quadrature) are built once, in the first call",
             f"bruteforce: the texel rule over all {quadrature.size} non-black texels per normal "
             "(harness.render.bruteforce), not exact at the horizon kink"]
    return impl, floor, notes


def _score_case(case: Case, sphericart: bool):
    from ..scoring.bench import score_case

    return score_case(case, sphericart)


BUILDERS = {"quadrature": _quadrature_case, "mc": _mc_case, "shade": _shade_case, "bruteforce": _bruteforce_case,
            "reference": _reference_case, "score": _score_case}


def _glossy_case(case: Case, sphericart: bool):
    from . import glossy

    return {"glossy_shade": glossy.glossy_shade_case, "glossy_reference": glossy.glossy_reference_case}[case.kind](
        case, sphericart)


BUILDERS.update(glossy_shade=_glossy_case, glossy_reference=_glossy_case)


PAIRED_MIN_ROUNDS = 41  # a full run's paired rounds, where they fit in PAIRED_MIN_SECONDS
PAIRED_MIN_SECONDS = 2.0


def time_paired(impl: dict, *, repeats: int, budget_s: float, min_rounds: int = 0,
                min_rounds_s: float = PAIRED_MIN_SECONDS) -> dict[str, Timing]:
    """Time several implementations in paired rounds: each round calls every one, in rotating order.

    On a shared machine the load drifts over seconds; interleaving gives every
    implementation the same load, so their ratio is fair even when the times
    are not (:meth:`CaseResult.ratios` takes the median of the rounds' ratios).
    Within a round each timed call comes right after an untimed call of the
    same implementation, so that it finds its own inputs in cache, as in
    :func:`time_callable`'s back-to-back repeats (a call right after another
    implementation's finds a cold cache and runs slower).
    Each is warmed up once first (its ``first_call_s``); the number of rounds
    is ``repeats``, raised to ``min_rounds`` as far as the rounds fit in
    ``min_rounds_s`` (9 rounds of a few milliseconds measure the machine's
    moment more than the code: 41 of them take under a second), and cut to fit
    ``budget_s`` for the slowest.
    """
    gc.collect()
    names = list(impl)
    first = {}
    for name in names:
        t0 = time.perf_counter()
        impl[name]()
        first[name] = time.perf_counter() - t0

    def fitting(seconds_per_call: float) -> int:
        """Rounds within ``budget_s`` for an implementation of this call time (twice a round: twin and timed)."""
        return int(budget_s / max(2 * seconds_per_call, 1e-9))

    rounds = max(1, min(repeats, fitting(max(first.values()))))
    seconds = {name: [] for name in names}
    enabled = gc.isenabled()
    gc.disable()
    try:
        r = 0
        while r < rounds:
            k = r % len(names)
            for name in names[k:] + names[:k]:
                impl[name]()
                t0 = time.perf_counter()
                impl[name]()
                seconds[name].append(time.perf_counter() - t0)
            if r == 0:  # the first timed round (warm, unlike the first calls) sizes the extra rounds
                round_s = max(2 * sum(seconds[name][0] for name in names), 1e-9)
                extra = min(min_rounds, int(min_rounds_s / round_s), fitting(max(seconds[name][0] for name in names)))
                rounds = max(rounds, extra)
            r += 1
    finally:
        if enabled:
            gc.enable()
    return {name: Timing(seconds[name], first[name], paired=True) for name in names}


PAIRED_WITH_OURS = {"quadrature": ("ducc0",), "shade": ("numpy", "sphericart"), "glossy_shade": ("diffuse",)}
"""Per case kind, the baselines timed in paired rounds with ours: those whose ratio to ours a target judges.

The quadrature's numpy and sphericart baselines are left out: a round with
them takes hundreds of milliseconds, so ours and ducc0 would lose their extra
rounds (and nothing judges those ratios).
"""


def run_case(case: Case, *, repeats: int, budget_s: float, sphericart: bool, baselines: bool = True,
             paired_min_rounds: int = 0, progress=None) -> CaseResult:
    """Build the case's inputs, time each implementation (ours first), drop the inputs.

    Ours and the case kind's :data:`PAIRED_WITH_OURS` baselines are timed in
    paired rounds (:func:`time_paired`, at least ``paired_min_rounds`` where
    they fit); the others one implementation after the other.
    """
    impl, floor, notes = BUILDERS[case.kind](case, sphericart)
    if not baselines:
        impl = {name: fn for name, fn in impl.items() if name.startswith("ours")}
    timings = {}
    partners = [name for name in PAIRED_WITH_OURS.get(case.kind, ()) if name in impl]
    if partners:
        pair = {name: impl.pop(name) for name in ["ours", *partners]}
        if progress is not None:
            progress(f"{case.id}: {', '.join(pair)}, paired")
        timings.update(time_paired(pair, repeats=repeats, budget_s=budget_s, min_rounds=paired_min_rounds))
        notes.append(f"ours and {' and '.join(partners)} in {len(timings['ours'].seconds)} paired rounds; "
                     "ratio: the median of the rounds' ratios")
    for name, fn in impl.items():
        if progress is not None:
            progress(f"{case.id}: {name}")
        # a case may ask for a few repeats beyond the full budget (a median, not one call); --quick keeps its budget
        min_repeats = case.params.get("min_repeats", 1) if budget_s >= FULL_BUDGET_S else 1
        timings[name] = time_callable(fn, repeats=repeats, budget_s=budget_s, min_repeats=min_repeats)
    del impl
    gc.collect()
    return CaseResult(case.id, case.kind, dict(case.params), timings, floor, case.target_s, notes, peak_rss_bytes())
