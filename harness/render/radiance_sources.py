"""Radiance sources of the glossy references: the bitmap as Mitsuba's envmap reads it, and SH lighting.

Each source is a callable of world directions (N, 3) -> radiance (N, 3)
[W m^-2 sr^-1] with an ``eval_dr`` for Dr.Jit kernels and a ``key`` for caches:
:class:`BitmapRadiance` (Mitsuba's bilinear envmap lookup of the bitmap, its
``to_world`` included; :func:`bitmap_cells` integrates its bilinear cells),
:class:`SHRadiance` (an SH reconstruction, negative values kept: the
``sh-exact-brdf`` lighting).
"""

from __future__ import annotations

import math

import numpy as np

from .. import backend

class BitmapRadiance:
    """Mitsuba's bilinear envmap radiance of an :class:`~harness.envmap.Environment`.

    ``radiance(directions)``: (N, 3) world-frame unit directions -> (N, 3)
    float64 [W m^-2 sr^-1] (:meth:`harness.envmap.Environment.eval`);
    :meth:`eval_dr` is the same lookup traced in Dr.Jit (float32), for the kernel.
    """

    def __init__(self, env):
        self.env = env
        self._device = None

    def __call__(self, directions) -> np.ndarray:
        return self.env.eval(directions)

    def key(self) -> dict:
        return {"radiance": "bitmap", "environment": self.env.content_hash()}

    def eval_dr(self, d):
        """Radiance (Array3f) at traced world directions ``d`` (Array3f, unit): the bilinear lookup in float32."""
        import drjit as dr

        m = backend.array_types()
        if self._device is None:
            # RGBA texels: one 16-byte packet load per texel instead of three scalar gathers
            b = np.zeros(self.env.bitmap.shape[:2] + (4,), np.float32)
            b[..., :3] = self.env.bitmap
            self._device = (m.Float(backend.aligned(b.reshape(-1))),
                            m.Float(backend.aligned(np.asarray(self.env.to_world, np.float32).ravel())))
        texels, rot = self._device
        height, width = self.env.height, self.env.width
        r = [dr.gather(m.Float, rot, k) for k in range(9)]  # opaque: a rotated map reuses the kernel
        x = r[0] * d.x + r[3] * d.y + r[6] * d.z  # local = to_world^T d
        y = r[1] * d.x + r[4] * d.y + r[7] * d.z
        z = r[2] * d.x + r[5] * d.y + r[8] * d.z
        u = dr.atan2(x, -z) * (0.5 / math.pi)
        u = u - dr.floor(u)
        v = dr.acos(dr.clip(y, -1.0, 1.0)) * (1.0 / math.pi)
        fx = u * width - 0.5
        x0 = dr.floor(fx)
        tx = fx - x0
        i0 = m.Int32(x0)
        i0 = dr.select(i0 < 0, i0 + width, i0)
        i0 = dr.select(i0 >= width, i0 - width, i0)
        i1 = dr.select(i0 + 1 >= width, i0 + 1 - width, i0 + 1)
        fy = dr.clip(v * (height - 1), 0.0, height - 1)
        j0 = dr.minimum(m.Int32(dr.floor(fy)), height - 2)
        ty = fy - m.Float(j0)
        base0, base1 = j0 * width, (j0 + 1) * width
        g00, g01, g10, g11 = (dr.gather(m.Array4f, texels, m.UInt32(k))
                              for k in (base0 + i0, base0 + i1, base1 + i0, base1 + i1))
        top = [dr.fma(tx, g01[c] - g00[c], g00[c]) for c in range(3)]
        bottom = [dr.fma(tx, g11[c] - g10[c], g10[c]) for c in range(3)]
        return m.Array3f(*(dr.fma(ty, bottom[c] - top[c], top[c]) for c in range(3)))


