"""Sweep definitions: a TOML file (or keyword arguments) validated into a dataclass.

Example (``configs/default-sweep.toml``)::

    name = "default"
    envmaps = ["city", "courtyard", "forest", "studio", "sunset"]
    scenes = ["sphere", "torus"]
    degrees = [0, 1, 2, 3, 4, 5, 6, 7, 8]
    seeds = 8                      # MC repeats: seeds 0..7 (or a list)

    [quadrature]
    enabled = true
    windows = ["none", "hann", "lanczos", "laplacian", "auto"]

    [mc]
    samplers = ["uniform", "stratified", "sobol", "importance"]
    samples = [100, 1000, 10000, 100000]
    windows = ["none"]
    scene_seeds = { suzanne = 2 } # fewer MC seeds for some scenes: the first 2 of seeds

    [ground_truth]
    spp = 256
    sampler = "multijitter"
    max_depth = 2
    resolution = 64
    seed = 0
    subpixel = 2                   # G-buffer rays per pixel side: the SH image averages the
                                   # pixel footprint like the GT's box filter

    [prt]                          # precomputed radiance transfer: the "transport" axis
    scenes = ["torus-knot"]        # scenes shaded by shadowed / interreflected PRT as well
    envmaps = ["city", "studio"]   # default: every envmap of the sweep
    transports = ["shadowed", "interreflected"]
    methods = ["quadrature"]       # coefficient sources shaded with PRT too (add "mc" for MC points)
    windows = ["none"]             # ... and their windows
    rays = 256                     # paths per G-buffer sample (even: two independent halves)
    degrees = [0, 1, 2, 4, 8]      # degrees of the PRT points (default: all degrees); the transfers
                                   # are estimated to max(prt.degrees): their cost grows as (L+1)^2
    bounces = -1                   # interreflection bounces; -1 = unlimited (GT max_depth = -1)
    seed = 0

    [rotations]                    # the rotating environment (harness/sweep/rotations.py)
    angles = [0, 30, 60, 90]       # degrees about axis; empty or absent: no rotation study
    axis = [0.0, 1.0, 0.0]
    scenes = ["pokeball"]
    envmaps = ["sunset"]
    degrees = [2, 8]               # default: [max(degrees)]

    [materials]                    # the material axis: glossy materials, judged like the diffuse points
    names = ["ggx:0.1", "ggx:0.3"] # harness.materials strings, on every scene of materials.scenes
    scenes = ["sphere"]
    scene_names = { pokeball = ["plastic:0.2"] }   # more (scene, material) pairs
    envmaps = []                   # default: every envmap
    methods = ["zonal", "zonal-frostbite", "zonal-filament", "split-sum", "sh-exact-brdf"]
    degrees = [0, 2, 4, 8, 16]     # default: all degrees (must be among them)
    resolution = 64                # image side of the material groups (default: ground_truth.resolution)

    [report]
    image_degrees = [0, 1, 2, 4, 8]
    perceptual = "quadrature"      # which points get SSIM/FLIP
    images = "shown"               # point images: those the report shows, or "all" quadrature windows / samplers

Transport axis. Every point has a ``transport``: ``unshadowed`` (classic SH
irradiance, judged against the GT of ``ground_truth.max_depth``), and, in the
(scene, envmap) groups of ``[prt]`` for the coefficient sources of
``prt.methods`` x ``prt.windows``, ``shadowed`` (judged against the GT of
``max_depth = 2``) and ``interreflected`` (``max_depth = bounces + 2``, or -1
for unlimited bounces). A PRT scene that is not in ``scenes`` is swept with
the PRT envmaps and sources only (every transport, unshadowed included, so the
comparison is complete). The transfer vectors depend on the scene alone: one
estimate (cached on disk) serves every envmap. PRT points, and the points of
a PRT-only scene, get SSIM/FLIP only with ``report.perceptual = "all"`` (FLIP
is the costliest metric of a point; docs/performance.md has its cost).

Material axis. The points above are Lambertian (``material = "diffuse"``).
``[materials]`` adds (scene, envmap, material) groups: each glossy material of
:mod:`harness.materials` on its scenes, with the exact projection's coefficients
at ``materials.degrees``, shaded by each of ``materials.methods``
(the ``glossy_method`` column; :mod:`harness.sweep.glossy`): ``zonal``,
``zonal-frostbite``, ``zonal-filament`` (SH radiance times the GGX lobe's zonal
coefficients at the reflection vector or a dominant direction, times the DFG
albedo), ``split-sum`` (the engines' prefiltered map: one point per group, no
degree) and ``sh-exact-brdf`` (the SH lighting integrated against the exact
BRDF: the truncation error alone). The single-lobe methods apply to ``ggx``;
``plastic`` (a coat over a diffuse base) and ``mirror`` (where zonal is the SH
reconstruction at the reflection vector, sh-exact-brdf's own, and split-sum the
reference's own lookup) get ``sh-exact-brdf``. A mirror's reflected image varies
within a pixel as fast as the map: its groups trace at least
:data:`MIRROR_SUBPIXEL` x :data:`MIRROR_SUBPIXEL` sub-samples a pixel, so the
sub-sample mean is the box-filtered pixel Mitsuba renders.
Convex scenes are judged against the deterministic glossy reference
(:mod:`harness.render.glossy_reference`), z-tested against Mitsuba; others
against the progressive Mitsuba GT of that material.

Every key is checked: an unknown key, a wrong type or an out-of-range value is
a :class:`UserError` naming the key and the file (and the line for TOML syntax).
"""

