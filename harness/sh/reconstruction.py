"""The reconstructed light L'(s) = sum_i c_i Y_i(s) and its error, exactly, by Parseval.

The lighting is Mitsuba's radiance function of an equirectangular bitmap
(bilinear in (u, v), periodic in u, rows pole-inclusive; DESIGN.md section 3).
For any coefficient set a (degree L, real orthonormal basis) and the exact
projection c of the same function::

    || L - sum_{i < K} a_i Y_i ||^2 = ||L||^2 - 2 sum_i a_i c_i + sum_i a_i^2

(L2 over the sphere, per channel), because Y_i are orthonormal and c_i = <L, Y_i>.
With a = c this is Parseval's ``||L||^2 - sum |c|^2`` (the truncation error);
windowed coefficients a = w_l c give ``||L||^2 - sum (2 w_l - w_l^2) |c|^2``; MC
estimates add their distance ``|a - c|^2`` to the truncation error. ``||L||^2`` is
computed exactly for the bilinear function (:func:`squared_norm`), so the error
needs no quadrature of the reconstruction at all.
"""

from __future__ import annotations

import numpy as np

from .. import conventions as cv

GAUSS_NODES = 12  # per row segment: the integrand is a quadratic in t times sin(theta_j + t delta)


def squared_norm(bitmap) -> np.ndarray:
    """Exact  int L(w)^2 dw  (C,) of Mitsuba's bilinear radiance function of ``bitmap``.

    Parameters
    ----------
    bitmap : ndarray (H, W, C)
        Lat-long bitmap in Mitsuba's convention (row j at v = j / (H - 1),
        column i at u = (i + 1/2) / W, periodic). A rotation (``to_world``)
        does not change the norm.

    Returns
    -------
    ndarray (C,) float64 [radiance^2 sr].

    Notes
    -----
    In u the function is the periodic piecewise-linear interpolation of each
    row, so the phi integral of a product of two rows X, Y is the hat-function
    mass matrix: (2 pi / W) [2/3 sum X_i Y_i + 1/6 sum (X_i Y_{i+1} + X_{i+1} Y_i)]
    (exact). Between rows j and j + 1 the radiance is (1 - t) A + t B with
    theta = (j + t) delta, delta = pi / (H - 1), so the theta integral is over
    a quadratic in t times sin(theta): a 12-point Gauss-Legendre rule per row
    segment integrates it to float64 rounding (the quadratic is exact and the
    rule's error on sin over an interval of width delta <= pi is below
    delta^24 / 24!, i.e. < 1e-11 relative even for a 2-row map, < 1e-30 for
    any bundled map).
    """
    b = np.asarray(bitmap, dtype=np.float64)
    if b.ndim == 2:
        b = b[..., None]
    height, width = b.shape[:2]
    if height < 2:
        raise ValueError(f"a lat-long bitmap needs at least 2 rows, got {height}")
    nxt = np.roll(b, -1, axis=1)

    def phi_form(x, y, x_next, y_next):  # (rows, W, C) pairs -> (rows, C)
        return (2.0 * np.pi / width) * ((2.0 / 3.0) * np.einsum("rwc,rwc->rc", x, y)
                                        + (1.0 / 6.0) * (np.einsum("rwc,rwc->rc", x, y_next)
                                                         + np.einsum("rwc,rwc->rc", x_next, y)))

    a, b1 = b[:-1], b[1:]
    an, bn = nxt[:-1], nxt[1:]
    p_aa = phi_form(a, a, an, an)
    p_ab = phi_form(a, b1, an, bn)
    p_bb = phi_form(b1, b1, bn, bn)
    delta = np.pi / (height - 1)
    t, w = np.polynomial.legendre.leggauss(GAUSS_NODES)
    t, w = 0.5 * (t + 1.0), 0.5 * w
    theta = (np.arange(height - 1)[:, None] + t[None, :]) * delta  # (rows, G)
    s = np.sin(theta) * w[None, :] * delta
    w_aa = s @ (1.0 - t) ** 2
    w_ab = s @ (2.0 * t * (1.0 - t))
    w_bb = s @ t ** 2
    return w_aa @ p_aa + w_ab @ p_ab + w_bb @ p_bb


def reconstruction_error_batch(coefficients, exact, norm_sq) -> np.ndarray:
    """Relative L2 error over the sphere of reconstructed lights, by Parseval.

    Parameters
    ----------
    coefficients : ndarray (K, C, P) or (K, C)
        P coefficient sets (zero-padded to K = (L+1)^2 for lower degrees),
        radiance SH in the harness convention, world frame.
    exact : ndarray (K', C), K' >= K
        The exact projection of the same lighting (quadrature), same frame.
    norm_sq : ndarray (C,)
        :func:`squared_norm` of the lighting's bitmap.

    Returns
    -------
    ndarray (P,) (or a float for one set): sqrt(sum_C ||L - L'||^2 / sum_C ||L||^2),
    RGB pooled; ``||L - L'||^2`` is clamped at 0 against rounding.
    """
    a = np.asarray(coefficients, dtype=np.float64)
    single = a.ndim == 2
    if single:
        a = a[..., None]
    c = np.asarray(exact, dtype=np.float64)[: a.shape[0]]
    if c.shape[0] < a.shape[0]:
        raise ValueError(f"exact coefficients ({c.shape[0]}) must cover the sets' {a.shape[0]}")
    n = np.asarray(norm_sq, dtype=np.float64)
    err = n.sum() - 2.0 * np.einsum("kcp,kc->p", a, c) + np.einsum("kcp,kcp->p", a, a)
    rel = np.sqrt(np.maximum(err, 0.0) / n.sum())
    return float(rel[0]) if single else rel


def reconstruction_error(coefficients, exact, norm_sq) -> float:
    """:func:`reconstruction_error_batch` of one set (K, C)."""
    return reconstruction_error_batch(np.asarray(coefficients)[..., None], exact, norm_sq)[0]


def reconstruct_equirect(coefficients, height: int, width: int | None = None, to_world=None) -> np.ndarray:
    """L'(s) = sum_i c_i Y_i(s) on an equirect grid (H, W, C) float32, in Mitsuba's layout.

    Parameters
    ----------
    coefficients : ndarray (K, C), world frame.
    height, width : grid size (width defaults to 2 height); pixel (j, i) is the
        bitmap texel direction (u = (i + 1/2) / W, v = j / (H - 1)) of the
        envmap's local frame, mapped to the world by ``to_world`` (3, 3), so the
        image lines up with the envmap's own bitmap.

    Negative values (ringing, the "negative lobes") are kept.
    """
    from .evaluate import radiance

    width = 2 * height if width is None else width
    u = cv.column_u(width)
    v = cv.row_v(height)
    uu, vv = np.meshgrid(u, v)
    d = cv.uv_to_direction(uu.ravel(), vv.ravel())
    if to_world is not None:
        d = d @ np.asarray(to_world, np.float64).T
    c = np.asarray(coefficients, dtype=np.float64)
    values = np.ascontiguousarray(radiance(d, c))
    return values.reshape(height, width, c.shape[1]).astype(np.float32)
