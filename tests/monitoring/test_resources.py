"""The memory estimate that gates a run: what it counts, and a refusal whose advice fits."""

import dataclasses
import pathlib
import re

import pytest

from drake_vrb.apps.cli import main as cli_main
from drake_vrb.monitoring.resources import (
    RunTooLarge,
    available_memory,
    check_memory,
    estimate_memory,
    fitting_duration,
    log_width,
)
from drake_vrb.scenario import load_scenario

REPO = pathlib.Path(__file__).resolve().parent.parent.parent
GRID = """
num_quads: {n}
formations: {library}
transformation_duration: 20.0
vrb_dynamics: {{e3: 0.0}}
"""
LIBRARY = """
num_quads: {n}
safety_diameter: 0.6
formations:
  - {{name: A, generator: {{kind: grid, spacing: 1.0}}}}
  - {{name: B, generator: {{kind: grid, spacing: 1.5}}}}
"""


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    folder = tmp_path_factory.mktemp("grid")
    (folder / "library.yaml").write_text(LIBRARY.format(n=2000))
    path = folder / "grid.yaml"
    path.write_text(GRID.format(n=2000, library=folder / "library.yaml"))
    return path


def test_the_estimate_counts_the_log_the_replay_and_the_planner():
    scenario = load_scenario(REPO / "diagrams" / "paper_200_msl.yaml")
    assert log_width(200) == 12 * 200 + 20 * 200 + 30 + 1 + 200
    short, long = (estimate_memory(scenario, d).parts for d in (100.0, 200.0))
    samples = 100.0 / scenario.config.log.period
    # Past Drake's preallocation the log grows by its width per sample (1.5 in Drake + 1 copy)
    # and the distances of every quad to the 2 obstacles.
    assert long["log"] - short["log"] == pytest.approx(8 * samples * (2.5 * log_width(200) + 200 * 2), rel=1e-3)
    frames = 100.0 / scenario.config.visualization.period
    assert long["replay"] - short["replay"] == pytest.approx(frames * 201 * 1250.0, rel=1e-3)
    assert "replay" not in estimate_memory(scenario, 100.0, replay=False).parts
    assert short["planner"] == 16.0 * 200 ** 2


def decimated(scenario, log_period=None, frame_period=None):
    config = scenario.config
    config = dataclasses.replace(
        config, log=dataclasses.replace(config.log, period=log_period or config.log.period),
        visualization=dataclasses.replace(config.visualization, period=frame_period or config.visualization.period))
    return dataclasses.replace(scenario, config=config)


@pytest.mark.parametrize("replay", [False, True], ids=["no replay", "replay"])
def test_a_run_that_does_not_fit_is_refused_with_advice_that_fits(grid, replay):
    scenario = load_scenario(grid)
    needed = estimate_memory(scenario, 100.0, replay=replay).total
    limit = 0.7 * needed
    with pytest.raises(RunTooLarge) as raised:
        check_memory(scenario, 100.0, replay=replay, limit=limit)
    message = str(raised.value)
    assert re.search(r"this run needs about [0-9.]+ GB of memory \(log .*\) for 2000 quads over 100 s", message)
    remedies = message.split("to fit, use any of: ")[1].split("; ")
    assert len(remedies) >= 2
    for remedy in remedies:  # each remedy on its own makes the run fit
        log = re.search(r"log\.period: ([0-9.e-]+)", remedy)
        frames = re.search(r"visualization\.period: ([0-9.e-]+)", remedy)
        duration = re.search(r"--duration ([0-9.e+]+) or less", remedy)
        if log or frames:
            fixed = decimated(scenario, log and float(log.group(1)), frames and float(frames.group(1)))
            assert estimate_memory(fixed, 100.0, replay=replay).total <= limit
        elif duration:
            assert estimate_memory(scenario, float(duration.group(1)), replay=replay).total <= limit
            assert float(duration.group(1)) == pytest.approx(fitting_duration(scenario, limit, replay=replay), rel=1e-2)
        else:
            assert remedy == "no replay (--no-replay)" and replay
            assert estimate_memory(scenario, 100.0, replay=False).total <= limit
    assert ("visualization.period" in message) == replay


def test_too_many_quads_are_refused_before_anything_is_built(grid, tmp_path, capsys):
    code = cli_main(["simulate", str(grid), "--duration", "30", "--max-memory", "1G", "--out", str(tmp_path / "out")])
    assert code == 2
    err = capsys.readouterr().err
    assert "this run needs about" in err and "more than the 1.07 GB available" in err and "fly fewer quads" in err
    assert not (tmp_path / "out").exists()


def test_the_machine_reports_what_it_has():
    available = available_memory()
    assert available is None or available > 1e8
