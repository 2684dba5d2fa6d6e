"""Mitsuba path-traced ground truth, rendered as two independent halves, cached.

Each ground truth is two renders of ``spp / 2`` samples per pixel with
different seeds, A and B. Their mean is the reference image and their
difference measures its noise: per pixel ``Var[(A + B) / 2] ~ (A - B)^2 / 4``
(unbiased, since A and B are independent and identically distributed), so the
noise floor is measured, never guessed.

Progressive rendering. Each half is a fixed, deterministic schedule of
batches: batch 0 and batch 1 have ``base_spp / 2`` samples per pixel, batch
b >= 2 has ``2^(b-1) base_spp / 2``, so after B batches a half holds
``2^(B-1) base_spp / 2`` samples and the GT ``spp = base_spp 2^(B-1)``
(``base_spp`` defaults to ``spp``: one batch, today's single render). Batch
b of half h renders with its own seed (:func:`batch_seed` of (seed, h, b)),
and a half is the sample-count-weighted float64 mean of its batch images.
The cache stores the *stream* -- the batch images of both halves, keyed
without the spp -- so a 4096-spp GT reuses the 1024-spp one's samples and
asking for more spp renders only the missing batches; resuming gives the
same bytes as rendering in one go. ``target_noise`` (a relative RMS floor,
:func:`noise_floor`) adds batches until the floor is reached or ``max_spp``
would be exceeded (``budget_exhausted``); :func:`refine_ground_truth`
continues an existing GT to a tighter target or a larger spp. A multijitter
stream of several batches is stratified within each batch only: measured on a
32^2 sphere under ``city``, 1024 spp as 128+128+256+512 had a 1.10-1.28x higher
floor than one 1024-spp render (the independent sampler: equal).

Determinism. ``mi.render``'s film scatter-adds samples into pixels with
atomics, so the same render differed by 1 ulp in a few pixels from run to run
(64^2, 128 spp: 1-4 of 4096 pixels in 5 of 7 repeats). :func:`render_pass`
traces the very same samples (Mitsuba's own render loop, replayed) and sums
each pixel in a fixed order in float64, so a GT is the same bytes on every
run and thread count, at the cost of reading the samples back: measured
1.11x / 1.05x / 1.00x ``mi.render``'s time at 64^2 x 128, 128^2 x 128 and
128^2 x 512 spp (paired medians, loaded 2-core machine) and +124 MB peak
RSS at 8.4 M samples per pass (301 MB against 177 MB).

Renders are cached on disk, content-addressed by everything that changes the
pixels (:func:`ground_truth_inputs`), written atomically, and verified by a
checksum when read back: a truncated or corrupt file is re-rendered.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import backend
from ..conventions import rec709_luminance
from ..errors import InputValueError
from .cache import ArrayCache, cache_key

CACHE_FORMAT = 3  # 3: pixel sums in a fixed order (2: film atomics, thread-order bytes; 1: two halves per spp)
CACHE_ENV = "SHBENCH_CACHE_DIR"
SAMPLERS = ("multijitter", "stratified", "ldsampler", "orthogonal", "independent")
DEFAULT_SAMPLER = "multijitter"
DEFAULT_SPP = 1024
# Vectorised variants only: the G-buffer and the SH evaluator trace whole images
# at once, which ``scalar_rgb`` cannot.
VARIANTS = ("auto", "llvm_ad_rgb", "cuda_ad_rgb")
SEED_LIMIT = 2**15  # GT seeds are below this: Mitsuba's 32-bit seed holds (2 seed + half) * 2^16 + pass
# Seed bits: GT seed (15) | half (1) | batch (6) | pass (10) -- a 32-bit Mitsuba seed.
MAX_BATCHES = 64
MAX_PASSES = 1024
# One Mitsuba pass traces width*height*spp paths at once; beyond this many the
# wavefront state needs several GB, so larger renders are split into passes.
MAX_SAMPLES_PER_PASS = 1 << 23


def default_cache_dir() -> Path:
    """``$SHBENCH_CACHE_DIR`` if set, else ``~/.cache/shbench/gt``."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "shbench" / "gt"


