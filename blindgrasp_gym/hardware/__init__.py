"""Allegro Hand over CAN: the v4 protocol codec, :mod:`blindgrasp_gym.hardware.protocol`
(pure functions over bytes).

The protocol facts and their public sources are in ``docs/can_protocol.md``. The hardware
environment and the simulated device build on the codec.
"""

from . import protocol

__all__ = ["protocol"]