from __future__ import annotations

import hashlib
import json
import warnings
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

from ..data import data_dir
from ..errors import UserError
from ..projection import MAX_SAMPLES, SAMPLERS
from ..sh.basis import MAX_DEGREE

CONFIGS_DIR = data_dir("configs")
DEFAULT_CONFIG = CONFIGS_DIR / "default-sweep.toml"
GT_SAMPLERS = ("multijitter", "stratified", "ldsampler", "orthogonal", "independent")
PERCEPTUAL = ("none", "quadrature", "first-seed", "all")
IMAGES = ("shown", "all")
MAX_SEED_COUNT = 100_000  # `seeds = N`: a count above this is a typo, not a sweep
TRANSPORTS = ("unshadowed", "shadowed", "interreflected")
GLOSSY_METHODS = ("zonal", "zonal-frostbite", "zonal-filament", "split-sum", "sh-exact-brdf")
MATERIAL_GENERIC_METHODS = ("sh-exact-brdf",)  # methods that shade any material, not only one GGX lobe
# a mirror group's G-buffer sub-samples per pixel side: enough that their mean is the pixel Mitsuba renders
# (the z-tests that chose it are on docs/performance.md)
MIRROR_SUBPIXEL = 16
PRT_TRANSPORTS = TRANSPORTS[1:]


@dataclass(frozen=True)
class GroundTruthConfig:
    """Path-tracer settings shared by every group of a sweep.

    ``spp`` is the first render; for groups without an exact reference the
    GT is refined (progressive ground truth, :func:`harness.sweep.refine.refine_ground_truths`)
    until its noise floor is at most 1/3 of the smallest quadrature error it
    judges, or ``target_noise`` (a relative RMS floor; 0 = only the 1/3 rule)
    if that is lower, up to ``max_spp`` (0 = ``spp``: no refinement).
    ``reference``: ``auto`` judges the unshadowed points of convex scenes
    against the exact reference (the Mitsuba GT still rendered, as its
    validation); ``mitsuba`` always against the Mitsuba GT.
    """

    spp: int = 256
    sampler: str = "multijitter"
    max_depth: int = 2
    resolution: int = 64
    seed: int = 0
    variant: str = "auto"
    subpixel: int = 2
    target_noise: float = 0.0
    max_spp: int = 0
    reference: str = "auto"


REFERENCES = ("auto", "mitsuba")


