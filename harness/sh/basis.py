"""Real SH basis of any degree: numpy (float64 reference) and Dr.Jit (fused).

Convention (``harness.conventions``): real, orthonormal, no Condon-Shortley
phase, polar axis +Z, flat index ``l (l + 1) + m``::

    Y_lm = sqrt(2) N_lm P_l^m(z) cos(m phi)    m > 0
    Y_l0 = N_l0 P_l(z)
    Y_lm = sqrt(2) N_l|m| P_l^|m|(z) sin(|m| phi)   m < 0

with ``N_lm = sqrt((2l+1)/(4 pi) (l-m)!/(l+m)!)`` and ``P_l^m`` *without* the
(-1)^m phase. Evaluation avoids trigonometry and overflow: ``sin^m(theta)
cos(m phi)`` and ``sin^m(theta) sin(m phi)`` are the real and imaginary parts of
``(x + i y)^m``, and the z-polynomial part uses the fully normalised
three-term recurrence, whose coefficients stay O(1) for any degree.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..conventions import n_coefficients, sh_index

MAX_DEGREE = 256


def _log_norm_sq(l: int, m: int) -> float:
    """log of N_lm^2 (times 2 for m > 0, the real-basis factor)."""
    value = math.log((2 * l + 1) / (4 * math.pi)) + math.lgamma(l - m + 1) - math.lgamma(l + m + 1)
    return value + (math.log(2.0) if m > 0 else 0.0)


@functools.lru_cache(maxsize=None)
def recurrence_coefficients(degree: int):
    """Coefficients of the normalised recurrence for q_l^m = N_lm P_l^m / sin^m.

    Returns ``(diag, sub, a, b)`` where, with ``q`` the normalised polynomial,
    ``q_m^m = diag[m] q_{m-1}^{m-1}`` (``diag[0] = q_0^0``),
    ``q_{m+1}^m = sub[m] z q_m^m`` and
    ``q_l^m = a[l, m] z q_{l-1}^m - b[l, m] q_{l-2}^m``.
    """
    if degree < 0 or degree > MAX_DEGREE:
        raise ValueError(f"degree must be in [0, {MAX_DEGREE}], got {degree}")
    # The ratios of normalisation constants in closed form (no exp of lgamma differences, which
    # lose digits at high degree): with N_lm^2 = (2l+1)/(4 pi) (l-m)!/(l+m)! (x2 for m > 0),
    # diag = sqrt((2m+1)/(2m)) (x sqrt 2 at m = 1), sub = sqrt(2m+3),
    # a = sqrt((2l-1)(2l+1) / ((l-m)(l+m))), b = sqrt((2l+1)(l+m-1)(l-m-1) / ((2l-3)(l-m)(l+m))).
    m = np.arange(1, degree + 1, dtype=np.float64)
    diag_m = np.sqrt((2 * m + 1) / (2 * m))
    if degree >= 1:
        diag_m[0] *= math.sqrt(2.0)
    diag = [math.sqrt(1.0 / (4.0 * math.pi))] + diag_m.tolist()
    sub = [math.sqrt(2 * k + 3) if k + 1 <= degree else 0.0 for k in range(degree + 1)]
    L, M = np.meshgrid(np.arange(degree + 1, dtype=np.float64), np.arange(degree + 1, dtype=np.float64),
                       indexing="ij")
    valid = L >= M + 2
    Ls, Ms = np.where(valid, L, 2.0), np.where(valid, M, 0.0)  # harmless values where unused
    a = np.where(valid, np.sqrt((2 * Ls - 1) * (2 * Ls + 1) / ((Ls - Ms) * (Ls + Ms))), 0.0)
    b = np.where(valid, np.sqrt((2 * Ls + 1) * (Ls + Ms - 1) * (Ls - Ms - 1) / ((2 * Ls - 3) * (Ls - Ms) * (Ls + Ms))), 0.0)
    return tuple(diag), tuple(sub), a, b


def _basis_terms(x, y, z, degree: int, one):
    """Yield (flat index, Y_lm) for generic array types (numpy or Dr.Jit)."""
    diag, sub, a, b = recurrence_coefficients(degree)
    c_m, s_m = one, 0.0 * one  # Re/Im of (x + i y)^m
    q_mm = diag[0] * one
    for m in range(degree + 1):
        if m > 0:
            c_m, s_m = x * c_m - y * s_m, x * s_m + y * c_m
            q_mm = diag[m] * q_mm
        q_prev2, q_prev = None, q_mm
        for l in range(m, degree + 1):
            if l == m:
                q = q_mm
            elif l == m + 1:
                q = sub[m] * z * q_mm
            else:
                q = float(a[l, m]) * z * q_prev - float(b[l, m]) * q_prev2
            if l > m:
                q_prev2, q_prev = q_prev, q
            if m == 0:
                yield sh_index(l, 0), q
            else:
                yield sh_index(l, m), q * c_m
                yield sh_index(l, -m), q * s_m


def sh_basis(directions, degree: int) -> np.ndarray:
    """Real SH basis (float64 reference implementation).

    Parameters
    ----------
    directions : array_like (N, 3)
        Unit vectors, world frame.
    degree : int
        l_max >= 0.

    Returns
    -------
    ndarray (N, (degree+1)^2) float64, column ``l (l + 1) + m`` = Y_lm.

    >>> sh_basis([[0.0, 0.0, 1.0]], 2).shape
    (1, 9)
    """
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    out = np.empty((d.shape[0], n_coefficients(degree)))
    for index, value in _basis_terms(d[:, 0], d[:, 1], d[:, 2], degree, np.ones(d.shape[0])):
        out[:, index] = value
    return out


def sh_basis_dr(direction, degree: int) -> list:
    """Real SH basis as a list of Dr.Jit arrays (traced, not evaluated).

    ``direction`` is a Dr.Jit Array3f of unit vectors (world frame). The list
    has (degree+1)^2 entries, entry ``l (l + 1) + m`` = Y_lm; evaluating
    expressions built from them fuses everything into one kernel.
    """
    import drjit as dr

    x, y, z = direction.x, direction.y, direction.z
    one = dr.full(type(x), 1.0, dr.width(x))
    out = [None] * n_coefficients(degree)
    for index, value in _basis_terms(x, y, z, degree, one):
        out[index] = value
    return out
