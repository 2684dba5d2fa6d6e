"""Running a sweep: groups share GT, G-buffer and projection; units are written as they finish.

Efficiency (what makes the default sweep minutes, not hours):
* one ground truth per judged ``max_depth`` (cached on disk) and one
  G-buffer per (scene, envmap); PRT transfer vectors once per scene (cached
  on disk, shared by every envmap);
* projection once at max(degrees), truncated for lower degrees;
* MC sample counts nested: one pass per (sampler, seed) yields every N;
* every point shaded by one fused Dr.Jit kernel over all covered pixels.

Each finished unit is written atomically as its rows, ``parts/<unit_id>.parquet``
(typed, :func:`harness.sweep.results.write_part`), then its record,
``points/<unit_id>.json`` (config hash, timings, the group's GT records): the
record marks the unit done. ``resume=True`` skips units already done (for the
same config), so an interrupted sweep loses at most the unit in flight. Groups
run on an executor (``harness.sweep.executors``: in process or on Dask); the
client alone writes files, and holds one unit's rows at a time: at the end,
results.csv and results.parquet are written by a streamed merge of the parts
(:func:`merged_rows`), never from a list of every row.
"""

from __future__ import annotations

import heapq
import json
import math
import platform
import subprocess
import sys
import time
from collections import OrderedDict
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__, backend
from ..conventions import n_coefficients, rec709_luminance
from ..errors import UserError
from ..metrics import finite_or_none as _finite, judged_statistics, point_statistics
from ..io_utils import image_stem, read_json, write_json_atomic
from .config import SweepConfig
from .plan import Group, Unit, plan
from .results import COLUMNS, PARQUET_NAME, PARTS_DIR, ResultsWriter, part_row_count, read_csv, read_part, \
    write_part, write_results_json

POINTS_DIR = "points"
IMAGES_DIR = "images"


@dataclass
class Judge:
    """One reference of a group and what the metrics need of it.

    ``kind`` is ``mitsuba`` (a path-traced GT: ``var`` is its per-pixel noise
    variance) or ``exact`` (the deterministic unshadowed-irradiance reference
    of a convex scene, :mod:`harness.render.reference`: no noise, ``var`` None,
    ``accuracy`` its own stated relative RMS error).
    """

    gt: object  # harness.render.GroundTruth (for an exact judge: the Mitsuba GT it was validated against)
    mask: np.ndarray  # (H, W) pixels covered in the GT and the G-buffer
    judged: np.ndarray  # indices of those pixels among the G-buffer's covered pixels
    noise: dict
    y: np.ndarray = None  # (M, 3) float64 reference radiance of the judged pixels
    var: np.ndarray = None  # (M, 3) noise variance of y (None: noiseless)
    lum_var: np.ndarray = None  # (M,) noise variance of y's luminance
    kind: str = "mitsuba"
    accuracy: float = 0.0  # exact judge: the reference's own relative RMS accuracy
    image: np.ndarray = None  # (H, W, 3) float32 reference image (error maps)

    def __post_init__(self):
        if self.y is None:
            self.y = self.gt.image[self.mask].astype(np.float64)
            self.var = self.gt.variance[self.mask]
            self.lum_var = self.gt.luminance_variance[self.mask]
        if self.image is None:
            self.image = self.gt.image

    @property
    def max_depth(self) -> int:
        return self.gt.settings.max_depth


@dataclass
class GroupContext:
    """What every unit of a group shares."""

    group: Group
    env: object
    spec: object
    gt: object  # the ground truth of ground_truth.max_depth (unshadowed points)
    gbuffer: object
    mask: np.ndarray
    exact: np.ndarray  # quadrature coefficients at max degree ((L+1)^2, 3)
    exposure: float
    noise: dict
    transfer: object  # harness.render.transfer.Transfer of the G-buffer's covered pixels
    judged: np.ndarray  # which of those pixels are also fully covered in the GT (the metric mask)
    seconds: dict = field(default_factory=dict)
    judges: dict = field(default_factory=dict)  # max_depth -> Judge
    transfers: dict = field(default_factory=dict)  # transport -> Transfer
    memo: dict = field(default_factory=dict)  # coefficient sets and windows shared by a group's units

    reference: Judge | None = None  # the exact reference judging the unshadowed points (convex scenes)
    reference_info: dict = field(default_factory=dict)
    assets: object = None  # harness.scene.SceneAssets (to refine the ground truths)

    def set_judge(self, depth: int, judge: Judge, config: SweepConfig) -> None:
        """Replace the Mitsuba GT of ``max_depth`` (a refined one); the main one updates the group's fields."""
        self.judges[depth] = judge
        if depth == config.ground_truth.max_depth:
            self.gt, self.mask, self.judged = judge.gt, judge.mask, judge.judged
            if self.reference is None:
                self.noise = dict(judge.noise)
            else:
                self.noise["mitsuba_noise_rel_rmse"] = judge.noise["gt_noise_rel_rmse"]

    def judge_of(self, transport: str, config: SweepConfig) -> Judge:
        if transport == "unshadowed" and self.reference is not None:
            return self.reference
        return self.judges[config.gt_max_depth(transport)]

    def info(self) -> dict:
        """The group's entry of results.json: the main GT's noise, every GT and transfer, the reference, timings."""
        return {**self.noise, "seconds": self.seconds,
                "ground_truths": {str(d): j.noise for d, j in self.judges.items()},
                "reference": self.reference_info,
                "transfers": {t: tr.provenance for t, tr in self.transfers.items() if tr.provenance}}


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parents[2],
                             capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or None if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def provenance(config: SweepConfig, variant: str) -> dict:
    import drjit as dr
    import mitsuba as mi

    return {
        "harness_version": __version__,
        "git_commit": _git_commit(),
        "mitsuba": mi.__version__,
        "drjit": dr.__version__,
        "llvm": ".".join(map(str, dr.detail.llvm_version())),
        "variant": variant,
        "python": sys.version.split()[0],
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpu_count": __import__("os").cpu_count()},
        "config": config.to_dict(),
        "config_hash": config.config_hash(),
    }


