"""``shbench render``: one scene under one envmap, path-traced truth versus SH.

A glossy material (``--material``, or the scene's ``material``) is shaded by
:mod:`harness.render.glossy_shading` (``--glossy-method``) where it models the
material (the white GGX conductor and the mirror); for others (``plastic``)
only the ground truth is written, and a one-line note says why.

Writes into the output folder: ``gt.exr`` (RGBA, alpha = coverage),
``sh.exr`` (RGBA, alpha = G-buffer mask), ``error.exr`` (SH - GT on the
compared pixels), ``gt.png`` / ``sh.png`` / ``error.png`` previews,
``side_by_side.png`` (GT | SH | error heat map with colour bar),
``beauty.png`` (both over their environments) and ``metrics.json``.
"""

from __future__ import annotations

import math
import platform
import time
from dataclasses import asdict
from pathlib import Path

SCHEMA = "shbench.render/1"


def add_parser(sub):
    from ..projection import METHODS, SAMPLERS
    from ..render.groundtruth import DEFAULT_SAMPLER, DEFAULT_SPP, VARIANTS
    from ..render.groundtruth import SAMPLERS as GT_SAMPLERS

    p = sub.add_parser(
        "render", help="path-trace a scene with Mitsuba and compare it with SH shading",
        description="Render SCENE under ENVMAP twice: Mitsuba path tracing (ground truth, cached, two "
                    "independent halves to measure its noise) and SH irradiance shading of degree L on "
                    "the same pixels; write EXR/PNG images and metrics.json.")
    p.add_argument("--scene", required=True, metavar="NAME|FILE",
                   help="bundled scene (sphere, sphere-mesh, cube, torus, pokeball, torus-knot, blob) or a TOML file")
    p.add_argument("--envmap", required=True, metavar="NAME|FILE",
                   help="bundled envmap (see `shbench envmaps`), file, cube:FILE or synthetic:NAME")
    p.add_argument("--degree", "-L", type=int, required=True, help="SH degree l_max >= 0")
    p.add_argument("--material", default=None, metavar="TEXT",
                   help="surface material, overriding the scene's: diffuse, ggx:ALPHA (Mitsuba's alpha), "
                        "roughness:R (= ggx:R^2), mirror, plastic:ALPHA (default: the scene's, diffuse)")
    p.add_argument("--glossy-method", default="zonal", metavar="NAME",
                   help="shading of a ggx or mirror material: " + _glossy_choices() + " (default: zonal)")
    p.add_argument("--method", choices=METHODS, default="quadrature",
                   help="SH projection: exact quadrature (default) or Monte Carlo")
    p.add_argument("--sampler", choices=SAMPLERS, default="uniform", help="MC projection sampler (default: uniform)")
    p.add_argument("--samples", "-n", type=int, default=10_000, help="MC projection sample count (default: 10000)")
    p.add_argument("--seed", type=int, default=0, help="MC projection seed (default: 0)")
    p.add_argument("--spp", type=int, default=DEFAULT_SPP,
                   help=f"GT samples per pixel, both halves together (default: {DEFAULT_SPP})")
    p.add_argument("--gt-sampler", choices=GT_SAMPLERS, default=DEFAULT_SAMPLER,
                   help=f"Mitsuba sampler of the GT (default: {DEFAULT_SAMPLER})")
    p.add_argument("--gt-seed", type=int, default=0, help="GT seed; halves use 2s and 2s+1 (default: 0)")
    p.add_argument("--resolution", type=int, default=None, metavar="N",
                   help="image width in pixels, height by the scene's aspect (default: the scene's)")
    p.add_argument("--max-depth", type=int, default=2, metavar="D",
                   help="path depth: 2 = direct light with shadows (default), -1 = all bounces")
    p.add_argument("--subpixel", type=int, default=1, metavar="S",
                   help="G-buffer rays per pixel side: 1 = pixel centres (default), S > 1 averages an "
                        "S x S grid like the GT's box filter")
    p.add_argument("--variant", choices=VARIANTS, default="auto",
                   help="Mitsuba variant (default: auto = cuda_ad_rgb with a GPU, else llvm_ad_rgb)")
    p.add_argument("--cache-dir", default=None,
                   help="GT cache folder (default: $SHBENCH_CACHE_DIR or ~/.cache/shbench/gt)")
    p.add_argument("--no-cache", action="store_true", help="render the GT even if cached, and do not store it")
    p.add_argument("--sanitize", action="store_true",
                   help="set NaN/Inf/large negative texels to 0 instead of refusing the map (small negative "
                        "ones, lossy EXR compression noise, are always zeroed with a warning)")
    p.add_argument("--rotate", type=float, default=0.0, metavar="DEG",
                   help="rotate the environment by DEG degrees about --axis: Mitsuba renders the envmap with its "
                        "to_world rotated, the SH lighting is the unrotated projection rotated by SH rotation "
                        "(rotate_coefficients, not re-projection)")
    p.add_argument("--axis", type=float, nargs=3, default=(0.0, 1.0, 0.0), metavar=("X", "Y", "Z"),
                   help="rotation axis of --rotate, world frame (default: 0 1 0, +Y up)")
    p.add_argument("-o", "--output", default=None, metavar="DIR",
                   help="output folder (default: reports/render/SCENE-ENVMAP-L<degree>)")
    p.set_defaults(func=run)
    return p


