"""Shading a G-buffer: SH irradiance, and the SH-reconstructed environment as background.

Lambertian outgoing radiance ``L_o = albedo / pi * E(n)`` [W m^-2 sr^-1],
with ``E(n) = sum_l Ahat_l sum_m L_lm Y_lm(n)`` evaluated by the fused Dr.Jit
kernel of :mod:`harness.sh.evaluate` in one pass over every sub-sample of every
covered pixel. Coefficients go to the kernel as a Dr.Jit array, so a sweep
shading many coefficient sets of one degree compiles the kernel once.
"""

from __future__ import annotations

import math

import numpy as np

from .gbuffer import GBuffer


def coefficient_values(coefficients) -> np.ndarray:
    """Radiance SH coefficients ((L+1)^2, 3) float64 from SHCoefficients or an array."""
    values = getattr(coefficients, "values", coefficients)
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2 or values.shape[1] != 3:
        raise ValueError(f"coefficients must have shape ((L+1)^2, 3), got {values.shape}")
    return values


def _to_numpy(channels) -> np.ndarray:
    from ..sh.evaluate import eval_wide

    eval_wide(*channels)
    return np.stack([np.asarray(c, dtype=np.float32) for c in channels], axis=-1)


def sh_irradiance(gbuffer: GBuffer, coefficients) -> np.ndarray:
    """SH irradiance E(n) [W m^-2] at every sub-sample: (M, S, 3) float32."""
    from ..sh.evaluate import evaluate_dr

    values = coefficient_values(coefficients)
    if gbuffer.n_covered == 0:
        return np.zeros((0, gbuffer.samples_per_pixel, 3), np.float32)
    channels = evaluate_dr(gbuffer.normals_dr(), values, convolve=True)
    return _to_numpy(channels).reshape(gbuffer.n_covered, gbuffer.samples_per_pixel, 3)


def shade_irradiance(gbuffer: GBuffer, irradiance) -> np.ndarray:
    """Image (H, W, 3) float32 of ``albedo / pi * E`` for irradiance (M, S, 3) or (M S, 3).

    Sub-samples are averaged per pixel (the box filter); uncovered pixels are 0.
    """
    e = np.asarray(irradiance, dtype=np.float32).reshape(gbuffer.n_covered, gbuffer.samples_per_pixel, 3)
    radiance = (gbuffer.albedo * e).mean(axis=1) * np.float32(1.0 / math.pi)
    return gbuffer.scatter(radiance)


def shade_sh(gbuffer: GBuffer, coefficients) -> np.ndarray:
    """SH-shaded image (H, W, 3) float32 [W m^-2 sr^-1]; zero outside ``gbuffer.mask``.

    Parameters
    ----------
    gbuffer : GBuffer
    coefficients : SHCoefficients or array ((L+1)^2, 3)
        Radiance coefficients L_lm, world frame (``harness.conventions``).
    """
    from ..sh.evaluate import evaluate_dr

    values = coefficient_values(coefficients)
    if gbuffer.n_covered == 0:
        return np.zeros((gbuffer.height, gbuffer.width, 3), np.float32)
    e = evaluate_dr(gbuffer.normals_dr(), values, convolve=True)
    a = gbuffer.albedo_dr()
    inv_pi = 1.0 / math.pi
    # albedo / pi * E fused into the same kernel as the SH evaluation
    channels = [e[0] * a.x * inv_pi, e[1] * a.y * inv_pi, e[2] * a.z * inv_pi]
    out = _to_numpy(channels).reshape(gbuffer.n_covered, gbuffer.samples_per_pixel, 3).mean(axis=1)
    return gbuffer.scatter(out)


def sh_background(gbuffer: GBuffer, coefficients) -> np.ndarray:
    """SH-reconstructed environment L'(s) (H, W, 3) along each pixel-centre view ray."""
    from ..sh.evaluate import radiance

    values = coefficient_values(coefficients)
    d = gbuffer.view_directions.reshape(-1, 3)
    return radiance(d, values).reshape(gbuffer.height, gbuffer.width, 3)


def environment_background(gbuffer: GBuffer, env) -> np.ndarray:
    """The true environment L(s) (H, W, 3) along each pixel-centre view ray."""
    d = gbuffer.view_directions.reshape(-1, 3)
    return env.eval(d).astype(np.float32).reshape(gbuffer.height, gbuffer.width, 3)


def beauty_sh(gbuffer: GBuffer, coefficients, image=None) -> np.ndarray:
    """SH render over the SH-reconstructed environment (the seed paper's Fig. 1).

    Covered pixels show ``image`` (default :func:`shade_sh`), the others L'(s).
    """
    shaded = shade_sh(gbuffer, coefficients) if image is None else image
    background = sh_background(gbuffer, coefficients)
    return np.where(gbuffer.mask[..., None], shaded, background).astype(np.float32)


def beauty_ground_truth(ground_truth, gbuffer: GBuffer, env) -> np.ndarray:
    """GT composited over the true environment: ``rgb + (1 - alpha) L(s)``.

    Mitsuba's RGB with ``hide_emitters`` is premultiplied by coverage, so this
    is the 'over' operator.
    """
    background = environment_background(gbuffer, env)
    alpha = ground_truth.alpha[..., None]
    return (ground_truth.image + (1.0 - alpha) * background).astype(np.float32)