def _judge(gt, gbuffer, group: Group, resolution: int) -> Judge:
    mask = gt.mask & gbuffer.mask
    if not mask.any():
        raise UserError(f"scene {group.scene!r} covers no pixel at resolution {resolution}; check its camera")
    y = gt.image[mask].astype(np.float64)
    var = gt.variance[mask]
    noise = {
        "gt_noise_rel_rmse": float(math.sqrt(var.mean()) / math.sqrt((y * y).mean())),
        "render_seconds": gt.render_seconds,
        "cache_hit": gt.cache_hit,
        "key": gt.key,
        "n_pixels": int(mask.sum()),
        "max_depth": int(gt.settings.max_depth),
        "spp": int(gt.settings.spp),
    }
    return Judge(gt, mask, np.flatnonzero(mask.ravel()[gbuffer.pixel_index]), noise)


def prepare_group(group: Group, config: SweepConfig) -> GroupContext:
    """Load, render (or read the cached GTs), trace the G-buffer, project exactly, get the transfers."""
    from ..envmap import load_environment
    from ..metrics import default_exposure
    from ..projection import project
    from ..render import GroundTruthSettings, build_gbuffer, render_ground_truth
    from ..render.prt import PRTSettings, prt_transfer
    from ..render.transfer import unshadowed_transfer
    from ..scene import build_assets, load_scene

    seconds = {}
    t = time.perf_counter()
    g = config.ground_truth
    spec = load_scene(group.scene).with_resolution(g.resolution)
    env = spec.light(load_environment(group.envmap, sanitize=config.sanitize))
    assets = build_assets(spec)
    seconds["load"] = time.perf_counter() - t
    t = time.perf_counter()
    transports = config.transports_of(group.scene, group.envmap)
    depths = list(dict.fromkeys([g.max_depth] + [config.gt_max_depth(tr) for tr in transports]))
    gts = {d: render_ground_truth(assets, env, GroundTruthSettings(spp=g.spp, sampler=g.sampler, seed=g.seed,
                                                                   max_depth=d, variant=g.variant))
           for d in depths}
    seconds["ground_truth"] = time.perf_counter() - t
    t = time.perf_counter()
    gbuffer = build_gbuffer(assets, subpixel=g.subpixel)
    seconds["gbuffer"] = time.perf_counter() - t
    judges = {d: _judge(gt, gbuffer, group, g.resolution) for d, gt in gts.items()}
    main = judges[g.max_depth]
    reference, reference_info = None, {"used": False}
    convex = _convex_reason(assets)
    if config.ground_truth.reference == "auto" and convex:
        t = time.perf_counter()
        reference, reference_info = exact_judge(gbuffer, env, main, convex, assets)
        seconds["reference"] = time.perf_counter() - t
    t = time.perf_counter()
    exact = project(env, config.max_degree).values
    seconds["projection"] = time.perf_counter() - t
    t = time.perf_counter()
    transfers = {"unshadowed": unshadowed_transfer(gbuffer, config.max_degree)}
    seconds["transfer"] = time.perf_counter() - t
    for transport in transports[1:]:
        t = time.perf_counter()
        settings = PRTSettings(rays=config.prt_rays, seed=config.prt_seed, variant=g.variant,
                               bounces=0 if transport == "shadowed" else config.prt_bounces)
        transfers[transport] = prt_transfer(assets, gbuffer, config.prt_max_degree, settings)
        seconds[f"transfer_{transport}"] = time.perf_counter() - t
    noise = dict(main.noise)
    if reference is not None:  # the floor the unshadowed points are judged with: the reference's own accuracy
        noise.update(gt_noise_rel_rmse=reference.accuracy, mitsuba_noise_rel_rmse=main.noise["gt_noise_rel_rmse"])
    return GroupContext(group, env, spec, main.gt, gbuffer, main.mask, exact, default_exposure(main.gt.image, main.mask),
                        noise, transfers["unshadowed"], main.judged, seconds, judges, transfers,
                        reference=reference, reference_info=reference_info, assets=assets)


def _quadrature_units(group: Group, config: SweepConfig) -> list[Unit]:
    if not config.quadrature:
        return []
    return [Unit(group, "quadrature", window, transport=t) for window in config.windows
            for t in config.transports_of(group.scene, group.envmap, "quadrature", window)]


def refine_ground_truths(ctx: GroupContext, config: SweepConfig) -> None:
    """Progressive ground truth: render more spp until the GT resolves the group's quadrature errors.

    For every Mitsuba GT that judges quadrature points (the exact reference
    needs none): compute those points' errors, and while the GT's noise floor
    is above the target -- 1/3 of the smallest of those errors, or
    ``ground_truth.target_noise`` if that is lower -- continue its stream of
    batches (:func:`harness.render.refine_ground_truth`: the samples already
    rendered are kept; the floor falls as spp^-1/2, so the spp the target
    needs, at most 16x a step, rounded up to the schedule ``spp 2^k``), up to
    ``ground_truth.max_spp``. The
    errors are recomputed after each step (a smaller floor debiases them
    better). Each GT's record (``noise["progressive"]``) gets the steps, the
    final spp and ``budget_exhausted`` (the target was not reached within
    ``max_spp``).
    """
    from ..render import refine_ground_truth

    g = config.ground_truth
    units = _quadrature_units(ctx.group, config)
    for depth in list(ctx.judges):
        judge = ctx.judges[depth]
        mine = [u for u in units if ctx.judge_of(u.transport, config) is judge]
        if not mine:
            continue
        steps = []
        while True:
            errors = [r["rel_rmse_debiased"] for u in mine for r in _unit_rows(ctx, u, config, None, probe=True)]
            errors = [e for e in errors if e is not None]
            smallest = min(errors) if errors else 0.0
            floor = judge.noise["gt_noise_rel_rmse"]
            target = smallest / 3.0 if g.target_noise <= 0 else min(smallest / 3.0, g.target_noise)
            spp = int(judge.gt.settings.spp)
            steps.append({"spp": spp, "floor": floor, "smallest_quadrature_error": smallest, "target": target,
                          "render_seconds": judge.gt.render_seconds, "cache_hit": judge.gt.cache_hit})
            reached = floor <= target
            if reached or spp >= g.max_spp:
                break
            # floor ~ spp^-1/2 (multijitter converges a little faster: measured 3.7x lower at 8x the spp on the
            # torus, so this rarely needs a second step). The GT's own stream continues (its schedule doubles:
            # base 2^k spp), so the samples already rendered are reused and only the missing batches rendered.
            need = spp * (floor / target) ** 2 * 1.05 if target > 0 else math.inf
            step = min(16 * spp, need) if need < math.inf else 16 * spp
            gt = refine_ground_truth(judge.gt, ctx.assets, ctx.env, spp=int(min(g.max_spp, max(spp + 1, step))),
                                     max_spp=g.max_spp)
            if int(gt.settings.spp) <= spp:  # no further batch of the schedule fits in max_spp
                break
            judge = _judge(gt, ctx.gbuffer, ctx.group, g.resolution)
            ctx.set_judge(depth, judge, config)
        record = {"spp": spp, "floor": floor, "target": target, "smallest_quadrature_error": smallest,
                  "max_spp": g.max_spp, "budget_exhausted": not reached, "steps": steps}
        judge.noise["progressive"] = record
        if depth == g.max_depth and ctx.reference is None:
            ctx.noise["progressive"] = record


