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


def brute_force_bsdf_sum(env, material: dict, normals, wo, gauss_points: int = 3, chunk: int = 1 << 16,
                         components=(None,)) -> np.ndarray:
    """int L(w) f cos(w) dw (N, 3) at N points: every cell's Gauss nodes, one by one, Mitsuba's ``bsdf.eval``.

    The cells' nodes come from the bitmap in float64 (its own bilinear
    interpolation times sin(theta), ``gauss_points`` per side); each is a point
    of its own (no merging, no cut), summed in float32 chunks of ``chunk``
    points added in float64. ``components``: Mitsuba BSDF components summed
    (None: the whole BSDF).
    """
    import drjit as dr
    import mitsuba as mi

    from harness import backend

    backend.ensure_variant()
    m = backend.array_types()
    b = np.asarray(env.bitmap, np.float64)
    height, width = b.shape[:2]
    t, w = np.polynomial.legendre.leggauss(gauss_points)
    t, w = 0.5 * (t + 1), 0.5 * w
    delta = np.pi / (height - 1)
    j, i, a, c = np.meshgrid(np.arange(height - 1), np.arange(width), np.arange(gauss_points),
                             np.arange(gauss_points), indexing="ij")
    fy, fx = t[a], t[c]
    i1 = (i + 1) % width
    value = ((b[j, i] * ((1 - fx) * (1 - fy))[..., None] + b[j, i1] * (fx * (1 - fy))[..., None]
              + b[j + 1, i] * ((1 - fx) * fy)[..., None] + b[j + 1, i1] * (fx * fy)[..., None]))
    theta = (j + fy) * delta
    local = cv.uv_to_direction((i + 0.5 + fx) / width, theta / np.pi)
    weight = value * (w[a] * w[c] * np.sin(theta) * delta * 2 * np.pi / width)[..., None]
    directions = local.reshape(-1, 3) @ np.asarray(env.to_world, np.float64).T
    weight = weight.reshape(-1, 3)
    n = np.asarray(normals, np.float64).reshape(-1, 3)
    v = np.asarray(wo, np.float64).reshape(-1, 3)
    bsdf = mi.load_dict(material)
    frame = mi.Frame3f(mi.Vector3f(np.ascontiguousarray(n.T, np.float32)))
    si = dr.zeros(mi.SurfaceInteraction3f, n.shape[0])
    si.wi = frame.to_local(mi.Vector3f(np.ascontiguousarray(v.T, np.float32)))
    si.sh_frame = frame
    out = np.zeros((n.shape[0], 3))
    for component in components:
        ctx = mi.BSDFContext()
        if component is not None:
            ctx.component = component
        for start in range(0, directions.shape[0], chunk):
            d = np.zeros((chunk, 3))
            d[:, 2] = 1.0
            wt = np.zeros((chunk, 3))
            k = min(chunk, directions.shape[0] - start)
            d[:k], wt[:k] = directions[start:start + k], weight[start:start + k]
            dd = m.Float(np.ascontiguousarray(d.ravel(), np.float32))
            ww = m.Float(np.ascontiguousarray(wt.ravel(), np.float32))

            def body(p, acc):
                wi = frame.to_local(mi.Vector3f(*(dr.gather(m.Float, dd, 3 * p + q) for q in range(3))))
                f = bsdf.eval(ctx, si, wi)
                wq = mi.Vector3f(*(dr.gather(m.Float, ww, 3 * p + q) for q in range(3)))
                ok = (si.wi.z > 0) & (wi.z > 0)
                return p + 1, dr.select(ok, dr.fma(mi.Vector3f(f.x, f.y, f.z), wq, acc), acc)

            _, acc = dr.while_loop((dr.zeros(m.UInt32, n.shape[0]), dr.zeros(mi.Vector3f, n.shape[0])),
                                   lambda p, acc: p < chunk, body)
            dr.eval(acc)
            out += np.asarray(acc, np.float64).T
    return out
