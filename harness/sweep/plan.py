"""A sweep expanded into work units: one (scene, envmap, material) group and one coefficient source each.

A *group* shares one G-buffer, one exact projection and its ground truths
(one per ``max_depth`` its transports are judged against). The groups of the
material axis (``[materials]``) hold one glossy material each, and a unit per
glossy method (``Unit.glossy_method``) over the exact projection's coefficients. A *unit* is one
coefficient source inside a group - quadrature with one window, or one MC
(sampler, seed) - shaded with one transport (unshadowed SH, shadowed or
interreflected PRT), and yields a row per degree (and per sample count for
MC). Units are what a sweep writes as they finish and what ``--resume`` skips.

A plan is made lazily (:func:`iter_units`, :func:`iter_points`,
:func:`count_points`): a sweep of a million points is a few thousand small
units, and nothing here holds them all unless asked to (:func:`plan`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from dataclasses import dataclass

from .config import SweepConfig

DEGREE_FREE_METHODS = ("split-sum",)  # glossy methods that read the envmap, not its SH: one point a group


@dataclass(frozen=True, slots=True)
class Group:
    scene: str
    envmap: str
    material: str = "diffuse"  # a canonical harness.materials string

    @property
    def label(self) -> str:
        return f"{self.scene} / {self.envmap}" + ("" if self.material == "diffuse" else f" / {self.material}")


@dataclass(frozen=True, slots=True)
class Unit:
    group: Group
    method: str  # "quadrature" | "mc" | "representation" (every listed representation, harness.representations)
    window: str = "none"
    sampler: str | None = None
    seed: int | None = None
    transport: str = "unshadowed"  # "unshadowed" | "shadowed" | "interreflected"
    glossy_method: str | None = None  # material groups: harness.sweep.config.GLOSSY_METHODS

    @property
    def unit_id(self) -> str:
        text = (f"{self.group.scene}|{self.group.envmap}|{self.method}|{self.window}|{self.sampler}|{self.seed}"
                f"|{self.transport}")
        if self.group.material != "diffuse":  # diffuse units keep the ids they had before materials
            text += f"|{self.group.material}|{self.glossy_method}"
        return hashlib.sha256(text.encode()).hexdigest()[:20]

    @property
    def source(self) -> tuple:
        """What determines the coefficients (everything but the window and the transport)."""
        return self.method, self.sampler, self.seed

    @property
    def label(self) -> str:
        what = (f"quadrature/{self.window}" if self.method == "quadrature" else "representations"
                if self.method == "representation" else f"mc/{self.sampler}/seed {self.seed}")
        via = "" if self.transport == "unshadowed" else f" ({self.transport} PRT)"
        if self.glossy_method is not None:
            what = self.glossy_method
        return f"{self.group.label}: {what}{via}"


def iter_groups(config: SweepConfig) -> Iterator[Group]:
    """The groups of ``config`` in plan order (every one has at least one unit)."""
    for scene in config.all_scenes:
        for envmap in config.envmaps_of(scene):
            group = Group(scene, envmap)
            if next(iter_group_units(config, group), None) is not None:
                yield group
    yield from iter_material_groups(config)


def iter_material_groups(config: SweepConfig) -> Iterator[Group]:
    """The (scene, envmap, material) groups of the material axis, after the diffuse groups."""
    for scene, material in config.material_pairs:
        for envmap in config.material_envmaps or config.envmaps:
            yield Group(scene, envmap, material)


def iter_group_units(config: SweepConfig, group: Group) -> Iterator[Unit]:
    """The units of one group, in plan order, made one at a time.

    Per coefficient source, every transport of the group, so a source's
    coefficients are computed once and shaded by each transfer.
    """
    scene, envmap = group.scene, group.envmap
    if group.material != "diffuse":
        for method in config.glossy_methods_of(group.material):
            yield Unit(group, "quadrature", "none", glossy_method=method)
        return
    if config.quadrature:
        for window in config.windows:
            for t in config.transports_of(scene, envmap, "quadrature", window):
                yield Unit(group, "quadrature", window, transport=t)
    seeds = config.seeds_of(scene)
    for sampler in config.samplers:
        for window in config.mc_windows:
            transports = config.transports_of(scene, envmap, "mc", window)
            for seed in seeds:
                for t in transports:
                    yield Unit(group, "mc", window, sampler, seed, t)
    if getattr(config, "representations", ()) and scene in (config.representation_scenes or config.scenes):
        yield Unit(group, "representation")


def iter_units(config: SweepConfig) -> Iterator[Unit]:
    """Every unit of ``config``, grouped by (scene, envmap), in a fixed order, made lazily:
    memory stays one unit however large the plan (:func:`plan` is its list)."""
    for scene in config.all_scenes:
        for envmap in config.envmaps_of(scene):
            yield from iter_group_units(config, Group(scene, envmap))
    for group in iter_material_groups(config):
        yield from iter_group_units(config, group)


def plan(config: SweepConfig) -> list[Unit]:
    """Every unit of ``config`` as a list (:func:`iter_units`; big sweeps should iterate that instead)."""
    return list(iter_units(config))


def rows_of(unit: Unit, config: SweepConfig) -> int:
    """How many rows (points) ``unit`` yields: a degree each (quadrature), a (sample count, MC degree)
    each (MC), a representation each."""
    if unit.glossy_method is not None:
        return 1 if unit.glossy_method in DEGREE_FREE_METHODS else len(config.glossy_degrees)
    if unit.method == "quadrature":
        return len(config.degrees)
    if unit.method == "mc":
        return len(config.samples) * len(config.mc_degrees)
    return len(config.representations)


def count_points(config: SweepConfig) -> tuple[int, int]:
    """(units, points) of ``config``, counted without holding the plan."""
    units = points = 0
    for unit in iter_units(config):
        units += 1
        points += rows_of(unit, config)
    return units, points


def iter_points(config: SweepConfig) -> Iterator[tuple]:
    """The identity of every point, lazily, in plan order: (scene, envmap, method, sampler, n_samples,
    seed, window, transport, degree, representation, material, glossy_method) -- results.csv's identity
    columns (:data:`harness.sweep.results.IDENTITY`); the rows a sweep writes are these, sorted."""
    for unit in iter_units(config):
        g = unit.group
        if unit.method == "representation":
            for name in config.representations:
                yield (g.scene, g.envmap, unit.method, None, None, None, unit.window, unit.transport, None, name,
                       g.material, None)
            continue
        counts = config.samples if unit.method == "mc" else (None,)
        degrees = config.mc_degrees if unit.method == "mc" else config.degrees
        if unit.glossy_method is not None:
            degrees = (None,) if unit.glossy_method in DEGREE_FREE_METHODS else config.glossy_degrees
        for n in counts:
            for degree in degrees:
                yield (g.scene, g.envmap, unit.method, unit.sampler, n, unit.seed, unit.window, unit.transport,
                       degree, None, g.material, unit.glossy_method)


def groups_of(units) -> list[Group]:
    """The distinct groups of ``units`` (any iterable), in order of first appearance."""
    return list(dict.fromkeys(u.group for u in units))