def _convex_reason(assets) -> str | None:
    """Why the scene is convex (so its unshadowed irradiance is the truth), or None (:func:`harness.scene.convex_reason`)."""
    from ..scene import convex_reason

    return convex_reason(assets)


REFERENCE_CACHE_FORMAT = 1


def _source_hash(*modules) -> str:
    """SHA-256 of the source files of ``modules``: any code change is a new cache key."""
    import hashlib

    h = hashlib.sha256()
    for module in modules:
        h.update(Path(module.__file__).read_bytes())
    return h.hexdigest()


def cached_reference_image(gbuffer, env, assets):
    """:func:`harness.render.reference.reference_image`, cached on disk like the GT renders.

    ``$SHBENCH_CACHE_DIR/reference`` (else ``~/.cache/shbench/reference``),
    keyed by the lighting's content, the scene's fingerprint (geometry, albedo,
    camera), the G-buffer's sub-samples, the Mitsuba/Dr.Jit versions and
    variant that traced it, and the source of the reference and G-buffer code
    (a changed algorithm is a new key, never a stale hit). Returns an object
    with the attributes the sweep reads: ``pixels``, ``image``, ``continuous``,
    ``accuracy_rel_rmse``, ``method``, ``seconds`` (of the original computation)
    and ``cache_hit``.
    """
    import os
    from types import SimpleNamespace

    import drjit as dr
    import mitsuba as mi

    from ..render import gbuffer as gbuffer_module
    from ..render import reference as reference_module
    from ..render.cache import ArrayCache, cache_key

    root = os.environ.get("SHBENCH_CACHE_DIR")
    directory = (Path(root).expanduser() if root else Path.home() / ".cache" / "shbench") / "reference"
    cache = ArrayCache(directory, label="exact-reference", format=REFERENCE_CACHE_FORMAT,
                       dtypes={"pixels": np.float64, "continuous": bool})
    inputs = {"format": REFERENCE_CACHE_FORMAT, "environment": env.content_hash(), "scene": assets.fingerprint(),
              "samples_per_pixel": int(gbuffer.samples_per_pixel), "n_covered": int(gbuffer.n_covered),
              "variant": mi.variant(), "mitsuba": mi.__version__, "drjit": dr.__version__,
              "code": _source_hash(reference_module, gbuffer_module)}
    key = cache_key(inputs)
    found = cache.load_arrays(key, ("pixels", "continuous"))
    if found is not None and found[0]["pixels"].shape == (gbuffer.n_covered, 3):
        arrays, header = found
        pixels, continuous, hit = arrays["pixels"], arrays["continuous"], True
        accuracy, method, seconds = header["accuracy_rel_rmse"], header["method"], header["seconds"]
    else:
        ref = reference_module.reference_image(gbuffer, env)
        pixels, accuracy, method, seconds, hit = ref.pixels, ref.accuracy_rel_rmse, ref.method, ref.seconds, False
        continuous = (np.ones(len(pixels), bool) if ref.continuous is None else np.asarray(ref.continuous, bool))
        cache.store_arrays(key, {"pixels": pixels, "continuous": continuous},
                           {"inputs": inputs, "accuracy_rel_rmse": float(accuracy), "method": method,
                            "seconds": float(seconds)})
    image = np.zeros((gbuffer.height * gbuffer.width, 3), np.float64)
    image[gbuffer.pixel_index] = pixels
    return SimpleNamespace(pixels=pixels, continuous=continuous, accuracy_rel_rmse=float(accuracy), method=method,
                           seconds=float(seconds), cache_hit=hit,
                           image=image.reshape(gbuffer.height, gbuffer.width, 3))


def exact_judge(gbuffer, env, mitsuba: Judge, why: str, assets) -> tuple[Judge, dict]:
    """The exact-reference judge of a convex group, and its record with the z-test against Mitsuba.

    The reference (:func:`harness.render.reference.reference_image`) is
    evaluated at the G-buffer's sub-samples, like the SH images it judges.
    Mitsuba stays the arbiter: ``z_vs_mitsuba`` is the debiased z of the
    reference against the Mitsuba GT of the same pixels (|z| small: they
    agree within the GT's noise).
    """
    from ..metrics import error_statistics_batch

    ref = cached_reference_image(gbuffer, env, assets)
    y = ref.pixels[mitsuba.judged]
    # the z-test where the sub-sample mean is Mitsuba's box-filtered pixel (no crease or albedo edge inside)
    tested = ref.continuous[mitsuba.judged]
    check = error_statistics_batch(mitsuba.y[tested], y[tested][..., None], mitsuba.var[tested])
    info = {"used": True, "convex": why, "method": ref.method, "accuracy": float(ref.accuracy_rel_rmse),
            "seconds": float(ref.seconds), "cache_hit": ref.cache_hit, "z_vs_mitsuba": _finite(check["debiased_z"][0]),
            "rel_rmse_vs_mitsuba": _finite(check["rel_rmse"][0]),
            "rel_rmse_debiased_vs_mitsuba": _finite(check["rel_rmse_debiased"][0]),
            "mitsuba_noise_rel_rmse": _finite(check["gt_noise_rel_rmse"][0]),
            "mitsuba_spp": int(mitsuba.gt.settings.spp), "z_test_pixels": int(tested.sum())}
    noise = dict(mitsuba.noise, gt_noise_rel_rmse=float(ref.accuracy_rel_rmse), reference="exact")
    image = ref.image.astype(np.float32)
    judge = Judge(mitsuba.gt, mitsuba.mask, mitsuba.judged, noise, y=y, var=None, lum_var=None, kind="exact",
                  accuracy=float(ref.accuracy_rel_rmse), image=image)
    return judge, info


