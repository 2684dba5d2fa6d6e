"""Lighting representations: a plugin kind (interface + registry), one module each.

>>> from harness.representations import get_representation
>>> rep = get_representation("zh3")
>>> rep.floats_per_channel
5

Registered here (storage in floats per channel):

===========================  ======  =============================================
name                         floats  module / source
===========================  ======  =============================================
sh-l1, sh-l2, sh-l3, sh-l4   4..25   :mod:`.sh` (Ramamoorthi & Hanrahan 2001)
sh-l2-hann                   9       :mod:`.sh` (Hann window, Sloan 2008)
geomerics-l1                 4       :mod:`.geomerics` (Hazel / Geomerics)
zh3, zh3-lum                 5       :mod:`.zh3` (Roughton et al., i3D 2024)
zh3-hallucinated(-lum)       4       :mod:`.zh3`
ambient-cube(-nnls)          6       :mod:`.ambient_cube` (McTaggart 2004)
ambient-dice(-nnls)          12      :mod:`.ambient_dice` (Iwanicki & Sloan 2017)
sg6/9/12-ls, sg6/9/12-nnls   6..12   :mod:`.spherical_gaussians` (Probulator; Hill)
===========================  ======  =============================================
"""

from .base import (FIT_DEGREE, Encoding, Representation, fit_coefficients_of, get_representation,
                   register_representation, representation_names)
from . import sh, geomerics, zh3, ambient_cube, ambient_dice, spherical_gaussians  # noqa: F401  (register)

__all__ = ["FIT_DEGREE", "Encoding", "Representation", "fit_coefficients_of", "get_representation", "register_representation",
           "representation_names"]