def bitmap_cells(bitmap, q: int = 1, *, rule: str = "gauss"):
    """The bilinear cells of an equirectangular bitmap as nodes: (local directions, RGB weights, cells).

    A cell spans sample rows j, j + 1 (theta = j pi / (H - 1)) and columns i,
    i + 1 (wrapping; u = (i + 0.5) / W); each is integrated by a q x q rule in
    (u, theta) of ``L(node) sin(theta) dtheta dphi``: Gauss-Legendre
    (``rule="gauss"``), or the midpoints of q x q equal sub-cells
    (``"midpoint"``, each node the integral over its own sub-cell to second
    order). Only
    cells touching a nonzero texel are kept. Returns directions (C, q^2, 3) in
    the emitter's local frame, weights (C, q^2, 3) [W m^-2] with
    ``sum weights = int L dw``, and the cells' (j, i) (C, 2).
    """
    from ..conventions import uv_to_direction

    b = np.asarray(bitmap, np.float64)
    height, width = b.shape[:2]
    nonzero = np.any(b != 0, axis=2)
    touched = np.zeros((height - 1, width), bool)
    for dj in (0, 1):  # cell (j, i) has corners (j + dj, i + di)
        for di in (0, 1):
            touched |= np.roll(nonzero, -di, axis=1)[dj:height - 1 + dj]
    cells = np.argwhere(touched).astype(np.int64)
    if rule == "gauss":
        t, w = np.polynomial.legendre.leggauss(int(q))
        t, w = 0.5 * (t + 1.0), 0.5 * w
    elif rule == "midpoint":
        t, w = (np.arange(int(q)) + 0.5) / int(q), np.full(int(q), 1.0 / int(q))
    else:
        raise ValueError(f"rule must be 'gauss' or 'midpoint', got {rule!r}")
    tx, ty = np.meshgrid(t, t, indexing="xy")
    wx, wy = np.meshgrid(w, w, indexing="xy")
    tx, ty, ww = tx.ravel()[None, :], ty.ravel()[None, :], (wx * wy).ravel()[None, :]
    j, i = cells[:, 0:1], cells[:, 1:2]
    i1 = (i + 1) % width
    corner = [b[j, i], b[j, i1], b[j + 1, i], b[j + 1, i1]]  # (C, 1, 3) each
    fx, fy = tx[..., None], ty[..., None]
    value = (corner[0] * (1 - fx) * (1 - fy) + corner[1] * fx * (1 - fy) + corner[2] * (1 - fx) * fy
             + corner[3] * fx * fy)  # (C, q^2, 3)
    delta = math.pi / (height - 1)
    theta = (j + ty) * delta
    local = uv_to_direction((i + 0.5 + tx) / width, theta / math.pi)  # (C, q^2, 3)
    return local, value * (ww * np.sin(theta) * delta * (2.0 * math.pi / width))[..., None], cells


class SHRadiance:
    """SH-reconstructed radiance ``L'(w) = sum_i c_i Y_i(w)`` (negative values kept).

    Parameters
    ----------
    coefficients : array_like ((L+1)^2, 3)
        Radiance coefficients, the project's basis (:mod:`harness.conventions`:
        real, orthonormal, no Condon-Shortley phase, polar axis +Z of the world
        frame, index ``l (l + 1) + m``).
    """

    def __init__(self, coefficients):
        c = np.asarray(coefficients, dtype=np.float64)
        if c.ndim != 2 or c.shape[1] != 3:
            raise ValueError(f"SH coefficients must have shape ((L+1)^2, 3), got {c.shape}")
        from ..conventions import degree_of

        self.degree = degree_of(c.shape[0])
        self.coefficients = c
        self._device = None

    def __call__(self, directions) -> np.ndarray:
        from ..sh.basis import sh_basis

        return sh_basis(np.asarray(directions, np.float64), self.degree) @ self.coefficients

    def key(self) -> dict:
        import hashlib

        return {"radiance": "sh", "degree": self.degree,
                "coefficients": hashlib.sha256(np.ascontiguousarray(self.coefficients).tobytes()).hexdigest()}

    def eval_dr(self, d):
        from ..sh.evaluate import _coefficient_array, _weighted_sum

        m = backend.array_types()
        if self._device is None:
            self._device = _coefficient_array(m, self.coefficients, lambda L: np.ones((L + 1) ** 2))
        degree, channels, flat = self._device
        return m.Array3f(*_weighted_sum(m, d.x, d.y, d.z, degree, channels, flat))


def as_radiance(source):
    """A radiance source: an Environment becomes :class:`BitmapRadiance`; anything callable is kept.

    A source with ``eval_dr`` (:class:`BitmapRadiance`, :class:`SHRadiance`) is
    traced into the kernel; a plain callable ``radiance(directions (N, 3) world
    frame) -> (N, 3)`` is called with numpy arrays once per grid point (slower:
    one kernel launch and one call each), and is integrated by the grid alone.
    """
    if hasattr(source, "eval_dr") or (callable(source) and not hasattr(source, "bitmap")):
        return source
    if hasattr(source, "bitmap") and hasattr(source, "to_world"):
        return BitmapRadiance(source)
    raise TypeError(f"radiance source must be an Environment, BitmapRadiance, SHRadiance or a callable of (N, 3) "
                    f"world directions, got {type(source).__name__}")