def _coefficient_sets(ctx: GroupContext, unit: Unit, config: SweepConfig) -> dict:
    """{n_samples or None: coefficients at max degree} for one unit (computed once per source and group)."""
    key = ("coefficients",) + unit.source
    if key in ctx.memo:
        return ctx.memo[key]
    if unit.method == "quadrature":
        sets = {None: ctx.exact}
    else:
        sets = _mc_sets(ctx, unit.sampler, unit.seed, tuple(config.samples), config.max_degree)
    if len(ctx.memo) > 256:  # units of one source are planned together: old entries are done with
        ctx.memo.clear()
    ctx.memo[key] = sets
    return sets


class _ProcessCache(OrderedDict):
    """What groups of this process share, least recently used first; at most ``size`` entries."""

    def __init__(self, size: int):
        super().__init__()
        self.size = size

    def get_or_compute(self, key, compute):
        if key in self:
            self.move_to_end(key)
            return self[key]
        value = self[key] = compute()
        while len(self) > self.size:
            self.popitem(last=False)
        return value


_MC_SETS = _ProcessCache(512)  # (envmap content, sampler, seed, samples, degree) -> sets; ~28 KB each at L16, 4 N


def _mc_sets(ctx: GroupContext, sampler: str, seed: int, samples: tuple, degree: int) -> dict:
    """{N: MC coefficients} of the group's lighting; shared by every group of this process with the same lighting.

    MC coefficients depend on the lighting alone (bitmap and rotation), not on
    the scene, so the groups of one envmap (five scenes in the default sweep)
    project each (sampler, seed) once. Deterministic, so sharing changes no number.
    """
    from ..projection import project_mc_nested

    def project():
        nested = project_mc_nested(ctx.env, degree, sampler=sampler, n_samples=list(samples), seed=seed)
        return {n: c.values for n, c in nested.items()}

    return _MC_SETS.get_or_compute((_lighting_key(ctx), sampler, seed, samples, degree), project)


@dataclass(frozen=True)
class LightingPoints:
    """What the points of one unit owe to the lighting alone (not to the scene): shared by every scene.

    ``points`` [(n_samples, degree, window strength, coefficient rel. L2 error)],
    ``coefficients`` (K_max, 3, P) windowed and zero-padded, and per point the
    radiance error over the sphere and the sign/minimum of the irradiance on
    4096 Fibonacci directions (:func:`harness.sh.windows.sphere_irradiance_batch`).
    """

    points: tuple
    coefficients: np.ndarray
    radiance_error: np.ndarray
    sphere_negative: np.ndarray
    sphere_min: np.ndarray


_LIGHTING_POINTS = _ProcessCache(512)  # (lighting, coefficients' digest, N, window, degrees, K); ~0.2 MB each


def _lighting_points(ctx: GroupContext, unit: Unit, config: SweepConfig, degrees) -> LightingPoints:
    """The unit's windowed coefficient batch and its lighting-only metrics, once per lighting in this process.

    Windows (the auto window's bisection above all), sphere irradiance and
    radiance errors depend on the lighting and its coefficients alone, so the
    five scenes of an envmap share them: keyed by the lighting's content and
    the coefficient arrays' bytes, sharing changes no number.
    """
    k_max = n_coefficients(config.max_degree)
    sets = _coefficient_sets(ctx, unit, config)
    key = (_lighting_key(ctx), _arrays_digest([ctx.exact, *sets.values()]), tuple(sets), unit.window,
           tuple(degrees), k_max)
    return _LIGHTING_POINTS.get_or_compute(key, lambda: _compute_lighting_points(ctx, sets, unit.window, degrees,
                                                                                  k_max))


def _compute_lighting_points(ctx: GroupContext, sets: dict, window: str, degrees, k_max: int) -> LightingPoints:
    from ..sh.windows import apply_window, sphere_irradiance_batch

    points, batch = [], []
    for n_samples, full in sets.items():
        for degree in degrees:
            k = n_coefficients(degree)
            coeffs, strength = apply_window(full[:k], window)
            padded = np.zeros((k_max, 3))
            padded[:k] = coeffs
            error = float(np.linalg.norm(full[:k] - ctx.exact[:k]) / np.linalg.norm(ctx.exact[:k]))
            points.append((n_samples, degree, float(strength), error))
            batch.append(padded)
    coefficients = np.stack(batch, axis=-1)  # (K, 3, P)
    coefficients.flags.writeable = False
    sphere = sphere_irradiance_batch(coefficients)  # (D, 3, P)
    mean_e = math.pi * rec709_luminance(coefficients[0].T) / math.sqrt(4 * math.pi)
    with np.errstate(divide="ignore", invalid="ignore"):
        sphere_min = rec709_luminance(np.moveaxis(sphere, 1, -1)).min(axis=0) / mean_e
    return LightingPoints(tuple(points), coefficients, _radiance_errors(ctx, coefficients),
                          (sphere < 0).any(axis=1).mean(axis=0), sphere_min)


def _arrays_digest(arrays) -> bytes:
    """A digest of the arrays' shapes and bytes: the key of what is computed from them alone."""
    import hashlib

    h = hashlib.blake2b(digest_size=20)
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(repr((a.dtype.str, a.shape)).encode())
        h.update(a.data)
    return h.digest()