@dataclass(frozen=True)
class SweepConfig:
    """envmaps x scenes x degrees x methods x samples x seeds x windows.

    Attributes
    ----------
    envmaps, scenes : names or paths
    degrees : SH degrees evaluated; projection runs once at max(degrees).
    quadrature : include the exact quadrature method.
    samplers : MC samplers (empty: no MC).
    samples : MC sample counts, nested in one pass per (sampler, seed).
    seeds : MC seeds (repeats).
    windows : SH windowing applied before shading ("none" = plain truncation).
    ground_truth : GroundTruthConfig
    image_degrees : degrees for which the report stores GT | SH | error images.
    images : {"shown", "all"}
        Which points at ``image_degrees`` get their EXR, PNG and error PNG in
        ``images/``: "shown", those the report shows (unwindowed quadrature, the
        first MC sampler's first seed, the PRT comparison); "all", also every
        quadrature window and the first seed of every MC sampler ("all" adds
        about 2100 files to the default sweep). EXRs are kept for the ground
        truths and the quadrature points only (:func:`harness.sweep.images.linear_copy`).
    perceptual : {"none", "quadrature", "first-seed", "all"}
        Which points get SSIM and FLIP: none; unwindowed quadrature points;
        those and MC points of the first seed; every point. They cost more
        than the rest of a point together (docs/performance.md). PRT comparison
        points get them only with "all".
    mc_windows : windows applied to MC coefficients (``windows`` is for quadrature).
    mc_degrees : degrees at which MC points are evaluated (``mc.degrees``; default: all
        ``degrees``; must be among them). Fewer MC degrees keep a 0-16 quadrature curve affordable.
    prt_scenes : scenes that are also shaded with PRT (the transport axis).
    prt_envmaps : envmaps of the PRT groups (empty: all ``envmaps``).
    prt_transports : subset of {"shadowed", "interreflected"}.
    prt_methods : coefficient sources shaded with PRT: subset of {"quadrature", "mc"}.
    prt_windows : windows of those sources shaded with PRT.
    prt_rays : paths per G-buffer sample of the transfer estimate (even).
    prt_degrees : degrees of the shadowed/interreflected points (``prt.degrees``; empty: all
        ``degrees``); the transfers are estimated to their maximum.
    prt_bounces : interreflection bounces (>= 1, or -1 = unlimited).
    prt_seed : seed of the transfer estimate.
    representations : lighting representations (:mod:`harness.representations` registry names)
        shaded on every (scene, envmap) group of ``scenes`` as well (method ``representation``).
    representation_scenes : the scenes (of ``scenes``) the representations are shaded on; empty: all.
    material_names : glossy materials (:func:`harness.materials.parse_material` strings, canonical
        after validation) shaded on every scene of ``material_scenes``; empty: no material axis.
    material_scenes : scenes of the material axis (need not be among ``scenes``).
    material_scene_names : ((scene, (material, ...)), ...): further (scene, material) pairs.
    material_envmaps : envmaps of the material groups (empty: all ``envmaps``).
    glossy_methods : the shading methods of the material points (see above).
    material_degrees : degrees of the material points (empty: all ``degrees``).
    material_resolution : image side of the material groups (0: ``ground_truth.resolution``).
    sanitize : set NaN/Inf/large negative envmap texels to 0 instead of refusing the map
        (small negative ones, lossy EXR compression noise, are always zeroed).
    """

    name: str = "sweep"
    envmaps: tuple[str, ...] = ("city", "courtyard", "forest", "studio", "sunset")
    scenes: tuple[str, ...] = ("sphere", "torus")
    degrees: tuple[int, ...] = tuple(range(9))
    quadrature: bool = True
    samplers: tuple[str, ...] = SAMPLERS
    samples: tuple[int, ...] = (100, 1000, 10_000, 100_000)
    seeds: tuple[int, ...] = tuple(range(8))
    windows: tuple[str, ...] = ("none",)
    ground_truth: GroundTruthConfig = field(default_factory=GroundTruthConfig)
    image_degrees: tuple[int, ...] = (0, 1, 2, 4, 8)
    perceptual: str = "quadrature"
    images: str = "shown"
    mc_windows: tuple[str, ...] = ("none",)
    mc_degrees: tuple[int, ...] = ()
    prt_scenes: tuple[str, ...] = ()
    prt_envmaps: tuple[str, ...] = ()
    prt_transports: tuple[str, ...] = PRT_TRANSPORTS
    prt_methods: tuple[str, ...] = ("quadrature",)
    prt_windows: tuple[str, ...] = ("none",)
    prt_rays: int = 256
    prt_degrees: tuple[int, ...] = ()
    prt_bounces: int = -1
    prt_seed: int = 0
    sanitize: bool = False
    mc_scene_seeds: tuple = ()  # ((scene, count), ...): [mc] scene_seeds, fewer MC seeds for some scenes
    rotation_angles: tuple[float, ...] = ()  # [rotations]: see harness.sweep.rotations
    rotation_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    rotation_scenes: tuple[str, ...] = ()
    rotation_envmaps: tuple[str, ...] = ()
    rotation_degrees: tuple[int, ...] = ()
    representations: tuple[str, ...] = ()
    representation_scenes: tuple[str, ...] = ()  # scenes of the representations axis (empty: every scene)
    material_names: tuple[str, ...] = ()
    material_scenes: tuple[str, ...] = ()
    material_scene_names: tuple = ()
    material_envmaps: tuple[str, ...] = ()
    glossy_methods: tuple[str, ...] = GLOSSY_METHODS
    material_degrees: tuple[int, ...] = ()
    material_resolution: int = 0

    def __post_init__(self):
        validate(self)

    def seeds_of(self, scene: str) -> tuple[int, ...]:
        """The MC seeds ``scene`` is swept with: the first ``[mc] scene_seeds[scene]`` of ``seeds``, else all."""
        count = dict(self.mc_scene_seeds).get(scene)
        return self.seeds if count is None else self.seeds[:count]

    @property
    def max_degree(self) -> int:
        return max(self.degrees)

    @property
    def prt_max_degree(self) -> int:
        """Degree the PRT transfers are estimated to."""
        return max(self.prt_degrees or self.degrees)

    def degrees_of(self, method: str, transport: str) -> tuple[int, ...]:
        """Degrees at which a unit of ``method`` shaded with ``transport`` yields points."""
        degrees = self.mc_degrees if method == "mc" else self.degrees
        if transport != "unshadowed" and self.prt_degrees:
            degrees = tuple(d for d in degrees if d in self.prt_degrees)
        return degrees

    @property
    def all_scenes(self) -> tuple[str, ...]:
        """``scenes`` followed by the PRT scenes, then the material scenes, not among them."""
        extra = self.prt_scenes + tuple(scene for scene, _ in self.material_pairs)
        return self.scenes + tuple(dict.fromkeys(s for s in extra if s not in self.scenes))

    @property
    def material_pairs(self) -> tuple[tuple[str, str], ...]:
        """Every (scene, material) of the material axis, in plan order (scenes, then their materials)."""
        pairs = [(scene, name) for scene in self.material_scenes for name in self.material_names]
        pairs += [(scene, name) for scene, names in self.material_scene_names for name in names]
        return tuple(dict.fromkeys(pairs))

    @property
    def materials(self) -> tuple[str, ...]:
        """``diffuse`` and every glossy material of the sweep, in the order of results.csv."""
        return ("diffuse",) + tuple(dict.fromkeys(name for _, name in self.material_pairs))

    def glossy_methods_of(self, material: str) -> tuple[str, ...]:
        """The methods of ``glossy_methods`` that shade ``material`` (single-lobe ones: ggx and mirror)."""
        from ..materials import parse_material

        kind = parse_material(material).kind
        if kind == "ggx":
            return self.glossy_methods
        if kind == "mirror":  # alpha = 0: zonal is the SH reconstruction at r (sh-exact-brdf's own), split-sum the
            return tuple(m for m in self.glossy_methods if m in MATERIAL_GENERIC_METHODS)  # reference's lookup
        return tuple(m for m in self.glossy_methods if m in MATERIAL_GENERIC_METHODS)

    @property
    def glossy_degrees(self) -> tuple[int, ...]:
        return self.material_degrees or self.degrees

    def subpixel_of(self, material: str) -> int:
        """G-buffer sub-samples per pixel side of a group of ``material``."""
        from ..materials import parse_material

        mirror = material != "diffuse" and parse_material(material).kind == "mirror"
        return max(self.ground_truth.subpixel, MIRROR_SUBPIXEL) if mirror else self.ground_truth.subpixel

    def resolution_of(self, material: str) -> int:
        """Image side of a group of ``material`` (``diffuse``: ``ground_truth.resolution``)."""
        if material == "diffuse" or not self.material_resolution:
            return self.ground_truth.resolution
        return self.material_resolution

    def envmaps_of(self, scene: str) -> tuple[str, ...]:
        """The envmaps ``scene`` is swept with."""
        return self.envmaps if scene in self.scenes else (self.prt_envmaps or self.envmaps)

    def is_prt_group(self, scene: str, envmap: str) -> bool:
        return scene in self.prt_scenes and envmap in (self.prt_envmaps or self.envmaps)

    def transports_of(self, scene: str, envmap: str, method: str | None = None,
                      window: str | None = None) -> tuple[str, ...]:
        """Transports of a group (every one any of its units uses), or of one (method, window) source of it.

        ``()`` for a source a PRT-only scene does not sweep.
        """
        prt = self.is_prt_group(scene, envmap) and (method is None or (
            method in self.prt_methods and window in self.prt_windows))
        if prt:
            return ("unshadowed",) + self.prt_transports
        return ("unshadowed",) if scene in self.scenes else ()

    def gt_max_depth(self, transport: str) -> int:
        """``max_depth`` of the ground truth a point of ``transport`` is judged against."""
        if transport == "unshadowed":
            return self.ground_truth.max_depth
        if transport == "shadowed":
            return 2
        from ..render.prt import matching_max_depth

        return matching_max_depth(self.prt_bounces)

    def to_dict(self) -> dict:
        doc = json.loads(json.dumps(asdict(self)))
        for key in ("representations", "representation_scenes", "prt_degrees", "material_names", "material_scenes",
                    "material_scene_names", "material_envmaps", "material_degrees", "material_resolution"):
            if not doc[key]:  # configs without the axis keep the hash they had before it existed
                del doc[key]
        if not (self.material_names or self.material_scene_names) or doc["glossy_methods"] == list(GLOSSY_METHODS):
            del doc["glossy_methods"]  # configs without the material axis keep the hash they had before it
        if doc["images"] == "shown":  # the default keeps the hash configs had before the key existed
            del doc["images"]
        return doc

    def config_hash(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]

    def with_overrides(self, **changes) -> "SweepConfig":
        return replace(self, **changes)


