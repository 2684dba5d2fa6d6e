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


TRANSFER_KINDS = ("unshadowed", "shadowed", "interreflected", "glossy")


@dataclass(frozen=True, eq=False)
class Transfer:
    """Transfer matrices of the covered pixels of a G-buffer.

    Attributes
    ----------
    matrix : ndarray (3, M, K) float32
        ``matrix[ch, p, i]``: radiance [W m^-2 sr^-1] of channel ch of pixel p
        per unit coefficient i (channel-major so each channel is one GEMM).
        World frame, the basis of :mod:`harness.conventions`.
    kind : {"unshadowed", "shadowed", "interreflected", "glossy"}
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
    def _apply(t, c) -> np.ndarray:
        if c.ndim == 2:
            return np.stack([t[ch] @ c[:, ch] for ch in range(3)], axis=1)
        return np.stack([t[ch] @ c[:, ch, :] for ch in range(3)], axis=1)

    def shade(self, coefficients, rotation=None) -> np.ndarray:
        """Pixel radiance (M, 3) for coefficients (K', 3), or (M, 3, P) for a batch (K', 3, P).

        K' <= K: missing higher bands count as zero (truncation).
        ``rotation`` (3, 3), optional: shade the lighting rotated by it
        (``f(R^-1 w)``, as an envmap's ``to_world``); the coefficients are
        rotated (:func:`harness.sh.rotation.rotate_coefficients`), the transfer
        is reused as is.
        """
        c, k = self._coefficients(coefficients, rotation)
        return self._apply(self.matrix[:, :, :k], c)

    def noise_variance(self, coefficients, rotation=None) -> np.ndarray | None:
        """Variance estimate (M, 3) or (M, 3, P) of :meth:`shade` from the transfer's MC noise; None if exact."""
        if self.difference is None:
            return None
        c, k = self._coefficients(coefficients, rotation)
        d = self._apply(self.difference[:, :, :k], c)
        return d * d


def unshadowed_transfer(gbuffer, degree: int) -> Transfer:
    """T = albedo / pi * Ahat_l Y_i(n), basis by the Dr.Jit evaluator, averaged over sub-samples."""
    from ..sh.basis import sh_basis_dr
    from ..sh.convolution import clamped_cosine_per_coefficient
    from ..sh.evaluate import eval_wide

    k = n_coefficients(degree)
    m, s = gbuffer.n_covered, gbuffer.samples_per_pixel
    if m == 0:
        return Transfer(np.zeros((3, 0, k), np.float32))
    terms = sh_basis_dr(gbuffer.normals_dr(), degree)
    eval_wide(*terms)  # K outputs a lane: whole-line stores (3-6x faster on AVX2, the same bits)
    basis = np.stack([np.asarray(t, dtype=np.float32) for t in terms], axis=-1).reshape(m, s, k)
    scale = (clamped_cosine_per_coefficient(degree) / math.pi).astype(np.float32)
    matrix = np.einsum("msk,msc->cmk", basis * scale, gbuffer.albedo) / np.float32(s)
    return Transfer(np.ascontiguousarray(matrix, dtype=np.float32), "unshadowed")
