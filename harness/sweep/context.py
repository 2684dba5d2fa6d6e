"""What every unit of a group shares: the prepare stage of a sweep.

:func:`prepare_group` loads the envmap and the scene, renders (or reads from
the cache) one Mitsuba ground truth per judged ``max_depth``, traces one
G-buffer, projects the lighting exactly at the sweep's largest degree and
builds the transfers (unshadowed, and PRT where the sweep asks for it). On a
convex scene the unshadowed points are judged by the deterministic exact
reference (:func:`exact_judge`), itself z-tested against Mitsuba.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..metrics import finite_or_none as _finite
from .config import SweepConfig
from .plan import Group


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
    transfer: object  # harness.render.transfer.Transfer of the G-buffer's covered pixels (None: material groups)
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


def mitsuba_judge(gt, gbuffer, group: Group, resolution: int) -> Judge:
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
    spec = load_scene(group.scene).with_resolution(config.resolution_of(group.material))
    glossy = group.material != "diffuse"
    if glossy:  # a group of the material axis: the scene with its material, judged unshadowed only
        spec = spec.with_material(group.material)
    env = spec.light(load_environment(group.envmap, sanitize=config.sanitize))
    assets = build_assets(spec)
    seconds["load"] = time.perf_counter() - t
    t = time.perf_counter()
    transports = ("unshadowed",) if glossy else config.transports_of(group.scene, group.envmap)
    depths = list(dict.fromkeys([g.max_depth] + [config.gt_max_depth(tr) for tr in transports]))
    gts = {d: render_ground_truth(assets, env, GroundTruthSettings(spp=g.spp, sampler=g.sampler, seed=g.seed,
                                                                   max_depth=d, variant=g.variant))
           for d in depths}
    seconds["ground_truth"] = time.perf_counter() - t
    t = time.perf_counter()
    # the G-buffer of the scene's diffuse twin (the same geometry and camera): its albedo is the scene's
    # (a conductor's diffuse reflectance is not), which a plastic's base and the smooth-pixel test read
    surface = replace(assets, spec=spec.with_material("diffuse")) if glossy else assets
    gbuffer = build_gbuffer(surface, subpixel=config.subpixel_of(group.material))
    seconds["gbuffer"] = time.perf_counter() - t
    judges = {d: mitsuba_judge(gt, gbuffer, group, spec.camera.width) for d, gt in gts.items()}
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
    transfers = {} if glossy else {"unshadowed": unshadowed_transfer(gbuffer, config.max_degree)}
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
                        noise, transfers.get("unshadowed"), main.judged, seconds, judges, transfers,
                        reference=reference, reference_info=reference_info, assets=assets)


def _convex_reason(assets) -> str | None:
    """Why the scene is convex (so its unshadowed irradiance is the truth), or None (:func:`harness.scene.convex_reason`)."""
    from ..scene import convex_reason

    return convex_reason(assets)


REFERENCE_CACHE_FORMAT = 1


def _source_hash(*modules) -> str:
    """SHA-256 of the source files of ``modules`` (:func:`harness.render.cache.source_hash`)."""
    from ..render.cache import source_hash

    return source_hash(*modules)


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


def glossy_reference(gbuffer, env, material, assets, **options):
    """The convex glossy reference of a group (:func:`harness.render.glossy_reference.cached_glossy_reference_image`).

    ``options`` go to it (``target_accuracy``, ``max_refine``: the refine
    stage's finer reference).

    A plastic's diffuse base is linear in its reflectance (``nonlinear``
    false), and the scene's albedo may be a texture: the reference is the
    coat (the plastic with a black base) plus the white base alone (Mitsuba's
    component 1) scaled per sub-sample by the G-buffer's albedo,
    ``I = I_coat + a I_base``, so a spatially varying albedo (the Poke ball's)
    is the one Mitsuba renders.
    """
    from ..render.glossy_reference import cached_glossy_reference_image

    if material.kind != "plastic":
        return cached_glossy_reference_image(gbuffer, env, material, assets, **options)
    black = cached_glossy_reference_image(gbuffer, env, material.mitsuba_bsdf((0.0, 0.0, 0.0)), assets, **options)
    white = cached_glossy_reference_image(gbuffer, env, material.mitsuba_bsdf((1.0, 1.0, 1.0)), assets,
                                          components=(1,), **options)  # the white base alone: the coat is black's
    base = gbuffer.albedo.astype(np.float64) * white.samples
    samples = black.samples + base
    pixels = samples.mean(axis=1)
    # each part's stated relative error, on its own size, over the sum's (triangle inequality)
    norm = float(np.sqrt(np.mean(pixels * pixels)))
    parts = (black.accuracy_rel_rmse * float(np.sqrt(np.mean(black.pixels ** 2)))
             + white.accuracy_rel_rmse * float(np.sqrt(np.mean(base.mean(axis=1) ** 2))))
    accuracy = parts / norm if norm > 0 else max(black.accuracy_rel_rmse, white.accuracy_rel_rmse)
    image = np.zeros((gbuffer.height * gbuffer.width, 3), np.float64)
    image[gbuffer.pixel_index] = pixels
    return replace(white, pixels=pixels, image=image.reshape(gbuffer.height, gbuffer.width, 3), samples=samples,
                   accuracy_rel_rmse=accuracy, seconds=black.seconds + white.seconds,
                   method=f"{black.method} + the white base x the albedo",
                   continuous=np.asarray(black.continuous) & np.asarray(white.continuous),
                   cache_hit=black.cache_hit and white.cache_hit)


def _z_excess(check: dict, accuracy: float, y: np.ndarray) -> float | None:
    """z of the reference's difference from Mitsuba beyond its own stated relative accuracy (as the gate's):
    ``(mse_debiased - accuracy^2 mean(GT^2)) / stderr``; a correct reference has it below k."""
    excess = float(check["mse_debiased"][0]) - accuracy ** 2 * float((y * y).mean())
    stderr = float(check["mse_debiased_stderr"][0])
    return _finite(excess / stderr) if stderr > 0 else (0.0 if excess <= 0 else None)


def exact_judge(gbuffer, env, mitsuba: Judge, why: str, assets, **options) -> tuple[Judge, dict]:
    """The exact-reference judge of a convex group, and its record with the z-test against Mitsuba.

    The reference (:func:`harness.render.reference.reference_image`, or for a
    glossy material :func:`harness.render.glossy_reference.cached_glossy_reference_image`)
    is evaluated at the G-buffer's sub-samples, like the SH images it judges.
    Mitsuba stays the arbiter: ``z_vs_mitsuba`` is the debiased z of the
    reference against the Mitsuba GT of the same pixels (|z| small: they
    agree within the GT's noise). ``options``: the glossy reference's
    (:func:`glossy_reference`).
    """
    from ..metrics import error_statistics_batch

    material = assets.spec.material
    if material.is_glossy:
        ref = glossy_reference(gbuffer, env, material, assets, **options)
    else:
        ref = cached_reference_image(gbuffer, env, assets)
    y = ref.pixels[mitsuba.judged]
    # the z-test where the sub-sample mean is Mitsuba's box-filtered pixel (no crease or albedo edge inside)
    tested = ref.continuous[mitsuba.judged]
    if not tested.any():  # no smooth pixel at this resolution: test them all (the record says how many)
        tested = np.ones_like(tested)
    check = error_statistics_batch(mitsuba.y[tested], y[tested][..., None], mitsuba.var[tested])
    info = {"used": True, "convex": why, "method": ref.method, "accuracy": float(ref.accuracy_rel_rmse),
            "seconds": float(ref.seconds), "cache_hit": ref.cache_hit, "z_vs_mitsuba": _finite(check["debiased_z"][0]),
            "rel_rmse_vs_mitsuba": _finite(check["rel_rmse"][0]),
            "rel_rmse_debiased_vs_mitsuba": _finite(check["rel_rmse_debiased"][0]),
            "mitsuba_noise_rel_rmse": _finite(check["gt_noise_rel_rmse"][0]),
            "mitsuba_spp": int(mitsuba.gt.settings.spp), "z_test_pixels": int(tested.sum()),
            "z_excess_vs_mitsuba": _z_excess(check, float(ref.accuracy_rel_rmse), mitsuba.y[tested])}
    noise = dict(mitsuba.noise, gt_noise_rel_rmse=float(ref.accuracy_rel_rmse), reference="exact")
    image = ref.image.astype(np.float32)
    judge = Judge(mitsuba.gt, mitsuba.mask, mitsuba.judged, noise, y=y, var=None, lum_var=None, kind="exact",
                  accuracy=float(ref.accuracy_rel_rmse), image=image)
    return judge, info