def _int_list(value, key, lo, hi):
    if isinstance(value, bool) or not isinstance(value, (int, list, tuple)):
        raise UserError(f"{key} must be an integer or a list of integers, got {value!r}")
    values = list(value) if isinstance(value, (list, tuple)) else None
    if values is None:
        raise UserError(f"{key} must be a list of integers, got {value!r}")
    if not values:
        raise UserError(f"{key} must not be empty")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise UserError(f"{key} entries must be integers in [{lo}, {hi}], got {v!r}")
    return tuple(sorted(set(values)))


def _degree_subset(value, key: str, degrees: tuple) -> tuple:
    """``value`` as a degree list whose every entry is one of the sweep's ``degrees``."""
    subset = _int_list(value, key, 0, MAX_DEGREE)
    stray = [d for d in subset if d not in degrees]
    if stray:
        raise UserError(f"{key} must be among degrees; {stray[0]} is not")
    return subset


def _names(value, key, allowed=None):
    if isinstance(value, str) or not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise UserError(f"{key} must be a list of strings, got {value!r}")
    if allowed is not None:
        for v in value:
            if v not in allowed:
                raise UserError(f"unknown {key[:-1] if key.endswith('s') else key} {v!r} in {key}; "
                                f"choose from {', '.join(allowed)}")
    return tuple(dict.fromkeys(value))


