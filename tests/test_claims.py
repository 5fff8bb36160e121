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


def _at_cone_from(e, k_slip, mu=2.5, **kw):
    """A synthetic run whose contact reaches the friction cone β = μ from step ``k_slip``."""
    r = _result(e, friction=mu, **kw)
    r.trace["beta"][k_slip:, 0] = mu
    return r


def test_ch5_centroid_drop_needs_slip_after_moving_towards_r():
    """§5.4.2: the centroid law slips and drops the flat case *when attempting the manipulation
    task*. A grasp lost at once, a slip before any motion, or a kept grasp does not count."""
    moved = _converging(n=1000)
    lost = dict(success=False, failure="contact_lost", failure_time=3.0)
    assert S._slips_after_moving(_at_cone_from(moved, 600, **lost), "p")
    assert not S._slips_after_moving(_at_cone_from(moved, 1, **lost), "p")      # slip at once
    assert not S._slips_after_moving(_at_cone_from(_standing_still(1000), 600, **lost), "p")
    assert not S._slips_after_moving(_result(moved, friction=2.5, **lost), "p")  # never slips
    assert not S._slips_after_moving(_at_cone_from(moved, 600), "p")            # kept the grasp


class _FakeRunner:
    """Stands in for the study runner: a control run is the given result, whatever the run."""

    def __init__(self, result):
        self.result, self.calls = result, []

    def fetch(self, calls):
        pass

    def __call__(self, run, contact, agent=None, use_filter=True):
        self.calls.append((run.label, agent))
        return self.result


class _Bar:
    def update(self):
        pass


def _any_of_study():
    runs = [S.Run(label, "BlindGrasp/HandModel1-SetPoint-v0", {}, "robust-pid")
            for label in ("a", "b")]

    def claims(res):
        return [S._claim("one of them fails", any(not res[k].success for k in ("a", "b")), "",
                         about=("a", "b"), any_of=True),
                S._claim("both fail", all(not res[k].success for k in ("a", "b")), "",
                         about=("a", "b"))]
    return S.Study("toy", "", "", runs, claims)


def test_a_claim_about_one_of_its_runs_puts_the_control_in_all_of_them_at_once():
    """With a kept-grasp control in the place of both runs "one of them fails" is false: the
    control does not satisfy it. In one run's place at a time the other run would still."""
    study = _any_of_study()
    failed = _result(_converging(n=100), success=False, failure="contact_lost", failure_time=0.3)
    results = {"a": failed, "b": failed}
    plan = list(S._controls_of(study, study.claims(results)))
    groups = [(c["claim"], [r.label for r in members], name) for c, members, name, *_ in plan]
    assert ("one of them fails", ["a", "b"], "zero") in groups
    assert ("both fail", ["a"], "zero") in groups and ("both fail", ["b"], "zero") in groups
    kept = _result(_converging())
    claims = S._with_controls(study, results, "physical", _FakeRunner(kept), _Bar())
    assert claims[0]["holds"] and not claims[0]["control_holds"]
    assert set(claims[0]["controls"]) == {"a + b → zero", "a + b → hold"}
    # a control that fails too satisfies it: no evidence
    claims = S._with_controls(study, results, "physical", _FakeRunner(failed), _Bar())
    assert claims[0]["control_holds"] and claims[1]["control_holds"]
