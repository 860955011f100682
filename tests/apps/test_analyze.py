"""``drake-vrb analyze`` as a user runs it."""

import json

import pytest

from drake_vrb.apps.cli import main


def test_analyze_writes_the_table_and_the_figures(repo, tmp_path, capsys):
    code = main(["analyze", str(repo / "diagrams/paper_exp1_five_quads.yaml"), "--no-packed", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    for name in ("analysis.json", "modes.png", "operator_bode.png", "disturbances.png", "margins.png"):
        assert (tmp_path / name).stat().st_size > 1000, name
    report = json.loads((tmp_path / "analysis.json").read_text())
    assert report["stability"]["stable"] and report["hover_check"]["flight_core_vs_quadrotor_linearization"] < 1e-9
    pitch = report["operator"]["pitch"]["VRB"]
    # e1 / a = 1 m/s per unit stick, read at the grid's lowest frequency (0.01 rad/s: 1 - O((w / a)^2))
    assert pitch["dc_gain"] == pytest.approx(1.0, rel=1e-4)
    # stick filter tau + VRB chain 1/a + 3/alpha = 1.433 s, plus the samples' own delays
    assert 1400 < pitch["delay_ms"] < 1470
    assert report["disturbances"]["external_force on quad 0"]["largest_other_peak"] < 1e-12
    assert "modes: stable" in out and "rate and latency limits" in out


@pytest.mark.parametrize("args, message", [
    (["--cruise", "5,0,0"], "beyond full stick"),
    (["--at", "99"], "scenario's duration"),
])
def test_bad_operating_points_are_refused(repo, tmp_path, capsys, args, message):
    code = main(["analyze", str(repo / "diagrams/paper_exp1_five_quads.yaml"), "--no-packed", "--out", str(tmp_path),
                 *args])
    assert code == 2 and message in capsys.readouterr().err


def test_cruise_and_turn_are_exclusive(repo, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["analyze", str(repo / "diagrams/paper_exp1_five_quads.yaml"), "--cruise", "1,0,0", "--turn", "0.2"])
    assert exit_.value.code == 2