@dataclass(frozen=True)
class GroundTruthSettings:
    """How the path tracer renders the reference.

    Attributes
    ----------
    spp : int
        Samples per pixel of the *whole* reference; each half gets ``spp // 2``.
        Even, >= 2.
    sampler : {"multijitter", "stratified", "ldsampler", "orthogonal", "independent"}
        Mitsuba sampler. Default ``multijitter``: 0.55 % relative error at 1024
        spp where ``independent`` gives 2.6 % (DESIGN.md section 3).
    seed : int
        Half A renders with seed ``2 seed``, half B with ``2 seed + 1``.
    max_depth : int
        ``path`` integrator depth: 2 = direct lighting with shadows, -1 =
        unlimited bounces (interreflection). Identical on convex shapes.
    variant : str
        Mitsuba variant or ``auto`` (``cuda_ad_rgb`` with a GPU, else
        ``llvm_ad_rgb``).
    target_noise : float
        Relative RMS noise floor of the GT mean (:func:`noise_floor`, the
        sweep's ``gt_noise_rel_rmse``) to render down to, adding batches
        beyond ``spp``; 0 (default): render exactly ``spp``.
    max_spp : int
        Budget of the progressive render (0: ``spp``, i.e. no refinement).
        Rounded down to the batch schedule.
    base_spp : int
        spp of the first batch pair, which fixes the stream (the schedule of
        batches and their seeds); 0 (default): ``spp``. ``spp`` must be
        ``base_spp 2^k``.
    """

    spp: int = DEFAULT_SPP
    sampler: str = DEFAULT_SAMPLER
    seed: int = 0
    max_depth: int = 2
    variant: str = "auto"
    target_noise: float = 0.0
    max_spp: int = 0
    base_spp: int = 0

    def __post_init__(self):
        validate_settings(self)

    @property
    def half_spp(self) -> int:
        return self.spp // 2

    @property
    def stream_spp(self) -> int:
        """spp of the first batch pair (``base_spp`` or ``spp``)."""
        return int(self.base_spp or self.spp)

    @property
    def batches(self) -> int:
        """Batches per half that make ``spp``."""
        return batches_for(self.spp, self.stream_spp)

    @property
    def budget_spp(self) -> int:
        """The largest schedule spp within ``max_spp`` (at least ``spp``)."""
        if not self.max_spp or self.max_spp <= self.spp:
            return int(self.spp)
        b = self.batches
        while b + 1 <= MAX_BATCHES and spp_after(b + 1, self.stream_spp) <= self.max_spp:
            b += 1
        return spp_after(b, self.stream_spp)

    @property
    def half_seeds(self) -> tuple[int, int]:
        """Seeds of batch 0 of each half (see :func:`batch_seed`)."""
        return batch_seed(self.seed, 0, 0), batch_seed(self.seed, 1, 0)

    def integrator(self) -> dict:
        return {"type": "path", "max_depth": int(self.max_depth), "hide_emitters": True}


def spp_after(batches: int, base_spp: int) -> int:
    """GT spp after ``batches`` batches per half: base, then doubling (``base 2^(batches - 1)``)."""
    return int(base_spp) if batches <= 1 else int(base_spp) << (batches - 1)


def batch_half_spp(index: int, base_spp: int) -> int:
    """Samples per pixel of batch ``index`` of one half: base/2 for batches 0 and 1, then doubling."""
    return int(base_spp) // 2 if index <= 1 else (int(base_spp) // 2) << (index - 1)


