"""Glossy shading as a linear map of the radiance SH coefficients: transfers for a whole degree sweep.

Every SH glossy method of :mod:`harness.render.glossy_shading` is linear in the
radiance coefficients ``L_lm``, so, like the diffuse transfer of
:mod:`harness.render.transfer`, it is a per-pixel matrix ``T[ch, p, k]``
averaged over the pixel's sub-samples; one GEMM per channel then shades every
degree of a sweep at once (missing higher bands count as zero: truncation).

``zonal`` (and its dominant-direction variants)::

    T[ch, p, k] = mean_s  A(n . wo_s, alpha) Lambda_l(k)(alpha) Y_k(d_s)

with ``d_s = normalize(n + t (r_s - n))`` the method's lookup direction of
sub-sample s, ``r_s = reflect(-wo_s, n)``, ``A`` the DFG albedo of Mitsuba's
separable-Smith GGX (:mod:`harness.materials.dfg`; 0 where ``n . wo <= 0``,
as the one-sided BSDF) and ``Lambda_l`` the GGX lobe's zonal coefficients
(:mod:`harness.materials.lobes`). It computes exactly what
:func:`harness.render.glossy_shading.glossy_radiance` computes per coefficient
set (a fused Dr.Jit kernel each), which is the independent check of this one.
"""

from __future__ import annotations

import numpy as np

from ..conventions import n_coefficients
from .transfer import Transfer


def lookup_directions(gbuffer, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(d, mu): the lookup directions (M, S, 3) float32 ``normalize(n + t (r - n))`` and ``mu = n . wo`` (M, S).

    World frame; ``r = 2 (n . wo) n - wo`` is the reflection of the direction
    towards the camera, ``t = 1`` looks up along it.
    """
    n = gbuffer.normals.astype(np.float64)
    wo = gbuffer.outgoing_directions().astype(np.float64)
    mu = np.einsum("msi,msi->ms", n, wo)
    r = 2.0 * mu[..., None] * n - wo
    d = n + t * (r - n)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d.astype(np.float32), mu


def zonal_transfer(gbuffer, *, method: str, alpha: float, degree: int, dfg=None, lobe=None) -> Transfer:
    """The transfer (3, M, (degree+1)^2) of a zonal glossy method of a white GGX reflector (F = 1).

    Parameters
    ----------
    gbuffer : GBuffer
        Covered pixels' shading normals and camera rays (world frame).
    method : {"zonal", "zonal-frostbite", "zonal-filament"}
        The lookup direction (:data:`harness.render.glossy_shading.GLOSSY_METHODS`).
    alpha : float in [0, 1]
        Mitsuba's GGX alpha; 0 is the mirror (Lambda_l = 1, A = 1).
    degree : int
        Highest SH degree of the transfer.
    dfg, lobe
        As :func:`harness.render.glossy_shading.shade_glossy_dr` (defaults: Mitsuba's
        separable-Smith DFG table, the GGX zonal coefficients).
    """
    from ..sh.basis import sh_basis_dr
    from ..sh.evaluate import eval_wide
    from .. import backend
    from .glossy_shading import _default_dfg, glossy_method, zonal_scales

    spec = glossy_method(method)
    if spec.lighting != "sh":
        raise ValueError(f"glossy method {method!r} reads the envmap, not its SH: it has no transfer")
    k = n_coefficients(degree)
    m, s = gbuffer.n_covered, gbuffer.samples_per_pixel
    if m == 0:
        return Transfer(np.zeros((3, 0, k), np.float32), "glossy")
    d, mu = lookup_directions(gbuffer, spec.direction_weight(alpha))
    if alpha == 0.0:
        albedo = (mu > 0).astype(np.float64)
    else:
        table = _default_dfg() if dfg is None else dfg
        albedo = np.where(mu > 0, table.albedo(np.clip(mu, 0.0, 1.0), np.full_like(mu, alpha)), 0.0)
    arrays = backend.array_types()
    terms = sh_basis_dr(arrays.Array3f(backend.aligned(d.reshape(-1, 3).T)), degree)
    eval_wide(*terms)
    basis = np.stack([np.asarray(term, dtype=np.float32) for term in terms], axis=-1).reshape(m, s, k)
    scales = np.repeat(zonal_scales(alpha, degree, lobe), 2 * np.arange(degree + 1) + 1).astype(np.float32)
    matrix = np.einsum("msk,ms->mk", basis * scales, albedo.astype(np.float32)) / np.float32(s)
    matrix = np.ascontiguousarray(np.broadcast_to(matrix, (3, m, k)), dtype=np.float32)
    return Transfer(matrix, "glossy", provenance={"method": method, "alpha": float(alpha), "degree": degree})
