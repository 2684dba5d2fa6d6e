"""The seed's reference lighting estimator: SH lighting from an image of a Lambertian object of known geometry.

Ramamoorthi and Hanrahan 2001 ("On the relationship between radiance and
irradiance: determining the illumination from images of a convex Lambertian
object"): a pixel of a Lambertian surface with albedo ``rho`` and shading
normal ``n`` has radiance

    B = rho / pi * E(n),   E(n) = sum_lm Ahat_l L_lm Y_lm(n)

(DESIGN.md section 3), linear in the lighting's radiance coefficients L_lm.
Given the image and the scene's G-buffer (:func:`harness.render.gbuffer.build_gbuffer`:
the sensor's own pixel-centre rays, so normals and albedo belong to exactly
the pixels Mitsuba rendered) the coefficients follow by least squares, one
channel at a time, over the fully covered pixels.

Observability: Ahat_l = 0 for odd l >= 3, so those coefficients leave no
trace in any image of a Lambertian object: they are not estimated (set to
0) and flagged unobservable. The even l >= 4 are observable in principle,
but dividing by Ahat_l amplifies noise (about 24x at l = 4, 64x at l = 6,
relative to l = 0, DESIGN.md section 8); the per-coefficient noise
amplification ``sqrt(diag((A^T A)^-1))`` is reported so that a user sees it.
A camera sees about half of a convex object's normals; the l <= 2
functions stay linearly independent on any open set of normals, so the
problem keeps full rank -- only its conditioning suffers, which the same
amplification measures. A coefficient is *observable* when its Ahat_l is
non-zero and the least-squares problem has full rank in it.

Not modelled: shadowing and interreflection (non-convex scenes: the fit
then absorbs them into the lighting), glossy materials (refused).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..conventions import SH_CONVENTION, n_coefficients, sh_lm
from ..errors import UserError

#: singular values below this fraction of the largest make a coefficient unobservable (rank deficiency)
RANK_TOLERANCE = 1e-9
#: sub-samples per pixel side of the G-buffer that models a rendered pixel: a path tracer's pixel is the box
#: integral over its footprint, and near the silhouette the normals turn fast inside it. Measured on the
#: sphere under courtyard (256 spp): the pixel-centre model is 5.6 % off the render in the outer ring of fully
#: covered pixels, 4 x 4 sub-samples 0.1 % (within the render's noise further in)
DEFAULT_SUBPIXEL = 4


@dataclass(frozen=True)
class LightingEstimate:
    """SH lighting recovered from an image.

    Attributes
    ----------
    coefficients : ndarray ((degree+1)^2, 3) float64
        Radiance coefficients L_lm in our convention (:mod:`harness.conventions`), in the *map's*
        frame (the scene's environment rotation undone, so they compare with ``shbench project``
        of the map); unobservable ones are 0.
    observable : ndarray ((degree+1)^2,) bool
        Coefficients the image constrains (Ahat_l != 0 and full rank).
    amplification : ndarray ((degree+1)^2,) float64
        ``sqrt(diag((A^T A)^-1))`` of the observable coefficients for unit albedo, times
        ``sqrt(pixels)``: how much pixel noise of relative RMS r becomes coefficient error,
        ``sigma(L_i) ~ r * rms(B) * amplification_i / sqrt(pixels) / rms(albedo / pi)``; inf where
        unobservable.
    standard_error : ndarray ((degree+1)^2, 3) float64
        The coefficients' standard errors from the fit's own residual (``s^2 (A^T A)^-1``), or from
        the per-pixel ``variance`` when one was given; 0 where unobservable.
    degree : int
    pixels : int
        Pixels used (fully covered, finite).
    residual_rel_rmse : float
        Relative RMS of image minus the fitted shading over those pixels.
    scene : str
    """

    coefficients: np.ndarray
    observable: np.ndarray
    amplification: np.ndarray
    standard_error: np.ndarray
    degree: int
    pixels: int
    residual_rel_rmse: float
    scene: str

    def to_json(self, *, envmap: str | None = None, image: str | None = None) -> dict:
        """Our coefficient JSON (as ``shbench project`` writes it) plus what the estimate knows."""
        return {
            "degree": self.degree,
            "method": "estimate",
            "sampler": None,
            "samples": None,
            "seed": None,
            "convention": SH_CONVENTION,
            "coefficients": self.coefficients.tolist(),
            "envmap": envmap,
            "observable": self.observable.tolist(),
            "unobservable": [f"L{l},{m}" for i, (l, m) in enumerate(map(sh_lm, range(len(self.observable))))
                             if not self.observable[i]],
            "standard_error": self.standard_error.tolist(),
            "amplification": [a if math.isfinite(a) else None for a in self.amplification.tolist()],
            "estimator": {"name": "lambertian-least-squares", "scene": self.scene, "image": image,
                          "pixels": self.pixels, "residual_rel_rmse": self.residual_rel_rmse,
                          "reference": "Ramamoorthi and Hanrahan 2001: B = albedo / pi sum Ahat_l L_lm Y_lm(n)"},
        }


def read_hdr_image(path) -> tuple[np.ndarray, np.ndarray | None]:
    """(RGB (H, W, 3) float32, alpha (H, W) float32 or None) of an EXR or Radiance HDR image.

    The alpha channel (Mitsuba's coverage with ``hide_emitters``) is kept: only pixels with
    alpha = 1 are used. LDR images are refused: the estimate needs linear radiance.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"image {path} does not exist")
    suffix = path.suffix.lower()
    if suffix == ".exr":
        import OpenEXR

        try:
            with OpenEXR.File(str(path)) as f:
                channels = {name: np.asarray(ch.pixels, dtype=np.float32) for name, ch in f.channels().items()}
        except Exception as error:  # OpenEXR raises plain exceptions on corrupt data
            raise UserError(f"cannot read EXR {path}: {error}") from None
        if "RGBA" in channels:
            return channels["RGBA"][..., :3], channels["RGBA"][..., 3]
        if "RGB" in channels:
            return channels["RGB"], None
        if all(c in channels for c in "RGB"):
            rgb = np.stack([channels[c] for c in "RGB"], axis=-1)
            return rgb, channels.get("A")
        raise UserError(f"EXR {path} has channels {sorted(channels)}; expected RGB or RGBA")
    if suffix in (".hdr", ".rgbe", ".pic"):
        from ..envmap.io import read_image

        return read_image(path), None
    raise UserError(f"image {path}: expected a linear HDR image (.exr or .hdr), got {suffix or 'no suffix'}; "
                    "an LDR image is not radiance")


