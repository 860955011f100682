"""The scripts in examples/ run as a user would run them."""

import pathlib
import runpy
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parent.parent / "examples"


def run_example(name, capsys, monkeypatch, *args):
    monkeypatch.setattr(sys, "argv", [name, *args])
    try:
        runpy.run_path(str(EXAMPLES / name), run_name="__main__")
    except SystemExit as exit_:  # scripts may end with sys.exit(main())
        assert exit_.code in (0, None)
    return capsys.readouterr().out


def test_hover_linearization_reports_a_stable_controllable_loop(capsys, monkeypatch):
    out = run_example("hover_linearization.py", capsys, monkeypatch)
    assert "-> stable" in out and "NOT stable" in out  # 1/16 s sampling is shown to fail
    assert "rank 12 of 12" in out


@pytest.mark.slow
def test_swarm_in_python_flies_the_obstacle_experiment(capsys, monkeypatch):
    out = run_example("swarm_in_python.py", capsys, monkeypatch)
    clearance = float(out.split("closest approach to an obstacle: ")[1].split(" m")[0])
    assert 0.0 < clearance < 0.5  # passes close to the cylinders, without touching them
    assert "'vector_fields'" in out and "'controller'" in out


def test_single_quad_example_writes_its_files(capsys, monkeypatch, tmp_path):
    out = run_example("single_quad_minsnap.py", capsys, monkeypatch, "--duration", "2", "--out", str(tmp_path))
    assert (tmp_path / "replay.html").exists() and (tmp_path / "tracking.png").exists()
    assert str(tmp_path) in out


def test_linearize_sub_diagram_names_its_inputs_and_modes(capsys, monkeypatch):
    out = run_example("linearize_sub_diagram.py", capsys, monkeypatch)
    assert "inputs (signals entering the sub-diagram): ['flow_disturbance', 'formation_planner.slot_targets', " \
           "'vrb_source.vrb_jet']" in out
    assert "formation-relative" in out and "spectral radius" in out
