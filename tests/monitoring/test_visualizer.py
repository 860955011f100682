"""Tests of drake_vrb.monitoring.visualizer: the system in a diagram, the live view's
operator feedback, and the replay (headless: Meshcat(port=0) serves without a browser)."""

import re

import msgpack
import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_vrb.math.layouts import FILTERED_PITCH
from drake_vrb.monitoring.view_plan import VisualizationConfig
from drake_vrb.monitoring.visualizer import SwarmVisualizer, static_html_commands, static_html_paths
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.vrb.sources import VrbDynamicsParams

PARAMS = QuadrotorParams.drake_default()


def new_meshcat():
    return Meshcat(MeshcatParams(host="127.0.0.1", port=0))


def random_states(num_quads, seed=0):
    rng = np.random.default_rng(seed)
    state = np.zeros((num_quads, 12))
    state[:, :3] = rng.uniform(-3, 3, (num_quads, 3))
    state[:, 3:6] = rng.uniform(-0.4, 0.4, (num_quads, 3)) * [1, 1, 5]
    return state


def packed_transform(meshcat, path):
    matrix = msgpack.unpackb(meshcat._GetPackedTransform(path))["matrix"]
    return np.array(matrix).reshape(4, 4).T  # column-major


def packed_property(meshcat, path, name):
    return msgpack.unpackb(meshcat._GetPackedProperty(path, name))["value"]


def vrb_jet(position, yaw, velocity=(0.0, 0.0, 0.0)):
    jet = np.zeros((2, 5, 3))
    jet[0, 0], jet[0, 1], jet[1, 0, 2] = position, velocity, yaw
    return jet


