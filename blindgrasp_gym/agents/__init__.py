"""Baseline policies (the thesis controllers) with the Stable-Baselines3 ``predict`` contract."""

from .adversarial import PushAwayPolicy
from .base import Policy
from .computed_torque import ComputedTorquePolicy
from .passivity import PassivityPolicy
from .registry import AGENTS, agent_names, make_agent
from .robust_pid import RobustPIDPolicy
from .robust_tracking import RobustTrackingPolicy
from .squeeze_hold import SqueezeHoldPolicy
from .trivial import RandomPolicy, ZeroPolicy

__all__ = ["Policy", "PushAwayPolicy", "ComputedTorquePolicy", "PassivityPolicy", "RobustPIDPolicy", "RobustTrackingPolicy", "SqueezeHoldPolicy", "RandomPolicy",
           "ZeroPolicy", "AGENTS", "agent_names", "make_agent"]