def _glossy_choices() -> str:
    try:
        from ..render.glossy_shading import GLOSSY_METHODS
    except ImportError:  # pragma: no cover - the glossy shading module is optional
        return "none available"
    return ", ".join(GLOSSY_METHODS)


#: material kinds the glossy shading models (a white GGX lobe; the mirror is its alpha = 0)
GLOSSY_SHADED_KINDS = ("ggx", "mirror")


def glossy_shading_reason(material) -> str | None:
    """Why ``material`` has no SH shading to compare with the ground truth, or None if it has one."""
    if not material.is_glossy:
        return None
    if material.kind not in GLOSSY_SHADED_KINDS:
        return (f"material {material.name} has no SH shading yet (modelled: diffuse, "
                f"{', '.join(GLOSSY_SHADED_KINDS)}); wrote the Mitsuba ground truth only")
    import importlib.util

    if importlib.util.find_spec("harness.render.glossy_shading") is None:  # pragma: no cover - optional module
        return f"material {material.name}: glossy SH shading is not available; wrote the Mitsuba ground truth only"
    return None


def _validate(args) -> None:
    from ..errors import InputValueError

    if isinstance(args.subpixel, int) and args.subpixel < 1:
        raise InputValueError(f"--subpixel must be >= 1, got {args.subpixel}; use 1 for pixel centres")
    if args.subpixel > 16:
        raise InputValueError(f"--subpixel {args.subpixel} is excessive; use at most 16")
    if not all(map(math.isfinite, list(args.axis) + [args.rotate])) or not any(args.axis):
        raise InputValueError(f"--axis must be a finite non-zero vector and --rotate a finite angle, got "
                              f"--axis {' '.join(map(str, args.axis))} --rotate {args.rotate}")
    try:
        from ..render.glossy_shading import GLOSSY_METHODS
    except ImportError:  # pragma: no cover
        GLOSSY_METHODS = {}
    if GLOSSY_METHODS and args.glossy_method not in GLOSSY_METHODS:
        raise InputValueError(f"--glossy-method must be one of {', '.join(GLOSSY_METHODS)}, "
                              f"got {args.glossy_method!r}")


