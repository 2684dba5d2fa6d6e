"""The single source of truth for frames, the envmap mapping and SH indexing.

Frames
------
World frame = Mitsuba's world frame. An environment map's *local* frame is the
envmap emitter's frame (+Y up); ``to_world`` rotates local to world
(``d_world = to_world @ d_local``), as Mitsuba's ``to_world`` does.

Envmap mapping (Mitsuba 3.9, verified against ``emitter.eval`` in the tests)
----------------------------------------------------------------------------
``u = atan2(x, -z) / (2 pi) mod 1``, ``v = acos(y) / pi``;
``d = (sin(phi) sin(theta), cos(theta), -cos(phi) sin(theta))`` with
``phi = 2 pi u``, ``theta = pi v``. u = 0 is -Z, u = 0.25 is +X.
Column ``i`` sits at ``u = (i + 0.5) / W`` (periodic), row ``j`` at
``v = j / (H - 1)``: row 0 *is* the +Y pole and row H-1 the -Y pole. Radiance is
the bilinear interpolation of those samples.

SH basis
--------
Real, orthonormal, without the Condon-Shortley phase (Sloan / Green / the seed
paper): ``Y_1,-1 = c y``, ``Y_1,0 = c z``, ``Y_1,1 = c x`` with
``c = sqrt(3/pi)/2``; polar axis +Z of the world frame; flat index
``l (l + 1) + m``.
"""

from __future__ import annotations

import numpy as np

SH_CONVENTION = (
    "real, orthonormal, no Condon-Shortley phase, polar axis +Z, index l(l+1)+m, "
    "Mitsuba world frame"
)


def sh_index(l: int, m: int) -> int:
    """Flat index of (l, m): ``l (l + 1) + m``."""
    return l * (l + 1) + m


def sh_lm(index: int) -> tuple[int, int]:
    """Inverse of :func:`sh_index`."""
    l = int(np.floor(np.sqrt(index)))
    return l, index - l * (l + 1)


def n_coefficients(degree: int) -> int:
    """Number of SH coefficients up to and including ``degree``: (L+1)^2."""
    return (degree + 1) ** 2


def degree_of(n_coeffs: int) -> int:
    """Degree L with (L+1)^2 == n_coeffs, or ValueError."""
    degree = int(round(np.sqrt(n_coeffs))) - 1
    if degree < 0 or (degree + 1) ** 2 != n_coeffs:
        raise ValueError(f"{n_coeffs} is not a square number of SH coefficients")
    return degree


def uv_to_direction(u, v):
    """Envmap (u, v) in [0,1]^2 to unit directions in the emitter's local frame.

    Returns an array of shape ``u.shape + (3,)``.
    """
    phi = 2.0 * np.pi * np.asarray(u, dtype=np.float64)
    theta = np.pi * np.asarray(v, dtype=np.float64)
    st = np.sin(theta)
    return np.stack([np.sin(phi) * st, np.cos(theta), -np.cos(phi) * st], axis=-1)


def direction_to_uv(d):
    """Unit directions (..., 3) in the emitter's local frame to (u, v)."""
    d = np.asarray(d, dtype=np.float64)
    u = np.mod(np.arctan2(d[..., 0], -d[..., 2]) / (2.0 * np.pi), 1.0)
    v = np.arccos(np.clip(d[..., 1], -1.0, 1.0)) / np.pi
    return u, v


def column_u(width: int) -> np.ndarray:
    """u of each bitmap column: (i + 0.5) / W."""
    return (np.arange(width) + 0.5) / width


def row_v(height: int) -> np.ndarray:
    """v of each bitmap row: j / (H - 1); rows 0 and H-1 are the poles."""
    return np.arange(height) / (height - 1)


def texel_solid_angles(height: int, width: int) -> np.ndarray:
    """Exact weights ``w_j`` (H,) such that  int L dw = sum_ij w_j L_ij.

    Integrates Mitsuba's bilinear interpolation exactly: each row's hat
    function in theta times sin(theta). Delta = pi / (H - 1). Interior rows
    ``(2 pi / W) sin(j Delta) 2 (1 - cos Delta) / Delta``; pole rows
    ``(2 pi / W) (1 - sin Delta / Delta)``. They sum (over all texels) to 4 pi.
    """
    if height < 2:
        raise ValueError("a lat-long map needs at least 2 rows")
    delta = np.pi / (height - 1)
    j = np.arange(height)
    w = np.sin(j * delta) * 4.0 * np.sin(0.5 * delta) ** 2 / delta  # 2 (1 - cos D) / D, stable
    if delta < 0.1:  # 1 - sin(D)/D without cancellation
        d2 = delta * delta
        pole = d2 / 6 * (1 - d2 / 20 * (1 - d2 / 42 * (1 - d2 / 72)))
    else:
        pole = 1.0 - np.sin(delta) / delta
    w[0] = pole
    w[-1] = pole
    return w * (2.0 * np.pi / width)


def rec709_luminance(rgb) -> np.ndarray:
    """Luminance of linear Rec.709 RGB (..., 3)."""
    rgb = np.asarray(rgb)
    return rgb[..., 0] * 0.212671 + rgb[..., 1] * 0.715160 + rgb[..., 2] * 0.072169


def rotation_matrix(axis, degrees: float) -> np.ndarray:
    """Right-handed rotation (3, 3) by ``degrees`` about ``axis`` (normalised here).

    Unlike ``mitsuba.ScalarTransform4f().rotate``, the axis need not be unit
    length. A zero angle gives the identity whatever the axis.
    """
    if degrees == 0.0:
        return np.eye(3)
    a = np.asarray(axis, dtype=np.float64)
    largest = np.max(np.abs(a))
    if not largest > 0.0:
        raise ValueError("rotation axis must be non-zero")
    a = a / largest  # first: the norm of a tiny axis (1e-300, 0, 0) would underflow to 0
    x, y, z = a / np.linalg.norm(a)
    t = np.radians(degrees)
    c, s, C = np.cos(t), np.sin(t), 1.0 - np.cos(t)
    return np.array([
        [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
        [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
        [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
    ])
