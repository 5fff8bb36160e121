"""blindgrasp-gym: tactile-based blind grasping with fully actuated robotic hands.

Importing the package registers the ``BlindGrasp/...`` Gymnasium ids (see
:mod:`blindgrasp_gym.registration`).
"""

import os as _os

# Offscreen rendering without a display: EGL, unless the user chose a backend.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"

from .registration import env_ids, register_envs  # noqa: E402

register_envs()

__version__ = "0.1.0"
__all__ = ["env_ids", "register_envs", "__version__"]
