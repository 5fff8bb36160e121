"""Baseline policies (the thesis controllers) with the Stable-Baselines3 ``predict`` contract."""

from .base import Policy
from .passivity import PassivityPolicy
from .registry import AGENTS, agent_names, make_agent
from .robust_pid import RobustPIDPolicy
from .squeeze_hold import SqueezeHoldPolicy
from .trivial import RandomPolicy, ZeroPolicy

__all__ = ["Policy", "PassivityPolicy", "RobustPIDPolicy", "SqueezeHoldPolicy", "RandomPolicy",
           "ZeroPolicy", "AGENTS", "agent_names", "make_agent"]
