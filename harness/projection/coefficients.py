"""The typed result of every projection."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..conventions import SH_CONVENTION, degree_of, n_coefficients


@dataclass(frozen=True, eq=False)
class SHCoefficients:
    """Radiance SH coefficients of an environment.

    Attributes
    ----------
    values : ndarray ((degree+1)^2, 3) float64
        L_lm per RGB channel [W m^-2 sr^-1], basis of ``harness.conventions``
        (real, no Condon-Shortley phase, +Z polar, world frame, l(l+1)+m).
    method : {"quadrature", "mc", "cubemap", "external"}
    sampler : MC sampler name, or None
    n_samples : MC sample count, or None
    seed : MC seed, or None
    """

    values: np.ndarray
    method: str = "quadrature"
    sampler: str | None = None
    n_samples: int | None = None
    seed: int | None = None

    def __post_init__(self):
        v = np.array(self.values, dtype=np.float64)
        if v.ndim == 1:
            v = v[:, None]
        degree_of(v.shape[0])
        v.setflags(write=False)
        object.__setattr__(self, "values", v)

    @property
    def degree(self) -> int:
        return degree_of(self.values.shape[0])

    def truncated(self, degree: int) -> "SHCoefficients":
        if degree > self.degree:
            raise ValueError(f"cannot truncate degree {self.degree} coefficients to {degree}")
        return replace(self, values=self.values[: n_coefficients(degree)])

    def to_json(self) -> dict:
        return {
            "degree": self.degree,
            "method": self.method,
            "sampler": self.sampler,
            "samples": self.n_samples,
            "seed": self.seed,
            "convention": SH_CONVENTION,
            "coefficients": self.values.tolist(),
        }
