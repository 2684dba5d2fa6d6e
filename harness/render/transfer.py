"""Per-pixel light transport as a linear map of the lighting coefficients.

Every diffuse shading model the harness compares is linear in the SH lighting
coefficients c (K, 3): pixel radiance ``L_o[p, ch] = sum_i T[p, i, ch] c[i, ch]``.

* unshadowed (classic SH irradiance): ``T[p, i, ch] = albedo_ch / pi * Ahat_l Y_i(n)``
  — what :func:`harness.render.shade_sh` evaluates per coefficient set;
* shadowed / interreflected PRT (Sloan et al. 2002): the same form with
  visibility and bounces folded into T.

T is averaged over a pixel's sub-samples (linear, so exact), and then a
whole batch of coefficient sets shades in one GEMM per channel: this is how a
sweep shades thousands of points per second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..conventions import degree_of, n_coefficients


@dataclass(frozen=True, eq=False)
class Transfer:
    """Transfer matrices of the covered pixels of a G-buffer.

    Attributes
    ----------
    matrix : ndarray (3, M, K) float32
        ``matrix[ch, p, i]``: radiance [W m^-2 sr^-1] of channel ch of pixel p
        per unit coefficient i (channel-major so each channel is one GEMM).
    kind : {"unshadowed", "shadowed", "interreflected"}
    """

    matrix: np.ndarray
    kind: str = "unshadowed"

    @property
    def degree(self) -> int:
        return degree_of(self.matrix.shape[2])

    def shade(self, coefficients) -> np.ndarray:
        """Pixel radiance (M, 3) for coefficients (K', 3), or (M, 3, P) for a batch (K', 3, P).

        K' <= K: missing higher bands count as zero (truncation).
        """
        c = np.asarray(coefficients, dtype=np.float32)
        k = c.shape[0]
        if k > self.matrix.shape[2]:
            raise ValueError(f"transfer has degree {self.degree}, coefficients degree {degree_of(k)}")
        t = self.matrix[:, :, :k]
        if c.ndim == 2:
            return np.stack([t[ch] @ c[:, ch] for ch in range(3)], axis=1)
        return np.stack([t[ch] @ c[:, ch, :] for ch in range(3)], axis=1)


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
