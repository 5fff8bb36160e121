"""`blindgrasp reproduce envelope`: the mass × set-point-size map."""

import csv
import json

import numpy as np
import pytest

from blindgrasp_gym.cli import main
from blindgrasp_gym.experiments import envelope

TINY = ["reproduce", "envelope", "--hand", "Allegro10x", "--agent", "robust-pid",
        "--masses", "0.1,1.0", "--translations", "0.1,0.224", "--rotations", "0.2,0.8",
        "--horizon-s", "0.1", "--no-progress"]


def _load(path):
    data = json.loads(path.read_text())
    data.pop("timing")
    for c in data["cells"]:
        c.pop("wall_s")
    return data


def test_default_grids_follow_the_hand():
    m, t, r = envelope.default_grid("Allegro10x")
    assert m == [0.1, 0.25, 0.5, 0.75, 1.0]                 # §4.4.1's box, absolute
    assert t[2] == pytest.approx(np.hypot(0.1, 0.2))         # factor 1: §4.4.1's Δr
    assert r == list(envelope.ROTATIONS)
    m1, t1, _ = envelope.default_grid("Allegro")              # 0.02 kg cube, length scale 0.1
    assert m1 == pytest.approx([0.004, 0.01, 0.02, 0.03, 0.04])
    assert t1[2] == pytest.approx(0.1 * np.hypot(0.1, 0.2))
    assert envelope._delta_r("translation", t[2]) == pytest.approx([0, -0.1, -0.2, 0, 0, 0])
    assert envelope._delta_r("rotation", 0.4) == [0, 0, 0, 0, 0, 0.4]


def test_tiny_grid_writes_json_csv_png_with_every_cell(tmp_path, capsys):
    assert main(TINY + ["--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "physical contact, mass × translation" in out and "ideal contact" in out
    stem = tmp_path / "envelope_Allegro10x_robust-pid"
    data = json.loads(stem.with_suffix(".json").read_text())
    assert data["hand"] == "Allegro10x" and data["agent"] == "robust-pid"
    assert data["contacts"] == ["physical", "ideal"] and data["horizon_s"] == 0.1
    assert data["env_kwargs"] == {"object": "box_200x034x034", "joint_damping": 0.1}
    cells = data["cells"]
    assert len(cells) == 2 * 2 * (2 + 2)                  # contacts × masses × sizes
    for contact in ("physical", "ideal"):
        for axis, sizes in (("translation", [0.1, 0.224]), ("rotation", [0.2, 0.8])):
            mine = [c for c in cells if c["contact"] == contact and c["axis"] == axis]
            assert sorted((c["mass"], c["size"]) for c in mine) == sorted(
                (m, s) for m in (0.1, 1.0) for s in sizes)
            sm = data["summary"][contact][axis]
            assert sm["cells"] == 4 and sm["held"] == sum(c["held"] for c in mine)
    for c in cells:
        assert c["held"] == (c["failure"] is None)
        err = c["final_pos_error"] if c["axis"] == "translation" else c["final_ori_error"]
        assert c["error_ratio"] == pytest.approx(err / c["size"])
        assert c["steps"] <= 34                            # 0.1 s at 3 ms
        if c["axis"] == "translation":
            d = np.array(c["delta_r"][:3])
            assert np.linalg.norm(d) == pytest.approx(c["size"])
            assert d / c["size"] == pytest.approx([0, -0.1 / 0.2236068, -0.2 / 0.2236068])
        else:
            assert c["delta_r"] == [0, 0, 0, 0, 0, c["size"]]
    with stem.with_suffix(".csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(cells)
    for row, c in zip(rows, cells):
        assert (row["contact"], row["axis"]) == (c["contact"], c["axis"])
        assert float(row["mass"]) == c["mass"] and float(row["size"]) == c["size"]
        assert row["held"] == str(c["held"]) and row["failure"] == (c["failure"] or "")
    assert stem.with_suffix(".png").stat().st_size > 10_000


def test_workers_give_the_serial_cells(tmp_path):
    args = TINY[:6] + ["--masses", "0.1,1.0", "--translations", "0.224", "--rotations", "0.4",
                       "--horizon-s", "0.1", "--no-progress"]
    assert main(args + ["--out", str(tmp_path / "serial")]) == 0
    assert main(args + ["--out", str(tmp_path / "pool"), "--workers", "2"]) == 0
    name = "envelope_Allegro10x_robust-pid.json"
    a, b = _load(tmp_path / "serial" / name), _load(tmp_path / "pool" / name)
    assert a == b


@pytest.mark.parametrize("flags,match", [
    (["--masses", "abc"], "--masses must be comma-separated numbers"),
    (["--masses", "0.1,-1"], "masses must be positive"),
    (["--translations", "0"], "translations must be positive"),
    (["--translations", "none", "--rotations", "none"], "no set-point sizes"),
    (["--workers", "0"], "--workers must be a positive integer"),
    (["--workers", "two"], "--workers must be a positive integer"),
    (["--hand", "Hand9"], "unknown hand"),
    (["--agent", "robust-pid,telepathy"], "unknown agent"),
    (["--contact", "physical,soft"], "contact mode"),
    (["--horizon-s", "-1"], "horizon_s must be a positive"),
    (["--all"], "--all apply to the studies"),
    (["--max-episodes", "2"], "--max-episodes apply to the studies"),
])
def test_bad_flags_exit_2_with_one_line(flags, match, capsys, tmp_path):
    assert main(["reproduce", "envelope", "--out", str(tmp_path), *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and match in err[0]
    assert not list(tmp_path.iterdir())                    # nothing ran


def test_envelope_flags_on_a_study_are_an_error(capsys):
    # (--workers applies to the studies too: their episodes on a process pool)
    assert main(["reproduce", "ch5-slip", "--hand", "Allegro10x", "--masses", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: --hand, --masses apply only to `blindgrasp reproduce envelope`"]


def test_unknown_flag_is_argparse_exit_2():
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "envelope", "--bogus"])
    assert exc.value.code == 2


def test_reproduce_all_and_list_do_not_run_the_envelope(monkeypatch, capsys, tmp_path):
    import blindgrasp_gym.experiments.studies as studies

    def boom(*a, **k):
        raise AssertionError("the envelope ran")

    monkeypatch.setattr(envelope, "run_config", boom)
    monkeypatch.setattr(envelope, "run_from_config", boom)
    assert main(["reproduce", "--list"]) == 0
    assert "envelope" not in capsys.readouterr().out
    monkeypatch.setattr(studies, "STUDIES", {})
    monkeypatch.setattr("blindgrasp_gym.experiments.STUDIES", {})
    assert main(["reproduce", "--all", "--out", str(tmp_path), "--no-progress"]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1] == "0/0 claims hold"
