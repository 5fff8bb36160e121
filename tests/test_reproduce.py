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
    assert data["claims"] and all({"claim", "holds", "evidence"} <= set(c) for c in data["claims"])
    assert (tmp_path / f"{name}.png").stat().st_size > 1000


def test_ch5_slip_claim_of_the_proposed_gfo(tmp_path):
    """The chapter-5 headline: with the friction margin the GFO keeps β below μ while the
    conventional centroid law and the ε = 0 GFO lose the grasp (2 s are enough to see it)."""
    report = run_study("ch5-slip", tmp_path, progress=False, horizon_s=2.0)
    assert all(c["holds"] for c in report["claims"]), report["claims"]


def test_ch6_blind_claims_hold_for_two_seconds(tmp_path):
    report = run_study("ch6-blind", tmp_path, progress=False, horizon_s=2.0)
    assert all(c["holds"] for c in report["claims"]), report["claims"]
