"""Tests of drake_vrb.monitoring.operator_feedback: margins, status lines, warnings."""

import msgpack
import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams

from drake_vrb.monitoring.operator_feedback import (
    BACKGROUND,
    LOW,
    NONE,
    OK,
    WARNING_BACKGROUND,
    LiveStatus,
    RealTimeMeter,
    StatusPanel,
    lowest_margin_quads,
    margin_classes,
    quad_margins,
)
from drake_vrb.monitoring.scene_writer import Frame


def test_margins_match_a_brute_force_computation():
    rng = np.random.default_rng(0)
    positions = rng.uniform(-5, 5, (60, 3))
    positions[7] = np.nan
    obstacles = np.array([[0.0, 0.0, 1.0], [3.0, -2.0, 0.5]])
    radius = 0.2
    margins = quad_margins(positions, obstacles, radius)
    for i, p in enumerate(positions):
        if i == 7:
            assert np.isnan(margins[i])
            continue
        to_obstacles = np.hypot(p[0] - obstacles[:, 0], p[1] - obstacles[:, 1]) - obstacles[:, 2] - radius
        others = np.delete(positions, [i, 7], axis=0)
        gap = np.linalg.norm(others - p, axis=1).min() - 2 * radius
        assert margins[i] == pytest.approx(min(to_obstacles.min(), gap))
    assert quad_margins(np.zeros((1, 3)), np.zeros((0, 3)), radius)[0] == np.inf


def test_margin_classes_and_lowest_quads():
    margins = np.array([0.5, 0.1, -0.05, np.nan, 0.3, 0.2])
    np.testing.assert_array_equal(margin_classes(margins, 0.25), [OK, LOW, NONE, OK, OK, LOW])
    np.testing.assert_array_equal(lowest_margin_quads(margins, 3), [2, 1, 5])


def test_status_panel_resends_only_from_the_first_change():
    """The page lists controls in the order they were added (Meshcat's GetButtonNames sorts
    them), so a changed line is re-added with every line after it."""
    meshcat = Meshcat(MeshcatParams(host="127.0.0.1", port=0))
    meshcat.AddButton("Forward (W)", "KeyW")  # an operator's button stays
    panel = StatusPanel(meshcat)
    assert panel.show(["a", None, "b", "c"]) == 3
    assert set(meshcat.GetButtonNames()) == {"Forward (W)", "a", "b", "c"}
    assert panel.show(["a", None, "b", "c"]) == 0
    assert panel.show(["a", "x", "b", "c"]) == 2 + 3  # b and c removed; x, b, c added
    assert panel.shown == ["a", "x", "b", "c"]
    assert panel.show(["a", "x", "b", "d"]) == 2
    assert set(meshcat.GetButtonNames()) == {"Forward (W)", "a", "x", "b", "d"}
    panel.clear()
    assert meshcat.GetButtonNames() == ["Forward (W)"]


def test_real_time_meter():
    meter = RealTimeMeter(window=1.0)
    assert meter.add(0.0, 0.0) is None
    assert meter.add(0.5, 0.25) is None
    for k in range(2, 10):
        rate = meter.add(0.5 * k, 0.25 * k)
    assert rate == pytest.approx(0.5)
    assert meter.add(5.0, 0.0) is None  # reset: simulated time went back


def frame(t=0.0, **kwargs):
    return Frame(t, np.zeros((3, 3)), np.zeros((3, 3)), low_margin=0.25, **kwargs)


def background(meshcat):
    return [msgpack.unpackb(meshcat._GetPackedProperty("/Background/<object>", name))["value"]
            for name in ("top_color", "bottom_color")]


def test_live_status_lines_and_warnings_follow_the_inputs():
    meshcat = Meshcat(MeshcatParams(host="127.0.0.1", port=0))
    status = LiveStatus(meshcat, ["A", "B"], transformation_duration=2.0, low_margin=0.25, view="View: test")
    status.target_rate = 1.0
    margins = np.array([1.0, 0.1, 2.0])
    lines = status.lines(frame(formation=0, requested=1, input_status=np.array([1.0, 0.0, 3.0]),
                               margins_fn=lambda: margins, vrb_velocity=np.array([0.3, 0.4, 0.0]),
                               command_velocity=np.array([1.0, 0.0, 0.0])))
    assert lines == ["View: test", "Formation: A", "Requested: B (pending)", "Input: live, 3 rejected",
                     "LOW MARGIN: 1 quads, min 0.10 m", None, "VRB 0.5 m/s, command 1.0 m/s"]
    # The planner switched: transforming for its duration, then settled.
    assert status.lines(frame(1.0, formation=1, requested=1))[1:3] == ["Formation: A -> B", None]
    assert status.lines(frame(3.5, formation=1, requested=1))[1] == "Formation: B"
    # Stale input and a slow simulation: warning lines and a red background, once each.
    wall = 0.0
    for k in range(40):
        wall = 0.1 * k
        status.update(frame(0.05 * k, formation=1, input_status=np.array([0.0, 0.7, 0.0])), wall)
    names = meshcat.GetButtonNames()
    assert "INPUT STALE 0.5 s: braking" in names
    assert "BEHIND REAL TIME: 0.50x" in names
    np.testing.assert_allclose(background(meshcat), WARNING_BACKGROUND)
    assert status.tints == 1
    for k in range(40, 80):  # input back, real time again
        wall = 0.1 * k
        status.update(frame(2.0 + 0.1 * (k - 40), formation=1, input_status=np.array([1.0, 0.0, 0.0])), wall)
    names = meshcat.GetButtonNames()
    assert "Input: live" in names and "Real time: 1.00x" in names
    np.testing.assert_allclose(background(meshcat), BACKGROUND)
    assert status.tints == 2
    # At most two recompositions per second of wall clock.
    assert status.panel.updates <= 2 * wall + 1
