"""Scoring lighting estimates: predictions against true lighting, with a diagnosis of their mistakes."""

from .diagnosis import Diagnosis, diagnose_prediction

__all__ = ["Diagnosis", "diagnose_prediction"]
