"""The study claims on synthetic counterexamples: a run that never moves, one that fails at
once, one that overshoots — the checks must reject what the thesis does not claim."""

import numpy as np

from blindgrasp_gym.evaluation import EpisodeResult
from blindgrasp_gym.experiments import studies as S


def _result(e, t=None, success=True, failure=None, failure_time=None, e0=None, **kw):
    """A synthetic episode whose error e (n, 6) evolves over t."""
    e = np.asarray(e, dtype=float)
    t = np.arange(1, len(e) + 1) * 0.003 if t is None else np.asarray(t)
    e0 = e[0] if e0 is None else np.asarray(e0, dtype=float)
    ep, eg = np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)
    base = dict(seed=0, steps=len(e), success=success, failure=failure,
                failure_time=failure_time, final_pos_error=float(ep[-1]),
                final_ori_error=float(eg[-1]), rms_pos_error=0.0, rms_ori_error=0.0,
                settling_time=None, max_required_friction=0.1, friction=0.9, cost_steps=0,
                saturation_fraction=0.0, compute_us_per_step=0.0)
    base.update(kw)
    return EpisodeResult(**base, trace={"t": t, "e_p": ep, "e_gamma": eg, "e": e, "e0": e0,
                                        "beta": np.full((len(e), 3), 0.1)})


def _converging(n=5000, final=0.001):
    """e_p from 0.2236 m towards ``final``, exponentially (a run that reaches r)."""
    s = np.exp(-np.arange(n) / 300.0)
    e = np.zeros((n, 6))
    e[:, 1], e[:, 2] = 0.1 * s + final, 0.2 * s
    return e


def _standing_still(n=5000):
    e = np.zeros((n, 6))
    e[:, 1], e[:, 2] = 0.1, 0.2
    return e


def test_progress_steady_overshoot_and_settling():
    still, conv = _result(_standing_still()), _result(_converging())
    assert S._progress(still) == 0.0 and S._progress(conv) > 0.99
    assert S._steady(still) and S._steady(conv)
    assert not S._steady(_result(_converging(n=400)))          # still moving at the end
    e = _converging()
    e[1000:1500, 2] -= 0.05                                      # goes 5 cm past the reference
    assert abs(S._signed_overshoot(_result(e), 2) - 0.05) < 0.01
    assert S._signed_overshoot(conv, 2) == 0.0
    assert S._settling_to_reference(still, 2) is None
    assert 0 < S._settling_to_reference(conv, 2) < 15


def test_setpoint_claim_rejects_a_run_that_never_moves_or_fails_at_once():
    good = {f"robust-pid m={m}": _result(_converging()) for m in S._MASSES}
    con = {"passivity m=0.1": _result(_converging(final=0.02)),
           "passivity m=0.5": _result(_converging(final=0.05)),
           "passivity m=1.0": _result(_converging(n=2000), success=False,
                                      failure="off_fingertip", failure_time=10.0)}
    claims = S._ch4_setpoint_claims({**good, **con})
    assert [c["holds"] for c in claims] == [True, True, True]
    still = S._ch4_setpoint_claims({**good, **con, "robust-pid m=0.5": _result(_standing_still())})
    assert not still[0]["holds"]
    # the drop claim needs the thesis's kind of failure, after the object moved
    at_once = _result(_standing_still(20), success=False, failure="contact_lost",
                      failure_time=0.05)
    assert not S._ch4_setpoint_claims({**good, **con, "passivity m=1.0": at_once})[2]["holds"]
    wrong_kind = _result(_converging(n=2000), success=False, failure="dropped", failure_time=10.0)
    too_early = _result(_converging(n=2000), success=False, failure="off_fingertip",
                        failure_time=3.0)
    assert not S._ch4_setpoint_claims({**good, **con, "passivity m=1.0": too_early})[2]["holds"]
    assert not S._ch4_setpoint_claims({**good, **con, "passivity m=1.0": wrong_kind})[2]["holds"]
    # an offset that does not grow with mass is not the thesis's finding
    flat = {**con, "passivity m=0.5": _result(_converging(final=0.01))}
    assert not S._ch4_setpoint_claims({**good, **flat})[1]["holds"]


def test_pair_claims_need_progress_and_the_failure_window():
    claims = S._ch6_pair_claims("nom", "fil", "fails", (6.0, 15.0), ("contact_lost",), "p")
    moving_fail = _result(_converging(n=3000), success=False, failure="contact_lost",
                          failure_time=9.0)
    fil = _result(_converging())
    assert [c["holds"] for c in claims({"nom": moving_fail, "fil": fil})] == [True, True]
    early = _result(_standing_still(20), success=False, failure="contact_lost", failure_time=0.05)
    assert not claims({"nom": early, "fil": fil})[0]["holds"]
    assert not claims({"nom": moving_fail, "fil": _result(_standing_still())})[1]["holds"]
    assert claims({"nom": moving_fail, "fil": fil})[1]["about"] == ["fil:filter"]
