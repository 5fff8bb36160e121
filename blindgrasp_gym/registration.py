"""Environment ids under the ``BlindGrasp/`` namespace.

``BlindGrasp/<Hand>-<Task>-v<N>`` for every hand in :data:`HANDS` and task in :data:`TASK_IDS`,
N the hand's current version (:data:`VERSIONS`); e.g.
``gymnasium.make("BlindGrasp/HandModel1-SetPoint-v0")``. Without importing the package first,
``gymnasium.make("blindgrasp_gym:BlindGrasp/HandModel1-SetPoint-v0")`` imports it.

Every simulated id has a vector entry point, :class:`~blindgrasp_gym.vector.BlindGraspVectorEnv`:
``gymnasium.make_vec(id, n)`` (mode ``"vector_entry_point"``, the default when a spec has one)
builds it; ``vectorization_mode="sync"`` / ``"async"`` still give Gymnasium's own vector envs.

Version history (behaviour changes bump the version; the old ids stay, with the old behaviour):

* ``Allegro-*-v1``: the real-scale Allegro carries a joint armature of 3e-3 kg·m²
  (:data:`~blindgrasp_gym.models.hands.ALLEGRO_JOINT_ARMATURE`). ``Allegro-*-v0`` is the bare-link
  model (``joint_armature=0``), on which every controller loses the grasp within 0.05 s.
"""

from __future__ import annotations

import gymnasium as gym

HANDS = ("HandModel1", "Allegro10x", "Allegro")
TASK_IDS = {
    "SetPoint": "setpoint",
    "Trajectory": "trajectory",
    "Disturbance": "disturbance",
    "TwistAndPull": "twist_and_pull",
    "Reorient": "reorient",
}
ENTRY_POINT = "blindgrasp_gym.envs.blind_grasp:BlindGraspEnv"
VECTOR_ENTRY_POINT = "blindgrasp_gym.vector:BlindGraspVectorEnv"


# current version per hand, and the kwargs that give each older version's behaviour
VERSIONS = {"HandModel1": 0, "Allegro10x": 0, "Allegro": 1}
LEGACY = {("Allegro", 0): {"joint_armature": 0.0}}


def env_ids() -> list[str]:
    """The current id of every hand and task."""
    return [f"BlindGrasp/{h}-{t}-v{VERSIONS[h]}" for h in HANDS for t in TASK_IDS]


def legacy_env_ids() -> list[str]:
    """Older versions, still registered with their old behaviour."""
    return [f"BlindGrasp/{h}-{t}-v{v}" for (h, v) in LEGACY for t in TASK_IDS]


HARDWARE_ID = "BlindGrasp/AllegroHardware-v0"


def register_envs() -> None:
    if HARDWARE_ID not in gym.registry:
        gym.register(id=HARDWARE_ID,
                     entry_point="blindgrasp_gym.envs.allegro_hardware:AllegroHardwareEnv",
                     disable_env_checker=True)
    versions = [(h, VERSIONS[h], {}) for h in HANDS] + [(h, v, kw) for (h, v), kw in
                                                          LEGACY.items()]
    for hand, version, extra in versions:
        for tid, task in TASK_IDS.items():
            env_id = f"BlindGrasp/{hand}-{tid}-v{version}"
            if env_id in gym.registry:
                continue
            gym.register(id=env_id, entry_point=ENTRY_POINT,
                         vector_entry_point=VECTOR_ENTRY_POINT, kwargs={"hand": hand, "task": task, **extra},
                         disable_env_checker=False)
