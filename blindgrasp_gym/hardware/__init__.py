"""Allegro Hand over CAN: the v4 protocol codec, :mod:`blindgrasp_gym.hardware.protocol`
(pure functions over bytes).

Facts and their public sources: ``shared/reference/allegro_can_protocol.md``. The hardware
environment and the simulated device (issue 5) build on the codec.
"""

from . import protocol

__all__ = ["protocol"]
