"""Reproductions of the thesis's simulation studies (``blindgrasp reproduce``)."""

from .studies import STUDIES, run_study

__all__ = ["STUDIES", "run_study"]
