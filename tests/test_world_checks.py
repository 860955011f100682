"""Scenarios against their world: starts outside the flight volume or too close to its planes are
refused with the key named; held full-down throttle and a push into the fence never take a
reference out of the volume or a flown quad into the ground; the gate scenario flies clean."""

import json

import numpy as np
import pytest

from drake_vrb.scenario import ScenarioError, load_scenario
from drake_vrb.simulation import run_simulation

FIVE = "formations/five_quads.yaml"


def scenario_text(body, formation="Pyramid", z=1.5):
    return (f"num_quads: 5\nformations: {FIVE}\ninitial_formation: {formation}\n"
            f"initial_vrb: {{position: [0.0, 0.0, {z}], yaw: 0.0}}\n{body}")


def load(repo, body, **kwargs):
    return load_scenario(data=scenario_text(body, **kwargs).replace(FIVE, str(repo / FIVE)))


@pytest.mark.parametrize("body, message", [
    ("flight_volume: {ground_height: 1.4}\n", r"flight_volume\.ground_height: quad \d .* inside the ground"),
    ("flight_volume: {ground_height: 1.1}\n", r"flight_volume\.ground_height: quad \d .* 0\.230 m from the ground"),
    ("flight_volume: {ceiling: 2.0}\n", r"flight_volume\.ceiling: quad \d .* the ceiling"),
    ("flight_volume: {inclusion: {center: [5.0, 0.0], radius: 5.3}}\n", r"flight_volume\.inclusion: quad"),
    ("flight_volume: {exclusions: [{polygon: [[-1, -1], [1, -1], [0, 1]]}]}\n",
     r"flight_volume\.exclusions: quad \d .* inside the exclusion 0"),
    ("obstacles: [{shape: sphere, position: [0.6, 0.6, 1.33], radius: 0.3}]\n",
     r"obstacles\[0\]: the initial formation 'Pyramid' at initial_vrb intersects this obstacle"),
    ("flight_volume: {ceiling: 2.8}\n", r"initial_vrb\.position: the formations reach 0\.\d+ m from a plane"),
    ("fields: {boundary_cutoff: 0.3}\n", r"fields\.boundary_cutoff: 0\.3 m must exceed the safety margin"),
])
def test_a_start_outside_the_volume_is_refused_naming_the_boundary(repo, body, message):
    with pytest.raises(ScenarioError, match=message):
        load(repo, body)


def test_a_keyframed_vrb_that_leaves_the_volume_is_refused(repo):
    keyframes = ("operator:\n  keyframes:\n    - {time: 0.0, position: [0.0, 0.0, 1.5]}\n"
                 "    - {time: 4.0, position: [0.0, 0.0, 0.3]}\n")
    with pytest.raises(ScenarioError, match=r"operator\.keyframes: at t = .* flight_volume\.ground_height"):
        load(repo, keyframes)


@pytest.mark.slow
def test_throttle_held_down_and_a_push_into_the_fence_stay_in_the_volume(repo, tmp_path):
    """The report's session (Pyramid at 1.5 m, throttle fully down for 18 s) and a push into a
    fence at full stick: every reference stays the standoff above the ground and inside the
    fence, no flown quad touches the ground, and the safety layer did not have to act."""
    body = ("flight_volume: {inclusion: {polygon: [[-4, -4], [6, -4], [6, 4], [-4, 4]]}}\n"
            "operator: {interpolation: linear, joystick: [[0.0, 0, 0, 0, 0], [0.5, 0, 0.0, 0, -1.0],"
            " [9.0, 0, 0.0, 0, -1.0], [9.5, 0, 1.0, 0, -1.0], [18.0, 0, 1.0, 0, -1.0]]}\nduration: 18.0\n")
    path = tmp_path / "down.yaml"
    path.write_text(scenario_text(body).replace(FIVE, str(repo / FIVE)))
    summary = run_simulation(load_scenario(path), tmp_path / "out", replay=False, plots=False)
    log = np.load(tmp_path / "out" / "log.npz")
    reference, flown = log["reference_positions"], log["positions"]
    assert reference[..., 2].min() >= 0.8 - 1e-3 and flown[..., 2].min() - log["quad_radius"] > 0.5
    assert reference[..., 0].max() <= 6.0 - 0.8 + 1e-3            # the fence at x = 6
    assert summary["ground_contacts"] == summary["fence_breaches"] == summary["collisions"] == 0
    assert summary["reference_min_volume_distance"] >= 0.8 - 1e-3
    # it pressed on the fence: the VRB stops where the library's widest formation (the Line,
    # 2.4 m from its centre) would keep the standoff at any yaw
    assert log["vrb_position"][-1, 0] == pytest.approx(6.0 - 2.4 - 0.8, abs=1e-3)
    saved = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert saved["monitor_counts"]["ground_contacts"] == 0


@pytest.mark.slow
def test_the_gate_scenario_flies_through_without_collision(repo, tmp_path):
    scenario = load_scenario(repo / "diagrams" / "gate_and_beam.yaml")
    summary = run_simulation(scenario, tmp_path, replay=False, plots=False)
    assert summary["collisions"] == summary["fence_breaches"] == 0
    assert summary["min_obstacle_clearance"] > 0.3 and summary["reference_min_obstacle_distance"] >= 0.325 - 1e-9
    log = np.load(tmp_path / "log.npz")
    assert log["positions"][-1, :, 0].min() > 5.5, "the formation passed the gate and the beam"
    assert set(log["shape_names"]) >= {"left post", "right post", "lintel", "beam", "ground", "ceiling"}
