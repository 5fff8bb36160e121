"""Why ``ch4-hardware``'s translation is lost at once (docs/reproductions.md): at the first step
the §4.4.2 law asks the two fingertips that press on the sphere from above to pull on it."""

import gymnasium as gym
import numpy as np

import blindgrasp_gym  # noqa: F401  (registers the ids)
from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.agents.blind_state import blind_state, task_error
from blindgrasp_gym.grasp.grasp_map import grasp_map, min_norm_solve
from blindgrasp_gym.grasp.task_frame import euler_rate_matrix
from blindgrasp_gym.experiments import studies as S


def _first_step_forces(label: str):
    """The fingertip forces f = (Pᵀ Ĝ)† (u_m + m̂_o g) + u_f of (4.46) at the reset state
    (u_m = −K_p e: the integral and the velocity are zero there), and the contact normals."""
    run = next(r for r in S.STUDIES["ch4-hardware"].runs if r.label == label)
    env = gym.make(run.env_id, **run.env_kwargs)
    obs, info = env.reset(seed=0)
    pol = make_agent(run.agent, env, **run.agent_kwargs)
    s = blind_state(pol.nominal, obs, pol.layout, pol.order, pol.R0)
    u_m = -pol.K_p @ task_error(s.x, obs[pol.layout["r"]])
    G = grasp_map(s.p_t, s.x[:3])
    G[3:] = euler_rate_matrix(s.x[3:], pol.R0).T @ G[3:]
    f = min_norm_solve(G, u_m + pol._weight).reshape(-1, 3) + pol.k_f * (s.x[:3] - s.p_t)
    env.close()
    return f, np.asarray(info["contact_normals"]), u_m


def test_the_translation_asks_the_upper_fingertips_to_pull():
    f, n, u_m = _first_step_forces("sphere 0.20 kg translated")
    assert abs(u_m[2] - 500 * 0.04) < 0.5                     # K_p e_3 ≈ 20 N upwards
    press = np.einsum("ij,ij->i", f, n)                         # along fingertip → object
    assert press[0] < -2.0 and press[1] < -2.0                  # index and middle: a pull
    assert press[2] > 5.0                                       # the thumb below presses


def test_the_rotations_ask_every_fingertip_to_press():
    for label in ("sphere 0.20 kg rotated", "cube 0.20 kg rotated"):
        f, n, _ = _first_step_forces(label)
        assert (np.einsum("ij,ij->i", f, n) > 0.3).all()
