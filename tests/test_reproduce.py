import json

import pytest

from blindgrasp_gym.cli import main
from blindgrasp_gym.experiments import STUDIES, run_study


def test_list(capsys):
    assert main(["reproduce", "--list"]) == 0
    out = capsys.readouterr().out
    for name in ("ch4-setpoint", "ch4-gain-sweep", "ch4-tracking", "ch5-slip", "ch6-exact",
                 "ch6-blind", "ch6-passivity", "ch6-random"):
        assert name in out


def test_unknown_study(capsys):
    assert main(["reproduce", "ch9-magic"]) == 2
    assert "unknown study" in capsys.readouterr().err


@pytest.mark.parametrize("name", sorted(STUDIES))
def test_study_report_structure(name, tmp_path):
    report = run_study(name, tmp_path, progress=False, horizon_s=0.15, max_episodes=2)
    data = json.loads((tmp_path / f"{name}.json").read_text())
    assert data == json.loads(json.dumps(report))
    assert data["study"] == name
    assert len(data["runs"]) == len(STUDIES[name].runs)
    for run in data["runs"]:
        assert {"controller", "params", "metrics"} <= set(run)
    assert data["claims"] and all({"claim", "holds", "evidence", "about", "control_holds",
                                   "controls"} <= set(c) for c in data["claims"])
    assert all(c["about"] for c in data["claims"])       # every claim names what it credits
    assert data["contact"] == STUDIES[name].contact
    if STUDIES[name].contact == "ideal":                  # the physical mode beside it
        assert len(data["physical"]["claims"]) == len(data["claims"])
    else:
        assert data["physical"] is None
    assert (tmp_path / f"{name}.png").stat().st_size > 1000


def test_ch5_slip_the_proposed_gfo_keeps_beta_below_mu(tmp_path):
    """The chapter-5 headline (2 s are enough to see it). In the study's ideal contact every
    law keeps the grasp, and only the GFO's holding forces stay inside the friction cone: the
    conventional centroid law and the ε = 0 GFO need β_req > μ after the step. In the physical
    contact beside it those two reach the cone and lose the grasp; the GFO keeps it."""
    from blindgrasp_gym.experiments import studies as S

    report = run_study("ch5-slip", tmp_path, progress=False, horizon_s=2.0, controls=False)
    assert report["contact"] == "ideal"
    m = {r["label"]: r["metrics"] for r in report["runs"]}
    assert all(v["success"] for v in m.values())
    assert "above μ 0.9: never" in report["claims"][2]["evidence"]
    for label in ("conventional-centroid", "conventional-gfo"):
        r = S._run(next(x for x in S.STUDIES["ch5-slip"].runs if x.label == label), "ideal",
                   2.0, None)
        assert r.success and S._first_slip_time(r, r.friction, 0.05) is not None
    p = report["physical"]["runs"]
    mu = p["gfo"]["friction"]
    assert p["gfo"]["success"] and p["gfo"]["max_required_friction"] < mu
    for label in ("conventional-centroid", "conventional-gfo"):
        assert not p[label]["success"] and p[label]["max_required_friction"] >= mu - 1e-3


def test_ch6_blind_filter_claim_holds_and_no_control_satisfies_it(tmp_path):
    report = run_study("ch6-blind", tmp_path, progress=False, horizon_s=2.0)
    filt = report["claims"][1]
    assert filt["holds"] and filt["about"] == ["blind PID + filter:filter"]
    assert filt["controls"] == {"blind PID + filter → no filter": False}
    assert filt["control_holds"] is False


def test_reproduce_all_prints_the_summary_line(capsys, tmp_path, monkeypatch):
    import blindgrasp_gym.experiments.studies as studies

    few = {k: studies.STUDIES[k] for k in ("ch6-passivity", "ch5-slip")}
    monkeypatch.setattr(studies, "STUDIES", few)
    monkeypatch.setattr("blindgrasp_gym.experiments.STUDIES", few)
    assert main(["reproduce", "--all", "--out", str(tmp_path), "--horizon-s", "0.1",
                 "--no-progress"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-1].split()[0].count("/") == 1 and "claims hold" in out[-1]
    total = int(out[-1].split()[0].split("/")[1])
    assert total == 5
