"""The points of a unit: coefficient sets, shading and metrics, one row per (N, degree).

MC sample counts are nested (one pass per sampler and seed yields every N), a
projection is done once at the sweep's largest degree and truncated for the
lower ones, and what depends on the lighting alone (windows, sphere
irradiance, radiance errors) is shared, within a process, by every scene of an
envmap. Every point of a unit is shaded in one fused Dr.Jit batch.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ..conventions import n_coefficients, rec709_luminance
from ..metrics import finite_or_none as _finite, judged_statistics, point_statistics
from .config import SweepConfig
from .context import GroupContext
from .images import point_images, stores_images
from .plan import Unit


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
    # FLIP is most of a point's cost: the transport comparison (PRT points, and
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
    return unit_rows(ctx, unit, config, images)


def unit_rows(ctx: GroupContext, unit: Unit, config: SweepConfig, images: list | None, *,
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
               "representation": None, "material": unit.group.material, "glossy_method": None,
               "floats_per_channel": n_coefficients(degree),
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
        wants_image = images is not None and degree in config.image_degrees and stores_images(unit, config)
        if perceptual or wants_image:
            image = ctx.gbuffer.scatter(shaded[:, :, p])
            if perceptual:
                row["ssim"] = _finite(ssim_masked(judge.image, image, mask, ctx.exposure))
                row["flip"] = _finite(flip_masked(judge.image, image, mask))
            if wants_image:
                images.extend(point_images(ctx, unit, n_samples, degree, image, judge))
        rows.append(row)
    return rows


def _radiance_errors(ctx: GroupContext, coefficients) -> np.ndarray:
    """Relative L2 error over the sphere of each set's reconstructed light, by Parseval (P,)."""
    from ..sh.reconstruction import reconstruction_error_batch, squared_norm

    # ||L||^2 of the group's map (exact, a pass over every texel): once per lighting, shared by its groups
    norm = _RADIANCE_NORMS.get_or_compute(_lighting_key(ctx), lambda: _read_only(squared_norm(ctx.env.bitmap)))
    return reconstruction_error_batch(coefficients, ctx.exact, norm)


_RADIANCE_NORMS = _ProcessCache(64)  # lighting content hash -> (C,) squared norm


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array
