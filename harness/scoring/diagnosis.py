"""Which known mistake turns the true SH lighting into a prediction (interface; hypotheses follow)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Diagnosis:
    """The best hypothesis for ``prediction ~ H(truth)``; see :func:`diagnose_prediction`."""

    hypothesis: str
    description: str
    parameters: dict
    given: float
    residual: float
    residual_per_band: tuple
    unexplained: bool
    noise: float
    candidates: tuple = field(default=())

    @property
    def improvement(self) -> float:
        return self.given / self.residual if self.residual > 0 else float("inf")

    @property
    def explained_fraction(self) -> float:
        return 1.0 - (self.residual / self.given) ** 2 if self.given > 0 else 0.0

    def warning(self) -> str:
        return ""


def diagnose_prediction(prediction_coefficients, truth_coefficients, *, truth_env=None, convention=None,
                        noise=None) -> Diagnosis:
    raise NotImplementedError
