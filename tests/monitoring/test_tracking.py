"""A quad farther than the bound from its reference ends the run as failed, naming the quad, the
time and the error, with the outputs kept."""

import json
import pathlib
import re

import numpy as np
import pytest

from drake_vrb.apps.cli import main as cli_main
from drake_vrb.math.layouts import STATE_SIZE
from drake_vrb.monitoring.tracking import tracking_errors
from drake_vrb.scenario import load_scenario
from drake_vrb.simulation import run_simulation

REPO = pathlib.Path(__file__).resolve().parent.parent.parent


def test_tracking_errors_are_position_distances():
    rng = np.random.default_rng(0)
    state, flat = rng.normal(size=(7, STATE_SIZE)), rng.normal(size=(7, 5, 4))
    expected = np.linalg.norm(state[:, :3] - flat[:, 0, :3], axis=1)
    np.testing.assert_allclose(tracking_errors(state.ravel(), flat.ravel(), 7), expected)


def test_a_quad_off_its_reference_fails_the_run_and_names_the_quad_and_time(tmp_path, capsys):
    path = tmp_path / "tight.yaml"
    base = (REPO / "diagrams" / "paper_exp2_obstacles.yaml").read_text()
    library = REPO / "formations" / "five_quads.yaml"
    path.write_text(re.sub(r"formations: .*", f"formations: {library}", base) + "max_tracking_error: 2.0e-6\n")
    summary = run_simulation(load_scenario(path), tmp_path / "run", duration=6.0, progress=False)
    found = re.search(r"quad (\d+) is ([0-9.e-]+) m from its reference at t = ([0-9.]+) s \(bound 2e-06 m",
                      summary["error"])
    assert found and summary["interrupted"], summary["error"]
    quad, error, time = int(found.group(1)), float(found.group(2)), float(found.group(3))
    assert time < 6.0 and summary["simulated_time"] == pytest.approx(time)
    # The same flight without the bound: at that instant that quad is that far off (and the
    # farthest), and no sample before went beyond the bound.
    free = run_simulation(load_scenario(REPO / "diagrams" / "paper_exp2_obstacles.yaml"), tmp_path / "free",
                          duration=time + 0.1, progress=False)
    assert free["error"] is None
    with np.load(tmp_path / "free" / "log.npz") as log:
        errors = np.linalg.norm(log["positions"] - log["reference_positions"], axis=-1)
        k = int(np.argmin(np.abs(log["t"] - time)))
        assert log["t"][k] == pytest.approx(time)
        assert errors[k, quad] == pytest.approx(error, rel=1e-3) and int(np.argmax(errors[k])) == quad
        assert errors[:k].max() <= 2.0e-6
    # The outputs up to then are kept, and the command line says it failed.
    written = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert written["error"] == summary["error"] and (tmp_path / "run" / "replay.html").exists()
    code = cli_main(["simulate", str(path), "--duration", "6", "--out", str(tmp_path / "cli"), "--no-progress"])
    assert code == 1 and f"quad {quad} is" in capsys.readouterr().err
