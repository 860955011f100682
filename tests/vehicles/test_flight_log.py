"""Session figures from the link log: collisions from resampled telemetry, tracking against the
last target sent."""

import numpy as np

from drake_vrb.vehicles.flight_log import resample_positions, telemetry_clearances, tracking_errors


def test_positions_resampled_on_the_common_span():
    t = np.array([0.0, 1.0, 0.5, 1.5])
    ids = np.array([1, 1, 2, 2])
    positions = np.array([[0, 0, 0], [1, 0, 0], [5, 0, 0], [5, 1, 0]], dtype=float)
    grid, resampled = resample_positions(t, ids, positions, [1, 2], 0.25)
    np.testing.assert_allclose(grid, [0.5, 0.75, 1.0])  # both vehicles reported from 0.5 s to 1.0 s
    np.testing.assert_allclose(resampled[:, 0, 0], [0.5, 0.75, 1.0])
    np.testing.assert_allclose(resampled[:, 1, 1], [0.0, 0.25, 0.5])


def test_telemetry_clearances_count_what_the_vehicles_reported():
    t = np.tile(np.arange(0.0, 1.0, 0.1), 2)
    ids = np.repeat([1, 2], 10)
    # Vehicle 2 comes from 2 m to 0.3 m of vehicle 1 (closer than two radii of 0.225 m).
    positions = np.zeros((20, 3))
    positions[10:, 0] = np.linspace(2.0, 0.3, 10)
    log = {"received_t": t, "received_system_id": ids, "received_position": positions}
    metrics = telemetry_clearances(log, [1, 2], np.zeros((0, 3)), 0.225, period=0.1)
    assert metrics["quad_collisions"] > 0 and abs(metrics["min_separation"] - 0.3) < 1e-9
    assert telemetry_clearances(log, [], np.zeros((0, 3)), 0.225) == {"samples": 0}


def test_tracking_errors_against_the_last_target_sent():
    log = {"sent_t": np.array([0.0, 1.0, 2.0]), "sent_system_id": np.array([1, 1, 1]),
           "sent_position": np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], dtype=float),
           "received_t": np.array([0.5, 1.5, 2.0, 3.0]), "received_system_id": np.array([1, 1, 1, 1]),
           "received_position": np.array([[0.1, 0, 0], [1.0, 0.2, 0], [2.0, 0, 0], [9, 9, 9]], dtype=float)}
    errors = tracking_errors(log, [1, 2])
    assert list(errors) == ["1"] and errors["1"]["samples"] == 3  # the report after the last target is not
    np.testing.assert_allclose(errors["1"]["max"], 0.2)
    np.testing.assert_allclose(errors["1"]["rms"], np.sqrt((0.01 + 0.04) / 3))
