"""How renderers' "roughness" maps to the microfacet alpha Mitsuba takes: the one place it is written.

==========================================  =================================
convention                                  alpha from roughness R in [0, 1]
==========================================  =================================
``"engines"``: Filament, UE4 (Karis 2013),  alpha = R**2  ("perceptual" roughness)
three.js, Babylon.js, Blender Cycles
``"mitsuba-principled"``: Mitsuba 3         alpha = max(0.001, R**2)
``principled``
Mitsuba ``roughconductor`` /                alpha = alpha (the parameter *is*
``roughplastic`` ``alpha``                  alpha; use no conversion)
==========================================  =================================
"""

from __future__ import annotations

import numpy as np

CONVENTIONS = ("engines", "mitsuba-principled")
PRINCIPLED_MIN_ALPHA = 0.001  # Mitsuba principled's floor on alpha


def alpha_from_roughness(roughness, *, convention: str = "engines"):
    """Microfacet alpha (Mitsuba's) of a renderer's roughness.

    Parameters
    ----------
    roughness : float or array_like
        Perceptual roughness R in [0, 1].
    convention : {"engines", "mitsuba-principled"}
        ``"engines"``: alpha = R**2; ``"mitsuba-principled"``: alpha =
        max(0.001, R**2).

    Returns
    -------
    float or ndarray (same shape as ``roughness``) float64
    """
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {CONVENTIONS}, got {convention!r}")
    r = np.asarray(roughness, dtype=np.float64)
    alpha = r * r
    if convention == "mitsuba-principled":
        alpha = np.maximum(PRINCIPLED_MIN_ALPHA, alpha)
    return float(alpha) if alpha.ndim == 0 else alpha


def roughness_from_alpha(alpha, *, convention: str = "engines"):
    """The roughness R whose alpha is ``alpha`` (inverse of :func:`alpha_from_roughness`).

    ``"mitsuba-principled"`` cannot invert its floor: alpha 0.001 gives
    R = sqrt(0.001), the smallest R that maps to it by R**2.
    """
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {CONVENTIONS}, got {convention!r}")
    a = np.asarray(alpha, dtype=np.float64)
    r = np.sqrt(a)
    return float(r) if r.ndim == 0 else r
