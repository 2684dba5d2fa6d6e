"""The gate's fixed, small sweep: everything the rules judge, measured once.

Built from the same public pieces as ``shbench sweep`` -- a Mitsuba ground
truth rendered as two independent halves (its noise measured from their
difference), a G-buffer from the sensor's own rays, exact quadrature
projection, and shading through per-pixel transfer matrices whose basis is
the Dr.Jit evaluator (:func:`harness.render.transfer.unshadowed_transfer`).
Functions are looked up on their modules at call time, so a mutation
(:mod:`harness.gate.mutations`) that replaces one of them is seen here.

Three kinds of measurement:

* :class:`BruteForcePoint` -- direct quadrature of the map against the
  clamped cosine (no SH) versus Mitsuba, per validation case;
* :class:`QuadraturePoint` -- SH of each degree 0..max versus Mitsuba, per
  (scene, envmap), with per-pixel squared errors kept for the curve test;
* :class:`MonteCarloPoint` -- relative squared coefficient error of MC
  projection against the exact quadrature, over seeds, per (envmap,
  sampler, N): MC noise alone, no ground-truth noise and no truncation in it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import UserError
from .config import GateConfig, Lighting, SceneRef
from .points import ErrorPoint, Group, ReferenceBounds, error_point, error_points  # noqa: F401  (re-exported)


@dataclass
class BruteForcePoint:
    group: Group
    error: ErrorPoint
    image: np.ndarray  # (H, W, 3) brute-force render, for the error map of a failure


@dataclass
class QuadraturePoint:
    """SH at every degree 0..L of one group."""

    group: Group
    degrees: tuple[int, ...]
    errors: dict  # degree -> ErrorPoint
    pixel_sq: np.ndarray  # (M, D) channel-mean squared error per judged pixel and degree
    shaded: np.ndarray  # (M, 3, D) SH radiance of the judged pixels

    def difference(self, lower: int, higher: int) -> tuple[float, float]:
        """e^2(higher) - e^2(lower) in units of mean GT^2, and its GT-noise standard error.

        Per pixel the difference is ``(x1 - x0)(x1 + x0 - 2 y)``, whose only
        random part is ``-2 (x1 - x0) n``: variance ``4 (x1 - x0)^2 sigma^2``
        (channels taken as fully correlated, an upper bound). The truncation
        error itself is not noise: the same pixels are judged at both degrees.
        """
        i, j = self.degrees.index(lower), self.degrees.index(higher)
        t = self.pixel_sq[:, j] - self.pixel_sq[:, i]
        step = np.abs(self.shaded[:, :, j] - self.shaded[:, :, i])
        per_pixel = (2.0 * step * np.sqrt(self.group.var)).mean(axis=1) ** 2
        scale = float((self.group.y * self.group.y).mean())
        se = math.sqrt(float(per_pixel.sum())) / t.size
        return float(t.mean()) / scale, se / scale


@dataclass(frozen=True)
class MonteCarloPoint:
    """Relative squared coefficient error ||c_N - c_exact||^2 / ||c_exact||^2 over seeds."""

    lighting: str
    sampler: str
    n_samples: int
    degree: int
    squared: tuple[float, ...]  # one per seed

    @property
    def mean_square(self) -> float:
        return float(np.mean(self.squared))

    @property
    def rms(self) -> float:
        return math.sqrt(self.mean_square)

    @property
    def rel_se_mean_square(self) -> float:
        """Relative standard error of the mean square over seeds."""
        s = np.asarray(self.squared)
        return float(s.std(ddof=1) / math.sqrt(s.size) / s.mean()) if s.mean() > 0 else float("inf")

    @property
    def log_rms_se(self) -> float:
        """Standard error of log(rms) (delta method: half the relative s.e. of the mean square)."""
        return 0.5 * self.rel_se_mean_square

    def to_dict(self) -> dict:
        return {"rms": self.rms, "log_rms_se": self.log_rms_se, "seeds": len(self.squared)}


@dataclass(frozen=True)
class ExternalPoint:
    """Bring-your-own coefficients shaded on one group, with the exact projection beside them."""

    group: Group
    degree: int
    error: ErrorPoint
    exact: ErrorPoint
    image: np.ndarray  # (H, W, 3) shaded with the external coefficients


@dataclass
class ExactPoint(ReferenceBounds):
    """SH at every degree 0..L of a convex group against the exact reference (no GT noise).

    ``validation`` is the reference itself against Mitsuba (its z-test, on the
    judged pixels one smooth piece of surface covers: ``continuous``).
    """

    group: Group
    degrees: tuple[int, ...]
    errors: dict  # degree -> relative RMS error of SH against the reference (pooled RGB, judged pixels)
    accuracy: float  # the reference's own stated accuracy (relative RMS)
    validation: ErrorPoint
    reference: np.ndarray  # (M, 3) float64 reference radiance of the judged pixels
    shaded: np.ndarray  # (M, 3, D) SH radiance of the judged pixels
    seconds: float = 0.0
    method: str = ""

    def to_dict(self) -> dict:
        return {"errors": {f"L{d}": e for d, e in self.errors.items()}, "accuracy": self.accuracy,
                "method": self.method, "seconds": self.seconds, "validation": self.validation.to_dict()}


@dataclass
class Measurements:
    validation: list = field(default_factory=list)  # BruteForcePoint
    exact: list = field(default_factory=list)  # ExactPoint
    glossy: list = field(default_factory=list)  # harness.gate.glossy.GlossyPoint
    quadrature: list = field(default_factory=list)  # QuadraturePoint
    monte_carlo: list = field(default_factory=list)  # MonteCarloPoint
    external: list = field(default_factory=list)  # ExternalPoint
    groups: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)

    def mc(self, lighting: str, sampler: str, n_samples: int) -> MonteCarloPoint | None:
        for p in self.monte_carlo:
            if (p.lighting, p.sampler, p.n_samples) == (lighting, sampler, n_samples):
                return p
        return None


# --------------------------------------------------------------------------- inputs


def load_lighting(lighting: Lighting):
    """The Environment of a gate lighting name (block-averaged to ``size`` if given)."""
    from ..envmap import load_environment
    from ..envmap.environment import Environment, require_light

    env = require_light(load_environment(lighting.name), lighting.name, "the gate judges errors relative to it")
    if lighting.size is None:
        return env
    width, height = lighting.size
    if env.width % width or env.height % height:
        raise UserError(f"envmap {lighting.label!r}: {env.width} x {env.height} does not divide into "
                        f"{width} x {height} blocks; pick a size whose sides divide the map's")
    fx, fy = env.width // width, env.height // height
    blocks = env.bitmap.astype(np.float64).reshape(height, fy, width, fx, 3).mean(axis=(1, 3))
    return Environment(blocks.astype(np.float32), env.to_world, lighting.label, env.source)


VALIDATION_MAX_ROWS = 128


def validation_lighting(lighting: Lighting) -> Lighting:
    """The map block-averaged to at most :data:`VALIDATION_MAX_ROWS` rows, for a quick brute force.

    The brute force costs texels x pixels; the conventions it proves do not
    depend on the map's size. The smallest factor dividing both sides is
    taken; a map no factor fits is validated at full size.
    """
    if lighting.size is not None:
        return lighting
    env = load_lighting(lighting)
    for factor in range(1, env.height + 1):
        if env.height % factor == 0 and env.width % factor == 0 and env.height // factor <= VALIDATION_MAX_ROWS:
            if factor == 1:
                return lighting
            size = (env.width // factor, env.height // factor)
            return Lighting(lighting.name, size, lighting.rotation_axis, lighting.rotation_degrees,
                            f"{lighting.text or lighting.name}@{size[0]}x{size[1]}")
    return lighting


def prepare_group(scene: SceneRef, lighting: Lighting, config: GateConfig, material: str | None = None) -> Group:
    """Render (or read the cached) GT, trace the G-buffer, and select the judged pixels.

    ``material`` (a :func:`harness.materials.parse_material` string) replaces the scene's own.
    """
    from .. import render
    from ..render import gbuffer as gbuffer_module
    from ..scene import build_assets, load_scene

    g = config.ground_truth
    seconds = {}
    t = time.perf_counter()
    spec = load_scene(scene.source).with_resolution(g.resolution)
    if material is not None:
        spec = spec.with_material(material)
    if lighting.rotation_degrees:
        spec = spec.with_environment_rotation(lighting.rotation_axis, lighting.rotation_degrees)
    env = spec.light(load_lighting(lighting))
    assets = build_assets(spec)
    seconds["load"] = time.perf_counter() - t
    t = time.perf_counter()
    gt = render.render_ground_truth(assets, env, render.GroundTruthSettings(
        spp=g.spp, sampler=g.sampler, seed=g.seed, max_depth=g.max_depth, variant=g.variant))
    seconds["ground_truth"] = time.perf_counter() - t
    t = time.perf_counter()
    gb = gbuffer_module.build_gbuffer(assets, subpixel=g.subpixel)
    seconds["gbuffer"] = time.perf_counter() - t
    mask = gt.mask & gb.mask
    if not mask.any():
        raise UserError(f"scene {scene.label!r} covers no pixel at resolution {g.resolution}; check its camera")
    judged = np.flatnonzero(mask.ravel()[gb.pixel_index])
    y = gt.image[mask].astype(np.float64)
    var = gt.variance[mask].astype(np.float64)
    return Group(scene, lighting, spec, env, gt, gb, mask, judged, y, var, seconds, material)


# --------------------------------------------------------------------------- measurements


def measure_bruteforce(group: Group) -> BruteForcePoint:
    from ..render import bruteforce

    image = bruteforce.render_bruteforce(group.gbuffer, group.env)
    return BruteForcePoint(group, error_point(group, image[group.mask]), image)


def measure_quadrature(group: Group, max_degree: int) -> QuadraturePoint:
    """SH of degrees 0..max_degree (exact projection, truncated) shaded in one batch."""
    from .. import projection
    from ..conventions import n_coefficients
    from ..render import transfer as transfer_module

    exact = projection.project(group.env, max_degree).values
    transfer = transfer_module.unshadowed_transfer(group.gbuffer, max_degree)
    degrees = tuple(range(max_degree + 1))
    k_max = n_coefficients(max_degree)
    batch = np.zeros((k_max, 3, len(degrees)))
    for p, d in enumerate(degrees):
        batch[:n_coefficients(d), :, p] = exact[:n_coefficients(d)]
    shaded = np.asarray(transfer.shade(batch), dtype=np.float64)[group.judged]  # (M, 3, D)
    errors = dict(zip(degrees, error_points(group, shaded)))
    pixel_sq = ((shaded - group.y[..., None]) ** 2).mean(axis=1)
    return QuadraturePoint(group, degrees, errors, pixel_sq, shaded)


def measure_exact(group: Group, max_degree: int) -> ExactPoint:
    """SH degrees 0..max_degree against :func:`harness.render.reference.reference_image`, and its z vs Mitsuba.

    The SH images go through the pipeline's transfer (the Dr.Jit basis), the
    product taken in float64 so that GEMM rounding stays far below the
    smallest error judged.
    """
    from .. import projection
    from ..conventions import n_coefficients
    from ..render import reference as reference_module
    from ..render import transfer as transfer_module

    t = time.perf_counter()
    ref = reference_module.reference_image(group.gbuffer, group.env)
    seconds = time.perf_counter() - t
    r = ref.pixels[group.judged]
    exact = projection.project(group.env, max_degree).values
    transfer = transfer_module.unshadowed_transfer(group.gbuffer, max_degree)
    degrees = tuple(range(max_degree + 1))
    matrix = transfer.matrix[:, group.judged, :].astype(np.float64)  # (3, M, K)
    shaded = np.zeros(r.shape + (len(degrees),))
    for p, d in enumerate(degrees):
        k = n_coefficients(d)
        shaded[:, :, p] = np.stack([matrix[ch, :, :k] @ exact[:k, ch] for ch in range(3)], axis=1)
    norm = math.sqrt(float((r * r).mean()))
    errors = {d: math.sqrt(float(((shaded[:, :, p] - r) ** 2).mean())) / norm
              for p, d in enumerate(degrees)}
    # the validation z-test: only pixels one smooth piece of surface covers (sub-sample mean = pixel integral)
    smooth = ref.continuous[group.judged]
    sub = Group(group.scene, group.lighting, group.spec, group.env, group.gt, group.gbuffer, group.mask,
                group.judged[smooth], group.y[smooth], group.var[smooth], group.seconds)
    validation = error_point(sub, r[smooth])
    return ExactPoint(group, degrees, errors, float(ref.accuracy_rel_rmse), validation, r, shaded, seconds,
                      ref.method)


def measure_monte_carlo(lighting: Lighting, config: GateConfig) -> list[MonteCarloPoint]:
    """Coefficient errors of every sampler over ``mc_seeds`` seeds (uniform at all its counts)."""
    from .. import projection

    c = config.curves
    env = load_lighting(lighting)
    exact = projection.project(env, c.mc_degree).values
    norm = float((exact * exact).sum())
    plan = {"uniform": sorted(set(c.uniform_samples) | {c.sampler_samples})}
    for sampler in c.samplers:
        plan[sampler] = [c.sampler_samples]
    points = []
    for sampler, counts in plan.items():
        squared = {n: [] for n in counts}
        for seed in range(c.mc_seeds):
            nested = projection.project_mc_nested(env, c.mc_degree, sampler=sampler, n_samples=counts, seed=seed)
            for n in counts:
                diff = nested[n].values - exact
                squared[n].append(float((diff * diff).sum()) / norm)
        points += [MonteCarloPoint(lighting.label, sampler, n, c.mc_degree, tuple(squared[n])) for n in counts]
    return points


def measure_external(group: Group, coefficients: np.ndarray) -> ExternalPoint:
    """External coefficients (K, 3), ours-convention, unrotated lighting, against the exact ones."""
    from .. import projection
    from ..conventions import degree_of
    from ..render import transfer as transfer_module
    from ..sh.rotation import rotate_coefficients

    degree = degree_of(coefficients.shape[0])
    rotated = rotate_coefficients(coefficients, group.rotation)  # the scene turns the lighting
    exact = projection.project(group.env, degree).values
    transfer = transfer_module.unshadowed_transfer(group.gbuffer, degree)
    shaded = np.asarray(transfer.shade(np.stack([rotated, exact], axis=-1)), dtype=np.float64)
    ours, reference = error_points(group, shaded[group.judged])
    image = group.gbuffer.scatter(shaded[:, :, 0])
    return ExternalPoint(group, degree, ours, reference, image)


def run_measurements(config: GateConfig, *, external=None, progress=None) -> Measurements:
    """Every measurement the rules need; ``external`` (K, 3) switches to bring-your-own mode.

    In bring-your-own mode the validation cases are the byo scenes that the
    config's validation cases declare convex, under the external
    coefficients' envmap block-averaged to at most 128 rows
    (:func:`validation_lighting`), and no accuracy, curve or regression
    measurement is made: those judge the harness's own projection, not the
    coefficients brought.
    """
    from ..envmap import sanitizing

    with sanitizing(config.sanitize):
        return _run_measurements(config, external=external, progress=progress)


def _run_measurements(config: GateConfig, *, external=None, progress=None) -> Measurements:
    from .. import backend

    say = progress or (lambda text: None)
    out = Measurements()
    start = time.perf_counter()
    backend.use_variant(config.ground_truth.variant)

    def group(scene: SceneRef, lighting: Lighting) -> Group:
        key = (scene.source, lighting)
        if key not in out.groups:
            say(f"ground truth {scene.label}/{lighting.label}")
            out.groups[key] = prepare_group(scene, lighting, config)
        return out.groups[key]

    if external is not None:
        convex = {case.scene.label for case in config.validation.cases}  # the scenes declared convex
        small = validation_lighting(external.lighting)
        for scene in config.byo.scenes:
            if scene.label in convex:
                g = group(scene, small)
                say(f"validation {g.label}")
                out.validation.append(measure_bruteforce(g))
            g = group(scene, external.lighting)
            say(f"coefficients {g.label}")
            out.external.append(measure_external(g, external.values))
        out.seconds["total"] = time.perf_counter() - start
        return out

    t = time.perf_counter()
    for case in config.validation.cases:
        g = group(case.scene, case.lighting)
        say(f"validation {g.label}")
        out.validation.append(measure_bruteforce(g))
    out.seconds["validation"] = time.perf_counter() - t
    t = time.perf_counter()
    for scene in config.accuracy.scenes:
        for lighting in config.accuracy.envmaps:
            g = group(scene, lighting)
            say(f"quadrature {g.label}")
            out.quadrature.append(measure_quadrature(g, config.accuracy.max_degree))
    out.seconds["accuracy"] = time.perf_counter() - t
    t = time.perf_counter()
    for scene in config.exact.scenes:
        for lighting in config.exact.envmaps:
            g = group(scene, lighting)
            say(f"exact reference {g.label}")
            out.exact.append(measure_exact(g, config.exact.max_degree))
    out.seconds["exact"] = time.perf_counter() - t
    t = time.perf_counter()
    if config.glossy.scenes:
        from .glossy import measure_glossy

        for scene in config.glossy.scenes:
            for material in config.glossy.materials:
                for lighting in config.glossy.envmaps:
                    key = (scene.source, lighting, material)
                    if key not in out.groups:
                        say(f"ground truth {scene.label}/{lighting.label} {material}")
                        out.groups[key] = prepare_group(scene, lighting, config, material)
                    g = out.groups[key]
                    say(f"glossy reference {g.label}")
                    out.glossy.append(measure_glossy(g, material, config.glossy))
    out.seconds["glossy"] = time.perf_counter() - t
    t = time.perf_counter()
    for lighting in config.curves.mc_envmaps:
        say(f"monte carlo {lighting.label}")
        out.monte_carlo += measure_monte_carlo(lighting, config)
    out.seconds["monte_carlo"] = time.perf_counter() - t
    out.seconds["total"] = time.perf_counter() - start
    return out