def _design(normals, albedo_channel, degree):
    """A (M, K): column i is albedo / pi * Ahat_l(i) * Y_i(n), the pixel's response to L_i = 1."""
    from ..sh.basis import sh_basis
    from ..sh.convolution import clamped_cosine_per_coefficient

    y = sh_basis(normals, degree) * clamped_cosine_per_coefficient(degree)[None, :]
    return y * (albedo_channel[:, None] / math.pi)


def estimate_lighting(image, gbuffer, *, degree: int = 2, alpha=None, variance=None, scene_name: str = "",
                      environment_rotation=None) -> LightingEstimate:
    """Least-squares SH lighting from an image of a Lambertian object (see the module docstring).

    Parameters
    ----------
    image : ndarray (H, W, 3) float
        Linear radiance [W m^-2 sr^-1] of the scene's film, H x W as the G-buffer.
    gbuffer : harness.render.gbuffer.GBuffer
        The scene's G-buffer (its covered pixels, normals in Mitsuba's world frame, albedo); with
        sub-samples, each pixel's model is the mean of its sub-samples' responses.
    degree : int
        Highest SH degree estimated (default 2: the part a Lambertian image reveals in practice).
    alpha : ndarray (H, W), optional
        Coverage; only pixels with alpha = 1 are used (besides the G-buffer's mask).
    variance : ndarray (H, W, 3), optional
        Per-pixel variance of ``image`` (e.g. from two independent renders); then the standard
        errors propagate it instead of the residual.
    scene_name : str
    environment_rotation : ndarray (3, 3), optional
        The scene's rotation of the environment (``SceneSpec.environment_rotation``): the
        estimate is returned in the map's frame.

    Returns
    -------
    LightingEstimate
    """
    from ..engines.base import transform
    from ..sh.convolution import clamped_cosine_per_coefficient

    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree < 0:
        raise UserError(f"--degree must be an integer >= 0, got {degree!r}")
    image = np.asarray(image, dtype=np.float64)
    if image.ndim != 3 or image.shape[2] < 3:
        raise UserError(f"image must be (H, W, 3) RGB, got shape {image.shape}")
    if image.shape[:2] != (gbuffer.height, gbuffer.width):
        raise UserError(f"image is {image.shape[1]}x{image.shape[0]} but the scene renders "
                        f"{gbuffer.width}x{gbuffer.height}: render the image with the scene's own camera")
    flat = image[..., :3].reshape(-1, 3)[gbuffer.pixel_index]
    keep = np.all(np.isfinite(flat), axis=1)
    if alpha is not None:
        keep &= np.asarray(alpha, dtype=np.float64).reshape(-1)[gbuffer.pixel_index] >= 1.0 - 1e-6
    k = n_coefficients(degree)
    ahat = clamped_cosine_per_coefficient(degree)
    visible = np.abs(ahat) > 0
    if int(keep.sum()) < int(visible.sum()):
        raise UserError(f"only {int(keep.sum())} usable pixels for {int(visible.sum())} coefficients: "
                        "is the object in view and the image the scene's render?")
    normals = gbuffer.normals.astype(np.float64)[keep]
    albedo = gbuffer.albedo.astype(np.float64)[keep]
    m, s = normals.shape[:2]
    b = flat[keep]
    var = None if variance is None else np.asarray(variance, np.float64).reshape(-1, 3)[gbuffer.pixel_index][keep]

    coefficients = np.zeros((k, 3))
    error = np.zeros((k, 3))
    observable = np.zeros(k, dtype=bool)
    amplification = np.full(k, math.inf)
    fitted = np.zeros_like(b)
    columns = np.flatnonzero(visible)
    for c in range(3):
        a = _design(normals.reshape(-1, 3), albedo[..., c].reshape(-1), degree).reshape(m, s, k).mean(axis=1)
        a = a[:, columns]
        u, sv, vt = np.linalg.svd(a, full_matrices=False)
        rank = int(np.sum(sv > RANK_TOLERANCE * sv[0])) if len(sv) and sv[0] > 0 else 0
        if rank < len(columns):
            # a rank-deficient fit: the null space's coefficients are not observable; the rest are
            null = vt[rank:]
            free = np.all(np.abs(null) < 1e-8, axis=0)
        else:
            free = np.ones(len(columns), dtype=bool)
        solution = vt[:rank].T @ ((u[:, :rank].T @ b[:, c]) / sv[:rank])
        coefficients[columns, c] = np.where(free, solution, 0.0)
        fitted[:, c] = a @ solution
        inverse_gram = (vt[:rank].T / sv[:rank] ** 2) @ vt[:rank]
        if var is not None:
            pseudo = vt[:rank].T @ (u[:, :rank].T / sv[:rank, None])  # (K', M)
            cov_diag = np.einsum("km,m,km->k", pseudo, var[:, c], pseudo)
        else:
            dof = max(m - rank, 1)
            s2 = float(np.sum((b[:, c] - fitted[:, c]) ** 2)) / dof
            cov_diag = s2 * np.diag(inverse_gram)
        error[columns, c] = np.where(free, np.sqrt(np.maximum(cov_diag, 0.0)), 0.0)
        if c == 1:  # the green channel's geometry for the amplification (albedo divided out below)
            rms_albedo = float(np.sqrt(np.mean((albedo[..., c].mean(axis=1) / math.pi) ** 2)))
            amplification[columns] = np.where(free, np.sqrt(np.diag(inverse_gram) * m) * rms_albedo, math.inf)
        observable[columns] = free if c == 0 else observable[columns] & free
    scale = float(np.sqrt(np.mean(b ** 2)))
    residual = float(np.sqrt(np.mean((b - fitted) ** 2)) / scale) if scale > 0 else math.nan
    if environment_rotation is not None and not np.allclose(environment_rotation, np.eye(3)):
        # the scene saw env.with_rotation(R): c_world = T(R) c_map, so c_map = T(R^T) c_world
        rotation = np.asarray(environment_rotation, dtype=np.float64)
        coefficients = transform(coefficients, rotation.T)
        # a rotation mixes coefficients within a band only, orthogonally: each gets its band's RMS error
        bands = np.array([sh_lm(i)[0] for i in range(k)])
        for l in range(degree + 1):
            error[bands == l] = np.sqrt(np.mean(error[bands == l] ** 2, axis=0))
    return LightingEstimate(coefficients, observable, amplification, error, int(degree), int(m), residual,
                            scene_name)


