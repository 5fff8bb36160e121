"""``copy.deepcopy`` of a BlindGrasp env: a copy that steps identically to the original.

The copy gets its own MuJoCo model and data (``MjModel`` / ``MjData`` deep copies: the same
object parameters, simulator state and solver warm start), the episode's bookkeeping (time, the
task's reference, contact-loss timers, the drop reference, the random generator), and a compiled
snapshot rebuilt on its own data. A renderer or viewer is not copied: the copy opens its own.
Pickling goes through ``EzPickle`` as in Gymnasium's MuJoCo envs: the constructor arguments,
so an unpickled env is fresh and must be reset.
"""

from __future__ import annotations

import copy
from typing import Any

__all__ = ["deepcopy_env"]

#: attributes rebuilt (not copied) in the copy
_REBUILT = ("_snapshots", "_snap", "_view", "_kernel")


def deepcopy_env(env: Any, memo: dict[int, Any]) -> Any:
    """The deep copy of ``env`` (a :class:`~blindgrasp_gym.envs.blind_grasp.BlindGraspEnv`)."""
    new = object.__new__(type(env))
    memo[id(env)] = new
    for k, v in env.__dict__.items():
        if k not in _REBUILT:
            setattr(new, k, copy.deepcopy(v, memo))
    new._kernel, new._snapshots, new._view, new._snap = env._kernel, {}, None, None
    if env._snap is not None:
        new._snap = new._snapshot_for_model(new._obj_spec.shape)
        new._snap.start_episode(new._warn0, new._rel0, new._drop_distance)
    return new