def test_ports_in_a_diagram_pose_the_quads_and_the_vrb_frame():
    meshcat = new_meshcat()
    state = random_states(3, seed=2)
    builder = DiagramBuilder()
    visualizer = builder.AddSystem(SwarmVisualizer(meshcat, 3, PARAMS, prefix="ports"))
    jet = vrb_jet([1.0, 2.0, 3.0], 0.7)
    jet[1, 0, :2] = [0.1, -0.2]
    for port, value in ((visualizer.get_state_input_port(), state.reshape(-1)),
                        (visualizer.get_vrb_jet_input_port(), jet.reshape(-1))):
        builder.Connect(builder.AddSystem(ConstantVectorSource(value)).get_output_port(), port)
    Simulator(builder.Build()).AdvanceTo(0.1)
    assert visualizer.num_publishes >= 4  # periodic at 1/32 s
    for i in range(3):
        transform = packed_transform(meshcat, f"ports/quads/{i}")
        np.testing.assert_allclose(transform[:3, 3], state[i, :3], atol=1e-12)
        np.testing.assert_allclose(transform[:3, :3], RollPitchYaw(state[i, 3:6]).ToRotationMatrix().matrix(),
                                   atol=1e-12)
    frame = packed_transform(meshcat, "ports/vrb")
    np.testing.assert_allclose(frame[:3, 3], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(frame[:3, :3], RollPitchYaw(jet[1, 0]).ToRotationMatrix().matrix(), atol=1e-12)
    assert meshcat.HasPath("ports/vrb/triad") and meshcat.HasPath("ports/quads/0/mesh")


def test_velocity_arrows_follow_the_vrb_and_the_command():
    meshcat = new_meshcat()
    dynamics = VrbDynamicsParams()
    visualizer = SwarmVisualizer(meshcat, 2, PARAMS, prefix="arrows", vrb_dynamics=dynamics)
    state = random_states(2)
    command = np.zeros(8)
    command[FILTERED_PITCH] = 0.5  # half forward stick
    yaw = 0.5 * np.pi
    for k, speed in enumerate((0.0, 0.4, 0.8)):
        visualizer.clock = lambda k=k: float(k)
        visualizer.draw(state[:, :3], state[:, 3:6], 0.125 * k, vrb=vrb_jet([0, 0, 1], yaw, [0.0, speed, 0.0]),
                        filtered_command=command)
        assert packed_property(meshcat, "arrows/vrb/velocity", "visible") == (speed > 0)
        if speed:
            # VRB frame yawed 90 deg: world +y is its +x; the arrow is |v| long (scale).
            np.testing.assert_allclose(packed_transform(meshcat, "arrows/vrb/velocity")[:3, 0], [1, 0, 0],
                                       atol=1e-12)
            scale = packed_property(meshcat, "arrows/vrb/velocity/arrow", "scale")
            np.testing.assert_allclose(scale, [speed * visualizer._arrow_scale] * 3)
    # The command: half stick forward = 0.5 e1/a along the heading.
    np.testing.assert_allclose(packed_property(meshcat, "arrows/vrb/command/arrow", "scale")[0],
                               0.5 * dynamics.max_speed * visualizer._arrow_scale)
    np.testing.assert_allclose(packed_transform(meshcat, "arrows/vrb/command")[:3, 0], [1, 0, 0], atol=1e-12)


def test_requested_formation_ghost_labels_and_warnings(library_of, points_of):
    library = library_of(30)  # Grid and Disk
    meshcat = new_meshcat()
    visualizer = SwarmVisualizer(meshcat, 30, PARAMS, library=library, prefix="ops", transformation_duration=2.0)
    visualizer.set_target_realtime_rate(1.0)
    positions, euler = library[0].positions + [0, 0, 2], np.zeros((30, 3))
    ghost = "ops/vrb/ghost/1"

    def draw(t, wall, formation, request, fresh=1.0):
        visualizer.clock = lambda: wall
        visualizer.draw(positions, euler, t, formation=formation, assignment=np.arange(30), request=request,
                        input_status=[fresh, 0.0 if fresh else 3.0, 0.0])

    draw(0.0, 0.0, 0, [0.0, 0.0])
    assert not meshcat.HasPath(ghost)
    assert "Formation: Grid" in meshcat.GetButtonNames()
    # The operator asks for the disk; the planner has not switched yet: its slots are shown.
    draw(0.5, 0.5, 0, [1.0, 1.0])
    assert packed_property(meshcat, ghost, "visible") is True
    packed = msgpack.unpackb(meshcat._GetPackedObject(ghost), raw=False, strict_map_key=False)
    points, _ = points_of(packed["object"])
    np.testing.assert_allclose(points, library[1].positions, atol=1e-5)
    assert "Requested: Disk (pending)" in meshcat.GetButtonNames()
    draw(1.0, 1.0, 1, [1.0, 1.0])  # switched: transforming for 2 s
    assert "Formation: Grid -> Disk" in meshcat.GetButtonNames()
    assert packed_property(meshcat, ghost, "visible") is True
    # Settled; and now the input goes stale and the simulation runs at half real time.
    for k in range(8):
        draw(3.5 + 0.25 * k, 3.5 + 0.5 * k, 1, [1.0, 1.0], fresh=0.0)
    assert packed_property(meshcat, ghost, "visible") is False
    names = meshcat.GetButtonNames()
    assert "Formation: Disk" in names
    assert any(name.startswith("INPUT STALE") for name in names)
    assert "BEHIND REAL TIME: 0.50x" in names
    assert packed_property(meshcat, "/Background/<object>", "top_color")[0] > 0.9  # tinted red
    # The grid's nearest neighbours are 1 m apart (gap 1 - 2 radius): no low margin.
    assert any(name.startswith("Margin: min 0.55 m") for name in names)


def test_safety_margin_input_overrides_the_computed_margins(library_of, points_of):
    library = library_of(30)
    meshcat = new_meshcat()
    visualizer = SwarmVisualizer(meshcat, 30, PARAMS, library=library, prefix="margin",
                                 config=VisualizationConfig(highlight_count=1))
    margins = np.full(30, 2.0)
    margins[17] = -0.1
    visualizer.draw(library[0].positions, np.zeros((30, 3)), 0.0, margins=margins)
    packed = msgpack.unpackb(meshcat._GetPackedObject("margin/vrb/cloud"), raw=False, strict_map_key=False)
    _, colors = points_of(packed["object"])
    np.testing.assert_allclose(colors[17], [1.0, 0.0, 0.0], atol=1e-6)
    assert np.abs(colors[np.arange(30) != 17] - [1.0, 0.0, 0.0]).max(axis=1).min() > 0.1
    # The quad with the lowest margin is the one drawn in full geometry.
    np.testing.assert_allclose(packed_transform(meshcat, "margin/highlight/0")[:3, 3], library[0].positions[17])


def test_non_finite_states_are_skipped_and_counted():
    meshcat = new_meshcat()
    visualizer = SwarmVisualizer(meshcat, 3, PARAMS, prefix="nan", show_vrb=False)
    state = random_states(3, seed=4)
    visualizer.clock = lambda: 0.0
    visualizer.draw(state[:, :3], state[:, 3:6], 0.0)
    bad = state.copy()
    bad[1, 0] = np.nan
    bad[0, :3] += 1.0
    visualizer.clock = lambda: 1.0
    visualizer.draw(bad[:, :3], bad[:, 3:6], 1.0)
    assert visualizer.num_skipped_poses == 1
    np.testing.assert_allclose(packed_transform(meshcat, "nan/quads/0")[:3, 3], bad[0, :3])
    np.testing.assert_allclose(packed_transform(meshcat, "nan/quads/1")[:3, 3], state[1, :3])


def test_replay_is_self_contained_and_separate_from_the_live_view(tmp_path, library_of, synthetic_flight):
    library = library_of(40)
    meshcat = new_meshcat()
    visualizer = SwarmVisualizer(meshcat, 40, PARAMS, [[0.0, 30.0, 0.5]], library=library, prefix="sep",
                                 camera=([-20.0, 0.0, 10.0], [0.0, 0.0, 2.0]))
    visualizer.start_recording(live=True)
    for t, positions, euler, jet, formation, _ in synthetic_flight(library, 1.0, visualizer.period, morph=(0.2, 0.6)):
        visualizer.draw(positions, euler, t, vrb=jet, formation=formation, assignment=np.arange(40))
    html = visualizer.finish_recording(tmp_path / "sub" / "replay.html").read_text()
    assert not re.search(r"<script[^>]+src\s*=\s*[\"']?https?:", html, re.I)
    assert not re.search(r"<link[^>]+href\s*=\s*[\"']?https?:", html, re.I)
    objects, animated = static_html_paths(html)
    assert "/drake/sep/obstacles/0" in objects and "/drake/sep/vrb" in animated
    # The live cloud is not in the replay; the replay's snapshots never reached the live page.
    assert "/drake/sep/vrb/cloud" not in objects and "/drake/sep/vrb/cloud_snapshots/0" in objects
    assert meshcat.HasPath("sep/vrb/cloud") and not meshcat.HasPath("sep/vrb/cloud_snapshots")
    # The camera sees beyond Meshcat's default 100 m far plane.
    cameras = [c for c in static_html_commands(html) if c.get("path") == "/Cameras/default/rotated"]
    assert cameras and cameras[-1]["object"]["object"]["far"] >= 1000
    assert visualizer.replay_stats["html_bytes"] == (tmp_path / "sub" / "replay.html").stat().st_size
    with pytest.raises(RuntimeError, match="no recording was started"):
        visualizer.finish_recording()


def test_edges_are_checked():
    visualizer = SwarmVisualizer(new_meshcat(), 4, PARAMS, prefix="edges", edges=[[0, 1]])
    with pytest.raises(ValueError, match=r"edges: quad indices must be in \[0, 3\]"):
        visualizer.set_edges([[0, 4]])
    with pytest.raises(ValueError, match="joins a quad to itself"):
        visualizer.set_edges([[1, 1]])
    with pytest.raises(ValueError, match="num_quads"):
        SwarmVisualizer(new_meshcat(), 0, PARAMS)
    with pytest.raises(ValueError, match="obstacles"):
        SwarmVisualizer(new_meshcat(), 2, PARAMS, obstacles=[[0, 0, -1]])


def test_trails_are_drawn_from_the_flown_positions(tmp_path, points_of):
    visualizer = SwarmVisualizer(new_meshcat(), 2, PARAMS, prefix="trail", show_vrb=False, trails=True)
    visualizer.start_recording(live=False)
    euler = np.zeros((2, 3))
    for k in range(40):  # 1.25 s at 32 Hz, the quads move along x and y
        visualizer.draw(np.array([[0.1 * k, 0.0, 1.0], [0.0, 0.1 * k, 2.0]]), euler, k / 32)
    commands = static_html_commands(visualizer.finish_recording(tmp_path / "t.html").read_text())
    lines = {c["path"]: c for c in commands if c["type"] == "set_object" and "trails" in c["path"]}
    assert set(lines) == {"/drake/trail/trails/0", "/drake/trail/trails/1"}
    points, _ = points_of(lines["/drake/trail/trails/0"]["object"])
    # Sampled every 1/8 s (every 4th frame): 0, 0.4, ..., 3.6 m.
    np.testing.assert_allclose(points, np.column_stack([0.4 * np.arange(10), np.zeros(10), np.ones(10)]), atol=1e-6)
    visualizer.clear_trails()
    assert not visualizer.meshcat.HasPath("trail/trails/0")
