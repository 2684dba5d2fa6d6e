"""Scoring lighting estimates: predictions against true lighting, with a diagnosis of their mistakes.

``shbench score`` (:func:`score`) renders three noise-free spheres under each
true HDRI and each prediction (:mod:`.references`), under a stated protocol
(:mod:`.protocols`), and reports the field's metrics (:mod:`.metrics`) per
prediction and over the set; :func:`diagnose_prediction` names the mistake
that explains an SH prediction.
"""

from .diagnosis import Diagnosis, diagnose_prediction, diagnose_predictions
from .metrics import (METRICS, SetSummary, angular_error, format_metric, image_metrics_batch, psnr, relative_rmse,
                      rmse, scale_invariant_scale, si_rmse, summarize)
from .protocols import PROTOCOLS, Protocol, Sphere, Tonemap, get_protocol, register_protocol, resize_environment
from .score import ScoreConfig, ScoreResult, parse_thresholds, score, score_group, write_results

__all__ = ["Diagnosis", "METRICS", "PROTOCOLS", "Protocol", "ScoreConfig", "ScoreResult", "SetSummary", "Sphere",
           "Tonemap", "angular_error", "diagnose_prediction", "diagnose_predictions", "format_metric", "get_protocol",
           "image_metrics_batch",
           "parse_thresholds", "psnr", "register_protocol", "relative_rmse", "resize_environment", "rmse",
           "scale_invariant_scale", "score", "score_group", "si_rmse", "summarize", "write_results"]