def run(args) -> int:
    import numpy as np

    from .. import backend
    from ..envmap import load_environment
    from ..io_utils import write_json_atomic
    from ..metrics import compare_to_ground_truth, error_maps, format_error
    from ..projection import project
    from ..render import (GroundTruthCache, GroundTruthSettings, beauty_ground_truth, beauty_sh,
                          build_gbuffer, render_ground_truth, shade_sh)
    from ..render.output import (error_limit, heat_map_rgb, preview, signed_relative_error, write_exr,
                                 write_png, write_side_by_side)
    from ..materials import parse_material
    from ..scene import build_assets, load_scene

    _validate(args)
    timings = {}
    t_start = time.perf_counter()
    spec = load_scene(args.scene)
    if args.material is not None:
        spec = spec.with_material(parse_material(args.material, source="--material"))
    material = spec.material
    if args.resolution is not None:
        spec = spec.with_resolution(args.resolution)
    settings = GroundTruthSettings(spp=args.spp, sampler=args.gt_sampler, seed=args.gt_seed,
                                   max_depth=args.max_depth, variant=args.variant)
    variant = backend.use_variant(args.variant)
    env = spec.light(load_environment(args.envmap, sanitize=args.sanitize))
    tag = f"-rot{args.rotate:g}" if args.rotate else ""
    if material.is_glossy:
        tag += "-" + material.name.replace(":", "")
    out = Path(args.output) if args.output else Path("reports") / "render" / f"{spec.name}-{env.name}-L{args.degree}{tag}"

    t = time.perf_counter()
    coefficients = project(env, args.degree, method=args.method, sampler=args.sampler,
                           n_samples=args.samples, seed=args.seed)
    if args.rotate:  # the GT sees the rotated map; SH rotates the unrotated map's coefficients
        from dataclasses import replace

        from ..conventions import rotation_matrix
        from ..sh.rotation import rotate_coefficients

        rotation = rotation_matrix(args.axis, args.rotate)
        env = env.with_rotation(rotation @ env.to_world)
        coefficients = replace(coefficients, values=rotate_coefficients(coefficients.values, rotation))
    timings["projection_seconds"] = time.perf_counter() - t

    t = time.perf_counter()
    assets = build_assets(spec)
    timings["assets_seconds"] = time.perf_counter() - t
    cache = False if args.no_cache else GroundTruthCache(args.cache_dir)
    gt = render_ground_truth(assets, env, settings, cache=cache)
    timings["gt_seconds"] = gt.load_seconds
    timings["gt_render_seconds"] = gt.render_seconds

    parameters = {
        "scene": spec.name,
        "scene_source": spec.source,
        "material": material.name,
        "envmap": env.name,
        "envmap_source": env.source,
        "environment_rotation": {"axis": list(spec.environment_rotation_axis),
                                 "degrees": spec.environment_rotation_degrees},
        "rotate": {"axis": list(args.axis), "degrees": args.rotate, "by": "rotate_coefficients"},
        "degree": coefficients.degree,
        "method": coefficients.method,
        "sampler": coefficients.sampler,
        "samples": coefficients.n_samples,
        "seed": coefficients.seed,
        "resolution": [spec.camera.width, spec.camera.height],
        "subpixel": args.subpixel,
        "gt": dict(asdict(settings), variant=gt.variant, half_spp_used=list(gt.half_spp_used)),
    }
    reason = glossy_shading_reason(material)
    if reason is not None:
        return _ground_truth_only(out, gt, env, assets, parameters, reason, cache, variant, timings, t_start)

    t = time.perf_counter()
    gbuffer = build_gbuffer(assets, subpixel=args.subpixel)
    timings["gbuffer_seconds"] = time.perf_counter() - t
    t = time.perf_counter()
    if material.is_glossy:
        from ..render.glossy_shading import shade_glossy

        parameters["glossy_method"] = args.glossy_method
        sh = shade_glossy(gbuffer, method=args.glossy_method, alpha=material.alpha or 0.0,
                          coefficients=coefficients, environment=env)
    else:
        sh = shade_sh(gbuffer, coefficients)
    timings["shading_seconds"] = time.perf_counter() - t

    t = time.perf_counter()
    mask = gt.mask & gbuffer.mask
    metrics = compare_to_ground_truth(gt, sh, mask)
    maps = error_maps(gt.image, sh, mask, gt.variance)
    timings["metrics_seconds"] = time.perf_counter() - t

    t = time.perf_counter()
    exposure = metrics.tone_map_exposure
    shown = format_error(metrics.rel_rmse_debiased, metrics.rel_rmse_upper, metrics.resolved)
    write_exr(out / "gt.exr", np.concatenate([gt.image, gt.alpha[..., None]], axis=-1))
    write_exr(out / "sh.exr", np.concatenate([sh, gbuffer.mask[..., None].astype(np.float32)], axis=-1))
    write_exr(out / "error.exr", maps.signed)
    write_png(out / "gt.png", preview(gt.image, exposure))
    write_png(out / "sh.png", preview(sh, exposure))
    rel = signed_relative_error(gt.image, sh, mask)
    write_png(out / "error.png", heat_map_rgb(rel, error_limit(rel)))
    shading = f"SH degree {args.degree} ({args.method})"
    if material.is_glossy:
        shading = f"{material.name}, {args.glossy_method}, {shading}"
    title = (f"{spec.name} / {env.name}, {shading}: rel. RMSE "
             f"{format_error(metrics.rel_rmse)} (debiased {shown}, GT noise "
             f"{format_error(metrics.gt_noise_rel_rmse)}), SSIM {metrics.ssim:.4f}, FLIP {metrics.flip:.4f}")
    write_side_by_side(out / "side_by_side.png", gt.image, sh, mask, exposure, title=title)
    beauty = np.concatenate([beauty_ground_truth(gt, gbuffer, env), beauty_sh(gbuffer, coefficients, sh)], axis=1)
    write_png(out / "beauty.png", preview(beauty, exposure))
    timings["output_seconds"] = time.perf_counter() - t
    timings["total_seconds"] = time.perf_counter() - t_start

    doc = {"schema": SCHEMA}
    doc.update(metrics.to_dict())
    doc["parameters"] = parameters
    doc["provenance"] = _provenance(env, gt, cache, variant, timings)
    write_json_atomic(out / "metrics.json", doc)
    label = f"{spec.name} / {env.name}" + (f" / {material.name} {args.glossy_method}" if material.is_glossy else "")
    print(f"{label} degree {coefficients.degree}: rel_rmse {format_error(metrics.rel_rmse)}, "
          f"debiased {shown}{'' if metrics.resolved else ' (not resolved: 95 % upper bound)'} "
          f"(GT noise floor {format_error(metrics.gt_noise_rel_rmse)}), "
          f"PSNR {metrics.psnr:.2f} dB, SSIM {metrics.ssim:.4f}, FLIP {metrics.flip:.4f}; "
          f"GT {'from cache' if gt.cache_hit else f'rendered in {gt.render_seconds:.1f} s'}")
    print(f"wrote {out}/")
    return 0