def _lighting_key(ctx: GroupContext) -> str:
    """The content hash of the group's lighting (bitmap and rotation), once per group."""
    return ctx.memo.get(("lighting",)) or ctx.memo.setdefault(("lighting",), ctx.env.content_hash())


def _wants_perceptual(unit: Unit, config: SweepConfig) -> bool:
    mode = config.perceptual
    if mode == "all":
        return True
    # FLIP costs 0.2-2 s a point (most of a sweep's time): the transport comparison (PRT points, and
    # the unshadowed points of a scene swept for PRT only) is judged by the error statistics alone
    if mode == "none" or unit.transport != "unshadowed" or unit.group.scene not in config.scenes:
        return False
    if unit.method == "quadrature":  # windowed variants: their error statistics tell the trade-off
        return unit.window == "none" or "none" not in config.windows
    return mode == "first-seed" and unit.seed == config.seeds[0] and unit.window == config.mc_windows[0]


def run_unit(ctx: GroupContext, unit: Unit, config: SweepConfig, images: list | None) -> list[dict]:
    """Rows (one per degree and sample count) of one unit; appends its images to ``images`` if given.

    All points of the unit are shaded in one batch through the group's
    transfer matrices and their metrics computed in one vectorised pass.
    A ``representation`` unit yields a row per listed representation
    (:mod:`harness.representations.sweep_points`).
    """
    if unit.method == "representation":
        from ..representations.sweep_points import representation_rows

        return representation_rows(ctx, unit, config, images)
    return _unit_rows(ctx, unit, config, images)


def _unit_rows(ctx: GroupContext, unit: Unit, config: SweepConfig, images: list | None, *,
               probe: bool = False) -> list[dict]:
    """:func:`run_unit`; ``probe``: the error statistics only (no SSIM/FLIP, no images), for the
    progressive ground truth."""
    from ..metrics import error_statistics_batch, flip_masked, ssim_masked

    judge = ctx.judge_of(unit.transport, config)
    transfer = ctx.transfers[unit.transport]
    mask = judge.mask
    lighting = _lighting_points(ctx, unit, config, config.degrees_of(unit.method, unit.transport))
    coefficients = lighting.coefficients
    shaded = transfer.shade(coefficients[:transfer.matrix.shape[-1]])  # (M_gbuffer, 3, P); PRT: to prt.degrees
    pixels, rgb, lum = judged_statistics(judge, shaded)
    y = judge.y
    transfer_var = transfer.noise_variance(coefficients[:transfer.matrix.shape[-1]])
    transfer_noise = (np.sqrt(transfer_var[judge.judged].mean(axis=(0, 1))) / math.sqrt(float((y * y).mean()))
                      if transfer_var is not None else None)
    # PRT groups with interreflection: every point is also judged against the interreflected GT, so the
    # report shows what ignoring interreflection (unshadowed, shadowed) costs against the full transport
    cross = None
    if "interreflected" in ctx.transfers:
        other = ctx.judge_of("interreflected", config)
        cross = (rgb["rel_rmse_debiased"] if other is judge else error_statistics_batch(
            other.y, shaded[other.judged], other.var)["rel_rmse_debiased"])
    negative = (pixels < 0).any(axis=1).mean(axis=0)
    perceptual = _wants_perceptual(unit, config) and not probe
    if probe:
        images = None
    rows = []
    for p, (n_samples, degree, strength, coeff_error) in enumerate(lighting.points):
        row = {"scene": unit.group.scene, "envmap": unit.group.envmap, "method": unit.method,
               "sampler": unit.sampler, "n_samples": n_samples, "seed": unit.seed, "window": unit.window,
               "transport": unit.transport, "degree": degree, "gt_max_depth": judge.max_depth,
               "representation": None, "floats_per_channel": n_coefficients(degree),
               "reference": judge.kind, "resolved": bool(rgb["resolved"][p])}
        row.update(point_statistics(rgb, lum, p))
        row["negative_fraction"] = float(negative[p])
        row["sphere_negative_fraction"] = float(lighting.sphere_negative[p])
        row["sphere_min_irradiance_rel"] = _finite(lighting.sphere_min[p])
        row["coeff_rel_error"] = coeff_error
        row["radiance_rel_l2"] = _finite(lighting.radiance_error[p])
        row["window_strength"] = float(strength)
        row["transfer_noise_rel_rmse"] = None if transfer_noise is None else _finite(transfer_noise[p])
        row["interreflected_gt_rel_rmse_debiased"] = None if cross is None else _finite(cross[p])
        wants_image = images is not None and degree in config.image_degrees and _stores_images(unit, config)
        if perceptual or wants_image:
            image = ctx.gbuffer.scatter(shaded[:, :, p])
            if perceptual:
                row["ssim"] = _finite(ssim_masked(judge.image, image, mask, ctx.exposure))
                row["flip"] = _finite(flip_masked(judge.image, image, mask))
            if wants_image:
                images.extend(_point_images(ctx, unit, n_samples, degree, image, judge))
        rows.append(row)
    return rows


def _radiance_errors(ctx: GroupContext, coefficients) -> np.ndarray:
    """Relative L2 error over the sphere of each set's reconstructed light, by Parseval (P,)."""
    from ..sh.reconstruction import reconstruction_error_batch, squared_norm

    # ||L||^2 of the group's map (exact; 80 ms at 1024 x 512): once per lighting, shared by its groups
    norm = _RADIANCE_NORMS.get_or_compute(_lighting_key(ctx), lambda: _read_only(squared_norm(ctx.env.bitmap)))
    return reconstruction_error_batch(coefficients, ctx.exact, norm)


_RADIANCE_NORMS = _ProcessCache(64)  # lighting content hash -> (C,) squared norm


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def _stores_images(unit: Unit, config: SweepConfig) -> bool:
    """Whether the unit's points at ``image_degrees`` write images (``report.images``): by default those
    the report shows, the unwindowed quadrature (PRT comparison included) and the first MC sampler's
    first seed; with "all" also every quadrature window and every sampler's first seed."""
    shown_window = bool(config.windows) and unit.window == ("none" if "none" in config.windows else config.windows[0])
    if unit.transport != "unshadowed":  # PRT: the comparison images, quadrature without window
        return unit.method == "quadrature" and shown_window
    every = config.images == "all"
    if unit.method == "quadrature":
        return every or shown_window
    return bool(config.samplers) and (every or unit.sampler == config.samplers[0]) and unit.seed == config.seeds[0] \
        and unit.window == config.mc_windows[0]


