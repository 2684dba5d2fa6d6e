"""Per-pixel light transport as a linear map of the lighting coefficients.

Every diffuse shading model the harness compares is linear in the SH lighting
coefficients c (K, 3): pixel radiance ``L_o[p, ch] = sum_i T[p, i, ch] c[i, ch]``.

* unshadowed (classic SH irradiance): ``T[p, i, ch] = albedo_ch / pi * Ahat_l Y_i(n)``
  — what :func:`harness.render.shade_sh` evaluates per coefficient set;
* shadowed / interreflected PRT (Sloan et al. 2002): the same form with
  visibility and bounces folded into T (:mod:`harness.render.prt`).

Transfer lives in the world frame, so rotating the environment rotates only
the coefficients (``shade(c, rotation=R)``), never the transfer.

T is averaged over a pixel's sub-samples (linear, so exact), and then a
whole batch of coefficient sets shades in one GEMM per channel: this is how a
sweep shades thousands of points per second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..conventions import degree_of, n_coefficients


TRANSFER_KINDS = ("unshadowed", "shadowed", "interreflected")


@dataclass(frozen=True, eq=False)
class Transfer:
    """Transfer matrices of the covered pixels of a G-buffer.

    Attributes
    ----------
    matrix : ndarray (3, M, K) float32
        ``matrix[ch, p, i]``: radiance [W m^-2 sr^-1] of channel ch of pixel p
        per unit coefficient i (channel-major so each channel is one GEMM).
        World frame, the basis of :mod:`harness.conventions`.
    kind : {"unshadowed", "shadowed", "interreflected"}
    difference : ndarray (3, M, K) float32 or None
        Monte Carlo transfers only: half the difference of two independent
        estimates A and B whose mean is ``matrix``; ``((A - B) . c / 2)^2`` is
        an unbiased estimate of the variance of the shaded pixel
        (:meth:`noise_variance`). None for exact transfer.
    provenance : dict
        How it was made (settings, cache key and hit, seconds).
    """

    matrix: np.ndarray
    kind: str = "unshadowed"
    difference: np.ndarray | None = None
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.kind not in TRANSFER_KINDS:
            raise ValueError(f"kind must be one of {', '.join(TRANSFER_KINDS)}, got {self.kind!r}")
        m = np.asarray(self.matrix)
        if m.ndim != 3 or m.shape[0] != 3:
            raise ValueError(f"matrix must have shape (3, M, K), got {m.shape}")
        degree_of(m.shape[2])
        if self.difference is not None and np.shape(self.difference) != m.shape:
            raise ValueError(f"difference must have the matrix's shape {m.shape}, got {np.shape(self.difference)}")

    @property
    def degree(self) -> int:
        return degree_of(self.matrix.shape[2])

    @property
    def n_pixels(self) -> int:
        return int(self.matrix.shape[1])

    def _coefficients(self, coefficients, rotation):
        c = np.asarray(coefficients, dtype=np.float64 if rotation is not None else np.float32)
        if c.ndim not in (2, 3) or c.shape[1] != 3:
            raise ValueError(f"coefficients must have shape (K, 3) or (K, 3, P), got {c.shape}")
        k = c.shape[0]
        if k > self.matrix.shape[2]:
            raise ValueError(f"transfer has degree {self.degree}, coefficients degree {degree_of(k)}")
        if rotation is not None:
            from ..sh.rotation import rotate_coefficients

            c = rotate_coefficients(c.reshape(k, -1), rotation).reshape(c.shape)
        return c.astype(np.float32, copy=False), k

    @staticmethod
    def _apply_points(t, c) -> np.ndarray:
        """``t`` (3, M, K) applied to ``c`` (K', 3, P), K' <= K: (P, 3, M) float32, one GEMM per channel
        written straight into its rows (measured at M = 8962, K = 289, P = 28: 13 ms, against 17 ms for the
        pixel-major product; cutting each point's zero-padded columns was slower, 29-39 ms, the small
        products being bound by their output)."""
        k = c.shape[0]
        by_channel = np.ascontiguousarray(np.transpose(c, (1, 2, 0)))  # (3, P, K')
        out = np.empty((c.shape[2], 3, t.shape[1]), np.float32)
        for ch in range(3):
            np.matmul(by_channel[ch], t[ch, :, :k].T, out=out[:, ch])
        return out

    def shade_points(self, coefficients, rotation=None) -> np.ndarray:
        """Pixel radiance of a batch, point-major: (P, 3, M) float32 for coefficients (K', 3, P).

        What :meth:`shade` returns, transposed: each point's pixels are
        contiguous (what :func:`harness.metrics.error_statistics_points` reads).
        """
        c, _ = self._coefficients(coefficients, rotation)
        if c.ndim != 3:
            raise ValueError(f"shade_points takes a batch of coefficients (K, 3, P), got {c.shape}")
        return self._apply_points(self.matrix, c)

    def shade(self, coefficients, rotation=None) -> np.ndarray:
        """Pixel radiance (M, 3) for coefficients (K', 3), or (M, 3, P) for a batch (K', 3, P).

        K' <= K: missing higher bands count as zero (truncation).
        ``rotation`` (3, 3), optional: shade the lighting rotated by it
        (``f(R^-1 w)``, as an envmap's ``to_world``); the coefficients are
        rotated (:func:`harness.sh.rotation.rotate_coefficients`), the transfer
        is reused as is.
        """
        c, _ = self._coefficients(coefficients, rotation)
        if c.ndim == 2:
            return self._apply_points(self.matrix, c[:, :, None])[0].T
        return np.transpose(self._apply_points(self.matrix, c), (2, 1, 0))

    def noise_variance(self, coefficients, rotation=None, *, point_major: bool = False) -> np.ndarray | None:
        """Variance estimate (M, 3) or (M, 3, P) of :meth:`shade` from the transfer's MC noise; None if exact.
        ``point_major``: of a batch, (P, 3, M) like :meth:`shade_points`."""
        if self.difference is None:
            return None
        c, _ = self._coefficients(coefficients, rotation)
        d = self._apply_points(self.difference, c if c.ndim == 3 else c[:, :, None])
        d *= d
        if point_major:
            return d
        return d[0].T if c.ndim == 2 else np.transpose(d, (2, 1, 0))


def unshadowed_transfer(gbuffer, degree: int) -> Transfer:
    """T = albedo / pi * Ahat_l Y_i(n), basis by the Dr.Jit evaluator, averaged over sub-samples."""
    import drjit as dr

    from ..sh.basis import sh_basis_dr
    from ..sh.convolution import clamped_cosine_per_coefficient

    k = n_coefficients(degree)
    m, s = gbuffer.n_covered, gbuffer.samples_per_pixel
    if m == 0:
        return Transfer(np.zeros((3, 0, k), np.float32))
    terms = sh_basis_dr(gbuffer.normals_dr(), degree)
    dr.eval(*terms)
    basis = np.stack([np.asarray(t, dtype=np.float32) for t in terms], axis=-1).reshape(m, s, k)
    scale = (clamped_cosine_per_coefficient(degree) / math.pi).astype(np.float32)
    matrix = np.einsum("msk,msc->cmk", basis * scale, gbuffer.albedo) / np.float32(s)
    return Transfer(np.ascontiguousarray(matrix, dtype=np.float32), "unshadowed")
