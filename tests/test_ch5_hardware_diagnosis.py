"""Why ``ch5-hardware``'s r_x = 0.02 m translations are lost (docs/reproductions.md): outside
v_p the sampled PID (5.14) acts on the task position like a PID on the grasp's effective mass,
and with Table 5.2's K_d = 0.005 N·s/m on the simulated joints (armature, no damping) that loop
is not damped: m s³ + K_d s² + K_p s + K_i is Hurwitz only if K_p K_d > m K_i (Routh)."""

from dataclasses import replace
from typing import cast

import gymnasium as gym
import mujoco
import numpy as np

import blindgrasp_gym  # noqa: F401  (registers the ids)
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.experiments import studies as S


def _run(label: str):
    return next(r for r in S.STUDIES["ch5-hardware"].runs if r.label == label)


def _effective_mass(label: str) -> float:
    """m_o + Σ_i Λ_i along the translation (x), Λ_i = (J_i M⁻¹ J_iᵀ)⁻¹ the operational-space
    inertia of fingertip i in the simulator at the reset state: the mass the task position
    moves when the fingertips move with the object."""
    run = _run(label)
    env = gym.make(run.env_id, **run.env_kwargs)
    env.reset(seed=0)
    u = cast(BlindGraspEnv, env.unwrapped)
    m, d = u.model, u.data
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    nj = u.n_joints
    Minv = np.linalg.inv(M[:nj, :nj])
    lam = np.zeros((3, 3))
    for site in u._frame_sites:
        jp = np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, None, int(site))
        J = jp[:, :nj]
        lam += np.linalg.inv(J @ Minv @ J.T)
    mass = float(lam[0, 0] + u.object_base.mass)
    env.close()
    return mass


def test_table_5_2_translation_loop_is_undamped_on_the_simulated_joints():
    K_p, K_i, K_d = 200.0, 30.0, 0.005                        # Table 5.2, position entries
    agent = _run("gfo lid translate").agent_kwargs
    assert (agent["K_p"][0], agent["K_i"][0], agent["K_d"][0]) == (K_p, K_i, K_d)
    for label in ("gfo lid translate", "gfo case translate"):
        m = _effective_mass(label)
        assert 1.0 < m < 10.0                                  # kg: the joints' armature
        assert K_p * K_d < 0.05 * m * K_i                      # far from Routh's K_p K_d > m K_i
        assert K_d / (2.0 * np.sqrt(K_p * m)) < 1e-3           # damping ratio of K_d alone


def _late_swing(label: str, horizon: float, **env) -> float:
    """The largest |e_1| over the last second of a ``horizon``-second run (m)."""
    run = _run(label)
    r = S._run(replace(run, env_kwargs={**run.env_kwargs, **env}), "physical", horizon, None)
    t, e = r.trace["t"], r.trace["e"][:, 0]
    return float(np.abs(e[t >= t[-1] - 1.0]).max())


def test_the_lid_translation_keeps_swinging_past_v_p_and_joint_damping_settles_it():
    """The 2 cm step leaves e_1 swinging by more than v_p = 0.005 m after 3 s; with viscous
    joint damping (a diagnostic, not the study's setting) it is inside v_p by then."""
    assert _late_swing("gfo lid translate", 3.0) > 0.005
    assert _late_swing("gfo lid translate", 3.0, joint_damping=0.01) < 0.005
