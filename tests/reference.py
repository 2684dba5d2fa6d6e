"""Independent computations the tests compare against (slow, simple, float64)."""

from __future__ import annotations

import numpy as np
from scipy.special import sph_harm_y

from harness import conventions as cv


def real_sh_scipy(l: int, m: int, directions) -> np.ndarray:
    """Real SH without Condon-Shortley phase, from scipy's complex Y_l^m (which has it)."""
    d = np.asarray(directions, dtype=np.float64)
    theta = np.arccos(np.clip(d[:, 2], -1, 1))
    phi = np.arctan2(d[:, 1], d[:, 0])
    y = sph_harm_y(l, abs(m), theta, phi)
    cs = (-1.0) ** abs(m)  # undo scipy's Condon-Shortley phase
    if m == 0:
        return y.real
    if m > 0:
        return np.sqrt(2.0) * cs * y.real
    return np.sqrt(2.0) * cs * y.imag


def brute_force_projection(env, degree: int, gauss_points: int = 3, chunk_rows: int = 16):
    """int L(w) Y(w) dw by a Gauss product rule on every cell between envmap samples.

    Evaluates Mitsuba's bilinear function (env.eval, numpy) and the SH basis at
    world directions; exact cell by cell up to the Gauss rule's order.
    """
    from harness.sh.basis import sh_basis

    H, W = env.height, env.width
    t, w = np.polynomial.legendre.leggauss(gauss_points)
    f, w = (t + 1) / 2, w / 2
    U = ((np.arange(W) + 0.5)[:, None] + f[None, :]).ravel() / W
    wu = np.tile(w, W) / W
    out = np.zeros((cv.n_coefficients(degree), 3))
    for r0 in range(0, H - 1, chunk_rows):
        rows = np.arange(r0, min(r0 + chunk_rows, H - 1))
        V = (rows[:, None] + f[None, :]).ravel() / (H - 1)
        wv = np.tile(w, len(rows)) / (H - 1)
        UU, VV = np.meshgrid(U, V)
        local = cv.uv_to_direction(UU, VV).reshape(-1, 3)
        world = local @ env.to_world.T
        weight = (np.outer(wv, wu) * 2 * np.pi * np.pi * np.sin(np.pi * VV)).ravel()
        values = env.eval(world) * weight[:, None]
        out += sh_basis(world, degree).T @ values
    return out