def estimate_from_file(image_path, scene, *, degree: int = 2, subpixel: int = DEFAULT_SUBPIXEL) -> LightingEstimate:
    """:func:`estimate_lighting` of an HDR image file rendered with a scene's camera.

    Parameters
    ----------
    image_path : path to an EXR (RGB or RGBA; alpha = coverage) or Radiance HDR
    scene : a bundled scene name (``scenes/*.toml``) or a scene TOML path
    degree : int
    subpixel : int
        Sub-samples per pixel side of the G-buffer (default :data:`DEFAULT_SUBPIXEL`: the box-filtered
        pixels of a render); 1 models pixel-centre images (harness's own exact reference images).
    """
    from ..render.gbuffer import build_gbuffer
    from ..scene.build import build_assets
    from ..scene.spec import load_scene

    if isinstance(subpixel, bool) or not isinstance(subpixel, (int, np.integer)) or subpixel < 1:
        raise UserError(f"--subpixel must be an integer >= 1, got {subpixel!r}")
    spec = load_scene(scene)
    if spec.material.is_glossy:
        raise UserError(f"scene {spec.name} has the glossy material {spec.material.name}: the estimator "
                        "models a Lambertian object only")
    rgb, alpha = read_hdr_image(image_path)
    gbuffer = build_gbuffer(build_assets(spec), subpixel=subpixel)
    return estimate_lighting(rgb, gbuffer, degree=degree, alpha=alpha, scene_name=spec.name,
                             environment_rotation=spec.environment_rotation)


