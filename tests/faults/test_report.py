"""Fault figures from a log: the healthy swarm's view and each fault's own figures, against
synthetic logs whose answers are known."""

import numpy as np
import pytest

from drake_vrb.faults.config import Fault
from drake_vrb.faults.report import FAR, failed_mask, false_alarms, fault_report, healthy_view, log_arrays
from drake_vrb.scenario import load_scenario
from drake_vrb.simulation import run_simulation


def synthetic_log():
    t = np.arange(0.0, 4.0, 0.25)
    positions = np.zeros((len(t), 3, 3))
    positions[:, :, 2] = 2.0
    positions[:, 1, 0] = 1.0
    positions[:, 2, 0] = 3.0
    positions[t >= 2.0, 0, 2] = 2.0 - 2.0 * (t[t >= 2.0] - 2.0)       # quad 0 falls from t = 2 s
    log = {"t": t, "positions": positions, "reference_positions": positions.copy()}
    log.update(log_arrays([Fault(quad=0, time=2.0, kind="motor_loss")], [2.5, -1.0, -1.0]))
    return log


def test_the_healthy_view_moves_the_failed_quad_away_from_its_failure_on():
    log = synthetic_log()
    mask = failed_mask(log)
    assert mask[:, 0].tolist() == (log["t"] >= 2.0).tolist() and not mask[:, 1:].any()
    view = healthy_view(log)
    assert np.all(view["positions"][log["t"] >= 2.0, 0, 0] >= FAR)
    np.testing.assert_array_equal(view["positions"][:, 1:], log["positions"][:, 1:])
    np.testing.assert_array_equal(view["positions"][log["t"] < 2.0], log["positions"][log["t"] < 2.0])


def test_a_healthy_quad_taken_for_failed_stays_in_the_figures_and_is_reported():
    """Quad 2 found failed at 1 s with no fault scheduled: a false alarm, listed, and (unlike
    quad 0, which failed) kept in the healthy view, its estimate too."""
    log = synthetic_log()
    log["estimated_positions"] = log["positions"] + 0.01
    log["fault_detections"] = np.array([2.5, -1.0, 1.0])
    assert false_alarms(log) == [{"quad": 2, "detected": 1.0}]
    mask = failed_mask(log)
    assert mask[:, 0].tolist() == (log["t"] >= 2.0).tolist() and not mask[:, 1:].any()
    view = healthy_view(log)
    np.testing.assert_array_equal(view["positions"][:, 2], log["positions"][:, 2])
    # the failed quad's estimate moved with its position (no error from the move), the others' kept
    error = view["estimated_positions"] - view["positions"]
    np.testing.assert_array_equal(error[mask], 0.0)
    np.testing.assert_allclose(error[~mask], 0.01, atol=1e-9)


def test_each_fault_reports_its_detection_distance_and_impact():
    log = synthetic_log()
    [entry] = fault_report(log, [Fault(quad=0, time=2.0, kind="motor_loss")], quad_radius=0.2)
    assert entry["detected"] == 2.5 and entry["detection_latency"] == 0.5
    assert entry["min_distance_to_healthy"] == pytest.approx(1.0 - 0.4)          # quad 1, 1 m off, at t = 2
    assert entry["contacts_with_healthy"] == 0
    assert entry["ground_impact"] == 3.0                                        # z - 0.2 < 0 from t = 3 (z = 0)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["motor_loss", "frozen", "unresponsive", "drifting"])
def test_a_failed_quad_is_found_and_kept_clear_of(repo, tmp_path, kind):
    """The obstacle experiment with quad 2 failing at 5 s: found within a second (unresponsive:
    when its stale velocity has taken it the threshold away), no healthy quad touches it or
    anything else, the run ends normally, and a quad that lost its motors lies on the ground."""
    text = (repo / "diagrams" / "paper_exp2_obstacles.yaml").read_text().replace("duration: 25.0", "duration: 12.0")
    text = text.replace("../formations", str(repo / "formations"))
    path = tmp_path / "fault.yaml"
    path.write_text(text + f"faults: [{{quad: 2, time: 5.0, kind: {kind}}}]\n")
    summary = run_simulation(load_scenario(path), tmp_path / "out", replay=False, plots=False)
    [fault] = summary["faults"]
    assert summary["error"] is None and summary["collisions"] == 0
    assert fault["detected"] is not None and fault["detection_latency"] < (3.5 if kind == "unresponsive" else 1.0)
    assert fault["contacts_with_healthy"] == 0 and fault["min_distance_to_healthy"] > 0
    log = np.load(tmp_path / "out" / "log.npz")
    if kind == "motor_loss":
        assert fault["ground_impact"] is not None
        rest = log["positions"][-1, 2]
        assert abs(rest[2] - log["quad_radius"]) < 0.2, "it lies on the ground"
