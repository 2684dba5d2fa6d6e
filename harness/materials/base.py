"""The material plugin kind: a small frozen description, a registry and one parser.

A *material* says how the scene's surface reflects light; the ground truth
(Mitsuba) and the SH shading read the same object, so the two sides cannot
disagree about it. Every material is one module of :mod:`harness.materials`
that registers itself under its *kind*, as ``mi.register_bsdf(name, ctor)``
adds a BSDF to Mitsuba::

    from harness.materials import Material, register_material
    register_material("mine", lambda argument, *, text, source: Material("mine", "mine"))

One string names a material everywhere (scene TOML ``material = "..."``, the
CLI's ``--material``, sweep configs): ``KIND`` or ``KIND:ARGUMENT``.

==================  ===========================================================
text                meaning
==================  ===========================================================
``diffuse``         Lambertian, the scene's albedo (Mitsuba ``diffuse``)
``ggx:ALPHA``       white GGX conductor, F = 1, microfacet alpha = ALPHA in (0, 1]
``roughness:R``     alias of ``ggx:R**2`` (the engines' roughness, see
                    :mod:`harness.materials.roughness`)
``mirror``          ideal mirror, F = 1 (Mitsuba ``conductor``, material none)
``plastic:ALPHA``   GGX dielectric coat over the scene's albedo (``roughplastic``)
==================  ===========================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import InputTypeError, InputValueError

#: significant digits an alpha keeps, so that a canonical name and its ``alpha`` are the same number
ALPHA_DIGITS = 12
DEFAULT_ALBEDO = (0.8, 0.8, 0.8)


def canonical_number(value: float) -> float:
    """``value`` rounded to :data:`ALPHA_DIGITS` significant digits (what a canonical name prints)."""
    return float(f"{float(value):.{ALPHA_DIGITS}g}")


def format_number(value: float) -> str:
    """The shortest text of ``value`` that parses back to it (``0.1`` -> ``"0.1"``)."""
    return repr(canonical_number(value))


@dataclass(frozen=True)
class Material:
    """A surface's reflection, as the ground truth and the shading both read it.

    Attributes
    ----------
    name : str
        Canonical text, which :func:`parse_material` turns back into an equal
        object (``"diffuse"``, ``"ggx:0.1"``, ``"mirror"``, ``"plastic:0.1"``).
    kind : str
        Registry key: one of {"diffuse", "ggx", "mirror", "plastic"} for the
        bundled plugins, or a user's.
    alpha : float or None
        Microfacet GGX alpha exactly as Mitsuba's ``alpha`` parameter takes it
        (no squaring; the engines' roughness R is alpha = R**2, see
        :mod:`.roughness`). None for materials without a microfacet lobe.
    """

    name: str
    kind: str
    alpha: float | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not isinstance(self.kind, str):
            raise TypeError(f"Material name and kind must be strings, got {self.name!r}, {self.kind!r}")
        if self.alpha is not None and not (isinstance(self.alpha, (int, float)) and 0.0 < self.alpha <= 1.0):
            raise ValueError(f"Material alpha must be None or a number in (0, 1], got {self.alpha!r}")

    @property
    def is_glossy(self) -> bool:
        """True unless Lambertian: the irradiance SH shading alone does not model it."""
        return self.kind != "diffuse"

    def mitsuba_bsdf(self, albedo=DEFAULT_ALBEDO) -> dict:
        """The BSDF as a dict for ``mi.load_dict``.

        Parameters
        ----------
        albedo : (3,) floats in [0, 1], or dict
            The scene's diffuse reflectance: an RGB triple, or a Mitsuba
            texture dict (``{"type": "rgb", ...}``, ``{"type": "bitmap", ...}``,
            as :meth:`harness.scene.albedo.Albedo.mitsuba_dict` makes). Used by
            materials with a diffuse part (``diffuse``, ``plastic``); the white
            conductors ignore it.
        """
        constructor = MATERIALS.get(self.kind)
        bsdf = getattr(constructor, "mitsuba_bsdf", None)
        if bsdf is None:
            raise NotImplementedError(f"material kind {self.kind!r} has no Mitsuba BSDF")
        return bsdf(self, albedo)


def reflectance_dict(albedo) -> dict:
    """A Mitsuba texture dict from an RGB triple, or ``albedo`` itself when it is one already."""
    if isinstance(albedo, dict):
        return albedo
    value = [float(x) for x in albedo]
    if len(value) != 3:
        raise ValueError(f"albedo must be three numbers (RGB) or a Mitsuba texture dict, got {albedo!r}")
    return {"type": "rgb", "value": value}


#: kind -> ``constructor(argument: str | None, *, text: str, source: str) -> Material``
MATERIALS: dict = {}


def register_material(kind: str, constructor) -> None:
    """Register ``constructor`` under ``kind``; re-registering a kind replaces it.

    Parameters
    ----------
    kind : str
        The text before the colon (lower case letters, digits, ``-``, ``_``).
    constructor : callable
        ``constructor(argument, *, text, source) -> Material`` where
        ``argument`` is the text after the colon (None when there is none),
        ``text`` the whole string and ``source`` the name of the argument or
        file it came from (for error messages). It may carry a
        ``mitsuba_bsdf(material, albedo) -> dict`` attribute, which
        :meth:`Material.mitsuba_bsdf` calls, and a ``syntax`` string shown
        in error messages (e.g. ``"ggx:ALPHA"``).
    """
    if not kind or not all(c.isalnum() or c in "-_" for c in kind) or kind != kind.lower():
        raise ValueError(f"material kind must be lower case letters, digits, '-' or '_', got {kind!r}")
    MATERIALS[kind] = constructor


def material_syntaxes() -> str:
    """The accepted forms, for messages: ``"diffuse", "ggx:ALPHA", ...``."""
    return ", ".join(f"'{getattr(c, 'syntax', k)}'" for k, c in MATERIALS.items())


def parse_material(text, *, source: str = "material") -> Material:
    """The :class:`Material` that ``text`` names (see the module docstring for the forms).

    Parameters
    ----------
    text : str or Material
        ``KIND`` or ``KIND:ARGUMENT``; case and surrounding blanks are ignored.
        A Material is returned as it is.
    source : str
        What the text was given as (``"--material"``, ``"scene sphere.toml:
        material"``): the error message names it.

    Raises
    ------
    harness.errors.InputValueError, harness.errors.InputTypeError
        (both :class:`~harness.errors.UserError`) with one line naming
        ``source``, the accepted forms and what came.

    Examples
    --------
    >>> parse_material("roughness:0.5")
    Material(name='ggx:0.25', kind='ggx', alpha=0.25)
    >>> parse_material(parse_material("ggx:0.1").name) == parse_material("ggx:0.1")
    True
    """
    if isinstance(text, Material):
        return text
    if not isinstance(text, str):
        raise InputTypeError(f"{source}: expected a material name ({material_syntaxes()}), "
                              f"got {type(text).__name__} {text!r}")
    cleaned = text.strip().lower()
    kind, colon, argument = cleaned.partition(":")
    kind = kind.strip()
    if kind not in MATERIALS:
        raise InputValueError(f"{source}: expected a material ({material_syntaxes()}), got {text!r}")
    return MATERIALS[kind](argument.strip() if colon else None, text=text, source=source)


def material_error(source: str, syntax: str, expected: str, text) -> InputValueError:
    """The one-line error of a malformed material string."""
    return InputValueError(f"{source}: expected '{syntax}' with {expected}, got {text!r}")


def no_argument(kind: str, argument, *, text, source) -> None:
    """Refuse an argument given to a material that takes none."""
    if argument is not None:
        raise material_error(source, kind, "no ':' argument", text)


def alpha_argument(syntax: str, argument, *, text, source, what: str = "ALPHA") -> float:
    """A number in (0, 1] after the colon, or a one-line error naming ``source``."""
    expected = f"{what} a number in (0, 1]"
    if not argument:
        raise material_error(source, syntax, expected, text)
    try:
        value = float(argument)
    except ValueError:
        raise material_error(source, syntax, expected, text) from None
    if not (math.isfinite(value) and 0.0 < value <= 1.0):
        raise material_error(source, syntax, expected, text)
    return value