def image_name(group: Group, method: str, window: str, sampler, n_samples, degree: int,
               transport: str = "unshadowed") -> str:
    tag = f"q-{window}" if method == "quadrature" else f"mc-{sampler}-{window}-N{n_samples}"
    if transport != "unshadowed":
        tag += f"-{transport}"
    return f"{image_stem(group.scene, group.envmap)}__{tag}__L{degree}"


def gt_image_name(group: Group, max_depth: int, main_depth: int) -> str:
    """``<scene>__<envmap>__gt`` for the main GT; ``__gt-depth<d>`` (``-depthinf`` for -1) for the others."""
    suffix = "" if max_depth == main_depth else f"-depth{'inf' if max_depth == -1 else max_depth}"
    return f"{image_stem(group.scene, group.envmap)}__gt{suffix}"


def _point_images(ctx, unit, n_samples, degree, image, judge: Judge) -> list:
    from ..report.images import error_heatmap, preview

    name = image_name(unit.group, unit.method, unit.window, unit.sampler, n_samples, degree, unit.transport)
    return [(f"{name}.exr", image), (f"{name}.png", preview(image, ctx.exposure)),
            (f"{name}__error.png", error_heatmap(judge.image, image, judge.mask))]


def group_images(ctx: GroupContext) -> list:
    """[(file name, array)]: every GT of the group, EXR and tone-mapped PNG."""
    from ..report.images import preview

    main_depth = ctx.gt.settings.max_depth
    files = []
    for depth, judge in ctx.judges.items():
        name = gt_image_name(ctx.group, depth, main_depth)
        files += [(f"{name}.exr", judge.gt.image), (f"{name}.png", preview(judge.gt.image, ctx.exposure))]
    return files


def write_images(files, images_dir: Path) -> None:
    """Write [(name, array)]: ``.exr`` linear float, ``.png`` uint8 display pixels."""
    from ..report.images import write_exr, write_png

    for name, pixels in files:
        (write_exr if name.endswith(".exr") else write_png)(images_dir / name, pixels)