def validate(c: SweepConfig) -> None:
    from ..sh import windows as sh_windows

    if not isinstance(c.name, str) or not c.name:
        raise UserError("name must be a non-empty string")
    object.__setattr__(c, "envmaps", _names(c.envmaps, "envmaps"))
    object.__setattr__(c, "scenes", _names(c.scenes, "scenes"))
    if not c.envmaps or not c.scenes:
        raise UserError("a sweep needs at least one envmap and one scene")
    object.__setattr__(c, "degrees", _int_list(c.degrees, "degrees", 0, MAX_DEGREE))
    object.__setattr__(c, "samplers", _names(c.samplers, "mc.samplers", SAMPLERS))
    if c.samplers:
        object.__setattr__(c, "samples", _int_list(c.samples, "mc.samples", 1, MAX_SAMPLES))
        object.__setattr__(c, "seeds", _int_list(c.seeds, "seeds", 0, 2**31 - 1))
    if not isinstance(c.quadrature, bool):
        raise UserError(f"quadrature.enabled must be true or false, got {c.quadrature!r}")
    if not c.quadrature and not c.samplers:
        raise UserError("nothing to sweep: enable quadrature or list MC samplers")
    object.__setattr__(c, "windows", _names(c.windows, "quadrature.windows", sh_windows.WINDOW_NAMES))
    object.__setattr__(c, "mc_windows", _names(c.mc_windows, "mc.windows", sh_windows.WINDOW_NAMES))
    if c.quadrature and not c.windows:
        raise UserError('quadrature.windows is empty: list at least one window ("none" is plain truncation), '
                        "or set quadrature.enabled = false")
    if c.samplers and not c.mc_windows:
        raise UserError('mc.windows is empty: list at least one window ("none" is plain truncation), '
                        "or set mc.samplers = []")
    if c.mc_degrees:
        object.__setattr__(c, "mc_degrees", _degree_subset(c.mc_degrees, "mc.degrees", c.degrees))
    else:
        object.__setattr__(c, "mc_degrees", c.degrees)
    if c.perceptual not in PERCEPTUAL:
        raise UserError(f"report.perceptual must be one of {', '.join(PERCEPTUAL)}, got {c.perceptual!r}")
    if c.images not in IMAGES:
        raise UserError(f"report.images must be one of {', '.join(IMAGES)}, got {c.images!r}")
    requested = _int_list(c.image_degrees, "report.image_degrees", 0, MAX_DEGREE) if c.image_degrees else []
    dropped = [d for d in requested if d not in c.degrees]
    if dropped and tuple(c.image_degrees) != SweepConfig.image_degrees:  # the default follows degrees silently
        warnings.warn(f"report.image_degrees {', '.join(map(str, dropped))} not among degrees: no images for "
                      f"{'it' if len(dropped) == 1 else 'them'}", stacklevel=3)
    object.__setattr__(c, "image_degrees", tuple(d for d in requested if d in c.degrees))
    g = c.ground_truth
    if not isinstance(g, GroundTruthConfig):
        raise UserError("ground_truth must be a table")
    for key, lo in (("spp", 2), ("resolution", 1), ("subpixel", 1)):
        v = getattr(g, key)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise UserError(f"ground_truth.{key} must be an integer >= {lo}, got {v!r}")
    if g.spp % 2:
        raise UserError(f"ground_truth.spp must be even (two independent halves), got {g.spp}")
    if g.resolution > 4096:
        raise UserError(f"ground_truth.resolution must be <= 4096, got {g.resolution}")
    if g.sampler not in GT_SAMPLERS:
        raise UserError(f"unknown ground_truth.sampler {g.sampler!r}; choose from {', '.join(GT_SAMPLERS)}")
    if isinstance(g.max_depth, bool) or not isinstance(g.max_depth, int) or not (g.max_depth == -1 or g.max_depth >= 1):
        raise UserError(f"ground_truth.max_depth must be -1 or >= 1, got {g.max_depth!r}")
    if isinstance(g.target_noise, bool) or not isinstance(g.target_noise, (int, float)) or not 0 <= g.target_noise < 1:
        raise UserError(f"ground_truth.target_noise must be a relative RMS floor in [0, 1) (0: only the 1/3 rule), "
                        f"got {g.target_noise!r}")
    if isinstance(g.max_spp, bool) or not isinstance(g.max_spp, int) or g.max_spp < 0 or g.max_spp % 2:
        raise UserError(f"ground_truth.max_spp must be an even integer >= spp (0: no refinement), got {g.max_spp!r}")
    if g.max_spp == 0:
        object.__setattr__(g, "max_spp", g.spp)
    if g.max_spp < g.spp:
        raise UserError(f"ground_truth.max_spp ({g.max_spp}) must be >= ground_truth.spp ({g.spp})")
    object.__setattr__(g, "target_noise", float(g.target_noise))
    from ..render.groundtruth import SEED_LIMIT as GT_SEED_LIMIT, VARIANTS as GT_VARIANTS

    if isinstance(g.seed, bool) or not isinstance(g.seed, int) or not 0 <= g.seed < GT_SEED_LIMIT:
        raise UserError(f"ground_truth.seed must be an integer in [0, {GT_SEED_LIMIT}) (Mitsuba's 32-bit seeds hold "
                        f"the pass and half too), got {g.seed!r}")

    if g.variant not in GT_VARIANTS:
        raise UserError(f"ground_truth.variant must be one of {', '.join(GT_VARIANTS)} (vectorised, for whole-image "
                        f"G-buffers), got {g.variant!r}")
    if g.reference not in REFERENCES:
        raise UserError(f"ground_truth.reference must be one of {', '.join(REFERENCES)} (auto: the exact reference "
                        f"on convex scenes), got {g.reference!r}")
    from ..representations import representation_names

    object.__setattr__(c, "representations", _names(c.representations, "representations", representation_names()))
    object.__setattr__(c, "representation_scenes", _names(c.representation_scenes, "representation_scenes", c.scenes))
    object.__setattr__(c, "prt_scenes", _names(c.prt_scenes, "prt.scenes"))
    object.__setattr__(c, "prt_envmaps", _names(c.prt_envmaps, "prt.envmaps", c.envmaps))
    transports = _names(c.prt_transports, "prt.transports", PRT_TRANSPORTS)
    object.__setattr__(c, "prt_transports", tuple(t for t in PRT_TRANSPORTS if t in transports))
    if c.prt_scenes and not c.prt_transports:
        raise UserError("prt.transports must list shadowed and/or interreflected when prt.scenes is set")
    object.__setattr__(c, "prt_methods", _names(c.prt_methods, "prt.methods", ("quadrature", "mc")))
    object.__setattr__(c, "prt_windows", _names(c.prt_windows, "prt.windows", sh_windows.WINDOW_NAMES))
    if c.prt_scenes:
        sources = ([w for w in c.windows if w in c.prt_windows] if c.quadrature and "quadrature" in c.prt_methods
                   else []) + ([w for w in c.mc_windows if w in c.prt_windows] if c.samplers and "mc" in c.prt_methods
                               else [])
        if not sources:
            raise UserError("prt.methods x prt.windows selects no coefficient source of the sweep: list a method "
                            "that is enabled and a window of it (e.g. methods = [\"quadrature\"], windows = [\"none\"])")
    if c.prt_degrees:
        object.__setattr__(c, "prt_degrees", _degree_subset(c.prt_degrees, "prt.degrees", c.degrees))
    if isinstance(c.prt_rays, bool) or not isinstance(c.prt_rays, int) or c.prt_rays < 2 or c.prt_rays % 2:
        raise UserError(f"prt.rays must be an even integer >= 2 (two independent halves), got {c.prt_rays!r}")
    if isinstance(c.prt_bounces, bool) or not isinstance(c.prt_bounces, int) or not (
            c.prt_bounces == -1 or 1 <= c.prt_bounces <= 64):
        raise UserError(f"prt.bounces must be -1 (unlimited) or 1..64 interreflection bounces, got {c.prt_bounces!r}")
    if isinstance(c.prt_seed, bool) or not isinstance(c.prt_seed, int) or not 0 <= c.prt_seed < 2**31:
        raise UserError(f"prt.seed must be an integer in [0, 2^31), got {c.prt_seed!r}")
    pairs = c.mc_scene_seeds.items() if isinstance(c.mc_scene_seeds, dict) else c.mc_scene_seeds
    checked = []
    for pair in pairs:
        if not (isinstance(pair, (list, tuple)) and len(pair) == 2 and isinstance(pair[0], str)
                and isinstance(pair[1], int) and not isinstance(pair[1], bool) and pair[1] >= 1):
            raise UserError(f"mc.scene_seeds must map scene names to seed counts >= 1, got {pair!r}")
        if pair[0] not in c.scenes:
            raise UserError(f"mc.scene_seeds names scene {pair[0]!r}, which is not among scenes "
                            f"({', '.join(c.scenes)})")
        checked.append((pair[0], int(pair[1])))
    object.__setattr__(c, "mc_scene_seeds", tuple(sorted(checked)))
    _validate_materials(c)
    from .rotations import validate_rotations

    for key, value in zip(("rotation_angles", "rotation_axis", "rotation_scenes", "rotation_envmaps",
                           "rotation_degrees"),
                          validate_rotations(c.rotation_angles, c.rotation_axis, c.rotation_scenes,
                                             c.rotation_envmaps, c.rotation_degrees, c.degrees)):
        object.__setattr__(c, key, value)


