"""Engine SH formats: one module per engine, a registry by name.

Each module defines ``FORMAT`` (:class:`harness.engines.base.EngineFormat`):
its frame, basis signs, constants, what is folded in, the file forms the
engine itself writes, and the source they were read from. ``shbench project
--format NAME[:VARIANT]`` writes them; ``shbench gate --coefficients FILE
--convention NAME`` reads them (the variant is recognised from the file).
"""

from __future__ import annotations

from ..errors import UserError
from . import babylon, filament, ours, pointar, skylibs, threejs, unity
from .base import EngineFormat, Parsed, transform

FORMATS: dict[str, EngineFormat] = {m.FORMAT.name: m.FORMAT for m in (ours, threejs, babylon, filament, unity,
                                                                  skylibs, pointar)}
_ALIASES = {alias: f.name for f in FORMATS.values() for alias in f.aliases}
NAMES = tuple(FORMATS)
#: every NAME:VARIANT, the default variant first for each engine
FORMAT_CHOICES = tuple(name if i == 0 else f"{name}:{variant}"
                       for name, f in FORMATS.items() for i, variant in enumerate(f.variants))


def get_format(name: str) -> EngineFormat:
    """The format called ``name`` (or one of its aliases), else a one-line :class:`UserError`."""
    key = _ALIASES.get(name, name)
    if key not in FORMATS:
        raise UserError(f"unknown SH format {name!r}; choose one of {', '.join(NAMES)}")
    return FORMATS[key]


def split(spec: str) -> tuple[EngineFormat, str]:
    """``"babylon:polynomial"`` -> (the babylon format, "polynomial"); no variant: the default one."""
    name, _, variant = spec.partition(":")
    fmt = get_format(name)
    variant = variant or fmt.default_variant
    if variant not in fmt.variants:
        raise UserError(f"{fmt.name} has no variant {variant!r}; choose one of {', '.join(fmt.variants)}")
    return fmt, variant


__all__ = ["FORMATS", "FORMAT_CHOICES", "NAMES", "EngineFormat", "Parsed", "get_format", "split", "transform"]
