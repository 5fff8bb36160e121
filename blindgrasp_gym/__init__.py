"""blindgrasp-gym: tactile-based blind grasping with fully actuated robotic hands.

Importing the package registers the ``BlindGrasp/...`` Gymnasium ids (see
:mod:`blindgrasp_gym.registration`) and does nothing else: it does not import ``mujoco`` and does
not change ``os.environ``. For offscreen rendering without a display, call
:func:`blindgrasp_gym.rendering.choose_offscreen_backend` before ``mujoco`` is imported, or set
``MUJOCO_GL=egl``.
"""

from .registration import env_ids, register_envs

register_envs()

__version__ = "0.1.0"
__all__ = ["env_ids", "register_envs", "__version__"]
