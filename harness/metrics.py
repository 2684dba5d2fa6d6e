"""Error metrics of an estimate against a noisy path-traced reference.

All statistics are over the pixels of ``mask`` (the covered pixels), per RGB
channel, for Rec.709 luminance, and pooled over RGB (the headline numbers).

Noise debiasing. The reference y is a Monte Carlo estimate of the truth t
with per-pixel variance sigma^2 (measured from two independent halves:
``sigma^2 ~ (A - B)^2 / 4``). For an estimate x independent of that noise,
``E[(x - y)^2] = (x - t)^2 + sigma^2``, so

    mse_debiased = mean((x - y)^2 - sigma^2)

is unbiased for the error against the truth; its standard error is the spread
of the per-pixel terms over sqrt(M) (M covered pixels; channels of a pixel are
averaged first because path-tracing noise is correlated across channels).
``rel_rmse_debiased = sqrt(max(mse_debiased, 0)) / rms(y)`` and the noise floor
``gt_noise_rel_rmse = sqrt(mean sigma^2) / rms(y)``: an estimate whose
``rel_rmse`` is near the floor is indistinguishable from the truth at this spp.

Resolution and honest display. A point is *resolved* when its debiased error
is significantly above zero: ``debiased_z >= RESOLVED_Z`` (3). An unresolved
point is shown as its one-sided 95 % upper bound,
``rel_rmse_upper = sqrt(max(mse_debiased + 1.645 stderr, 0)) / rms(y)``, as
``< 0.31 %`` (:func:`format_error`), never as ``0.00 %``.

Re-render uncertainty. ``mse_debiased_stderr`` (the pixel spread) answers
"is there any error above the noise?"; once the error has structure it
overstates how much the number moves when only the GT is rendered again.
``rel_sq_noise_stderr`` is that second quantity, the GT-noise standard error
of ``rel_sq_debiased = mse_debiased / mean(y^2)`` (the signed squared
relative error), from the per-pixel linearisation: with ``e = x - t`` and
``n`` the GT noise, ``rel_sq`` moves by ``-2 (e + rel_sq t) n / (M C mean y^2)``
plus ``(n^2 - s^2)`` terms of variance ``4 sigma^4`` (Gaussian noise: ``2
sigma^4`` each from ``y`` and from the two-halves estimate ``s^2``); estimated
per pixel without bias from the halves (:func:`_rel_sq_noise_stderr`),
channels taken as fully correlated (an upper bound). ``shbench compare`` tests
differences against it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from .conventions import rec709_luminance
from .errors import InputValueError

LUMINANCE = np.array([0.212671, 0.715160, 0.072169])
CHANNELS = ("r", "g", "b", "luminance")
# relMSE = mean((x - y)^2 / (y^2 + eps)), eps relative to the mean squared
# reference so the number does not depend on exposure (Rousselle et al. use an
# absolute 1e-2 on images of unit scale).
REL_MSE_EPSILON = 1e-2
# a point's error is resolved when debiased_z >= RESOLVED_Z (3 sigma above zero)
RESOLVED_Z = 3.0
# one-sided 95 % quantile of the normal distribution: the upper bound of an unresolved point
UPPER_BOUND_Z = 1.6448536269514722


@dataclass(frozen=True)
class ErrorStatistics:
    """Errors of one channel (or of pooled RGB) over the covered pixels.

    Attributes
    ----------
    mse, rmse, mae, max_error : float
        Of x - y [image units, W m^-2 sr^-1].
    rel_rmse : float
        ||x - y|| / ||y||.
    rel_mse : float
        mean((x - y)^2 / (y^2 + eps mean(y^2))).
    psnr : float
        10 log10(peak^2 / mse) [dB], peak = max y (HDR).
    noise_variance : float
        mean sigma^2 of the reference (NaN when unknown).
    mse_debiased, mse_debiased_stderr : float
        mean((x - y)^2 - sigma^2) and its standard error.
    rel_rmse_debiased : float
        sqrt(max(mse_debiased, 0)) / rms(y).
    gt_noise_rel_rmse : float
        sqrt(noise_variance) / rms(y): the noise floor.
    debiased_z : float
        mse_debiased / mse_debiased_stderr: ``|z| < 3`` means no error is
        detectable above the reference's noise.
    rel_rmse_upper : float
        One-sided 95 % upper bound of the error (:func:`error_upper_bound`).
    resolved : bool
        ``debiased_z >= RESOLVED_Z`` (True without a noise estimate: nothing to resolve).
    rel_sq_debiased, rel_sq_noise_stderr : float
        mse_debiased / mean(y^2) (signed) and its GT-noise standard error.
    """

    mse: float
    rmse: float
    rel_rmse: float
    rel_mse: float
    mae: float
    max_error: float
    psnr: float
    noise_variance: float
    mse_debiased: float
    mse_debiased_stderr: float
    rel_rmse_debiased: float
    gt_noise_rel_rmse: float
    debiased_z: float
    rel_rmse_upper: float = float("nan")
    resolved: bool = True
    rel_sq_debiased: float = float("nan")
    rel_sq_noise_stderr: float = float("nan")


@dataclass(frozen=True)
class Metrics:
    """Every metric of one estimate; ``to_dict()`` is the ``metrics.json`` schema.

    ``rgb`` pools the three channels (headline); ``channels`` has r, g, b and
    luminance.
    """

    n_pixels: int
    rgb: ErrorStatistics
    channels: dict = field(default_factory=dict)
    ssim: float = float("nan")
    flip: float = float("nan")
    negative_fraction: float = 0.0
    tone_map_exposure: float = float("nan")

    def __getattr__(self, name):
        # headline numbers: metrics.rmse is metrics.rgb.rmse
        if name != "rgb" and name in ErrorStatistics.__dataclass_fields__:
            return getattr(self.rgb, name)
        raise AttributeError(name)

    def to_dict(self) -> dict:
        out = {"n_pixels": self.n_pixels}
        out.update(_clean(asdict(self.rgb)))
        out.update({"ssim": _num(self.ssim), "flip": _num(self.flip),
                    "negative_fraction": self.negative_fraction,
                    "tone_map_exposure": _num(self.tone_map_exposure)})
        out["channels"] = {k: _clean(asdict(v)) for k, v in self.channels.items()}
        return out


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _clean(d: dict) -> dict:
    return {k: v if isinstance(v, bool) else _num(v) for k, v in d.items()}


def sidak_z(alpha: float, n: int) -> float:
    """Two-sided normal critical value at family-wise false-alarm rate ``alpha`` over ``n`` tests (Sidak).

    Per test ``1 - (1 - alpha)^(1/n)``; e.g. ``sidak_z(1e-3, 1) = 3.29``.
    """
    from statistics import NormalDist

    n = max(int(n), 1)
    per_test = -math.expm1(math.log1p(-alpha) / n)  # accurate for tiny alpha / n
    return NormalDist().inv_cdf(1.0 - per_test / 2.0)


# family-wise false-alarm rate of the reference-vs-Mitsuba validation of a sweep (as the gate's)
VALIDATION_ALPHA = 1e-3


def error_upper_bound(mse_debiased, stderr, mean_square, z: float = UPPER_BOUND_Z):
    """One-sided upper confidence bound of the relative RMS error (default 95 %).

    Parameters
    ----------
    mse_debiased, stderr : float or ndarray
        Debiased MSE and its standard error [image units^2].
    mean_square : float
        mean(y^2) of the reference [image units^2].
    z : float
        Normal quantile of the bound (1.645: 95 %, one-sided).

    Returns
    -------
    float or ndarray: ``sqrt(max(mse_debiased + z stderr, 0) / mean_square)``.
    """
    upper = np.maximum(np.asarray(mse_debiased, np.float64) + z * np.asarray(stderr, np.float64), 0.0)
    out = np.sqrt(upper / mean_square) if mean_square > 0 else np.full(np.shape(upper), np.nan)
    return float(out) if np.ndim(out) == 0 else out


def is_resolved(debiased_z) -> np.ndarray | bool:
    """``debiased_z >= RESOLVED_Z``; NaN (no noise estimate) counts as resolved (a noiseless reference)."""
    z = np.asarray(debiased_z, dtype=np.float64)
    out = ~(z < RESOLVED_Z)  # NaN -> True
    return bool(out) if out.ndim == 0 else out


def format_error(value, upper=None, resolved: bool = True, *, percent: bool = True) -> str:
    """The display form of a relative error: ``1.23 %`` if resolved, else ``< 0.31 %`` (its upper bound).

    Never rounds a non-zero number to ``0.00``: below 0.1 % two significant
    digits are kept (``0.0042 %``), below 0.001 % in scientific notation (``7.9e-09 %``). ``None``/NaN give ``–``. An unresolved point
    without a finite bound gives ``unresolved``.

    Parameters
    ----------
    value : float or None
        The point estimate (relative, 0.01 = 1 %).
    upper : float or None
        One-sided 95 % upper bound (``rel_rmse_upper``); shown when not resolved.
    resolved : bool
    percent : bool
        Format as a percentage (default) or as a plain number.
    """
    if not resolved:
        if upper is None or not math.isfinite(float(upper)):
            return "unresolved"
        return "< " + _format_number(float(upper), percent)
    if value is None or not math.isfinite(float(value)):
        return "–"
    return _format_number(float(value), percent)


def _format_number(value: float, percent: bool) -> str:
    v = 100.0 * value if percent else value
    unit = " %" if percent else ""
    if v == 0.0:
        return f"0{unit}"
    a = abs(v)
    if a >= 10:
        text = f"{v:.1f}"
    elif a >= 0.1:
        text = f"{v:.2f}"
    elif a >= 1e-3:  # two significant digits, never 0.00
        text = f"{v:.{max(2, 1 - math.floor(math.log10(a)))}f}"
    else:
        text = f"{v:.1e}"
    return text + unit


def _validate(reference, estimate, mask, noise_variance):
    y = np.asarray(reference, dtype=np.float64)
    x = np.asarray(estimate, dtype=np.float64)
    if y.ndim != 3 or y.shape[2] != 3:
        raise ValueError(f"reference must be an (H, W, 3) image, got shape {y.shape}")
    if x.shape != y.shape:
        raise ValueError(f"estimate shape {x.shape} differs from reference shape {y.shape}")
    m = np.ones(y.shape[:2], bool) if mask is None else np.asarray(mask, dtype=bool)
    if m.shape != y.shape[:2]:
        raise ValueError(f"mask must have shape {y.shape[:2]}, got {m.shape}")
    if not m.any():
        raise InputValueError("the shape covers no pixel of the image: check the scene's camera (position, "
                              "target, fov) and size, or raise the resolution")
    var = None
    if noise_variance is not None:
        var = np.asarray(noise_variance, dtype=np.float64)
        if var.shape != y.shape:
            raise ValueError(f"noise_variance must have shape {y.shape}, got {var.shape}")
    return y, x, m, var


def error_statistics_batch(y, x, var=None) -> dict:
    """:func:`error_statistics` for a batch of estimates at once.

    ``y`` (M,) or (M, C) reference, ``x`` (M, P) or (M, C, P) estimates (P of
    them, last axis), ``var`` like ``y`` or None. Returns a dict of
    :class:`ErrorStatistics` field names to arrays (P,).

    Computed point-major: the estimates are copied once to (P, M, C), so every
    pass runs over one contiguous (M * C) block per point (a sweep's P is ~30,
    and point-last loops ran numpy's inner loop over only P values). Every sum
    is numpy's own reduction or einsum's loop, never BLAS: their order does not
    depend on the thread count.
    """
    y = np.asarray(y, dtype=np.float64)
    x = np.asarray(x)
    if y.ndim == 1:
        y, x = y[:, None], x[:, None, :]
        var = None if var is None else np.asarray(var, dtype=np.float64)[:, None]
    n_pix, n_ch = y.shape
    diff = np.array(np.moveaxis(x, -1, 0), dtype=np.float64, order="C")  # (P, M, C), a copy: modified below
    diff -= y
    sq = diff * diff
    n_mc = n_pix * n_ch
    sq_pixel = _channel_mean(sq)  # (P, M)
    mse = sq_pixel.mean(axis=1)
    mean_y2 = float((y * y).mean())
    rms_y = math.sqrt(mean_y2)
    peak = float(y.max())
    eps = REL_MSE_EPSILON * mean_y2
    nan = np.full(mse.shape, np.nan)
    rel_mse = (np.einsum("pk,k->p", sq.reshape(len(mse), -1), (1.0 / (y * y + eps)).ravel()) / n_mc
               if mean_y2 > 0 else nan)
    rel = (lambda v: v / rms_y) if rms_y > 0 else (lambda v: np.full(np.shape(v), np.nan))
    out = {}
    if var is None:
        for key in ("noise_variance", "mse_debiased", "mse_debiased_stderr", "debiased_z", "gt_noise_rel_rmse",
                    "rel_rmse_debiased", "rel_rmse_upper", "rel_sq_debiased", "rel_sq_noise_stderr"):
            out[key] = nan
        out["resolved"] = np.ones(mse.shape, bool)
    else:
        var = np.asarray(var, dtype=np.float64)
        per_pixel = sq_pixel
        per_pixel -= var.mean(axis=1)  # (P, M): channel mean of (x - y)^2 - s^2
        debiased = per_pixel.mean(axis=1)
        stderr = per_pixel.std(axis=1, ddof=1) / math.sqrt(n_pix) if n_pix > 1 else nan
        with np.errstate(divide="ignore", invalid="ignore"):
            out["debiased_z"] = np.where(stderr > 0, debiased / np.where(stderr > 0, stderr, 1.0), np.nan)
        noise = float(var.mean())
        out["noise_variance"] = np.full(mse.shape, noise)
        out["mse_debiased"] = debiased
        out["mse_debiased_stderr"] = stderr
        out["gt_noise_rel_rmse"] = np.full(mse.shape, rel(math.sqrt(noise)))
        out["rel_rmse_debiased"] = rel(np.sqrt(np.maximum(debiased, 0.0)))
        out["rel_rmse_upper"] = (error_upper_bound(debiased, stderr, mean_y2) if mean_y2 > 0 else nan)
        out["resolved"] = is_resolved(out["debiased_z"])
        if mean_y2 > 0:
            q = debiased / mean_y2
            out["rel_sq_debiased"] = q
            out["rel_sq_noise_stderr"] = _rel_sq_noise_stderr(y, diff, var, q, mean_y2)
        else:
            out["rel_sq_debiased"] = out["rel_sq_noise_stderr"] = nan
    with np.errstate(divide="ignore"):
        psnr = np.where((mse > 0) & (peak > 0), 10.0 * np.log10(peak * peak / np.where(mse > 0, mse, 1.0)), np.inf)
    absolute = np.abs(diff, out=sq).reshape(len(mse), -1)  # sq is no longer needed
    out.update(mse=mse, rmse=np.sqrt(mse), rel_rmse=rel(np.sqrt(mse)), rel_mse=rel_mse,
               mae=absolute.mean(axis=1), max_error=absolute.max(axis=1), psnr=psnr)
    return out


def _channel_mean(a: np.ndarray) -> np.ndarray:
    """Mean over the last (channel) axis of (P, M, C), as C strided adds (a reduction over 3 values per pixel
    runs numpy's loop once per pixel)."""
    total = a[..., 0].copy()
    for c in range(1, a.shape[-1]):
        total += a[..., c]
    if a.shape[-1] > 1:
        total /= a.shape[-1]
    return total


def _rel_sq_noise_stderr(y, diff, var, q, mean_y2) -> np.ndarray:
    """GT-noise standard error of ``rel_sq = mse_debiased / mean(y^2)`` (see the module notes), (P,).

    ``y`` (M, C), ``diff = x - y`` (P, M, C), ``var`` (M, C) the two-halves
    estimate ``s^2 = d^2`` (``d = (A - B) / 2``), ``q`` (P,).

    Per pixel and channel the random part of ``(x - y)^2 - s^2`` (normalised)
    is ``-2 (e + q t) n + (n^2 - d^2)``; for Gaussian noise ``E[4 l^2 d^2]``
    with ``l = x - y + q y`` equals its variance ``4 (e + q t)^2 sigma^2 + 4
    sigma^4`` (to O(q)), since ``E[l^2] = (e + q t)^2 + sigma^2``, ``d`` is
    independent of ``l`` and ``E[d^4] = 3 sigma^4`` cancels the cross term. The
    channels are then combined as fully correlated, ``(mean_c 2 |l_c| |d_c|)^2``:
    exact when they are, an upper bound (at most sqrt(3) high) when not.
    """
    n_pix, n_ch = y.shape
    lin = y * q[:, None, None]  # (P, M, C): |x - y + q y| s, summed over channels below
    lin += diff
    np.abs(lin, out=lin)
    lin *= np.sqrt(var)
    acc = _channel_mean(lin)
    acc *= 2.0
    return np.sqrt(np.einsum("pm,pm->p", acc, acc)) / (n_pix * mean_y2)


def error_statistics(y, x, var=None) -> ErrorStatistics:
    """Statistics of estimate ``x`` vs reference ``y`` (M,) or (M, C); var like them or None.

    With (M, C) inputs the channels are pooled (and averaged per pixel for the
    standard error).
    """
    batch = error_statistics_batch(y, np.asarray(x)[..., None], var)
    return ErrorStatistics(**{key: bool(batch[key][0]) if key == "resolved" else float(batch[key][0])
                              for key in ErrorStatistics.__dataclass_fields__})


def tone_map(image, exposure: float) -> np.ndarray:
    """Display image (..., 3) in [0, 1]: Reinhard ``x / (1 + x)`` of ``exposure * image``, sRGB-encoded.

    Negative values (SH ringing) clip to black.
    """
    x = np.maximum(np.asarray(image, dtype=np.float64) * exposure, 0.0)
    x = x / (1.0 + x)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def default_exposure(reference, mask) -> float:
    """Exposure putting the reference's mean covered luminance at Reinhard 0.5 (1 / mean)."""
    lum = rec709_luminance(np.asarray(reference, dtype=np.float64))[np.asarray(mask, bool)]
    mean = float(lum.mean()) if lum.size else 0.0
    return 1.0 / mean if mean > 0 else 1.0


def ssim_masked(reference, estimate, mask, exposure: float) -> float:
    """Mean SSIM (scikit-image, 7x7 window) of the tone-mapped images over ``mask``.

    Pixels outside the mask are set to black in both images so the silhouette
    does not count.
    """
    from skimage.metrics import structural_similarity

    m = np.asarray(mask, bool)
    a = np.where(m[..., None], tone_map(reference, exposure), 0.0)
    b = np.where(m[..., None], tone_map(estimate, exposure), 0.0)
    if min(m.shape) < 7:
        return float("nan")
    _, smap = structural_similarity(a, b, channel_axis=2, data_range=1.0, full=True)
    return float(smap.mean(axis=2)[m].mean())


def flip_masked(reference, estimate, mask) -> float:
    """Mean HDR-FLIP (``flip-evaluator``) over ``mask``; outside the mask both are black. NaN where the
    reference is black over the whole mask (FLIP's exposures are relative to the reference)."""
    import flip_evaluator

    m = np.asarray(mask, bool)
    ref = np.ascontiguousarray(np.where(m[..., None], reference, 0.0), dtype=np.float32)
    test = np.ascontiguousarray(np.where(m[..., None], np.maximum(estimate, 0.0), 0.0), dtype=np.float32)
    if not np.any(ref > 0):  # HDR-FLIP's exposure range is empty: flip-evaluator aborts the process
        return float("nan")
    # applyMagma defaults to True, which returns a *coloured* map: ask for the raw values
    error_map, _, _ = flip_evaluator.evaluate(ref, test, "HDR", applyMagma=False)
    error_map = np.asarray(error_map, dtype=np.float64)
    if error_map.ndim == 3:
        error_map = error_map[..., 0]
    return float(error_map[m].mean())


def compute_metrics(reference, estimate, mask=None, noise_variance=None, *, luminance_noise_variance=None,
                    perceptual: bool = True, exposure: float | None = None) -> Metrics:
    """All metrics of ``estimate`` against ``reference`` over ``mask``.

    Parameters
    ----------
    reference : ndarray (H, W, 3)
        Linear HDR reference (the GT mean image).
    estimate : ndarray (H, W, 3)
        Linear HDR image being judged (e.g. the SH render).
    mask : ndarray (H, W) bool, optional
        Pixels to judge (default all). Use ``gt.mask & gbuffer.mask``.
    noise_variance : ndarray (H, W, 3), optional
        Per-pixel variance of ``reference`` (``GroundTruth.variance``); enables
        the debiased statistics and the noise floor.
    luminance_noise_variance : ndarray (H, W), optional
        Per-pixel variance of the reference's luminance
        (``GroundTruth.luminance_variance``). When omitted but
        ``noise_variance`` is given, channels are assumed fully correlated
        (``(sum_c w_c sigma_c)^2``, an upper bound).
    perceptual : bool
        Compute SSIM and FLIP (slower; off for quick sweeps).
    exposure : float, optional
        Tone-mapping exposure for SSIM; default :func:`default_exposure`.

    Returns
    -------
    Metrics
    """
    y, x, m, var = _validate(reference, estimate, mask, noise_variance)
    ym, xm = y[m], x[m]
    vm = None if var is None else var[m]
    stats = {"rgb": error_statistics(ym, xm, vm)}
    channels = {}
    for c, name in enumerate("rgb"):
        channels[name] = error_statistics(ym[:, c], xm[:, c], None if vm is None else vm[:, c])
    lum_var = None
    if luminance_noise_variance is not None:
        lum_var = np.asarray(luminance_noise_variance, dtype=np.float64)[m]
    elif vm is not None:
        lum_var = (np.sqrt(vm) @ LUMINANCE) ** 2
    channels["luminance"] = error_statistics(ym @ LUMINANCE, xm @ LUMINANCE, lum_var)
    negative = float(np.mean(np.any(xm < 0.0, axis=1)))
    exposure = default_exposure(y, m) if exposure is None else float(exposure)
    ssim = flip = float("nan")
    if perceptual:
        ssim = ssim_masked(y, x, m, exposure)
        flip = flip_masked(y, x, m)
    return Metrics(int(m.sum()), stats["rgb"], channels, ssim, flip, negative, exposure)


def compare_to_ground_truth(ground_truth, estimate, mask=None, **kwargs) -> Metrics:
    """:func:`compute_metrics` against a :class:`~harness.render.GroundTruth` (its mask, variance)."""
    m = ground_truth.mask if mask is None else (np.asarray(mask, bool) & ground_truth.mask)
    return compute_metrics(ground_truth.image, estimate, m, ground_truth.variance,
                           luminance_noise_variance=ground_truth.luminance_variance, **kwargs)


@dataclass(frozen=True)
class ErrorMaps:
    """Per-pixel error images; zero outside the mask.

    Attributes
    ----------
    signed : ndarray (H, W, 3) float32
        estimate - reference.
    absolute : ndarray (H, W) float32
        ``|luminance(estimate) - luminance(reference)|``.
    relative : ndarray (H, W) float32
        absolute / (luminance(reference) + 1e-2 mean luminance).
    debiased_squared : ndarray (H, W) float32
        mean over channels of (x - y)^2 - sigma^2 (NaN-free; zeros without variance).
    """

    signed: np.ndarray
    absolute: np.ndarray
    relative: np.ndarray
    debiased_squared: np.ndarray


def error_maps(reference, estimate, mask=None, noise_variance=None) -> ErrorMaps:
    """Per-pixel error maps of ``estimate`` against ``reference``."""
    y, x, m, var = _validate(reference, estimate, mask, noise_variance)
    signed = np.where(m[..., None], x - y, 0.0)
    ly, lx = y @ LUMINANCE, x @ LUMINANCE
    absolute = np.where(m, np.abs(lx - ly), 0.0)
    scale = 1e-2 * float(ly[m].mean()) if m.any() else 0.0
    relative = np.where(m, absolute / (np.abs(ly) + scale + 1e-30), 0.0)
    deb = (signed * signed).mean(axis=2)
    if var is not None:
        deb = np.where(m, deb - var.mean(axis=2), 0.0)
    return ErrorMaps(signed.astype(np.float32), absolute.astype(np.float32), relative.astype(np.float32),
                     deb.astype(np.float32))


def finite_or_none(value) -> float | None:
    """``float(value)``, or None when it is NaN or infinite (CSV/JSON cells)."""
    value = float(value)
    return value if math.isfinite(value) else None


def exact_statistics(stats: dict, accuracy: float) -> dict:
    """Fill the debiased fields of :func:`~harness.metrics.error_statistics_batch` output against a noiseless
    reference whose own relative RMS accuracy is ``accuracy``.

    The error is the plain one (nothing to debias); it is uncertain by at most
    the reference's accuracy ``a`` (relative): ``rel_rmse_upper = rel + a``,
    ``mse_debiased_stderr = 2 rel a mean(y^2)`` (delta method), resolved when
    ``rel > RESOLVED_Z a`` -- always, where the accuracy is 1 % of the errors
    it judges (issue 12). Nothing moves when the Mitsuba GT is re-rendered:
    ``rel_sq_noise_stderr = 0``.
    """
    rel = stats["rel_rmse"]
    mean_square = np.where(rel > 0, (stats["rmse"] / np.where(rel > 0, rel, 1.0)) ** 2, np.nan)
    out = dict(stats)
    out["mse_debiased"] = stats["mse"]
    out["rel_rmse_debiased"] = rel
    out["gt_noise_rel_rmse"] = np.full(rel.shape, accuracy)
    out["mse_debiased_stderr"] = 2.0 * rel * accuracy * mean_square
    with np.errstate(divide="ignore", invalid="ignore"):
        out["debiased_z"] = np.where(accuracy > 0, rel / (2.0 * accuracy), np.inf)
    out["rel_rmse_upper"] = rel + accuracy
    out["resolved"] = rel > RESOLVED_Z * accuracy
    out["rel_sq_debiased"] = rel * rel
    out["rel_sq_noise_stderr"] = np.zeros(rel.shape)
    return out


def judged_statistics(judge, shaded: np.ndarray) -> tuple[np.ndarray, dict, dict]:
    """(judged pixels (M_judged, 3, P), RGB statistics, luminance statistics) of a batch of shaded points.

    ``judge``: a sweep judge (:class:`harness.sweep.context.Judge`: ``y``, ``var``,
    ``lum_var``, ``judged``, ``kind``, ``accuracy``). ``shaded`` (M_gbuffer,
    3, P): P points over the G-buffer's covered pixels;
    the statistics are :func:`~harness.metrics.error_statistics_batch` against
    the judge's reference (noise-debiased for a Mitsuba GT, through
    :func:`exact_statistics` for the exact reference).
    """
    pixels = shaded[judge.judged]
    rgb = error_statistics_batch(judge.y, pixels, judge.var)
    lum = error_statistics_batch(judge.y @ LUMINANCE, np.einsum("mcp,c->mp", pixels, LUMINANCE), judge.lum_var)
    if judge.kind == "exact":
        rgb = exact_statistics(rgb, judge.accuracy)
        lum = exact_statistics(lum, judge.accuracy)
    return pixels, rgb, lum


POINT_STATISTICS = ("rmse", "rel_rmse", "rel_mse", "mae", "max_error", "psnr", "rel_rmse_debiased",
                    "rel_rmse_upper", "mse_debiased", "mse_debiased_stderr", "debiased_z", "gt_noise_rel_rmse",
                    "rel_sq_debiased", "rel_sq_noise_stderr")


def point_statistics(rgb: dict, lum: dict, p: int) -> dict:
    """The results.csv error cells of point ``p`` of a batch (:func:`judged_statistics` output), NaN/Inf as None."""
    row = {key: finite_or_none(rgb[key][p]) for key in POINT_STATISTICS}
    row["luminance_rel_rmse"] = finite_or_none(lum["rel_rmse"][p])
    row["luminance_rel_rmse_debiased"] = finite_or_none(lum["rel_rmse_debiased"][p])
    return row
