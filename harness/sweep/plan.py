"""A sweep expanded into work units: one (scene, envmap) group and one coefficient source each.

A *group* shares one ground truth, one G-buffer and one exact projection. A
*unit* is one coefficient source inside a group - quadrature with one window,
or one MC (sampler, seed) - and yields a row per degree (and per sample count
for MC). Units are what a sweep writes as they finish and what ``--resume``
skips.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

from .config import SweepConfig


@dataclass(frozen=True)
class Group:
    scene: str
    envmap: str

    @property
    def label(self) -> str:
        return f"{self.scene} / {self.envmap}"


@dataclass(frozen=True)
class Unit:
    group: Group
    method: str  # "quadrature" | "mc"
    window: str = "none"
    sampler: str | None = None
    seed: int | None = None

    @property
    def unit_id(self) -> str:
        text = f"{self.group.scene}|{self.group.envmap}|{self.method}|{self.window}|{self.sampler}|{self.seed}"
        return hashlib.sha256(text.encode()).hexdigest()[:20]

    @property
    def label(self) -> str:
        what = f"quadrature/{self.window}" if self.method == "quadrature" else f"mc/{self.sampler}/seed {self.seed}"
        return f"{self.group.label}: {what}"


def plan(config: SweepConfig) -> list[Unit]:
    """Every unit of ``config``, grouped by (scene, envmap), in a fixed order."""
    units = []
    for scene in config.scenes:
        for envmap in config.envmaps:
            group = Group(scene, envmap)
            if config.quadrature:
                units += [Unit(group, "quadrature", window) for window in config.windows]
            for sampler in config.samplers:
                units += [Unit(group, "mc", window, sampler, seed)
                          for window in config.mc_windows for seed in config.seeds]
    return units


def groups_of(units: list[Unit]) -> list[Group]:
    return list(dict.fromkeys(u.group for u in units))