__all__ = ["LightingEstimate", "estimate_from_file", "estimate_lighting", "read_hdr_image"]


# --------------------------------------------------------------------------- example predictions

#: the deliberately perturbed copies :func:`example_predictions` writes beside each estimate
PERTURBATIONS = ("yaw37", "odd-band-flip", "channel-swap", "times-pi", "babylon-clamp")


def perturb(coefficients, name: str, env=None) -> np.ndarray | None:
    """A deliberately wrong copy of ``coefficients`` (K, 3), ours, of the lighting ``env``.

    ``yaw37``: the lighting turned 37 deg about +Y; ``odd-band-flip``: odd bands negated (d -> -d);
    ``channel-swap``: red and blue exchanged; ``times-pi``: multiplied by pi; ``babylon-clamp``: the
    change Babylon.js's 4096 texel clamp makes to the map's coefficients (its pipeline at 256^2
    faces, :func:`harness.scoring.diagnosis.simulate_pipeline`, minus the exact projection) added,
    None when the map never exceeds 4096.
    """
    from ..conventions import rotation_matrix
    from ..engines.base import transform

    c = np.asarray(coefficients, dtype=np.float64)
    if name == "yaw37":
        return transform(c, rotation_matrix([0.0, 1.0, 0.0], 37.0))
    if name == "odd-band-flip":
        return c * np.array([(-1.0) ** sh_lm(i)[0] for i in range(len(c))])[:, None]
    if name == "channel-swap":
        return c[:, ::-1].copy()
    if name == "times-pi":
        return c * math.pi
    if name == "babylon-clamp":
        from ..projection import project
        from .diagnosis import BABYLON_MAX_HDRI_VALUE, simulate_pipeline

        if env is None or float(np.max(env.bitmap)) <= BABYLON_MAX_HDRI_VALUE:
            return None
        degree = int(math.isqrt(len(c))) - 1
        return c + simulate_pipeline(env, "babylon", 256, degree) - project(env, degree).values
    raise ValueError(f"unknown perturbation {name!r}; choose one of {', '.join(PERTURBATIONS)}")


