"""What every step path shares, below both :mod:`blindgrasp_gym.envs` and
:mod:`blindgrasp_gym.hardware` (neither imports the other's internals):

* :mod:`.layout` — the observation layout, the nominal frame rotation R0 and the observation
  vector, as pure functions of the hand and ``tactile``;
* :mod:`.grasp_init` and :mod:`.grasp_reset` — the initial grasp: placement, finger IK and
  settling in the simulated scene (:class:`.grasp_reset.GraspScene`);
* :mod:`.episode` — failure, cost, reward and the privileged ``info`` of a step.
"""
