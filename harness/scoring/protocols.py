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
    StyleLight's published evaluation (Wang et al. 2022, reused by
    DiffusionLight), as far as it is published: both maps resized to
    256 x 128 (a box filter: the block average where the sizes divide,
    :func:`resize_environment`); three spheres
    with Mitsuba's ``principled`` BSDF and base colour 0.8 (Blender's
    default: the published table names no other): "diffuse" (metallic 0,
    specular 0.5, roughness 0.364), "matte silver" (metallic 1, roughness
    0.3271) and "mirror" (metallic 1, roughness 0, so alpha = max(0.001,
    r^2) = 0.001 in Mitsuba's ``principled``, integrated as the lobe's albedo
    times the reflected radiance); the rendered images tone-mapped
    each on its own as StyleLight's ``TonemapHDR`` does: gamma first
    (x^(1/2.4)), then an exposure that maps the median of the positive
    gamma-corrected values to 0.5, then clipped to [0, 1]; metrics over the
    sphere's fully covered pixels (its mask) on the tone-mapped values, PSNR
    with peak 1. The camera and sphere are those of ``shbench`` (the
    published sphere framing is not released).

Differences to StyleLight's Cycles renders that remain (:data:`STYLELIGHT_DIFFERENCES`)
are listed in the report.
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
    """StyleLight's ``TonemapHDR``: x -> clip(alpha x^(1/gamma), 0, 1), alpha = target / median(x^(1/gamma) > 0)."""

    gamma: float = 2.4
    percentile: float = 50.0
    target: float = 0.5

    def apply(self, values) -> np.ndarray:
        """Tone-map one image's values (any shape, last axis RGB); its own exposure."""
        v = np.asarray(values, dtype=np.float64)
        powered = np.power(np.maximum(v, 0.0), 1.0 / self.gamma)
        positive = powered[powered > 0]
        level = np.percentile(positive if positive.size else powered, self.percentile)
        alpha = self.target / (level + 1e-10)
        return np.clip(alpha * powered, 0.0, 1.0)

    def describe(self) -> str:
        return (f"gamma {self.gamma:g} first (x^(1/{self.gamma:g}), negative values to 0), then an exposure "
                f"mapping the {self.percentile:g}th percentile of the positive values to {self.target:g}, "
                "then clipped to [0, 1]; each image its own exposure")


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
        The scene whose camera and analytic sphere are rendered (``sphere``).
    resolution : int
        Film side [pixels] (square).
    subpixel : int
        Sub-samples per pixel side; a pixel is their mean.
    envmap_size : (width, height) or None
        Both maps resized to this before rendering; None: used as given.
    tonemap : Tonemap or None
        Applied to each rendered sphere image before the metrics; None: linear HDR.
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
    differences: tuple = field(default_factory=tuple)

    @property
    def psnr_peak(self) -> float | None:
        """PSNR peak: 1 for tone-mapped values, None (the truth's own maximum) for linear HDR."""
        return 1.0 if self.tonemap is not None else None

    def sphere(self, name: str) -> Sphere:
        for s in self.spheres:
            if s.name == name:
                return s
        raise KeyError(name)

    def prepare(self, env):
        """The Environment as this protocol renders it (resized where it says so)."""
        if self.envmap_size is None:
            return env
        return resize_environment(env, *self.envmap_size)

    def display(self, pixels) -> np.ndarray:
        """Sphere pixel values as the metrics see them (tone-mapped, or unchanged)."""
        return np.asarray(pixels, np.float64) if self.tonemap is None else self.tonemap.apply(pixels)

    def describe(self) -> str:
        """The protocol in full, as the report states it."""
        lines = [f"Protocol `{self.name}`: {self.summary}",
                 f"- Scene: `scenes/{self.scene}.toml`'s analytic unit sphere and camera (origin (0, 0, 4), "
                 "target the origin, +Y up, 34° vertical field of view), "
                 f"{self.resolution} × {self.resolution} pixels, {self.subpixel} × {self.subpixel} sub-samples "
                 "per pixel (a pixel is their mean, which approximates Mitsuba's box filter).",
                 "- Lighting: " + ("used as given (any size), Mitsuba's envmap convention (bilinear, row j at "
                                   "θ = πj/(H−1))." if self.envmap_size is None else
                                   f"both maps resized to {self.envmap_size[0]} × {self.envmap_size[1]} (a box "
                                   "filter: the block average where the sizes divide, else the mean of the map's "
                                   "bilinear radiance over each new texel's spacing)."),
                 "- Spheres: " + "; ".join(f"`{s.name}` ({s.label}): {s.text()}" for s in self.spheres) + ".",
                 "- References: deterministic, noise-free (exact irradiance for a diffuse sphere, the glossy "
                 "quadrature of Mitsuba's own bsdf.eval for glossy lobes, the reflected lookup for a mirror), for "
                 "the true and the predicted lighting alike; an SH prediction is shaded as SH (irradiance through "
                 "Â_l for the diffuse sphere, the reconstructed radiance, negative lobes as they are, for the "
                 "others).",
                 "- Values compared: " + ("linear HDR radiance, no tone mapping." if self.tonemap is None else
                                          "tone-mapped: " + self.tonemap.describe() + "."),
                 "- Metrics over the sphere's fully covered pixels, RGB pooled: RMSE, relative RMSE, si-RMSE "
                 "(closed-form scale ⟨gt, est⟩/⟨est, est⟩), mean per-pixel RGB angle [degrees], PSNR "
                 + ("(peak 1)." if self.tonemap is not None else "(peak: the truth image's largest value, HDR)."),
                 "- Over the set: mean, median and a 95 % bootstrap interval of the mean (percentile, 9999 "
                 "resamples, fixed seed)."]
        if self.differences:
            lines.append("- Differences that remain: " + "; ".join(self.differences) + ".")
        return "\n".join(lines)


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