def example_predictions(output, envmaps=None, *, scene: str = "sphere", degree: int = 2, render: str = "reference",
                        spp: int = 256, subpixel: int = DEFAULT_SUBPIXEL) -> dict:
    """Estimates of bundled maps from renders of ``scene``, and their perturbed copies, as files.

    Writes ``output/estimate/<map>.json`` and ``output/<perturbation>/<map>.json`` (our coefficient
    JSON; the map's file stem, so ``shbench score`` matches them to ``envmaps/<map>.exr``) and
    ``output/manifest.json``: for each map the estimate's error against the exact projection, and
    for each copy the diagnosis (:func:`harness.scoring.diagnosis.diagnose_prediction`) against the
    truth and against the unperturbed estimate; under ``sets`` the same for each perturbation's whole
    set of maps (:func:`harness.scoring.diagnosis.diagnose_predictions`, one parameter for all).

    Parameters
    ----------
    output : path of the folder to write (created)
    envmaps : names of bundled maps (default: all of them)
    scene : a Lambertian scene (default the sphere)
    degree : int
    render : {"reference", "mitsuba"}
        ``reference``: the exact irradiance image (noise-free; the mean over the G-buffer's
        sub-samples); ``mitsuba``: a path-traced ground truth at ``spp`` (its variance propagated
        into the standard errors).
    subpixel : int
        Sub-samples per pixel side of the G-buffer (see :data:`DEFAULT_SUBPIXEL`).
    """
    from ..envmap import bundled_names, load_environment
    from ..io_utils import write_json_atomic
    from ..projection import project
    from ..render.gbuffer import build_gbuffer
    from ..scene.build import build_assets
    from ..scene.spec import load_scene
    from .diagnosis import diagnose_prediction, diagnose_predictions

    out = Path(output)
    spec = load_scene(scene)
    assets = build_assets(spec)
    gbuffer = build_gbuffer(assets, subpixel=subpixel)
    manifest = {"scene": spec.name, "degree": degree, "render": render, "subpixel": subpixel, "maps": {},
                "sets": {}}
    pooled = {p: {"copies": [], "truths": [], "estimates": [], "envs": []} for p in PERTURBATIONS}
    for name in envmaps or bundled_names():
        env = load_environment(name)
        lit = spec.light(env)
        truth = project(env, degree).values
        if render == "reference":
            from ..render.reference import reference_image

            image, alpha, variance = reference_image(gbuffer, lit).image, None, None
        elif render == "mitsuba":
            from ..render.groundtruth import GroundTruthSettings, render_ground_truth

            halves = render_ground_truth(assets, lit, GroundTruthSettings(spp=spp)).halves.astype(np.float64)
            image, alpha = halves[..., :3].mean(axis=0), halves[..., 3].mean(axis=0)
            variance = ((halves[0, ..., :3] - halves[1, ..., :3]) / 2) ** 2
        else:
            raise ValueError(f"render must be 'reference' or 'mitsuba', got {render!r}")
        estimate = estimate_lighting(image, gbuffer, degree=degree, alpha=alpha, variance=variance,
                                     scene_name=spec.name, environment_rotation=spec.environment_rotation)
        doc = estimate.to_json(envmap=name)
        write_json_atomic(out / "estimate" / f"{name}.json", doc)
        entry = {"estimate_rel_error": float(np.linalg.norm(estimate.coefficients - truth) / np.linalg.norm(truth)),
                 "copies": {}}
        for perturbation in PERTURBATIONS:
            copy = perturb(estimate.coefficients, perturbation, env)
            if copy is None:
                entry["copies"][perturbation] = None
                continue
            write_json_atomic(out / perturbation / f"{name}.json", {**doc, "coefficients": copy.tolist(),
                                                                    "perturbation": perturbation})
            entry["copies"][perturbation] = {
                "against_truth": _diagnosis_summary(diagnose_prediction(copy, truth, truth_env=env)),
                "against_estimate": _diagnosis_summary(diagnose_prediction(copy, estimate.coefficients,
                                                                           truth_env=env)),
            }
            for key, value in (("copies", copy), ("truths", truth), ("estimates", estimate.coefficients),
                               ("envs", env)):
                pooled[perturbation][key].append(value)
        manifest["maps"][name] = entry
    for perturbation, group in pooled.items():
        if group["copies"]:  # one diagnosis of the whole set, one parameter for all maps
            manifest["sets"][perturbation] = {
                "maps": len(group["copies"]),
                "against_truth": _diagnosis_summary(diagnose_predictions(group["copies"], group["truths"],
                                                                         truth_envs=group["envs"])),
                "against_estimate": _diagnosis_summary(diagnose_predictions(group["copies"], group["estimates"],
                                                                            truth_envs=group["envs"])),
            }
    write_json_atomic(out / "manifest.json", manifest)
    return manifest


def _diagnosis_summary(d) -> dict:
    params = {k: v for k, v in d.parameters.items() if k != "matrix"}
    return {"hypothesis": d.hypothesis, "partial": d.partial, "parameters": params, "given": d.given,
            "residual": d.residual, "improvement": d.improvement if math.isfinite(d.improvement) else None,
            "warning": d.warning()}
