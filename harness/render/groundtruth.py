"""Mitsuba path-traced ground truth, rendered as two independent halves, cached.

Each ground truth is two renders of ``spp / 2`` samples per pixel with
different seeds, A and B. Their mean is the reference image and their
difference measures its noise: per pixel ``Var[(A + B) / 2] ~ (A - B)^2 / 4``
(unbiased, since A and B are independent and identically distributed), so the
noise floor is measured, never guessed.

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

CACHE_FORMAT = 1
CACHE_ENV = "SHBENCH_CACHE_DIR"
SAMPLERS = ("multijitter", "stratified", "ldsampler", "orthogonal", "independent")
DEFAULT_SAMPLER = "multijitter"
DEFAULT_SPP = 1024
# Vectorised variants only: the G-buffer and the SH evaluator trace whole images
# at once, which ``scalar_rgb`` cannot.
VARIANTS = ("auto", "llvm_ad_rgb", "cuda_ad_rgb")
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
    """

    spp: int = DEFAULT_SPP
    sampler: str = DEFAULT_SAMPLER
    seed: int = 0
    max_depth: int = 2
    variant: str = "auto"

    def __post_init__(self):
        validate_settings(self)

    @property
    def half_spp(self) -> int:
        return self.spp // 2

    @property
    def half_seeds(self) -> tuple[int, int]:
        return 2 * self.seed, 2 * self.seed + 1

    def integrator(self) -> dict:
        return {"type": "path", "max_depth": int(self.max_depth), "hide_emitters": True}


def validate_settings(s: GroundTruthSettings) -> None:
    """Raise :class:`InputValueError` naming the bad setting and the fix."""
    if isinstance(s.spp, bool) or not isinstance(s.spp, (int, np.integer)) or s.spp < 2 or s.spp % 2:
        raise InputValueError(f"spp must be an even integer >= 2 (two halves of spp/2 each), got {s.spp!r}; "
                              "e.g. --spp 1024")
    if s.sampler not in SAMPLERS:
        raise InputValueError(f"GT sampler must be one of {', '.join(SAMPLERS)}, got {s.sampler!r}")
    # Mitsuba seeds are 32-bit; passes use (2 seed + half) * 2^16 + pass
    if isinstance(s.seed, bool) or not isinstance(s.seed, (int, np.integer)) or not 0 <= s.seed < 2**15:
        raise InputValueError(f"GT seed must be an integer in [0, 32768), got {s.seed!r}")
    if isinstance(s.max_depth, bool) or not isinstance(s.max_depth, (int, np.integer)) or not (
            s.max_depth == -1 or s.max_depth >= 1):
        raise InputValueError(f"max_depth must be -1 (unlimited) or >= 1 (2 = direct light with shadows), "
                              f"got {s.max_depth!r}")
    if s.variant not in VARIANTS:
        raise InputValueError(f"variant must be one of {', '.join(VARIANTS)} (vectorised, for whole-image "
                              f"G-buffers), got {s.variant!r}")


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
        "spp": int(settings.spp),
        "half_spp": int(settings.half_spp),
        "seeds": list(settings.half_seeds),
        "sampler": settings.sampler,
        "integrator": settings.integrator(),
        "film": {"filter": "box", "pixel_format": "rgba"},
        "max_samples_per_pass": MAX_SAMPLES_PER_PASS,
        "variant": variant,
        "mitsuba": mi.__version__,
        "drjit": dr.__version__,
    }


# --------------------------------------------------------------------------- cache


class GroundTruthCache(ArrayCache):
    """Content-addressed store of half renders: ``<dir>/<key[:2]>/<key>.npz``.

    Each file holds the halves and a JSON header with the inputs and a SHA-256
    of the pixel bytes; :meth:`load` returns None (and warns) when a file is
    missing, truncated, corrupt or for another key. The layout is the generic
    :class:`harness.render.cache.ArrayCache`.
    """

    def __init__(self, directory=None):
        super().__init__(directory if directory is not None else default_cache_dir(), label="ground-truth",
                         format=CACHE_FORMAT, dtypes={"halves": np.float32})

    def load(self, key: str):
        """(halves, header) or None."""
        found = self.load_arrays(key, ("halves",))
        return None if found is None else (found[0]["halves"], found[1])

    def store(self, key: str, halves: np.ndarray, header: dict) -> Path:
        return self.store_arrays(key, {"halves": np.ascontiguousarray(halves, dtype=np.float32)}, header)


# --------------------------------------------------------------------------- render


def render_half(scene, spp: int, seed: int, n_pixels: int) -> tuple[np.ndarray, int]:
    """One independent render (H, W, 4) float32 and the spp Mitsuba really used.

    Large renders are split into passes with seeds derived from ``seed``
    (``seed * 2^16 + pass``), so every pass is independent of every other pass
    of either half. Stratified samplers round the count up to their grid
    (``multijitter``: 512 -> 528; powers of 4 are exact), hence the second
    return value.
    """
    import mitsuba as mi

    passes = max(1, -(-n_pixels * spp // MAX_SAMPLES_PER_PASS))
    counts = [spp // passes + (1 if k < spp % passes else 0) for k in range(passes)]
    sampler = scene.sensors()[0].sampler()
    acc, used = None, 0
    for k, n in enumerate(counts):
        img = np.array(mi.render(scene, spp=n, seed=seed if passes == 1 else seed * 65536 + k), dtype=np.float64)
        n_used = int(sampler.sample_count())
        acc = img * n_used if acc is None else acc + img * n_used
        used += n_used
    return (acc / used).astype(np.float32), used


def render_ground_truth(assets, env, settings: GroundTruthSettings | None = None, *,
                        cache: GroundTruthCache | None | bool = None) -> GroundTruth:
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

    Returns
    -------
    GroundTruth
    """
    settings = settings or GroundTruthSettings()
    start = time.perf_counter()
    variant = backend.use_variant(settings.variant)
    inputs = ground_truth_inputs(assets, env, settings, variant)
    key = cache_key(inputs)
    store = None if cache is False else (cache if isinstance(cache, GroundTruthCache) else GroundTruthCache())
    if store is not None:
        found = store.load(key)
        if found is not None:
            halves, header = found
            return GroundTruth(halves, settings, variant, key, inputs, True,
                               float(header.get("render_seconds", 0.0)), time.perf_counter() - start,
                               tuple(header.get("half_spp_used", (settings.half_spp,) * 2)))

    from ..scene.build import mitsuba_scene

    scene = mitsuba_scene(assets, env, integrator=settings.integrator(), sampler=settings.sampler,
                          spp=settings.half_spp)
    cam = assets.spec.camera
    t0 = time.perf_counter()
    rendered = [render_half(scene, settings.half_spp, seed, cam.width * cam.height)
                for seed in settings.half_seeds]
    render_seconds = time.perf_counter() - t0
    halves = np.stack([image for image, _ in rendered])
    spp_used = [n for _, n in rendered]
    if not np.all(np.isfinite(halves)):
        raise RuntimeError("Mitsuba returned non-finite pixels; the environment map or scene is invalid")
    if store is not None:
        store.store(key, halves, {"inputs": inputs, "render_seconds": render_seconds,
                                  "half_spp_used": spp_used,
                                  "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    return GroundTruth(halves, settings, variant, key, inputs, False, render_seconds,
                       time.perf_counter() - start, tuple(spp_used))
