"""What the gate measures a group with: the group's judged pixels and the noise-debiased error of an estimate.

Shared by the measurements (:mod:`harness.gate.measure`) and the glossy rule
(:mod:`harness.gate.glossy`), which import them from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .config import Lighting, SceneRef


@dataclass
class Group:
    """One (scene, lighting) pair: its ground truth, G-buffer and judged pixels."""

    scene: SceneRef
    lighting: Lighting
    spec: object
    env: object
    gt: object
    gbuffer: object
    mask: np.ndarray  # (H, W) pixels covered in both the GT and the G-buffer
    judged: np.ndarray  # indices into the G-buffer's covered pixels of the mask's pixels
    y: np.ndarray  # (M, 3) float64 GT radiance of the judged pixels
    var: np.ndarray  # (M, 3) float64 its per-pixel variance (two halves)
    seconds: dict = field(default_factory=dict)
    material: str | None = None  # a glossy group's material string; None: the scene's own (diffuse)

    @property
    def label(self) -> str:
        text = f"{self.scene.label}/{self.lighting.label}"
        return text if self.material is None else f"{text} {self.material}"

    @property
    def floor(self) -> float:
        """GT noise floor: sqrt(mean sigma^2) / rms(GT) (relative RMS)."""
        return math.sqrt(float(self.var.mean()) / float((self.y * self.y).mean()))

    @property
    def rotation(self) -> np.ndarray:
        """World rotation the scene applies to the lighting (3, 3)."""
        return self.spec.environment_rotation


@dataclass(frozen=True)
class ErrorPoint:
    """Noise-debiased error statistics of one estimate against a group's GT (pooled RGB).

    Two standard errors of ``mse_debiased``, for two questions:

    * ``mse_stderr`` -- :mod:`harness.metrics`' spread of the per-pixel terms
      over sqrt(pixels). Under "estimate = truth" the terms are pure GT noise,
      so ``z = mse_debiased / mse_stderr`` is the validation test statistic.
      Once the error has structure (it does for SH) the spread is mostly that
      structure, not noise, and overstates how much a re-render would move.
    * ``mse_noise_stderr`` -- how much ``mse_debiased`` moves when only the GT
      noise is drawn again (another seed, another variant): per pixel
      ``Var[(x - y)^2 - s^2] = 4 (x - t)^2 sigma^2 + 4 sigma^4`` (Gaussian GT
      noise; ``2 sigma^4`` each from ``y``'s noise and from the two-halves
      estimate ``s^2``), channels taken as fully correlated (an upper bound).
      This is the yardstick of the accuracy limits and of the regression rule.
    """

    rel_rmse: float
    rel_rmse_debiased: float
    mse_debiased: float
    mse_stderr: float
    mse_noise_stderr: float
    mean_square: float  # mean GT^2 (the normalisation of every relative number)
    floor: float
    z: float

    @property
    def rel_stderr(self) -> float:
        """GT-noise standard error of rel_rmse_debiased (delta method, regularised where the error is ~0)."""
        se = self.mse_noise_stderr
        e = max(math.sqrt(max(self.mse_debiased, 0.0)), math.sqrt(max(se, 0.0)))
        return se / (2.0 * e * math.sqrt(self.mean_square)) if e > 0 else 0.0

    def to_dict(self) -> dict:
        return {"rel_rmse": self.rel_rmse, "rel_rmse_debiased": self.rel_rmse_debiased,
                "mse_debiased": self.mse_debiased, "mse_stderr": self.mse_stderr,
                "mse_noise_stderr": self.mse_noise_stderr, "rel_stderr": self.rel_stderr,
                "gt_noise_rel_rmse": self.floor, "z": self.z}


def error_point(group: Group, estimate: np.ndarray) -> ErrorPoint:
    """Statistics of a judged-pixel estimate (M, 3) against the group's GT."""
    return error_points(group, np.asarray(estimate)[..., None])[0]


def error_points(group: Group, estimates: np.ndarray) -> list[ErrorPoint]:
    """Statistics of a batch of estimates (M, 3, P) of the judged pixels."""
    from ..metrics import error_statistics_batch

    s = error_statistics_batch(group.y, estimates, group.var)
    mean_square = float((group.y * group.y).mean())
    var = group.var[..., None]
    excess = np.maximum((estimates - group.y[..., None]) ** 2 - var, 0.0)  # (x - t)^2 estimated
    per_pixel = np.sqrt(4.0 * excess * var + 4.0 * var * var).mean(axis=1) ** 2  # (M, P)
    noise_se = np.sqrt(per_pixel.sum(axis=0)) / per_pixel.shape[0]
    return [ErrorPoint(float(s["rel_rmse"][p]), float(s["rel_rmse_debiased"][p]), float(s["mse_debiased"][p]),
                       float(s["mse_debiased_stderr"][p]), float(noise_se[p]), mean_square,
                       float(s["gt_noise_rel_rmse"][p]), float(s["debiased_z"][p]))
            for p in range(estimates.shape[-1])]


class ReferenceBounds:
    """What a point judged against a noiseless reference of stated accuracy says of its errors.

    For the dataclasses with ``errors`` (degree -> relative RMS error against
    the reference) and ``accuracy`` (the reference's own stated relative RMS
    accuracy): the exact irradiance points and the glossy points.
    """

    errors: dict
    accuracy: float

    def resolved(self, degree: int, fraction: float) -> bool:
        """The reference's accuracy is at most ``fraction`` of the error at ``degree``."""
        return self.accuracy <= fraction * self.errors[degree]

    def upper(self, degree: int) -> float:
        """Upper bound of the true error: measured plus the reference's accuracy."""
        return self.errors[degree] + self.accuracy
