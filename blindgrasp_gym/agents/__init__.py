"""Baseline policies with the Stable-Baselines3 ``predict`` contract."""

from .squeeze_hold import SqueezeHoldPolicy

__all__ = ["SqueezeHoldPolicy"]
