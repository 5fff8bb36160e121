"""Gymnasium wrappers for the BlindGrasp environments."""

from .observation_dict import ObservationDict

__all__ = ["ObservationDict"]
