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


def _slip_run(beta_req=None, *, e=None, mu=0.9, **kw):
    """A §5.4.1 run of 5000 steps: its error converges to r (or ``e``), and ``beta_req`` (a
    function of the trace's (steps, 3) array) sets the ideal contact's required friction."""
    r = _result(_converging() if e is None else e, friction=mu, **kw)
    if beta_req is not None:
        b = np.full((len(r.trace["t"]), 3), 0.3)
        beta_req(b)
        r.trace["beta_req"] = b
    return r


def _ch5_slip(**runs):
    res = {"conventional-centroid": _slip_run(lambda b: b.__setitem__((slice(100, None), 0), 1.8)),
           "conventional-gfo": _slip_run(lambda b: b.__setitem__((slice(0, 120), 1), np.inf)),
           "gfo": _slip_run(lambda b: None)}
    return [c["holds"] for c in S._ch5_slip_claims({**res, **runs})]


def test_ch5_slip_needs_more_friction_than_mu_after_the_step_while_holding_at_r():
    """§5.4.1, Fig 5.7: a law that holds the object at r (Fig 5.6) while its contacts need
    β_req,i > μ would slip. A contact that would separate (β_req = inf) needs more than any μ."""
    assert _ch5_slip() == [True, True, True]

    def only_at_the_step(b):
        b[:10, 0] = 1.8                                        # t ≤ 0.03 s: within the grace
    assert _ch5_slip(**{"conventional-centroid": _slip_run(only_at_the_step)})[0] is False
    assert _ch5_slip(**{"conventional-centroid": _slip_run(lambda b: None)})[0] is False
    # the zero and hold controls: their contacts need more than μ, and they lose the object
    lost = dict(success=False, failure="off_fingertip", failure_time=1.0)
    needs = _slip_run(lambda b: b.__setitem__((slice(100, None), 0), 1.8), **lost)
    assert _ch5_slip(**{"conventional-centroid": needs, "conventional-gfo": needs}) \
        == [False, False, True]
    # kept, but never brought back to r: not the law of Fig 5.6
    off_r = _slip_run(lambda b: b.__setitem__((slice(100, None), 0), 1.8), e=_standing_still())
    assert _ch5_slip(**{"conventional-centroid": off_r})[0] is False
    # the proposed GFO: one step with a contact that would separate breaks "β_i < μ at all times"
    assert _ch5_slip(gfo=_slip_run(lambda b: b.__setitem__((2000, 2), np.inf)))[2] is False
    assert _ch5_slip(gfo=_slip_run(lambda b: b.__setitem__((2000, 2), 0.91)))[2] is False
    assert _ch5_slip(gfo=_slip_run(lambda b: None, **lost))[2] is False


def test_ch5_slip_in_the_physical_contact_reads_the_contact_sensor_at_the_cone():
    """Without ``beta_req`` (the physical contact) the claims read the sensor's β, which
    MuJoCo's contact holds at μ while it slides: at the cone counts, below it does not."""
    def at(value):
        r = _slip_run()
        r.trace["beta"][100:, 0] = value
        return r
    res = {"conventional-centroid": at(0.9), "conventional-gfo": at(0.899), "gfo": at(0.5)}
    assert [c["holds"] for c in S._ch5_slip_claims(res)] == [True, True, True]
    res["conventional-gfo"] = at(0.85)
    assert [c["holds"] for c in S._ch5_slip_claims(res)] == [True, False, True]
    assert "contact sensor" in S._ch5_slip_claims(res)[0]["evidence"]


def test_evidence_intervals_of_flagged_steps():
    t = np.arange(1, 11) * 0.5
    assert S._intervals(t, np.zeros(10, bool)) == "never"
    flags = np.array([0, 1, 1, 0, 1, 0, 1, 1, 1, 1], bool)
    assert S._intervals(t, flags) == "1.000–1.500 s, 2.500–2.500 s, 3.500–5.000 s"
    assert S._intervals(t, flags, most=1) == "1.000–1.500 s (+2 more)"


def test_ch6_exact_nominal_claim_needs_a_lost_grasp_near_12_3_s():
    """§6.5.1: tracked, then lost at 12.3 s. A run kept for the 15 s (what the ideal mode gave
    without the thesis's stop rule) does not count, nor a loss at once or one of another kind."""
    claims = S.STUDIES["ch6-exact"].claims
    fil = _result(_converging())

    def nominal(**kw):
        return claims({"computed-torque": _result(_converging(n=4000), **kw),
                       "computed-torque + filter": fil})[0]["holds"]
    assert nominal(success=False, failure="contact_lost", failure_time=12.28)
    assert not nominal()                                              # kept for the whole run
    assert not nominal(success=False, failure="contact_lost", failure_time=0.27)
    assert not nominal(success=False, failure="slip", failure_time=12.2)
    assert not nominal(success=False, failure="joint_limit", failure_time=9.3)
