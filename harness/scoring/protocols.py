"""Scoring protocols: which spheres, camera, lighting preparation, tone mapping and metrics.

A protocol is a frozen description (:class:`Protocol`) in a registry
(:data:`PROTOCOLS`, :func:`register_protocol`, :func:`get_protocol`); its
:meth:`Protocol.describe` text opens every score report, so a number is never
read without the rules that made it.

Bundled:

``shbench`` (default)
    Linear HDR, no tone mapping. Three spheres on the analytic unit sphere of
    ``scenes/sphere.toml`` (camera at (0, 0, 4) looking at the origin, +Y up,
    34 degree field of view) at 64 x 64 pixels, 2 x 2 sub-samples per pixel
    (the pixel value is their mean, Mitsuba's box filter): a Lambertian
    ``diffuse`` sphere of albedo 0.8, ``ggx:0.107`` (StyleLight's "matte
    silver", roughness 0.3271 with alpha = roughness^2: a white GGX
    conductor, Mitsuba ``roughconductor`` with F = 1) and ``mirror`` (a white
    smooth conductor). Lighting used as given (any size). Metrics over the
    fully covered pixels; PSNR's peak is the truth image's largest value.

``stylelight``
    StyleLight's evaluation code (Wang et al. 2022, github.com/Wanggcong/StyleLight,
    ``evaluation/``; reused by DiffusionLight), read line by line
    (:data:`STYLELIGHT_MATCHED`): both maps resized to 256 x 128 (a box
    filter, :func:`resize_environment`), then each map tone-mapped on its own
    by their ``TonemapHDR(gamma=2.4, percentile=50, max_mapping=0.5)`` called
    with ``clip=False`` (x^(1/2.4), times 0.5 / (the median of the map's
    positive values + 1e-10), no clipping), and the spheres rendered under the
    tone-mapped maps: Mitsuba's ``principled`` with their node values
    (diffuse: base colour 0.8, metallic 0, specular 0.5, roughness 0.364;
    matte silver: metallic 1, roughness 0.3271; mirror: metallic 1,
    roughness 0, so alpha = max(0.001, r^2) = 0.001, integrated as the lobe's
    albedo times the reflected radiance), seen from their camera's position
    (Blender (0, -16, 2), Mitsuba's frame (-16, 2, 0), looking at the sphere).
    The renders are compared as they are (no further tone mapping) by their
    ``fast_rmse.py`` metrics (:func:`harness.scoring.metrics.image_metrics_batch`
    with ``convention="stylelight"``). An SH prediction is first written as a
    256 x 128 map. What still differs from their Cycles renders is
    :data:`STYLELIGHT_DIFFERENCES`; both lists are in every report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import UserError
from ..materials import alpha_from_roughness

STYLELIGHT_ROUGHNESS_SILVER = 0.3271
SHBENCH_GLOSSY_ALPHA = round(float(alpha_from_roughness(STYLELIGHT_ROUGHNESS_SILVER)), 3)  # 0.107


@dataclass(frozen=True)
class Sphere:
    """One sphere of a protocol.

    Attributes
    ----------
    name : str
        Column value in the results (``diffuse``, ``ggx``, ``mirror``).
    label : str
        What the field calls it (``matte silver``).
    material : str or None
        A :func:`harness.materials.parse_material` text; None when ``bsdf`` is given.
    bsdf : dict or None
        A Mitsuba BSDF dict (``principled``) for materials outside the
        registry.
    """

    name: str
    label: str
    material: str | None = None
    bsdf: dict | None = None

    def mitsuba_bsdf(self) -> dict:
        if self.bsdf is not None:
            return _copy(self.bsdf)
        from ..materials import parse_material

        return parse_material(self.material).mitsuba_bsdf({"type": "rgb", "value": [0.8, 0.8, 0.8]})

    @property
    def kind(self) -> str:
        """``diffuse``, ``glossy`` or ``mirror``: which deterministic reference renders it."""
        from .references import NARROW_ALPHA, _number

        spec = self.mitsuba_bsdf()
        if spec["type"] == "diffuse":
            return "diffuse"
        if spec["type"] == "conductor":
            return "mirror"
        if spec["type"] == "principled" and max(0.001, float(_number(spec.get("roughness", 0.5))) ** 2) <= NARROW_ALPHA:
            return "mirror"  # Mitsuba's alpha = max(0.001, r^2): integrated as rho(wo) L(r), like a mirror
        return "glossy"

    def text(self) -> str:
        if self.bsdf is None:
            return self.material
        params = ", ".join(f"{k} {_value(v)}" for k, v in self.bsdf.items() if k != "type")
        return f"{self.bsdf['type']} ({params})"


def _copy(d):
    return {k: (_copy(v) if isinstance(v, dict) else v) for k, v in d.items()}


def _value(v):
    if isinstance(v, dict):
        return _value(v.get("value"))
    if isinstance(v, (list, tuple)):
        return "/".join(f"{x:g}" for x in v) if len(set(v)) > 1 else f"{v[0]:g}"
    return f"{v:g}" if isinstance(v, float) else str(v)


@dataclass(frozen=True)
class Tonemap:
    """StyleLight's ``TonemapHDR`` (``evaluation/util.py``), as ``evaluation/tonemap.py`` calls it.

    ``x -> alpha x^(1/gamma)`` with ``alpha = target / (P(x^(1/gamma) > 0) + 1e-10)``,
    ``P`` the ``percentile``-th percentile (numpy's linear interpolation) of
    the positive gamma-corrected values, every channel pooled; clipped to
    [0, 1] only when ``clip`` (their ``tonemap.py`` passes ``clip=False``).
    Negative values are set to 0 before the power (theirs gives NaN there,
    which their percentile leaves out as it leaves out 0: the same exposure).
    """

    gamma: float = 2.4
    percentile: float = 50.0
    target: float = 0.5
    clip: bool = False

    def exposure(self, values) -> float:
        """alpha of ``values``: ``target / (percentile of the positive gamma-corrected values + 1e-10)``."""
        powered = self._powered(values)
        positive = powered[powered > 0]
        level = np.percentile(positive if positive.size else powered, self.percentile)
        return float(self.target / (level + 1e-10))

    def apply(self, values) -> np.ndarray:
        """Tone-map one image's values (any shape, last axis RGB) with its own exposure."""
        powered = self._powered(values)
        positive = powered[powered > 0]
        level = np.percentile(positive if positive.size else powered, self.percentile)
        out = (self.target / (level + 1e-10)) * powered
        return np.clip(out, 0.0, 1.0) if self.clip else out

    def _powered(self, values) -> np.ndarray:
        return np.power(np.maximum(np.asarray(values, dtype=np.float64), 0.0), 1.0 / self.gamma)

    def describe(self) -> str:
        return (f"x^(1/{self.gamma:g}) first (negative values to 0), then times alpha = {self.target:g} / (P + 1e-10), "
                f"P the {self.percentile:g}th percentile of the positive values (all channels pooled), "
                + ("then clipped to [0, 1]" if self.clip else "not clipped"))


@dataclass(frozen=True)
class Camera:
    """A protocol's own view of the scene's sphere (pinhole, Mitsuba's world frame, ``fov`` along x)."""

    origin: tuple
    target: tuple = (0.0, 0.0, 0.0)
    up: tuple = (0.0, 1.0, 0.0)
    fov: float = 34.0


@dataclass(frozen=True)
class Protocol:
    """How a lighting estimate is scored.

    Attributes
    ----------
    name : str
    summary : str
        One line for listings.
    spheres : tuple of Sphere
    scene : str
        The scene whose analytic sphere (and, unless ``camera``, camera) is rendered (``sphere``).
    resolution : int
        Film side [pixels] (square).
    subpixel : int
        Sub-samples per pixel side; a pixel is their mean.
    envmap_size : (width, height) or None
        Both maps resized to this before rendering (and SH predictions written
        as maps of this size when ``tonemap``); None: used as given.
    tonemap : Tonemap or None
        Applied to each map (truth and prediction, each its own exposure)
        before the spheres are rendered under it; None: linear HDR.
    camera : Camera or None
        Replaces the scene's camera (the film stays ``resolution`` square).
    metric_convention : str
        ``shbench`` or ``stylelight``: the normalisation of
        :func:`harness.scoring.metrics.image_metrics_batch`.
    matched : tuple of str
        What was checked against the protocol's origin (stated in reports).
    differences : tuple of str
        What still differs from the protocol's origin (stated in reports).
    """

    name: str
    summary: str
    spheres: tuple
    scene: str = "sphere"
    resolution: int = 64
    subpixel: int = 2
    envmap_size: tuple | None = None
    tonemap: Tonemap | None = None
    camera: Camera | None = None
    metric_convention: str = "shbench"
    matched: tuple = field(default_factory=tuple)
    differences: tuple = field(default_factory=tuple)

    @property
    def sh_as_map(self) -> bool:
        """Whether an SH prediction is written as a map first (a tone map is not linear in the lighting)."""
        return self.tonemap is not None

    def sphere(self, name: str) -> Sphere:
        for s in self.spheres:
            if s.name == name:
                return s
        raise KeyError(name)

    def scene_spec(self, resolution: int | None = None):
        """The scene as this protocol renders it: its film size and, when given, its own camera."""
        from dataclasses import replace

        from ..scene import load_scene

        res = int(resolution or self.resolution)
        spec = load_scene(self.scene).with_resolution(res, res)
        if self.camera is not None:
            c = self.camera
            spec = replace(spec, camera=replace(spec.camera, origin=tuple(map(float, c.origin)),
                                                target=tuple(map(float, c.target)), up=tuple(map(float, c.up)),
                                                fov=float(c.fov), fov_axis="x"))
        return spec

    def prepare(self, env):
        """The Environment in linear radiance as this protocol sees it (resized where it says so)."""
        if self.envmap_size is None:
            return env
        return resize_environment(env, *self.envmap_size)

    def lighting(self, env):
        """The Environment the spheres are rendered under: :meth:`prepare`, then the tone map of the map."""
        from ..envmap.environment import Environment

        env = self.prepare(env)
        if self.tonemap is None:
            return env
        bitmap = self.tonemap.apply(env.bitmap).astype(np.float32)  # TonemapHDR returns float32 too
        return Environment(bitmap, env.to_world, env.name, f"{env.source} (tone-mapped: {self.name})")

    def sh_lighting(self, coefficients):
        """An SH prediction as the map this protocol renders (:func:`sh_environment`, then :meth:`lighting`)."""
        width, height = self.envmap_size or (256, 128)
        return self.lighting(sh_environment(coefficients, width, height))

    def describe(self) -> str:
        """The protocol in full, as the report states it."""
        cam = self.scene_spec().camera
        view = (f"camera at ({', '.join(f'{x:g}' for x in cam.origin)}) looking at "
                f"({', '.join(f'{x:g}' for x in cam.target)}), up ({', '.join(f'{x:g}' for x in cam.up)}), "
                f"{cam.fov:g}° field of view")
        lines = [f"Protocol `{self.name}`: {self.summary}",
                 f"- Scene: `scenes/{self.scene}.toml`'s analytic unit sphere, {view}, "
                 f"{self.resolution} × {self.resolution} pixels, {self.subpixel} × {self.subpixel} sub-samples "
                 "per pixel (a pixel is their mean, which approximates Mitsuba's box filter).",
                 "- Lighting: " + ("used as given (any size), Mitsuba's envmap convention (bilinear, row j at "
                                   "θ = πj/(H−1))." if self.envmap_size is None else
                                   f"both maps resized to {self.envmap_size[0]} × {self.envmap_size[1]} (a box "
                                   "filter: the block average where the sizes divide, else the mean of the map's "
                                   "bilinear radiance over each new texel's spacing), Mitsuba's envmap convention "
                                   "(bilinear, row j at θ = πj/(H−1))."),
                 "- Tone mapping: " + ("none, linear HDR radiance." if self.tonemap is None else
                                       "of each map on its own (truth and prediction, each its own exposure) before "
                                       "the spheres are rendered under it: " + self.tonemap.describe() + "; the "
                                       "renders are compared as they are."),
                 "- Spheres: " + "; ".join(f"`{s.name}` ({s.label}): {s.text()}" for s in self.spheres) + ".",
                 "- References: deterministic, noise-free (exact irradiance for a diffuse sphere, the glossy "
                 "quadrature of Mitsuba's own bsdf.eval for glossy lobes, the reflected lookup for a mirror), for "
                 "the true and the predicted lighting alike; " +
                 ("an SH prediction is written as a map of the protocol's size (its radiance at the texel "
                  "directions) and then treated as a map." if self.sh_as_map else
                  "an SH prediction is shaded as SH (irradiance through Â_l for the diffuse sphere, the "
                  "reconstructed radiance, negative lobes as they are, for the others)."),
                 "- Metrics over the sphere's fully covered pixels: " + _metric_text(self.metric_convention),
                 "- Over the set: mean, median and a 95 % bootstrap interval of the mean (percentile, 9999 "
                 "resamples, fixed seed)."]
        if self.matched:
            lines.append("- Matched to the origin's code:")
            lines.extend(f"  - {item}." for item in self.matched)
        if self.differences:
            lines.append("- Differences that remain:")
            lines.extend(f"  - {item}." for item in self.differences)
        return "\n".join(lines)


def _metric_text(convention: str) -> str:
    if convention == "stylelight":
        return ("StyleLight's `fast_rmse.py` definitions: RMSE = sqrt(Σ over pixels and RGB of (est − gt)² / N "
                "pixels) (√3 × the per-value RMSE), si-RMSE the same after the closed-form scale ⟨gt, est⟩/⟨est, "
                "est⟩ on the estimate, angular error the mean over all N pixels of the RGB angle capped at 90° "
                "[degrees] (a pixel with a zero vector counts 0°); relative RMSE (RMSE / the truth's RMS in the "
                "same normalisation) and PSNR (per-value MSE, peak the truth render's largest value) are ours, "
                "not in their evaluation.")
    return ("RGB pooled: RMSE, relative RMSE, si-RMSE (closed-form scale ⟨gt, est⟩/⟨est, est⟩), mean per-pixel "
            "RGB angle [degrees], PSNR (peak: the truth image's largest value, HDR).")


def sh_environment(coefficients, width: int, height: int):
    """SH radiance coefficients ((L+1)^2, 3), world frame, as a ``width`` x ``height`` map (Mitsuba's texels).

    Each texel holds the reconstructed radiance at its direction (negative
    values kept; a tone map sets them to 0).
    """
    from ..conventions import column_u, degree_of, row_v, uv_to_direction
    from ..envmap.environment import Environment
    from ..sh.basis import sh_basis

    c = np.asarray(coefficients, np.float64)
    u, v = np.meshgrid(column_u(int(width)), row_v(int(height)), indexing="xy")
    directions = uv_to_direction(u.ravel(), v.ravel())
    bitmap = (sh_basis(directions, degree_of(c.shape[0])) @ c).reshape(int(height), int(width), 3)
    return Environment(bitmap.astype(np.float32), np.eye(3), "sh", f"SH degree {degree_of(c.shape[0])}")


PROTOCOLS: dict[str, Protocol] = {}


def register_protocol(protocol: Protocol) -> None:
    """Add ``protocol`` to the registry under its name (replacing one of the same name)."""
    if not isinstance(protocol, Protocol):
        raise TypeError(f"protocol must be a Protocol, got {type(protocol).__name__}")
    PROTOCOLS[protocol.name] = protocol


def get_protocol(name: str) -> Protocol:
    """The registered protocol ``name``; an unknown name is a one-line :class:`UserError`."""
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise UserError(f"unknown --protocol {name!r}; choose one of {', '.join(PROTOCOLS)}") from None


def resize_environment(env, width: int, height: int):
    """``env`` at ``width`` x ``height`` texels: a box filter of the map's radiance at the new texel spacing.

    Where the sides divide, the block average of the texels (``cv2.INTER_AREA``'s
    result); else the mean of k x k samples of the bilinear radiance function
    spread over each new texel's spacing (k = the ceiling of the size ratio,
    rows clipped at the poles), Mitsuba's texel positions on both sides.
    """
    from ..conventions import column_u, row_v, uv_to_direction
    from ..envmap.environment import Environment

    if (env.width, env.height) == (width, height):
        return env
    if env.width % width == 0 and env.height % height == 0:
        fx, fy = env.width // width, env.height // height
        bitmap = env.bitmap.astype(np.float64).reshape(height, fy, width, fx, 3).mean(axis=(1, 3))
    else:
        k = max(1, math.ceil(max(env.width / width, env.height / height)))
        offsets = (np.arange(k) + 0.5) / k - 0.5
        bitmap = np.zeros((height, width, 3))
        rotation = np.asarray(env.to_world, np.float64)
        for a in offsets:
            for b in offsets:
                u, v = np.meshgrid(column_u(width) + a / width, np.clip(row_v(height) + b / max(1, height - 1), 0, 1),
                                   indexing="xy")
                local = uv_to_direction(np.mod(u.ravel(), 1.0), v.ravel())
                bitmap += env.eval(local @ rotation.T).reshape(height, width, 3)
        bitmap /= k * k
    return Environment(np.ascontiguousarray(bitmap, dtype=np.float32), env.to_world, env.name, env.source)


def _principled(**params) -> dict:
    return {"type": "principled", "base_color": {"type": "rgb", "value": [0.8, 0.8, 0.8]}, **params}


STYLELIGHT_CODE = "github.com/Wanggcong/StyleLight at 9dcd569, evaluation/"
"""Where :data:`STYLELIGHT_MATCHED` and :data:`STYLELIGHT_DIFFERENCES` were read (the last commit, 2023)."""

STYLELIGHT_BLENDER_CAMERA = (0.0, -16.0, 2.0)  # evaluation/diffuse.py, matte_silver.py, mirror.py: camera_add
STYLELIGHT_CAMERA = Camera(origin=(STYLELIGHT_BLENDER_CAMERA[1], STYLELIGHT_BLENDER_CAMERA[2],
                                   STYLELIGHT_BLENDER_CAMERA[0]),  # n_mitsuba = (n_b.y, n_b.z, n_b.x)
                           fov=8.416)  # the sphere fills the film as in shbench (silhouette 0.845 of its half side)

STYLELIGHT_MATCHED = (
    f"read in {STYLELIGHT_CODE}",
    "tone mapping: tonemap.py builds TonemapHDR(gamma=2.4, percentile=50, max_mapping=0.5) (line 24) and calls "
    "it on each map, truth and prediction each its own exposure, with clip=False (line 34) before Blender renders "
    "under it; TonemapHDR (util.py lines 31–64) takes x^(1/2.4) first, then alpha = 0.5 / (np.percentile of the "
    "values > 0, all channels pooled, 50 + 1e-10), float32: the same here",
    "the spheres' node values: diffuse.py principled base colour 0.8, metallic 0, specular 0.5, roughness 0.364; "
    "matte_silver.py principled base colour 0.8, metallic 1, specular 0, roughness 0.3271 (its Glossy, Fresnel "
    "and Mix nodes are built but the Mix output is never linked: the principled BSDF alone is rendered); "
    "mirror.py base colour 0.8, metallic 1, specular 0.2, roughness 0. Blender's principled ignores specular at "
    "metallic 1 (F0 = base colour); Mitsuba's does too for specular > 0 (0.2 and 0.5 give the same bsdf.eval) "
    "but returns 0 at specular 0 exactly, so the matte silver keeps Mitsuba's default 0.5 for their 0",
    "the view: the camera at Blender (0, −16, 2), Track To the sphere at the origin with up +Z (the same three "
    "files; utils/utils.py add_track_to_constraint), here (−16, 2, 0) in Mitsuba's frame (n_m = (n_b.y, n_b.z, "
    "n_b.x), DESIGN.md §8) with +Y up, so the spheres show the same side of the map",
    "metrics (fast_rmse.py, the script test_rmse.sh runs): rmse (lines 17–36) = sqrt(Σ over masked pixels and "
    "RGB of squared differences / the number of masked pixels); si_rmse (lines 39–79) = sqrt((4ac − b²)/(4a) / "
    "pixels), a = Σ est², b = −2 Σ est·gt, c = Σ gt²: the RMSE after the least-squares scale on the estimate; "
    "angular (lines 84–97) = degrees of the mean over masked pixels of arccos(clip(cos, 0, 1)), a zero vector's "
    "NaN set to 0 and still counted; the set's value the plain mean (lines 157–169)",
)

STYLELIGHT_DIFFERENCES = (
    "renderer: Cycles of Blender 3.0.1 (render_D/S/M.sh) at 5 samples and 50 % of 1920 × 1080 (their "
    "`-- 50 5` arguments) with its denoiser on (utils/utils.py set_cycles_renderer use_denoising=True, "
    "the default denoiser), no adaptive sampling; ours noise-free references (their images carry noise and "
    "denoiser bias, ours the references' stated accuracy)",
    "BSDF: Blender 3.0's Principled BSDF (v1, GGX: the node's default distribution, the scripts set none) is not "
    "Mitsuba's principled: the diffuse lobes' retro-reflection terms, the metallic Fresnel and the microfacet "
    "shadowing differ in detail, and roughness 0 is a delta in Cycles but α = 0.001 in Mitsuba",
    "envmap reading: Cycles puts row j at θ = π(j + ½)/H, Mitsuba at θ = πj/(H−1) (0.11–0.17 % less "
    "irradiance read by Cycles on held-out maps, DESIGN.md §8)",
    "geometry: their sphere is a mesh (utils/mesh.py create_smooth_sphere: Blender's default UV sphere, radius 1, "
    "one level of Catmull–Clark subdivision, smooth shading), ours Mitsuba's analytic unit sphere",
    "camera: theirs an 85 mm lens on a 36 mm sensor (horizontal fit) with depth of field at f/0.5 focused on the "
    "sphere (utils/camera.py set_camera_params), the sphere about 282 pixels across in 960 × 540, Cycles' "
    "default Blackman–Harris pixel filter; ours a pinhole seeing the same perspective, a square crop of "
    "64 × 64 pixels (the sphere about 54 across), a box filter of 2 × 2 sub-samples",
    "mask: theirs every pixel with alpha > 0 in the prediction's render (film_transparent: edge pixels included, "
    "their values scaled by their coverage), ours the fully covered pixels only",
    "resizing: the evaluation scripts take every map at the size it comes in (a comment in tonemap.py line 39 "
    "records 128 × 256 maps); the released data preparation (data_prepare_laval.py) resizes the dataset's maps "
    "with skylibs' EnvironmentMap.resize, which is scipy.ndimage.zoom(order=1) (bilinear point samples, no "
    "prefilter), to 256 × 512 in the released version; we resize both maps to 256 × 128 with a box filter",
    "the true renders: fast_rmse.py reads them from data/ground_truth_ours_neg0.6_60degree_HR/test_tone_<sphere>/, "
    "whose making is not in the repository (presumably the same scripts on the tone-mapped true maps; what "
    "'neg0.6_60degree' did to the maps is not stated); we render the truth as we render the prediction",
    "negative texels: np.power gives NaN there in their TonemapHDR and the NaN reaches Blender; we set them to 0 "
    "(the exposure is the same: their percentile leaves out NaN as it leaves out 0)",
    "edge cases of the metrics: an all-zero estimate has si-RMSE NaN in theirs (0/0), here the scale is 1 "
    "(si-RMSE = RMSE); the angle here is atan2-based (accurate at small angles) and capped at 90°, their "
    "arccos(clip(cos, 0, 1)) to rounding",
    "SH predictions: their pipeline takes maps only; an SH prediction is written here as a 256 × 128 map "
    "(its radiance at Mitsuba's texel directions) and then scored as a map",
)

register_protocol(Protocol(
    "shbench", "linear HDR, no tone mapping, noise-free references; diffuse, GGX and mirror spheres.",
    (Sphere("diffuse", "Lambertian, albedo 0.8", "diffuse"),
     Sphere("ggx", f"matte silver: roughness {STYLELIGHT_ROUGHNESS_SILVER}, α = roughness² = "
                   f"{SHBENCH_GLOSSY_ALPHA:g}", f"ggx:{SHBENCH_GLOSSY_ALPHA:g}"),
     Sphere("mirror", "ideal white mirror", "mirror")),
))

register_protocol(Protocol(
    "stylelight", "StyleLight's evaluation code (maps tone-mapped by their TonemapHDR, then principled spheres "
                  "rendered under them from their camera's side, their fast_rmse.py metrics), with noise-free "
                  "references instead of Cycles.",
    (Sphere("diffuse", "diffuse", bsdf=_principled(metallic=0.0, specular=0.5, roughness=0.364)),
     Sphere("ggx", "matte silver", bsdf=_principled(metallic=1.0, roughness=STYLELIGHT_ROUGHNESS_SILVER)),
     Sphere("mirror", "mirror", bsdf=_principled(metallic=1.0, specular=0.2, roughness=0.0))),
    envmap_size=(256, 128), tonemap=Tonemap(), camera=STYLELIGHT_CAMERA, metric_convention="stylelight",
    matched=STYLELIGHT_MATCHED, differences=STYLELIGHT_DIFFERENCES,
))
