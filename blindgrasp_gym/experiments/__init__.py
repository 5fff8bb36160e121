"""Reproductions of the thesis's simulation studies (``blindgrasp reproduce``)."""

from .envelope import plot_envelope, run_envelope, save_envelope
from .studies import STUDIES, run_study

__all__ = ["STUDIES", "run_study", "run_envelope", "save_envelope", "plot_envelope"]
