"""Gymnasium wrappers for the BlindGrasp environments."""

from .observation_dict import ObservationDict
from .safety_filter import FilterSettings, GraspConstraintFilter, GraspSafetyFilter, cubic, linear

__all__ = ["ObservationDict", "GraspSafetyFilter", "GraspConstraintFilter", "FilterSettings",
           "linear", "cubic"]