def _validate_materials(c: SweepConfig) -> None:
    """The ``[materials]`` keys: material strings made canonical, methods and degrees checked."""
    from ..materials import parse_material

    def glossy(name, key):
        material = parse_material(name, source=key)
        if not material.is_glossy:
            raise UserError(f"{key} lists {name!r}: the diffuse points are the rest of the sweep; name glossy "
                            "materials (ggx:ALPHA, roughness:R, mirror, plastic:ALPHA)")
        return material.name

    names = _names(c.material_names, "materials.names")
    object.__setattr__(c, "material_names", tuple(dict.fromkeys(glossy(n, "materials.names") for n in names)))
    object.__setattr__(c, "material_scenes", _names(c.material_scenes, "materials.scenes"))
    pairs = c.material_scene_names.items() if isinstance(c.material_scene_names, dict) else c.material_scene_names
    checked = []
    for pair in pairs:
        if not (isinstance(pair, (list, tuple)) and len(pair) == 2 and isinstance(pair[0], str)):
            raise UserError(f"materials.scene_names must map scene names to lists of materials, got {pair!r}")
        listed = _names(pair[1], f"materials.scene_names.{pair[0]}")
        checked.append((pair[0], tuple(dict.fromkeys(glossy(n, f"materials.scene_names.{pair[0]}") for n in listed))))
    object.__setattr__(c, "material_scene_names", tuple(checked))
    if c.material_names and not c.material_scenes:
        raise UserError("materials.names is set but materials.scenes is empty: list the scenes to shade them on")
    object.__setattr__(c, "material_envmaps", _names(c.material_envmaps, "materials.envmaps", c.envmaps))
    object.__setattr__(c, "glossy_methods", _names(c.glossy_methods, "materials.methods", GLOSSY_METHODS))
    if (c.material_names or c.material_scene_names) and not c.glossy_methods:
        raise UserError("materials.methods is empty: list at least one method, e.g. [\"sh-exact-brdf\"]")
    if c.material_degrees:
        object.__setattr__(c, "material_degrees", _degree_subset(c.material_degrees, "materials.degrees", c.degrees))
    r = c.material_resolution
    if isinstance(r, bool) or not isinstance(r, int) or not 0 <= r <= 4096:
        raise UserError(f"materials.resolution must be an integer in [1, 4096] (0: ground_truth.resolution), got {r!r}")


