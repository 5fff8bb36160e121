"""The studies' settings that come from the thesis's text: §4.4.1's squeeze gain for the
conventional law, and the chapter-6 simulations' contact and stopping rule."""

import numpy as np

from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.experiments import studies as S


def test_conventional_law_of_section_4_4_1_squeezes_with_k_f_10_and_keeps_6_122():
    """§4.4.1's k_f = 10 as the squeeze gain alone gives the torques of the former setting,
    f_d = k_f Σ f_rad with K_px and K_vx divided by f_d (which kept (6.122) §6.5.2's)."""
    env = BlindGraspEnv(hand="Allegro10x", delta_r=[0, -0.1, -0.2, 0, 0, 0])
    obs, _ = env.reset(seed=0)
    obs[env.obs_layout["qdot"]] = 0.3          # a moving state, so that the K_vx term counts
    sum_r = sum(f.tip_radius for f in env.hand.grasping_fingers)
    f_d = 10.0 * sum_r
    rescaled = make_agent("passivity", env, f_d=f_d, K_px=2.5 / f_d, K_vx=1.0 / f_d)
    ch4 = make_agent("passivity", env, **S._CH4_CONVENTIONAL)
    u = ch4.act(obs)
    np.testing.assert_allclose(u, rescaled.act(obs), rtol=0, atol=1e-9 * np.abs(u).max())
    assert np.abs(u - make_agent("passivity", env).act(obs)).max() > 1e-3   # not the default


def test_both_set_point_studies_run_the_conventional_law_with_section_4_4_1_squeeze():
    for name in ("ch4-setpoint", "ch4-setpoint-centred"):
        runs = [r for r in S.STUDIES[name].runs if r.agent == "passivity"]
        assert runs and all(r.agent_kwargs == S._CH4_CONVENTIONAL for r in runs)
    assert S._CH4_CONVENTIONAL == {"k_f": 10.0}


def test_chapter_6_simulations_run_the_rolling_contact():
    for name in ("ch6-exact", "ch6-blind", "ch6-passivity"):
        assert S.STUDIES[name].contact == "ideal"
    for name in ("ch6-hardware", "ch6-random"):
        assert S.STUDIES[name].contact == "physical"


def test_chapter_6_simulation_stops_at_the_fingertip_workspace_not_at_a_joint_limit():
    """§6.5.2: the nominal exceeds joint limits (the thesis: at 0.461 s and 0.498 s) and runs
    on until a contact leaves the fingertip workspace (0.928 s). In the ideal mode the env's
    ending is that rule: the blind PID passes a joint limit, then ends ``off_fingertip``."""
    run = next(r for r in S.STUDIES["ch6-blind"].runs if r.label == "blind PID")
    r = S._run(run, "ideal", 2.0, None)
    assert r.failure == "off_fingertip" and 0.3 <= r.failure_time <= 2.0
    t, jm = np.asarray(r.trace["t"]), np.asarray(r.trace["joint_margin"])
    over = t[jm < -1e-3]
    assert len(over) and over[0] < r.failure_time - 0.1     # well before the episode ends


def test_ideal_stop_is_checked_and_stamped_on_the_runs():
    import pytest

    run = S.Run("a", "BlindGrasp/HandModel1-SetPoint-v0", {}, "zero")
    for bad in (("glue",), "separation"):
        with pytest.raises(ValueError, match="ideal_stop"):
            S.Study("toy", "", "", [run], lambda res: [], contact="ideal", ideal_stop=bad)
    S.Study("toy", "", "", [run], lambda res: [], contact="ideal", ideal_stop=("separation",))
    assert run.ideal_stop == ("separation",)
    # §6.5.1–6.5.2 stop at a lost contact only; §5.4.1 is "not stopped if slip occurs"
    for name in ("ch6-exact", "ch6-blind", "ch6-passivity"):
        assert all(r.ideal_stop == ("separation",) for r in S.STUDIES[name].runs)
    assert S.STUDIES["ch5-slip"].contact == "ideal"
    assert all(r.ideal_stop == () for r in S.STUDIES["ch5-slip"].runs)


def _ch6_exact_nominal(stop, agent=None, horizon_s=0.5):
    from dataclasses import replace

    run = replace(next(r for r in S.STUDIES["ch6-exact"].runs if r.label == "computed-torque"),
                  ideal_stop=stop)
    return S._run(run, "ideal", horizon_s, None, agent=agent)


def test_the_stop_rule_ends_an_ideal_run_where_a_fingertip_would_let_go():
    """With zero torque the fingertips of the ch6-exact grasp would let go at about 0.22 s:
    the ideal contact's adhesion alone holds them (f_n ≤ 0). Under the stop rule the run ends
    ``contact_lost`` once that lasts longer than the env's 0.05 s grace; without it, it runs on."""
    stopped = _ch6_exact_nominal(("separation",), agent="zero")
    assert stopped.failure == "contact_lost" and 0.1 < stopped.failure_time < 0.45
    b = stopped.trace["beta_req"]
    assert b.shape == (stopped.steps, 3) and np.isinf(b[-17:]).any(axis=1).all()
    free = _ch6_exact_nominal((), agent="zero")
    assert free.failure != "contact_lost" and (free.failure_time or 0.5) > stopped.failure_time
    assert np.isinf(free.trace["beta_req"]).any()


def test_stopping_on_slip_would_end_the_computed_torque_run_at_its_first_step():
    """Why slip does not end a thesis-mode run: the nominal's first command needs β_req = 0.93
    > μ = 0.9 for one step (measured), and the thesis runs on through slip (§5.4.1)."""
    r = _ch6_exact_nominal(("slip",), horizon_s=0.1)
    assert r.failure == "slip" and r.steps == 1
    assert _ch6_exact_nominal(("separation",), horizon_s=0.1).success