def _provenance(env, gt, cache, variant, timings) -> dict:
    import drjit as dr
    import mitsuba as mi
    import numpy as np

    from .. import __version__

    return {
        "shbench": __version__,
        "mitsuba": mi.__version__,
        "drjit": dr.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "variant": variant,
        "llvm": ".".join(map(str, dr.detail.llvm_version())) if variant.startswith("llvm") else None,
        "envmap_hash": env.content_hash(),
        "gt_cache_hit": gt.cache_hit,
        "gt_cache_key": gt.key,
        "gt_cache_path": None if cache is False else str(cache.path(gt.key)),
        "timings": timings,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def _ground_truth_only(out, gt, env, assets, parameters, reason, cache, variant, timings, t_start) -> int:
    """Write the ground truth of a material no shading models (gt.exr, gt.png, beauty.png, metrics.json)."""
    import sys

    import numpy as np

    from ..io_utils import write_json_atomic
    from ..render import beauty_ground_truth, build_gbuffer
    from ..render.output import preview, write_exr, write_png

    image = gt.image[gt.mask]
    exposure = 0.5 / max(float(np.median(image.mean(axis=-1))), 1e-12) if image.size else 1.0
    write_exr(out / "gt.exr", np.concatenate([gt.image, gt.alpha[..., None]], axis=-1))
    write_png(out / "gt.png", preview(gt.image, exposure))
    write_png(out / "beauty.png", preview(beauty_ground_truth(gt, build_gbuffer(assets), env), exposure))
    timings["total_seconds"] = time.perf_counter() - t_start
    doc = {"schema": SCHEMA, "compared": False, "reason": reason,
           "gt_noise_rel_rmse": float(gt.noise_floor),
           "parameters": parameters, "provenance": _provenance(env, gt, cache, variant, timings)}
    write_json_atomic(out / "metrics.json", doc)
    print(f"shbench render: {reason}", file=sys.stderr)
    print(f"wrote {out}/")
    return 0