STYLELIGHT_DIFFERENCES = (
    "Cycles renders at 5 samples with a denoiser, we use noise-free references (their images carry noise and "
    "denoiser bias; ours carry the references' stated accuracy only)",
    "Mitsuba's principled BSDF is not Blender's Principled v2: Mitsuba's diffuse is Disney's with retro-"
    "reflection, its metallic Fresnel is Schlick's with F0 = base colour, its specular lobe uses separable "
    "Smith shadowing, and neither has Blender's multiple-scattering GGX compensation",
    "Cycles reads a latlong with rows at θ = π(j + ½)/H, Mitsuba at θ = πj/(H−1) (0.11–0.17 % less irradiance "
    "on held-out maps, DESIGN.md §8)",
    "the sphere's framing, resolution and mask of the published renders are not released: ours is the shbench "
    "camera at 64 × 64 and the fully covered pixels",
    "base colour 0.8 (Blender's default) is assumed for the two metallic spheres",
    "whether the published exposure is per image or shared between truth and prediction is not stated; we "
    "tone-map each image on its own, as TonemapHDR does when called per image",
)

register_protocol(Protocol(
    "shbench", "linear HDR, no tone mapping, noise-free references; diffuse, GGX and mirror spheres.",
    (Sphere("diffuse", "Lambertian, albedo 0.8", "diffuse"),
     Sphere("ggx", f"matte silver: roughness {STYLELIGHT_ROUGHNESS_SILVER}, α = roughness² = "
                   f"{SHBENCH_GLOSSY_ALPHA:g}", f"ggx:{SHBENCH_GLOSSY_ALPHA:g}"),
     Sphere("mirror", "ideal white mirror", "mirror")),
))

register_protocol(Protocol(
    "stylelight", "StyleLight's published evaluation (256 × 128 maps, principled spheres, gamma 2.4 and median "
                  "exposure, their metrics), with noise-free references instead of Cycles.",
    (Sphere("diffuse", "diffuse", bsdf=_principled(metallic=0.0, specular=0.5, roughness=0.364)),
     Sphere("ggx", "matte silver", bsdf=_principled(metallic=1.0, roughness=STYLELIGHT_ROUGHNESS_SILVER)),
     Sphere("mirror", "mirror", bsdf=_principled(metallic=1.0, roughness=0.0))),
    envmap_size=(256, 128), tonemap=Tonemap(), differences=STYLELIGHT_DIFFERENCES,
))