# ------------------------------------------------------------------ the sweep
class UnitWriter:
    """Writes finished units on one background thread, in the order they were submitted.

    A unit's files (images, then its part, then its record) take ~10 ms of
    compression and fsync per image, most of it outside the GIL, so writing
    beside the next unit's computation keeps the second core and the disk busy
    instead of the sweep waiting. A write that raises stops the writing: every
    later :meth:`submit` raises it (the executor reports those groups), and
    :meth:`close` raises it if nothing did. ``close`` waits for every unit
    submitted before it (also after Ctrl-C, so that computed units are kept).
    """

    def __init__(self, write, max_pending: int = 16):
        import queue
        import threading

        self._write, self._error, self._raised = write, None, False
        self._queue = queue.Queue(maxsize=max_pending)
        self._thread = threading.Thread(target=self._loop, name="shbench-unit-writer", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while (item := self._queue.get()) is not None:
            if self._error is None:
                try:
                    self._write(item)
                except BaseException as error:  # noqa: B036 -- re-raised in the submitting thread
                    self._error = error

    def _raise(self) -> None:
        if self._error is not None:
            self._raised = True
            raise self._error

    def submit(self, item) -> None:
        self._raise()
        self._queue.put(item)

    def close(self, raise_error: bool = True) -> None:
        self._queue.put(None)
        self._thread.join()
        if raise_error and not self._raised:
            self._raise()


@dataclass
class SweepResult:
    n_points: int  # rows of results.csv
    output: Path
    seconds: float
    units_run: int
    units_resumed: int
    failures: list = field(default_factory=list)  # GroupFailure of groups whose computation raised

    @property
    def rows(self) -> list[dict]:
        """Every row of results.csv, read on access (small sweeps; big ones: :func:`harness.sweep.iter_results`)."""
        return read_csv(self.output / "results.csv")


def _unit_file(out: Path, unit: Unit) -> Path:
    return out / POINTS_DIR / f"{unit.unit_id}.json"


def _part_file(out: Path, unit: Unit) -> Path:
    return out / PARTS_DIR / f"{unit.unit_id}.parquet"


def _load_unit(out: Path, unit: Unit, config_hash: str, check_part: bool = False):
    """The record of a finished unit (its rows are in its part file), or None if it must be computed.

    ``check_part``: also read the part's row count (``--resume``: a part damaged since it was written is
    computed again); the collection after the run reads parts that this run wrote or checked.
    """
    path = _unit_file(out, unit)
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # written atomically, so this is foreign damage: recompute
    if doc.get("config_hash") != config_hash or doc.get("unit_id") != unit.unit_id:
        return None
    part = _part_file(out, unit)
    if not part.is_file():
        if "rows" not in doc:
            return None  # its part was removed: recompute
        write_part(part, doc["rows"])  # a unit written before the parts existed
    elif check_part and part_row_count(part) != doc.get("n_rows", len(doc.get("rows", ()))):
        return None  # a damaged or foreign part (parts are written atomically): recompute
    doc.pop("rows", None)
    return doc


def merged_rows(out: Path, units: list[Unit], config: SweepConfig):
    """Yield the rows of the finished ``units`` (parts under ``out``) in results.csv's order.

    The order is the stable sort by :func:`_sort_key` of every unit's rows
    concatenated in plan order, i.e. by (key, unit index, row index). A unit's
    part is read only when its smallest key can come next (a first pass reads
    just the key columns), so at a time the merge holds the units whose key
    ranges overlap: in the sweeps :func:`plan` makes, none do, and it holds one.
    """
    key = sort_key_function(config)
    starts = []
    for index, unit in enumerate(units):
        keys = read_part(_part_file(out, unit), columns=list(SORT_COLUMNS))
        if keys:
            starts.append((min(map(key, keys)), index, unit))
    starts.sort(key=lambda s: s[:2])
    heap, pending = [], iter(starts)
    following = next(pending, None)
    while heap or following is not None:
        while following is not None and (not heap or following[:2] < heap[0][:2]):
            _, index, unit = following
            rows = read_part(_part_file(out, unit))
            keyed = sorted(((key(r), index, n, r) for n, r in enumerate(rows)), key=lambda e: e[:3])
            stream = iter(keyed)
            heapq.heappush(heap, (*next(stream), stream))
            following = next(pending, None)
        *_, row, stream = heap[0]
        entry = next(stream, None)
        if entry is None:
            heapq.heappop(heap)
        else:
            heapq.heapreplace(heap, (*entry, stream))
        yield row


@dataclass
class UnitResult:
    """What computing one unit yields: its results document and its image files."""

    unit: Unit
    doc: dict
    images: list


def compute_group(group: Group, units: list[Unit], config: SweepConfig):
    """Yield a :class:`UnitResult` per unit of ``group``: a pure function of its inputs.

    Runs anywhere (in process or on a Dask worker); writes nothing but the
    GT / transfer caches. The group's GT images travel with its first unit.
    """
    backend.use_variant(config.ground_truth.variant)
    config_hash = config.config_hash()
    ctx = prepare_group(group, config)
    t = time.perf_counter()
    refine_ground_truths(ctx, config)
    ctx.seconds["progressive_ground_truth"] = time.perf_counter() - t
    extra = group_images(ctx)
    for unit in units:
        t = time.perf_counter()
        images = list(extra)
        extra = []
        rows = run_unit(ctx, unit, config, images)
        doc = {"unit_id": unit.unit_id, "config_hash": config_hash, "unit": asdict(unit),
               "seconds": time.perf_counter() - t, "group": ctx.info(), "rows": rows}
        yield UnitResult(unit, doc, images)


def _validate_inputs(config: SweepConfig) -> None:
    """Fail fast, before any rendering, on names that do not resolve."""
    from ..envmap import load_environment
    from ..envmap.environment import require_light
    from ..scene import load_scene

    for name in config.envmaps:
        require_light(load_environment(name, sanitize=config.sanitize), name, "drop it from envmaps")
    for name in config.all_scenes:
        load_scene(name)
    for name in getattr(config, "rotation_envmaps", ()):
        load_environment(name, sanitize=config.sanitize)
    for name in getattr(config, "rotation_scenes", ()):
        load_scene(name)


def run_sweep(config: SweepConfig, output, *, resume: bool = False, progress: bool = True,
              write_report: bool = True, executor=None) -> SweepResult:
    """Run every unit of ``config`` and write the results folder ``output``.

    Parameters
    ----------
    config : SweepConfig
    output : path of the results folder (created).
    resume : keep units already finished in ``output`` for this same config.
    progress : show a progress bar with ETA on stderr.
    write_report : also write ``report.html`` and ``summary.md``.
    executor : :class:`~harness.sweep.executors.LocalExecutor` (default) or
        :class:`~harness.sweep.executors.DaskExecutor`; groups run there, results
        are written here, atomically, as they arrive.
    """
    from .executors import LocalExecutor

    start = time.perf_counter()
    out = Path(output)
    if out.exists() and not out.is_dir():
        raise UserError(f"-o {out} is a file, not a folder; name a results folder")
    variant = backend.use_variant(config.ground_truth.variant)
    executor = executor or LocalExecutor()
    _validate_inputs(config)
    units = plan(config)
    config_hash = config.config_hash()
    manifest_path = out / "sweep.json"
    if resume and manifest_path.is_file():
        manifest = read_json(manifest_path, "sweep manifest", "drop --resume to start the sweep again")
        previous = manifest.get("config_hash") if isinstance(manifest, dict) else None
        if previous != config_hash:
            raise UserError(f"{out} holds a sweep of another config ({previous} != {config_hash}); "
                            "drop --resume or choose another -o")
    elif not resume:
        for folder, pattern in ((POINTS_DIR, "*.json"), (PARTS_DIR, "*.parquet")):
            for stale in (out / folder).glob(pattern):
                stale.unlink()
    (out / PARQUET_NAME).unlink(missing_ok=True)  # rewritten at the end; until then readers see the parts
    write_json_atomic(manifest_path, {"config_hash": config_hash, "config": config.to_dict()})
    images_dir = out / IMAGES_DIR

    done = {u.unit_id for u in units if _load_unit(out, u, config_hash, check_part=True)} if resume else set()
    pending = [u for u in units if u.unit_id not in done]
    resumed = len(units) - len(pending)
    bar = _progress(len(units), resumed, progress)

    def write_unit(result: UnitResult) -> None:
        write_images(result.images, images_dir)
        record = dict(result.doc)
        rows = record.pop("rows")
        write_part(_part_file(out, result.unit), rows)
        write_json_atomic(_unit_file(out, result.unit), {**record, "n_rows": len(rows)})  # last: the unit is done
        bar.set_description(result.unit.label)
        bar.update(1)

    by_group = {}
    for unit in pending:
        by_group.setdefault(unit.group, []).append(unit)
    tasks = [(group, group_units, config) for group, group_units in by_group.items()]
    writer = UnitWriter(write_unit)
    try:
        failures = executor.run(tasks, writer.submit,
                                lambda group: bar.set_description(f"{group.label}: ground truth"),
                                compute=compute_group)
    except BaseException:
        writer.close(raise_error=False)  # what was computed is still written: resume keeps it
        bar.close()
        raise
    writer.close()
    bar.close()

    finished, groups = [], {}
    for unit in units:
        doc = _load_unit(out, unit, config_hash)
        if doc is None:  # its group failed: reported in failures
            continue
        finished.append(unit)
        groups.setdefault(unit.group.label, doc["group"])
        for depth, noise in doc["group"].get("ground_truths", {}).items():  # PRT units add their GTs
            groups[unit.group.label].setdefault("ground_truths", {}).setdefault(depth, noise)
    from ..report.summary import unresolved_counts

    prov = {**provenance(config, variant), "executor": executor.describe()}
    writer = ResultsWriter(out, prov)
    try:
        unresolved, chunk = {"total": 0, "points": 0, "quadrature": 0, "per_method": {}}, []
        for row in merged_rows(out, finished, config):
            writer.write(row)
            chunk.append(row)
            if len(chunk) >= 4096:
                _add_counts(unresolved, unresolved_counts(chunk))
                chunk = []
        _add_counts(unresolved, unresolved_counts(chunk))
        figures = _seed_figures(config, out, progress, groups)
        seconds = time.perf_counter() - start
        document = {
            "provenance": prov,
            "seeds": list(config.seeds),
            "groups": groups,
            "failures": [asdict(f) for f in failures],
            "unresolved": unresolved,
            "timings": {"total_seconds": seconds, "units_run": len(pending), "units_resumed": resumed,
                        "peak_rss_bytes": _peak_rss_bytes()},
            "columns": list(COLUMNS),
            "figures": figures,
        }
        write_results_json(out / "results.json", document)
    except BaseException:
        writer.abort()
        raise
    writer.close()  # results.csv and results.parquet appear together, after results.json
    if write_report and writer.n_rows:
        from ..report import write_report as _write_report

        _write_report(out)
    return SweepResult(writer.n_rows, out, seconds, len(pending), resumed, failures)


def _add_counts(total: dict, counts: dict) -> None:
    """Add :func:`harness.report.summary.unresolved_counts` of a chunk of rows into ``total``."""
    for name in ("total", "points", "quadrature"):
        total[name] += counts[name]
    for method, n in counts["per_method"].items():
        total["per_method"][method] = total["per_method"].get(method, 0) + n


GRID_DEGREES = (3, 8)  # the model x envmap grid of the report: the seed's degree 3, and 8


def _seed_figures(config: SweepConfig, out: Path, progress: bool, groups: dict) -> dict:
    """The seed paper's figures (envmap samples and reconstructions, rotation study and turntables),
    written to ``out``, and the names of every image the report shows (results.json ``figures``):
    the report reads these names, it never rebuilds them.

    ``grid``: {"scenes", "envmaps", "degrees", "cells": {scene: {envmap: {"gt": EXR, "sh": {degree: EXR}}}}}
    (quadrature, no window, unshadowed; only files that exist). ``gt_images``: {"scene/envmap":
    {max_depth: PNG}} for every GT of every group.
    """
    from ..report.seed_figures import envmap_figures
    from .rotations import run_rotations

    say = (lambda text: print(text, file=sys.stderr)) if progress else None
    images = out / IMAGES_DIR
    main = config.ground_truth.max_depth
    degrees = [d for d in GRID_DEGREES if d in config.image_degrees] or list(config.image_degrees[-1:])
    cells = {}
    for scene in config.scenes:
        for envmap in config.envmaps:
            group = Group(scene, envmap)
            gt = f"{gt_image_name(group, main, main)}.exr"
            sh = {str(d): f"{image_name(group, 'quadrature', 'none', None, None, d)}.exr" for d in degrees}
            sh = {d: name for d, name in sh.items() if (images / name).is_file()}
            if (images / gt).is_file() and sh:
                cells.setdefault(scene, {})[envmap] = {"gt": gt, "sh": sh}
    gt_images = {}
    for scene in config.all_scenes:
        for envmap in config.envmaps_of(scene):
            group = Group(scene, envmap)
            depths = (groups.get(group.label) or {}).get("ground_truths") or {str(main): None}
            gt_images[f"{scene}/{envmap}"] = {str(d): f"{gt_image_name(group, int(d), main)}.png" for d in depths}
    if say:
        say("envmap figures: samples, reconstructions")
    return {"grid": {"scenes": list(config.scenes), "envmaps": list(config.envmaps), "degrees": degrees,
                     "cells": cells},
            "gt_images": gt_images,
            "envmaps": envmap_figures(config, out), "rotations": run_rotations(config, out, progress=say)}


def _peak_rss_bytes() -> int:
    """Peak resident set size of this process [bytes] (the client's; Dask workers are not counted)."""
    from ..bench.memory import high_water_rss

    return high_water_rss()


SORT_COLUMNS = ("scene", "envmap", "method", "representation", "transport", "window", "sampler", "seed",
                "n_samples", "degree")  # what _sort_key reads


def _sort_key(row: dict, config: SweepConfig):
    """results.csv's order of a row: group, transport, method, window, sampler, seed, N, degree."""
    return sort_key_function(config)(row)


def sort_key_function(config: SweepConfig):
    """:func:`_sort_key` of ``config`` with its lookup tables made once (the merge calls it per row)."""
    from .config import TRANSPORTS

    scenes = {name: i for i, name in enumerate(config.all_scenes)}
    envmaps = {name: i for i, name in enumerate(config.envmaps)}
    transports = {name: i for i, name in enumerate(TRANSPORTS)}
    samplers = {name: i for i, name in enumerate(config.samplers)}
    windows = {"quadrature": {w: i for i, w in enumerate(config.windows)},
               "mc": {w: i for i, w in enumerate(config.mc_windows)}}
    representations = {name: i for i, name in enumerate(getattr(config, "representations", ()))}

    def key(row: dict) -> tuple:
        method = row["method"]
        if method == "representation":
            return (scenes[row["scene"]], envmaps[row["envmap"]], 0, 2, representations[row["representation"]],
                    0, 0, 0, 0)
        quadrature = method == "quadrature"
        return (scenes[row["scene"]], envmaps[row["envmap"]], transports[row.get("transport") or "unshadowed"],
                0 if quadrature else 1, windows["quadrature" if quadrature else "mc"][row["window"]],
                samplers.get(row["sampler"], -1), row["seed"] if row["seed"] is not None else -1,
                row["n_samples"] or 0, row["degree"])

    return key


class _NoBar:
    def update(self, n=1):
        pass

    def set_description(self, text):
        pass

    def close(self):
        pass


def _progress(total: int, done: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="unit", dynamic_ncols=True, file=sys.stderr,
                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}]")