def batches_for(spp: int, base_spp: int) -> int:
    """Batches per half giving ``spp`` (``spp`` must be ``base_spp 2^k``)."""
    ratio, rest = divmod(int(spp), int(base_spp))
    if rest or ratio < 1 or ratio & (ratio - 1):
        raise InputValueError(f"spp {spp} is not on the batch schedule of base_spp {base_spp} "
                              f"(base_spp x 2^k); e.g. spp {base_spp * 2 ** max(0, (max(ratio, 1)).bit_length() - 1)}")
    return ratio.bit_length()


def batch_seed(seed: int, half: int, batch: int, render_pass: int = 0) -> int:
    """Mitsuba seed of pass ``render_pass`` of batch ``batch`` of half ``half``: distinct for every tuple.

    Bits: GT seed (15) | half (1) | batch (6) | pass (10), a 32-bit integer.
    """
    return ((((int(seed) << 1) | int(half)) << 6 | int(batch)) << 10) | int(render_pass)


def validate_settings(s: GroundTruthSettings) -> None:
    """Raise :class:`InputValueError` naming the bad setting and the fix."""
    if isinstance(s.spp, bool) or not isinstance(s.spp, (int, np.integer)) or s.spp < 2 or s.spp % 2:
        raise InputValueError(f"spp must be an even integer >= 2 (two halves of spp/2 each), got {s.spp!r}; "
                              "e.g. --spp 1024")
    if s.sampler not in SAMPLERS:
        raise InputValueError(f"GT sampler must be one of {', '.join(SAMPLERS)}, got {s.sampler!r}")
    # Mitsuba seeds are 32-bit; passes use (2 seed + half) * 2^16 + pass
    if isinstance(s.seed, bool) or not isinstance(s.seed, (int, np.integer)) or not 0 <= s.seed < SEED_LIMIT:
        raise InputValueError(f"GT seed must be an integer in [0, {SEED_LIMIT}), got {s.seed!r}")
    if isinstance(s.max_depth, bool) or not isinstance(s.max_depth, (int, np.integer)) or not (
            s.max_depth == -1 or s.max_depth >= 1):
        raise InputValueError(f"max_depth must be -1 (unlimited) or >= 1 (2 = direct light with shadows), "
                              f"got {s.max_depth!r}")
    if s.variant not in VARIANTS:
        raise InputValueError(f"variant must be one of {', '.join(VARIANTS)} (vectorised, for whole-image "
                              f"G-buffers), got {s.variant!r}")
    if isinstance(s.target_noise, bool) or not isinstance(s.target_noise, (int, float, np.floating)) or not (
            0.0 <= float(s.target_noise) < 1.0):
        raise InputValueError(f"target_noise must be a relative RMS floor in [0, 1) (0: render exactly spp), "
                              f"got {s.target_noise!r}")
    for name in ("max_spp", "base_spp"):
        value = getattr(s, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0 or value % 2:
            raise InputValueError(f"{name} must be an even integer >= 0 (0: spp), got {value!r}")
    if s.max_spp and s.max_spp < s.spp:
        raise InputValueError(f"max_spp ({s.max_spp}) must be >= spp ({s.spp}) (0: no refinement)")
    if s.base_spp and s.base_spp < 2:
        raise InputValueError(f"base_spp must be >= 2, got {s.base_spp!r}")
    b = batches_for(s.spp, s.stream_spp)
    if b > MAX_BATCHES:
        raise InputValueError(f"spp {s.spp} needs {b} batches of base_spp {s.stream_spp}; at most {MAX_BATCHES}")


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """A path-traced reference image with its measured noise.

    Attributes
    ----------
    halves : ndarray (2, H, W, 4) float32
        The two independent half renders, linear RGB radiance
        [W m^-2 sr^-1] and coverage alpha (box filter; ``hide_emitters``, so
        the RGB is premultiplied by coverage).
    settings : GroundTruthSettings
    variant : str
        The Mitsuba variant that rendered it.
    key : str
        Cache key (SHA-256 of :attr:`inputs`).
    inputs : dict
        Everything the key covers.
    cache_hit : bool
        Read from the cache rather than rendered now.
    render_seconds : float
        Wall time of the original render (both halves).
    load_seconds : float
        Wall time of this call (render or cache read).
    half_spp_used : tuple of int
        Samples per pixel Mitsuba really took in each half (samplers round up).
    noise_floor : float
        :func:`noise_floor` of the halves (relative RMS of the mean).
    batches : int
        Batches per half accumulated (``settings.spp = base 2^(batches-1)``).
    rendered_batches : int
        Batches per half rendered by this call (0: all from the cache).
    target_noise : float
        The floor asked for (0: none).
    budget_exhausted : bool
        A ``target_noise`` was asked for and not reached within ``max_spp``.
    """

    halves: np.ndarray
    settings: GroundTruthSettings
    variant: str
    key: str
    inputs: dict = field(default_factory=dict)
    cache_hit: bool = False
    render_seconds: float = 0.0
    load_seconds: float = 0.0
    half_spp_used: tuple = ()
    noise_floor: float = float("nan")
    batches: int = 1
    rendered_batches: int = 0
    target_noise: float = 0.0
    budget_exhausted: bool = False

    @property
    def half_images(self) -> np.ndarray:
        """(2, H, W, 3) RGB of the halves."""
        return self.halves[..., :3]

    @property
    def image(self) -> np.ndarray:
        """(H, W, 3) float32 reference: the mean of the halves."""
        return (0.5 * (self.halves[0, ..., :3] + self.halves[1, ..., :3])).astype(np.float32)

    @property
    def alpha(self) -> np.ndarray:
        """(H, W) float32 coverage, mean of the halves."""
        return 0.5 * (self.halves[0, ..., 3] + self.halves[1, ..., 3])

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool: pixels fully covered by the shape in both halves."""
        return np.all(self.halves[..., 3] >= 1.0 - 1e-6, axis=0)

    @property
    def variance(self) -> np.ndarray:
        """(H, W, 3) per-pixel variance estimate of :attr:`image`: (A - B)^2 / 4."""
        d = self.halves[0, ..., :3].astype(np.float64) - self.halves[1, ..., :3]
        return 0.25 * d * d

    @property
    def luminance_variance(self) -> np.ndarray:
        """(H, W) variance estimate of the Rec.709 luminance of :attr:`image`."""
        d = rec709_luminance(self.halves[0, ..., :3].astype(np.float64) - self.halves[1, ..., :3])
        return 0.25 * d * d

    @property
    def shape(self) -> tuple[int, int]:
        return self.halves.shape[1], self.halves.shape[2]

    def provenance(self) -> dict:
        return {
            "key": self.key,
            "cache_hit": self.cache_hit,
            "render_seconds": self.render_seconds,
            "load_seconds": self.load_seconds,
            "variant": self.variant,
            "settings": asdict(self.settings),
            "half_spp_used": list(self.half_spp_used),
            "noise_floor": self.noise_floor,
            "batches": self.batches,
            "rendered_batches": self.rendered_batches,
            "target_noise": self.target_noise,
            "budget_exhausted": self.budget_exhausted,
            "mitsuba": self.inputs.get("mitsuba"),
            "drjit": self.inputs.get("drjit"),
        }


# --------------------------------------------------------------------------- key


def ground_truth_inputs(assets, env, settings: GroundTruthSettings, variant: str) -> dict:
    """JSON-able record of every input that affects the rendered pixels.

    Lighting by content (bitmap bytes and rotation), geometry and albedo by
    content, the camera, sampling, integrator, variant and the renderer's
    versions. Labels (scene or envmap names) are left out on purpose: renaming
    a file must not invalidate its renders.
    """
    import drjit as dr
    import mitsuba as mi

    return {
        "format": CACHE_FORMAT,
        "environment": env.content_hash(),
        "scene": assets.fingerprint(),
        # the stream: batch b of half h has batch_half_spp(b, base_spp) samples, seed batch_seed(seed, h, b, pass)
        "base_spp": int(settings.stream_spp),
        "seed": int(settings.seed),
        "schedule": "base/2, base/2, then doubling; seed|half|batch|pass bits 15|1|6|10",
        "sampler": settings.sampler,
        "integrator": settings.integrator(),
        "film": {"filter": "box", "pixel_format": "rgba", "reduction": "per-pixel float64 sum in lane order"},
        "max_samples_per_pass": MAX_SAMPLES_PER_PASS,
        "variant": variant,
        "mitsuba": mi.__version__,
        "drjit": dr.__version__,
    }


# --------------------------------------------------------------------------- cache


class GroundTruthCache(ArrayCache):
    """Content-addressed store of batch streams: ``<dir>/<key[:2]>/<key>.npz``.

    Each file holds the batch images of both halves (``batches`` (B, 2, H, W, 4)
    float32, ``used`` (B, 2) the spp Mitsuba took) and a JSON header with the inputs and a SHA-256
    of the pixel bytes; :meth:`load` returns None (and warns) when a file is
    missing, truncated, corrupt or for another key. The layout is the generic
    :class:`harness.render.cache.ArrayCache`.
    """

    def __init__(self, directory=None):
        super().__init__(directory if directory is not None else default_cache_dir(), label="ground-truth",
                         format=CACHE_FORMAT, dtypes={"batches": np.float32, "used": np.int64})

    def load(self, key: str):
        """(batches (B, 2, H, W, 4) float32, used (B, 2) int64, header) of a stream, or None."""
        found = self.load_arrays(key, ("batches", "used"))
        if found is None:
            return None
        arrays, header = found
        return arrays["batches"], arrays["used"].astype(np.int64), header

    def store(self, key: str, batches: np.ndarray, used: np.ndarray, header: dict) -> Path:
        return self.store_arrays(key, {"batches": np.ascontiguousarray(batches, dtype=np.float32),
                                       "used": np.ascontiguousarray(used, dtype=np.int64)}, header)


# --------------------------------------------------------------------------- render


def render_pass(scene, spp: int, seed: int) -> tuple[np.ndarray, int]:
    """Per-pixel float64 sums (H, W, 4) of ``spp`` camera samples and the spp the sampler took.

    Mitsuba's JIT ``SamplingIntegrator::render`` to the letter -- the same
    sampler seeding and call order, pixel-major lanes (lane = pixel spp +
    sample), film position = pixel + ``sampler.next_2d()``, the sensor's ray
    differential scaled by spp^-1/2, ``integrator.sample`` -- so every sample
    is bit for bit the one ``mi.render`` traces (tests/test_determinism.py
    checks this at 1 spp). Only the reduction differs: ``mi.render``'s film
    scatter-adds the samples into pixels with atomics in whatever order the
    threads run (the same render differed in 1-6 pixels by 1 ulp from run to
    run); here the radiance (``ray_weight * L``, RGB) and coverage alpha
    (1 on a valid path, ``hide_emitters``) of every lane are read back and each
    pixel's samples are summed in lane order in float64 by numpy, so the sums
    are the same bytes on any thread count. Box filter: a sample counts only
    in its own pixel, weight 1, as Mitsuba's box-filter fast path does.
    """
    import drjit as dr
    import mitsuba as mi

    sensor = scene.sensors()[0]
    film, sampler, integrator = sensor.film(), sensor.sampler(), scene.integrator()
    if not film.rfilter().is_box_filter() or film.sample_border():
        raise ValueError("the ground truth needs a box-filtered film without border sampling")
    sampler.set_sample_count(int(spp))
    spp = int(sampler.sample_count())  # stratified samplers round up to their grid
    width, height = (int(x) for x in film.crop_size())
    lanes = width * height * spp
    sampler.set_samples_per_wavefront(spp)
    sampler.seed(int(seed), lanes)
    pixel = dr.arange(mi.UInt32, lanes) // spp
    row = pixel // width
    pos = mi.Vector2f(mi.Vector2i(pixel - row * width, row)) + mi.ScalarVector2f(film.crop_offset())
    scale = mi.ScalarVector2f(1.0 / width, 1.0 / height)
    offset = -mi.ScalarVector2f(film.crop_offset()) * scale
    film_pos = dr.fma(pos + sampler.next_2d(), scale, offset)
    aperture = sampler.next_2d() if sensor.needs_aperture_sample() else mi.Point2f(0.5)
    time_ = mi.Float(sensor.shutter_open())
    if sensor.shutter_open_time() > 0:
        time_ += sampler.next_1d() * sensor.shutter_open_time()
    ray, ray_weight = sensor.sample_ray_differential(time_, 0.0, film_pos, aperture)
    if ray.has_differentials:
        ray.scale_differential(float(1.0 / np.sqrt(np.float32(spp))))
    radiance, valid, _ = integrator.sample(scene, sampler, ray)
    rgb = ray_weight * radiance
    alpha = dr.select(valid, mi.Float(1.0), mi.Float(0.0))
    dr.eval(rgb, alpha)
    sums = np.empty((height * width, 4), np.float64)
    for c, channel in enumerate((rgb.x, rgb.y, rgb.z, alpha)):  # one channel at a time: no stacked copy
        sums[:, c] = np.asarray(channel).reshape(height * width, spp).sum(axis=1, dtype=np.float64)
    return sums.reshape(height, width, 4), spp


def render_half(scene, spp: int, seed, n_pixels: int) -> tuple[np.ndarray, int]:
    """One independent render (H, W, 4) float32 and the spp Mitsuba really used.

    ``seed``: an int, or a callable ``pass -> seed``. Large renders are split
    into passes (:data:`MAX_SAMPLES_PER_PASS`), pass k seeded ``seed(k)``
    (an int seed: ``seed * 2^16 + k``), each rendered by :func:`render_pass`;
    the float64 pixel sums of the passes are added in pass order and divided
    by the total spp: the box-filtered pixel mean, the same bytes on any
    thread count. Stratified samplers round the count up to their grid
    (``multijitter``: 512 -> 528; powers of 4 are exact), hence the second
    return value.
    """
    # at least 1 spp a pass: a pass of 0 spp would divide by zero inside the kernel (SIGFPE), so an image of
    # more than MAX_SAMPLES_PER_PASS pixels at few spp renders passes of 1 spp, each above the limit
    passes = max(1, min(spp, -(-n_pixels * spp // MAX_SAMPLES_PER_PASS)))
    if passes > MAX_PASSES:
        raise InputValueError(f"{spp} spp at {n_pixels} pixels needs {passes} render passes (at most {MAX_PASSES}); "
                              "use fewer spp per batch (a smaller base_spp) or a smaller image")
    if not callable(seed):
        base = int(seed)
        seed = (lambda k: base) if passes == 1 else (lambda k: base * 65536 + k)
    counts = [spp // passes + (1 if k < spp % passes else 0) for k in range(passes)]
    acc, used = None, 0
    for k, n in enumerate(counts):
        sums, n_used = render_pass(scene, n, seed(k))
        acc = sums if acc is None else acc + sums
        used += n_used
    return (acc / used).astype(np.float32), used


def accumulate_halves(batches: np.ndarray, used: np.ndarray) -> np.ndarray:
    """Halves (2, H, W, 4) float32: the spp-weighted float64 mean of batch images (B, 2, H, W, 4)."""
    total = np.zeros(batches.shape[1:], np.float64)
    for b in range(batches.shape[0]):  # fixed order: the same bytes however the batches were rendered
        for h in range(2):
            total[h] += batches[b, h].astype(np.float64) * float(used[b, h])
    weights = used.sum(axis=0).astype(np.float64)
    return (total / weights[:, None, None, None]).astype(np.float32)


def noise_floor(halves: np.ndarray) -> float:
    """Relative RMS noise of the mean of two halves (2, H, W, 4): sqrt(mean sigma^2) / rms(y).

    Over the fully covered pixels, pooled RGB, with ``sigma^2 = (A - B)^2 / 4``
    -- the sweep's ``gt_noise_rel_rmse`` (:mod:`harness.metrics`). NaN when
    nothing is covered or the image is black.
    """
    mask = np.all(halves[..., 3] >= 1.0 - 1e-6, axis=0)
    if not mask.any():
        return float("nan")
    a, b = halves[0, ..., :3][mask].astype(np.float64), halves[1, ..., :3][mask].astype(np.float64)
    y2 = float(np.mean((0.5 * (a + b)) ** 2))
    if y2 <= 0.0:
        return float("nan")
    return float(np.sqrt(np.mean(0.25 * (a - b) ** 2) / y2))


class _Stream:
    """The batches of one GT stream: loaded from the cache, extended by rendering."""

    def __init__(self, assets, env, settings, inputs, key, store):
        self.assets, self.env, self.settings, self.inputs, self.key, self.store = \
            assets, env, settings, inputs, key, store
        self.images, self.used, self.seconds = [], [], []
        self.rendered = 0
        self.scene = None
        found = store.load(key) if store is not None else None
        if found is not None:
            batches, used, header = found
            seconds = list(header.get("batch_render_seconds", [0.0] * batches.shape[0]))
            self.images = [batches[b] for b in range(batches.shape[0])]
            self.used = [tuple(int(x) for x in used[b]) for b in range(used.shape[0])]
            self.seconds = [float(x) for x in seconds[: batches.shape[0]]]

    def ensure(self, count: int) -> None:
        """Render batches until the stream has ``count`` per half."""
        if len(self.images) >= count:
            return
        if self.scene is None:
            from ..scene.build import mitsuba_scene

            st = self.settings
            self.scene = mitsuba_scene(self.assets, self.env, integrator=st.integrator(), sampler=st.sampler,
                                       spp=batch_half_spp(0, st.stream_spp))
        cam = self.assets.spec.camera
        while len(self.images) < count:
            b = len(self.images)
            n = batch_half_spp(b, self.settings.stream_spp)
            t0 = time.perf_counter()
            rendered = [render_half(self.scene, n, (lambda k, h=h: batch_seed(self.settings.seed, h, b, k)),
                                    cam.width * cam.height) for h in (0, 1)]
            image = np.stack([img for img, _ in rendered])
            if not np.all(np.isfinite(image)):
                raise RuntimeError("Mitsuba returned non-finite pixels; the environment map or scene is invalid")
            self.images.append(image)
            self.used.append(tuple(u for _, u in rendered))
            self.seconds.append(time.perf_counter() - t0)
            self.rendered += 1

    def halves(self, count: int) -> np.ndarray:
        return accumulate_halves(np.stack(self.images[:count]), np.array(self.used[:count], np.int64))

    def save(self) -> None:
        if self.store is None or not self.rendered:
            return
        self.store.store(self.key, np.stack(self.images), np.array(self.used, np.int64),
                         {"inputs": self.inputs, "batch_render_seconds": self.seconds,
                          "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")})


def _next_batches(spp: int, floor: float, target: float, batches: int, budget_batches: int) -> int:
    """Batches per half whose spp should reach ``target`` (floor ~ spp^-1/2, 10 % margin), within the budget."""
    need = spp * (floor / target) ** 2 * 1.1 if target > 0 and np.isfinite(floor) else np.inf
    b = batches + 1
    while b < budget_batches and spp_after(b, 1) / spp_after(batches, 1) * spp < need:
        b += 1
    return min(b, budget_batches)


def render_ground_truth(assets, env, settings: GroundTruthSettings | None = None, *,
                        cache: GroundTruthCache | None | bool = None, target_noise: float | None = None,
                        max_spp: int | None = None) -> GroundTruth:
    """The path-traced reference of ``assets`` lit by ``env``; from the cache if there.

    Parameters
    ----------
    assets : harness.scene.SceneAssets
        Geometry, albedo, camera (``build_assets(spec)``).
    env : Environment
        Lighting as the scene sees it (``spec.light(env)``, rotation applied).
    settings : GroundTruthSettings
    cache : GroundTruthCache, None or False
        None: the default cache (:func:`default_cache_dir`); False: no cache.
    target_noise, max_spp : optional
        Override ``settings.target_noise`` / ``settings.max_spp``.

    Returns
    -------
    GroundTruth
        ``settings`` of the result: ``spp`` the spp reached, ``base_spp`` the
        stream's, so rendering with them again is a cache hit.
    """
    settings = settings or GroundTruthSettings()
    if target_noise is not None or max_spp is not None:
        from dataclasses import replace

        settings = replace(settings, target_noise=settings.target_noise if target_noise is None else target_noise,
                           max_spp=settings.max_spp if max_spp is None else max_spp)
    start = time.perf_counter()
    variant = backend.use_variant(settings.variant)
    inputs = ground_truth_inputs(assets, env, settings, variant)
    key = cache_key(inputs)
    store = None if cache is False else (cache if isinstance(cache, GroundTruthCache) else GroundTruthCache())
    stream = _Stream(assets, env, settings, inputs, key, store)
    batches = settings.batches
    budget = batches_for(settings.budget_spp, settings.stream_spp)
    target = float(settings.target_noise)
    stream.ensure(batches)
    halves = stream.halves(batches)
    floor = noise_floor(halves)
    while target > 0 and not floor <= target and batches < budget:
        batches = _next_batches(spp_after(batches, settings.stream_spp), floor, target, batches, budget)
        stream.ensure(batches)
        halves = stream.halves(batches)
        floor = noise_floor(halves)
    stream.save()
    from dataclasses import replace

    final = replace(settings, spp=spp_after(batches, settings.stream_spp), base_spp=settings.stream_spp)
    used = np.array(stream.used[:batches], np.int64).sum(axis=0)
    return GroundTruth(halves, final, variant, key, inputs, stream.rendered == 0,
                       float(sum(stream.seconds[:batches])), time.perf_counter() - start,
                       tuple(int(u) for u in used), floor, batches, stream.rendered, target,
                       bool(target > 0 and not floor <= target))


def refine_ground_truth(ground_truth: GroundTruth, assets, env, *, target_noise: float | None = None,
                        spp: int | None = None, max_spp: int | None = None,
                        cache: GroundTruthCache | None | bool = None) -> GroundTruth:
    """Continue a GT's stream: to ``spp`` (rounded up to the schedule, down to ``max_spp``) and/or to ``target_noise``.

    Only the missing batches are rendered; the result equals a GT rendered
    in one go with the same stream. ``max_spp`` (default: the GT's own, or
    ``spp``) bounds the refinement; ``budget_exhausted`` says a target was
    not reached within it.
    """
    from dataclasses import replace

    s = ground_truth.settings
    base = s.stream_spp
    want = int(s.spp)
    if spp is not None:
        b = 1
        while spp_after(b, base) < spp and b < MAX_BATCHES:
            b += 1
        want = max(want, spp_after(b, base))
    if max_spp is not None:  # never past the budget: the largest schedule spp within it
        while want > s.spp and want > max_spp:
            want //= 2
    limit = max(max_spp if max_spp is not None else (s.max_spp or 0), want)
    settings = replace(s, spp=want, base_spp=base, max_spp=limit,
                       target_noise=float(target_noise if target_noise is not None else s.target_noise))
    return render_ground_truth(assets, env, settings, cache=cache)
