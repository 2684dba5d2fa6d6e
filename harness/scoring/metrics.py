"""Image metrics of lighting estimates, as the lighting-estimation field reports them.

Every metric compares a reference image ``truth`` (rendered under the true
lighting) with an estimate ``estimate`` (rendered under the predicted
lighting) over the pixels of a mask, with the RGB channels pooled. Images are
linear radiance [W m^-2 sr^-1] under the ``shbench`` protocol, and renders
under tone-mapped maps under ``stylelight`` (:mod:`.protocols`), which also
uses StyleLight's own normalisation of the same formulas
(:func:`image_metrics_batch`'s ``convention="stylelight"``).

With ``y`` the truth and ``x`` the estimate over the M masked pixels (M x 3
values):

* ``rmse``      = sqrt(mean((x - y)^2));
* ``rel_rmse``  = rmse / sqrt(mean(y^2)) (relative RMSE);
* ``si_rmse``   = rmse of ``s x`` with the closed-form least-squares scale
  ``s = <y, x> / <x, x>`` (the scale-invariant RMSE of StyleLight's
  evaluation; ``s`` = 1 when ``x`` is all zero);
* ``angular_error`` = mean over pixels of the angle between the RGB vectors
  ``x_p`` and ``y_p`` [degrees], computed as ``atan2(|x_p x y_p|, x_p . y_p)``
  (accurate at small angles, where ``arccos`` of the normalised dot is not);
  a pixel where either vector is zero has no direction and is left out of
  the mean (NaN when no pixel is left);
* ``psnr`` = 10 log10(peak^2 / mse) [dB]. Peak convention: ``peak`` is the
  largest value of the truth over the mask (all channels) unless given; for
  linear HDR images that is the truth's own brightest pixel (as
  :func:`harness.metrics.error_statistics` does), for tone-mapped images the
  protocol passes ``peak = 1``. Infinite where mse = 0.

Over a set of predictions (:func:`summarize`): mean, median and a 95 %
percentile-bootstrap interval of the mean (9999 resamples with replacement
drawn by ``numpy.random.default_rng(BOOTSTRAP_SEED)``, in chunks so that a
set of thousands needs little memory; the interval of
``scipy.stats.bootstrap(method="percentile")``, drawn independently).

>>> import numpy as np
>>> y = np.ones((4, 4, 3)); x = 2 * y
>>> round(si_rmse(y, x), 12), round(rmse(y, x), 12)
(0.0, 1.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

METRICS = ("rmse", "rel_rmse", "si_rmse", "angular_error", "psnr")
"""The per-image metrics, in the column order of the results."""

UNITS = {"rmse": "radiance", "rel_rmse": "fraction", "si_rmse": "radiance", "angular_error": "degrees",
         "psnr": "dB"}
BOOTSTRAP_SEED = 20261224
BOOTSTRAP_RESAMPLES = 9999
CONFIDENCE = 0.95


def _masked(image, mask) -> np.ndarray:
    """(M, 3) float64 values of ``image`` ((H, W, 3) or already (M, 3)) at ``mask`` ((H, W) bool or None)."""
    a = np.asarray(image, dtype=np.float64)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if a.shape[:-1] != mask.shape:
            raise ValueError(f"mask of shape {mask.shape} does not match the image's {a.shape[:-1]}")
        a = a[mask]
    if a.shape[-1] != 3:
        raise ValueError(f"images must have 3 (RGB) channels last, got shape {a.shape}")
    return a.reshape(-1, 3)


def _pair(truth, estimate, mask):
    y, x = _masked(truth, mask), _masked(estimate, mask)
    if y.shape != x.shape:
        raise ValueError(f"truth {y.shape} and estimate {x.shape} differ in shape")
    return y, x


def rmse(truth, estimate, mask=None) -> float:
    """Root mean squared error over the mask, RGB pooled (the images' units)."""
    y, x = _pair(truth, estimate, mask)
    return float(np.sqrt(np.mean((x - y) ** 2))) if y.size else math.nan


def relative_rmse(truth, estimate, mask=None) -> float:
    """rmse / rms(truth) (NaN where the truth is all zero)."""
    y, x = _pair(truth, estimate, mask)
    scale = math.sqrt(float(np.mean(y * y))) if y.size else 0.0
    return rmse(y, x) / scale if scale > 0 else math.nan


def scale_invariant_scale(truth, estimate, mask=None) -> float:
    """The least-squares scale ``<y, x> / <x, x>`` that brings the estimate closest to the truth (1 if x = 0)."""
    y, x = _pair(truth, estimate, mask)
    xx = float(np.sum(x * x))
    return float(np.sum(y * x)) / xx if xx > 0 else 1.0


def si_rmse(truth, estimate, mask=None) -> float:
    """Scale-invariant RMSE: rmse(truth, s * estimate) with s = :func:`scale_invariant_scale`."""
    y, x = _pair(truth, estimate, mask)
    return rmse(y, scale_invariant_scale(y, x) * x)


def angular_error(truth, estimate, mask=None) -> float:
    """Mean per-pixel angle between the RGB vectors of truth and estimate [degrees] (zero pixels left out)."""
    y, x = _pair(truth, estimate, mask)
    return float(_angular(y[None], x[None])[0])


def psnr(truth, estimate, mask=None, *, peak: float | None = None) -> float:
    """10 log10(peak^2 / mse) [dB]; ``peak`` defaults to the truth's largest masked value."""
    y, x = _pair(truth, estimate, mask)
    return float(_psnr(np.mean((x - y) ** 2, axis=(0, 1))[None], float(y.max()) if peak is None else peak)[0])


def _pixel_angles(y: np.ndarray, x: np.ndarray):
    """(angle [degrees], defined) (P, M) per pixel of (P, M, 3) estimates against (1 or P, M, 3) truths;
    a pixel is defined where neither RGB vector is zero."""
    y = np.broadcast_to(y, x.shape)
    cross = np.cross(x, y)
    sin = np.sqrt(np.einsum("pmc,pmc->pm", cross, cross))
    cos = np.einsum("pmc,pmc->pm", x, y)
    defined = (np.einsum("pmc,pmc->pm", x, x) > 0) & (np.einsum("pmc,pmc->pm", y, y) > 0)
    return np.degrees(np.arctan2(sin, cos)), defined


def _angular(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(P,) mean angle [degrees] over the defined pixels of (P, M, 3) estimates against (1 or P, M, 3) truths."""
    angle, defined = _pixel_angles(y, x)
    count = defined.sum(axis=1)
    total = np.where(defined, angle, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _psnr(mse: np.ndarray, peak: float) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.where(mse > 0, 10.0 * np.log10(peak * peak / np.where(mse > 0, mse, 1.0)), np.inf)


CONVENTIONS = ("shbench", "stylelight")


def image_metrics_batch(truth, estimates, *, peak: float | None = None,
                        convention: str = "shbench") -> dict[str, np.ndarray]:
    """Every metric of :data:`METRICS` for P estimates of one truth, vectorised.

    Parameters
    ----------
    truth : array_like (M, 3)
        Masked reference pixels (float64 internally).
    estimates : array_like (P, M, 3)
        Masked estimate pixels, the same pixels in the same order.
    peak : float, optional
        PSNR peak; default the truth's largest value (see the module docstring).
    convention : str
        ``shbench`` (the module docstring's definitions, RGB pooled) or
        ``stylelight``: StyleLight's ``evaluation/fast_rmse.py``, where the
        squared errors summed over pixels *and* channels are divided by the
        number of pixels (``rmse``, ``si_rmse`` and ``truth_rms`` are sqrt(3)
        times the pooled ones; ``rel_rmse`` is unchanged), and the angular
        error is the mean over all M pixels of the angle capped at 90 degrees
        (their ``arccos(clip(cos, 0, 1))``), a pixel where either vector is
        zero counting 0 degrees (their ``nan_to_num``). ``psnr`` keeps the
        per-value MSE (not in their evaluation).

    Returns
    -------
    dict of str to ndarray (P,) float64, plus ``scale`` (the si-RMSE scale s)
    and ``truth_rms`` (float: the truth's RMS in the same normalisation as ``rmse``).
    """
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {', '.join(CONVENTIONS)}, got {convention!r}")
    y = np.asarray(truth, dtype=np.float64)
    x = np.asarray(estimates, dtype=np.float64)
    if x.ndim == 2:
        x = x[None]
    if y.ndim != 2 or y.shape[1] != 3 or x.shape[1:] != y.shape:
        raise ValueError(f"truth must be (M, 3) and estimates (P, M, 3) over the same pixels, got {y.shape} "
                         f"and {x.shape}")
    n = y.size
    norm = y.shape[0] if convention == "stylelight" else n  # fast_rmse.py divides by the pixels, not the values
    diff = x - y
    sse = np.einsum("pmc,pmc->p", diff, diff)
    mse = sse / max(norm, 1)
    rms_y = math.sqrt(float(np.sum(y * y)) / norm) if n else 0.0
    xx = np.einsum("pmc,pmc->p", x, x)
    yx = np.einsum("mc,pmc->p", y, x)
    scale = np.where(xx > 0, yx / np.where(xx > 0, xx, 1.0), 1.0)
    # ||y - s x||^2 = ||y||^2 - 2 s <y, x> + s^2 ||x||^2, computed directly (no cancellation at s = 1)
    residual = x * scale[:, None, None] - y
    si_mse = np.einsum("pmc,pmc->p", residual, residual) / max(norm, 1)
    top = float(y.max()) if (peak is None and n) else (1.0 if peak is None else float(peak))
    if convention == "stylelight":
        angular = _angular_capped(y[None], x)
    else:
        angular = _angular(y[None], x)
    return {"rmse": np.sqrt(mse), "rel_rmse": np.sqrt(mse) / rms_y if rms_y > 0 else np.full(mse.shape, np.nan),
            "si_rmse": np.sqrt(si_mse), "angular_error": angular, "psnr": _psnr(sse / max(n, 1), top),
            "scale": scale, "truth_rms": rms_y}


def _angular_capped(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(P,) StyleLight's angular error: mean over all pixels of min(angle, 90°), undefined pixels 0° [degrees]."""
    angle, defined = _pixel_angles(y, x)
    return np.where(defined, np.minimum(angle, 90.0), 0.0).sum(axis=1) / max(x.shape[1], 1)


@dataclass(frozen=True)
class SetSummary:
    """A metric over a set of predictions.

    ``low``/``high``: the 95 % bootstrap interval of the mean (None with fewer
    than 2 finite values, or when every value is the same).
    """

    n: int
    mean: float
    median: float
    low: float | None
    high: float | None

    def to_json(self) -> dict:
        return {"n": self.n, "mean": self.mean, "median": self.median, "ci95_low": self.low, "ci95_high": self.high}


def summarize(values, *, seed: int = BOOTSTRAP_SEED, confidence: float = CONFIDENCE,
              resamples: int = BOOTSTRAP_RESAMPLES) -> SetSummary:
    """Mean, median and the bootstrap interval of the mean of ``values`` (non-finite values left out)."""
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        return SetSummary(0, math.nan, math.nan, None, None)
    mean, median = float(v.mean()), float(np.median(v))
    if v.size < 2 or np.all(v == v[0]):
        return SetSummary(int(v.size), mean, median, None, None)
    rng = np.random.default_rng(seed)
    means = np.empty(int(resamples))
    chunk = max(1, (1 << 22) // v.size)  # resamples per pass: about 4M indices in memory at once
    for start in range(0, means.size, chunk):
        stop = min(means.size, start + chunk)
        means[start:stop] = v[rng.integers(0, v.size, size=(stop - start, v.size))].mean(axis=1)
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(means, [tail, 100.0 - tail])
    return SetSummary(int(v.size), mean, median, float(low), float(high))


def format_metric(value: float, metric: str, *, floor: float = 0.0) -> str:
    """``value`` for a table; at or below ``floor`` (the references' own resolution) a bound, never 0.

    ``floor`` is in the metric's units (for ``rel_rmse`` a fraction): an error
    the references cannot resolve is written ``< floor`` (``> floor dB`` for
    PSNR, where ``floor`` is then the PSNR the resolution allows).
    """
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    if metric == "psnr":
        if not math.isfinite(value) or (floor and value >= floor):
            return f"> {floor:.1f} dB" if floor else "> 300 dB"
        return f"{value:.2f} dB"
    if floor > 0 and value <= floor:
        return f"< {_short(floor * 100, '%') if metric == 'rel_rmse' else _short(floor, _unit(metric))}"
    if metric == "rel_rmse":
        return _short(value * 100, "%")
    return _short(value, _unit(metric))


def _unit(metric: str) -> str:
    return "°" if metric == "angular_error" else ""


def _short(value: float, unit: str) -> str:
    if value == 0:
        return f"0{unit}"
    if abs(value) >= 0.01 and abs(value) < 1e4:
        return f"{value:.3g}{unit}" if abs(value) < 100 else f"{value:.1f}{unit}"
    return f"{value:.1e}{unit}"
