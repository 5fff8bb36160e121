"""Environment ids under the ``BlindGrasp/`` namespace.

``BlindGrasp/<Hand>-<Task>-v0`` for every hand in :data:`HANDS` and task in :data:`TASK_IDS`;
e.g. ``gymnasium.make("BlindGrasp/HandModel1-SetPoint-v0")``. Without importing the package
first, ``gymnasium.make("blindgrasp_gym:BlindGrasp/HandModel1-SetPoint-v0")`` imports it.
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


def env_ids() -> list[str]:
    return [f"BlindGrasp/{h}-{t}-v0" for h in HANDS for t in TASK_IDS]


HARDWARE_ID = "BlindGrasp/AllegroHardware-v0"


def register_envs() -> None:
    if HARDWARE_ID not in gym.registry:
        gym.register(id=HARDWARE_ID,
                     entry_point="blindgrasp_gym.envs.allegro_hardware:AllegroHardwareEnv",
                     disable_env_checker=True)
    for hand in HANDS:
        for tid, task in TASK_IDS.items():
            env_id = f"BlindGrasp/{hand}-{tid}-v0"
            if env_id in gym.registry:
                continue
            gym.register(id=env_id, entry_point=ENTRY_POINT,
                         kwargs={"hand": hand, "task": task},
                         disable_env_checker=False)
