"""SH mathematics: basis, clamped-cosine convolution, fused Dr.Jit evaluation."""

from .basis import sh_basis, sh_basis_dr
from .convolution import (
    clamped_cosine_coefficient,
    clamped_cosine_per_coefficient,
    irradiance_coefficients,
    ramamoorthi_hanrahan_irradiance,
    truncation_bound,
)
from .evaluate import irradiance, irradiance_dr, radiance, shade_lambertian, shade_lambertian_dr

__all__ = [
    "sh_basis",
    "sh_basis_dr",
    "clamped_cosine_coefficient",
    "clamped_cosine_per_coefficient",
    "irradiance_coefficients",
    "ramamoorthi_hanrahan_irradiance",
    "truncation_bound",
    "irradiance",
    "irradiance_dr",
    "radiance",
    "shade_lambertian",
    "shade_lambertian_dr",
]
