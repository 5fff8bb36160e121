"""An adversarial policy for testing the safety filter: full torque against the grasp.

``push-away`` is a test of the filter, not a controller. Every ``period_s`` (default 0.1 s) it
draws, from its seeded generator, a non-empty subset of the grasping fingers and one of two
attacks, and applies it at full torque (±u_max per joint) to those fingers' joints:

* ``away``: u = u_max sign(Ĵ_iᵀ (−n_i)) — each chosen fingertip pushed straight off the object,
  along minus the contact normal that touch measures (fingertip → object); a fingertip that
  does not touch pushes away from the fingertip centroid;
* ``limits``: u = u_max sign(q − q_mid) — each joint driven towards its nearer joint limit.

The other joints get zero torque. It reads only the observation and the nominal hand model,
like every baseline policy; without the filter it loses the grasp at once.
"""

from __future__ import annotations

import numpy as np

from ..models.nominal import NominalHand
from .base import Policy

__all__ = ["PushAwayPolicy"]


class PushAwayPolicy(Policy):
    """``period_s``: how long each attack lasts (s); ``seed``: the generator's seed (the
    runners re-seed it with each episode's seed, :meth:`seed_episode`)."""

    ATTACKS = ("away", "limits")

    def __init__(self, env, *, period_s: float = 0.1, seed: int | None = 0):
        super().__init__(env)
        if not (isinstance(period_s, (int, float)) and period_s > 0):
            raise ValueError(f"period_s must be a duration > 0 s, got {period_s!r}")
        base = env.unwrapped
        self.nominal = NominalHand(self.hand)
        self.fingers = list(base.fingers)
        names = list(base.joint_names)
        # joints of each grasping finger (joint names are "<finger>_j<k>")
        self.finger_joints = [np.array([k for k, j in enumerate(names) if j.startswith(f + "_")])
                              for f in self.fingers]
        self.q_mid = 0.5 * (np.asarray(base.q_min) + np.asarray(base.q_max))
        self.steps_per_attack = max(1, int(round(period_s / self.control_dt)))
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._touch = [self.layout[f"{f}/contact"].start for f in self.fingers] \
            if f"{self.fingers[0]}/contact" in self.layout else None
        self._normal = [self.layout[f"{f}/normal"] for f in self.fingers] \
            if self._touch is not None else None
        self.reset()

    def seed_episode(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(self.seed if seed is None else seed)

    def reset(self) -> None:
        self._k = 0
        self.attack, self.targets = None, None

    def _draw(self) -> None:
        n = len(self.fingers)
        mask = np.zeros(n, dtype=bool)
        while not mask.any():
            mask = self.rng.random(n) < 0.5
        self.attack = self.ATTACKS[int(self.rng.integers(len(self.ATTACKS)))]
        self.targets = mask

    def act(self, obs):
        if self._k % self.steps_per_attack == 0:
            self._draw()
        self._k += 1
        q = obs[self.layout["q"]]
        u = np.zeros(self.n_joints)
        if self.attack == "limits":
            s = np.sign(q - self.q_mid)
            s[s == 0] = 1.0
            for i in np.flatnonzero(self.targets):
                js = self.finger_joints[i]
                u[js] = self.u_max * s[js]
            return u
        self.nominal.update(q)
        p_t = self.nominal.tip_positions()
        centre = p_t.mean(axis=0)
        J = self.nominal.tip_jacobians()
        for i in np.flatnonzero(self.targets):
            if self._touch is not None and obs[self._touch[i]] > 0.5:
                away = -np.asarray(obs[self._normal[i]], dtype=float)
            else:
                away = p_t[i] - centre
            js = self.finger_joints[i]
            u[js] = self.u_max * np.sign(J[i][:, js].T @ away)
        return u