_TOP_KEYS = {"representations", "representation_scenes", "name", "envmaps", "scenes", "degrees", "seeds", "quadrature", "mc", "ground_truth", "prt", "report",
             "sanitize", "rotations", "materials"}
_TABLE_KEYS = {
    "quadrature": {"enabled", "windows"},
    "prt": {"scenes", "envmaps", "transports", "methods", "windows", "rays", "bounces", "seed", "degrees"},
    "mc": {"samplers", "samples", "windows", "scene_seeds", "degrees"},
    "ground_truth": {f.name for f in fields(GroundTruthConfig)},
    "report": {"image_degrees", "perceptual", "images"},
    "rotations": {"angles", "axis", "scenes", "envmaps", "degrees"},
    "materials": {"names", "scenes", "scene_names", "envmaps", "methods", "degrees", "resolution"},
}


def _check_keys(table: dict, allowed: set, where: str, source: str):
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise UserError(f"{source}: unknown key {where}{unknown[0]!r}; valid keys: {', '.join(sorted(allowed))}")


def from_dict(doc: dict, source: str = "config") -> SweepConfig:
    """Build a SweepConfig from a parsed TOML document."""
    _check_keys(doc, _TOP_KEYS, "", source)
    for table in _TABLE_KEYS:
        if table in doc and not isinstance(doc[table], dict):
            raise UserError(f"{source}: [{table}] must be a table")
        _check_keys(doc.get(table, {}), _TABLE_KEYS[table], f"{table}.", source)
    kwargs = {}
    for key in ("name", "envmaps", "scenes", "degrees", "representations", "representation_scenes"):
        if key in doc:
            kwargs[key] = doc[key]
    if "sanitize" in doc:
        if not isinstance(doc["sanitize"], bool):
            raise UserError(f"{source}: sanitize must be true or false, got {doc['sanitize']!r}")
        kwargs["sanitize"] = doc["sanitize"]
    if "seeds" in doc:
        seeds = doc["seeds"]
        if isinstance(seeds, int) and not isinstance(seeds, bool):
            if not 1 <= seeds <= MAX_SEED_COUNT:
                raise UserError(f"{source}: seeds must be a count in 1..{MAX_SEED_COUNT} or a list, got {seeds}")
            seeds = list(range(seeds))
        kwargs["seeds"] = seeds
    if "quadrature" in doc:
        kwargs["quadrature"] = doc["quadrature"].get("enabled", True)
        if "windows" in doc["quadrature"]:
            kwargs["windows"] = doc["quadrature"]["windows"]
    mc = doc.get("mc", {})
    if "windows" in mc:
        kwargs["mc_windows"] = mc["windows"]
    if "degrees" in mc:
        kwargs["mc_degrees"] = mc["degrees"]
    if "samplers" in mc:
        kwargs["samplers"] = mc["samplers"]
    if "samples" in mc:
        kwargs["samples"] = mc["samples"]
    if "scene_seeds" in mc:
        if not isinstance(mc["scene_seeds"], dict):
            raise UserError(f"{source}: mc.scene_seeds must be a table of scene = seed count, e.g. "
                            f"{{ suzanne = 2 }}, got {mc['scene_seeds']!r}")
        kwargs["mc_scene_seeds"] = tuple(mc["scene_seeds"].items())
    if "ground_truth" in doc:
        kwargs["ground_truth"] = GroundTruthConfig(**doc["ground_truth"])
    for key in ("scenes", "envmaps", "transports", "methods", "windows", "rays", "bounces", "seed", "degrees"):
        if key in doc.get("prt", {}):
            kwargs[f"prt_{key}"] = doc["prt"][key]
    for key in ("image_degrees", "perceptual", "images"):
        if key in doc.get("report", {}):
            kwargs[key] = doc["report"][key]
    for key in ("angles", "axis", "scenes", "envmaps", "degrees"):
        if key in doc.get("rotations", {}):
            kwargs[f"rotation_{key}"] = doc["rotations"][key]
    materials = doc.get("materials", {})
    if "scene_names" in materials and not isinstance(materials["scene_names"], dict):
        raise UserError(f"{source}: materials.scene_names must be a table of scene = [materials], e.g. "
                        f"{{ pokeball = [\"plastic:0.2\"] }}, got {materials['scene_names']!r}")
    for key, field_name in (("names", "material_names"), ("scenes", "material_scenes"),
                            ("scene_names", "material_scene_names"), ("envmaps", "material_envmaps"),
                            ("methods", "glossy_methods"), ("degrees", "material_degrees"),
                            ("resolution", "material_resolution")):
        if key in materials:
            value = materials[key]
            kwargs[field_name] = tuple(value.items()) if isinstance(value, dict) else value
    try:
        return SweepConfig(**kwargs)
    except UserError as error:
        raise UserError(f"{source}: {error}") from None
    except TypeError as error:
        raise UserError(f"{source}: {error}") from None


def load_config(path=None) -> SweepConfig:
    """Read a sweep TOML file (default: ``configs/default-sweep.toml``)."""
    from ..io_utils import read_toml

    path = Path(path) if path is not None else DEFAULT_CONFIG
    doc = read_toml(path, "sweep config")
    return from_dict(doc, str(path))
