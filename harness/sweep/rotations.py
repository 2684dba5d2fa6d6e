"""The rotating environment (the seed paper's Fig. 1): a ``rotations`` sweep axis.

At each angle a about ``axis`` (world frame, default +Y) the environment's
``to_world`` becomes ``R(axis, a) @ to_world``. Mitsuba renders the scene under
that rotated map (ground truth); the SH lighting is the *unrotated* map's exact
projection rotated by SH rotation (:func:`harness.sh.rotation.rotate_coefficients`,
not a re-projection), shaded on the same G-buffer and judged with the usual
noise-debiased statistics. Where SH rotation is right, the error at every angle
is what SH truncation costs for that orientation of the light: it moves with
the angle only as much as the view-dependent truncation error does, and for
band-limited light (or high degrees) it is flat at zero up to GT noise.

Each point also records ``coeff_rotation_error``: ||rotate(c) - c_R|| / ||c||
with c_R the exact quadrature of the rotated map (the quadrature applies the
rotation by its own band matrices; both are exact, so this is rounding).

Output (beside ``results.csv``): ``rotations.csv`` (one row per scene, envmap,
angle and degree; columns :data:`COLUMNS`) and, per (scene, envmap), an
animated PNG turntable ``images/<scene>__<envmap>__turntable.png`` (GT | SH |
error per angle, at the highest rotation degree) with per-angle frames.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..io_utils import image_stem

# read back by harness.report.seed_section.read_rotations_csv (the report reads data, not sweep code)
COLUMNS = ("scene", "envmap", "axis", "rotation_degrees", "degree", "rel_rmse", "rel_rmse_debiased",
           "rel_rmse_upper", "mse_debiased", "mse_debiased_stderr", "debiased_z", "gt_noise_rel_rmse",
           "resolved", "coeff_rotation_error", "gt_render_seconds")
ROTATIONS_CSV = "rotations.csv"


@dataclass(frozen=True)
class RotationStudy:
    """What the ``[rotations]`` table of a sweep asks for.

    Attributes
    ----------
    angles : tuple of float, degrees (rotation of the environment about ``axis``).
    axis : (3,) world frame, non-zero (normalised when used).
    scenes, envmaps : names (each scene x each envmap).
    degrees : SH degrees judged at every angle.
    """

    angles: tuple
    axis: tuple
    scenes: tuple
    envmaps: tuple
    degrees: tuple


def validate_rotations(angles, axis, scenes, envmaps, degrees, sweep_degrees) -> tuple:
    """Checked (angles, axis, scenes, envmaps, degrees) of a ``[rotations]`` table; raises UserError."""
    if isinstance(angles, (str, bytes)) or not isinstance(angles, (list, tuple)):
        raise UserError(f"rotations.angles must be a list of degrees, got {angles!r}")
    out_angles = []
    for a in angles:
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not math.isfinite(a):
            raise UserError(f"rotations.angles entries must be finite numbers (degrees), got {a!r}")
        out_angles.append(float(a))
    if not out_angles:
        return (), (0.0, 1.0, 0.0), (), (), ()
    if not (isinstance(axis, (list, tuple)) and len(axis) == 3 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in axis)) or not any(axis):
        raise UserError(f"rotations.axis must be a non-zero vector [x, y, z], got {axis!r}")
    for key, value in (("scenes", scenes), ("envmaps", envmaps)):
        if isinstance(value, str) or not isinstance(value, (list, tuple)) or not value or not all(
                isinstance(v, str) for v in value):
            raise UserError(f"rotations.{key} must be a non-empty list of names when rotations.angles is set, "
                            f"got {value!r}")
    degrees = tuple(degrees) if degrees else (max(sweep_degrees),)
    for d in degrees:
        if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= max(sweep_degrees):
            raise UserError(f"rotations.degrees entries must be integers in [0, {max(sweep_degrees)}] "
                            f"(the sweep's max degree), got {d!r}")
    return (tuple(dict.fromkeys(out_angles)), tuple(float(x) for x in axis), tuple(dict.fromkeys(scenes)),
            tuple(dict.fromkeys(envmaps)), tuple(sorted(set(degrees))))


def study_of(config) -> RotationStudy | None:
    """The :class:`RotationStudy` of a SweepConfig (None without rotation angles)."""
    angles = tuple(getattr(config, "rotation_angles", ()) or ())
    if not angles:
        return None
    return RotationStudy(angles, tuple(config.rotation_axis), tuple(config.rotation_scenes),
                         tuple(config.rotation_envmaps), tuple(config.rotation_degrees) or (config.max_degree,))


def turntable_name(scene: str, envmap: str) -> str:
    return f"{image_stem(scene, envmap)}__turntable.png"


def compute_rotation_group(scene: str, envmap: str, study: RotationStudy, ground_truth, *, sanitize: bool = False,
                           frames: bool = True):
    """Rows (dicts of :data:`COLUMNS`) and turntable frames of one (scene, envmap).

    Parameters
    ----------
    ground_truth : :class:`harness.sweep.config.GroundTruthConfig` (spp, sampler, seed,
        max_depth, resolution, subpixel, variant); GTs are cached like the sweep's.
    frames : also return the turntable frames (GT | SH | error, uint8) at max(study.degrees).

    Returns
    -------
    (rows, frames or [])
    """
    from ..conventions import n_coefficients, rotation_matrix
    from ..envmap import load_environment
    from ..metrics import default_exposure, error_statistics_batch
    from ..projection import project
    from ..render import GroundTruthSettings, build_gbuffer, render_ground_truth
    from ..render.transfer import unshadowed_transfer
    from ..report.images import error_heatmap, preview
    from ..report.seed_figures import turntable_frames
    from ..scene import build_assets, load_scene
    from ..sh.rotation import rotate_coefficients

    g = ground_truth
    spec = load_scene(scene).with_resolution(g.resolution)
    env = spec.light(load_environment(envmap, sanitize=sanitize))
    assets = build_assets(spec)
    settings = GroundTruthSettings(spp=g.spp, sampler=g.sampler, seed=g.seed, max_depth=g.max_depth,
                                   variant=g.variant)
    gbuffer = build_gbuffer(assets, subpixel=g.subpixel)
    top = max(study.degrees)
    exact = project(env, top).values
    transfer = unshadowed_transfer(gbuffer, top)
    k_max = n_coefficients(top)
    axis_text = " ".join(f"{x:g}" for x in study.axis)
    rows, gt_tiles, sh_tiles, err_tiles = [], [], [], []
    exposure = None
    for angle in study.angles:
        rotation = rotation_matrix(study.axis, angle)
        env_r = env.with_rotation(rotation @ env.to_world)
        gt = render_ground_truth(assets, env_r, settings)
        rotated = rotate_coefficients(exact, rotation)
        reprojected = project(env_r, top).values
        coeff_error = float(np.linalg.norm(rotated - reprojected) / np.linalg.norm(exact))
        batch = np.zeros((k_max, 3, len(study.degrees)))
        for p, degree in enumerate(study.degrees):
            batch[: n_coefficients(degree), :, p] = rotated[: n_coefficients(degree)]
        shaded = transfer.shade(batch)  # (M, 3, P)
        mask = gt.mask & gbuffer.mask
        judged = np.flatnonzero(mask.ravel()[gbuffer.pixel_index])
        stats = error_statistics_batch(gt.image[mask].astype(np.float64), shaded[judged], gt.variance[mask])
        for p, degree in enumerate(study.degrees):
            row = {"scene": scene, "envmap": envmap, "axis": axis_text, "rotation_degrees": float(angle),
                   "degree": int(degree), "coeff_rotation_error": coeff_error,
                   "gt_render_seconds": float(gt.render_seconds or 0.0)}
            for key in ("rel_rmse", "rel_rmse_debiased", "rel_rmse_upper", "mse_debiased", "mse_debiased_stderr",
                        "debiased_z", "gt_noise_rel_rmse"):
                value = float(stats[key][p]) if key in stats else float("nan")
                row[key] = value if math.isfinite(value) else None
            row["resolved"] = bool(stats["resolved"][p]) if "resolved" in stats else None
            rows.append(row)
        if frames:
            if exposure is None:
                exposure = default_exposure(gt.image, mask)
            image = gbuffer.scatter(shaded[:, :, -1])
            gt_tiles.append(preview(gt.image, exposure))
            sh_tiles.append(preview(image, exposure))
            err_tiles.append(error_heatmap(gt.image, image, mask))
    return rows, (turntable_frames(gt_tiles, sh_tiles, err_tiles) if frames else [])


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def write_rotations_csv(path, rows) -> None:
    from ..io_utils import write_text_atomic

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([_format(row.get(c)) for c in COLUMNS])
    write_text_atomic(path, buf.getvalue())


def run_rotations(config, out, *, progress=None) -> dict:
    """Compute every rotation group of ``config``; write ``rotations.csv`` and the turntables.

    Returns the ``rotations`` entry of results.json: the study, the turntable image names
    (``{"scene/envmap": file name}``) and the spread of the error over the angles per
    (scene, envmap, degree). ``{}`` when the config has no rotation angles.
    """
    from ..io_utils import write_bytes_atomic
    from ..report.seed_figures import animated_png

    study = study_of(config)
    if study is None:
        return {}
    out = Path(out)
    rows, turntables = [], {}
    for scene in study.scenes:
        for envmap in study.envmaps:
            if progress:
                progress(f"{scene}/{envmap}: rotations")
            group_rows, frames = compute_rotation_group(scene, envmap, study, config.ground_truth,
                                                        sanitize=getattr(config, "sanitize", False))
            rows += group_rows
            if frames:
                name = turntable_name(scene, envmap)
                write_bytes_atomic(out / "images" / name, animated_png(frames, duration_ms=250))
                turntables[f"{scene}/{envmap}"] = name
    write_rotations_csv(out / ROTATIONS_CSV, rows)
    return {"angles": list(study.angles), "axis": list(study.axis), "scenes": list(study.scenes),
            "envmaps": list(study.envmaps), "degrees": list(study.degrees), "csv": ROTATIONS_CSV,
            "turntables": turntables, "spread": spread(rows)}


def spread(rows) -> list[dict]:
    """Per (scene, envmap, degree): min / max / mean of rel_rmse_debiased over the angles, the mean GT
    noise floor, how many angles are unresolved (debiased z < 3) and the largest rotate-vs-reproject gap."""
    groups = {}
    for r in rows:
        groups.setdefault((r["scene"], r["envmap"], r["degree"]), []).append(r)
    out = []
    for (scene, envmap, degree), rs in groups.items():
        e = [r["rel_rmse_debiased"] for r in rs if r["rel_rmse_debiased"] is not None]
        noise = [r["gt_noise_rel_rmse"] for r in rs if r["gt_noise_rel_rmse"] is not None]
        out.append({"scene": scene, "envmap": envmap, "degree": degree, "angles": len(rs),
                    "min": min(e) if e else None, "max": max(e) if e else None,
                    "mean": float(np.mean(e)) if e else None,
                    "noise_mean": float(np.mean(noise)) if noise else None,
                    "unresolved": sum(1 for r in rs if r.get("resolved") is False),
                    "max_coeff_rotation_error": max(r["coeff_rotation_error"] for r in rs)})
    return out
