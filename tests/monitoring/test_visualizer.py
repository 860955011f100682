"""Tests of drake_vrb.monitoring.visualizer (headless: Meshcat(port=0) serves without a browser)."""

import base64
import re

import msgpack
import numpy as np
import pytest
from pydrake.geometry import Meshcat
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_vrb.monitoring.visualizer import (
    SwarmVisualizer,
    edge_poses,
    quad_colors,
    static_html_commands,
    static_html_paths,
)
from drake_vrb.quadrotor.params import QuadrotorParams

PARAMS = QuadrotorParams.drake_default()


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat(port=0)


def random_states(num_quads, seed=0):
    rng = np.random.default_rng(seed)
    state = np.zeros((num_quads, 12))
    state[:, :3] = rng.uniform(-3, 3, (num_quads, 3))
    state[:, 3:6] = rng.uniform(-0.4, 0.4, (num_quads, 3)) * [1, 1, 5]
    return state


def html_messages(html):
    """The Meshcat commands embedded in a StaticHtml page (base64 msgpack data URLs)."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [msgpack.unpackb(base64.b64decode(blob), raw=False, strict_map_key=False) for blob in blobs]


def animation_tracks(messages):
    """``{path: {track name: (times, values)}}`` from the set_animation command."""
    (animation,) = [m for m in messages if m["type"] == "set_animation"]
    out = {}
    for entry in animation["animations"]:
        clip = entry["clip"]
        out[entry["path"]] = {
            track["name"]: (np.array([key["time"] for key in track["keys"]]) / clip["fps"],
                            [key["value"] for key in track["keys"]])
            for track in clip["tracks"]}
    return out


def packed_transform(meshcat, path):
    matrix = msgpack.unpackb(meshcat._GetPackedTransform(path))["matrix"]
    return np.array(matrix).reshape(4, 4).T  # column-major


def simulate_visualizer(meshcat, state, duration, prefix, **kwargs):
    num_quads = state.shape[0]
    builder = DiagramBuilder()
    visualizer = builder.AddSystem(SwarmVisualizer(meshcat, num_quads, PARAMS, prefix=prefix, **kwargs))
    source = builder.AddSystem(ConstantVectorSource(state.reshape(-1)))
    builder.Connect(source.get_output_port(), visualizer.GetInputPort("state"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    visualizer.start_recording()
    simulator.AdvanceTo(duration)
    return visualizer, simulator


def test_replay_html_has_every_quad_and_is_self_contained(meshcat, tmp_path):
    num_quads = 6
    state = random_states(num_quads)
    edges = np.array([[i, (i + 1) % num_quads] for i in range(num_quads)])
    visualizer, _ = simulate_visualizer(meshcat, state, 0.5, prefix="replay_test",
                                        obstacles=[[0.0, 0.0, 0.5], [2.0, -1.0, 0.3]], edges=edges,
                                        show_vrb=False)
    path = visualizer.finish_recording(tmp_path / "sub" / "replay.html")
    html = path.read_text()
    # Self-contained: no script or stylesheet fetched from the network.
    assert not re.search(r"<script[^>]+src\s*=\s*[\"']?https?:", html, re.I)
    assert not re.search(r"<link[^>]+href\s*=\s*[\"']?https?:", html, re.I)
    messages = html_messages(html)
    objects = {m["path"] for m in messages if m["type"] == "set_object"}
    for i in range(num_quads):
        assert f"/drake/replay_test/quads/{i}/body" in objects
        assert f"/drake/replay_test/quads/{i}/nose" in objects
        assert all(f"/drake/replay_test/quads/{i}/rotor{k}" in objects for k in range(4))
    assert "/drake/replay_test/quads/6/body" not in objects
    assert {"/drake/replay_test/obstacles/0", "/drake/replay_test/obstacles/1"} <= objects
    tracks = animation_tracks(messages)
    objects_helper, animated = static_html_paths(html)
    assert objects_helper == objects and messages == static_html_commands(html)
    assert {f"/drake/replay_test/quads/{i}" for i in range(num_quads)} <= animated
    for i in range(num_quads):
        times, positions = tracks[f"/drake/replay_test/quads/{i}"][".position"]
        # One frame per publish at 32 Hz over [0, 0.5] s.
        np.testing.assert_allclose(times, np.arange(17) / 32)
        np.testing.assert_allclose(positions, np.tile(state[i, :3], (17, 1)), atol=1e-12)
        _, quaternions = tracks[f"/drake/replay_test/quads/{i}"][".quaternion"]
        q = RollPitchYaw(state[i, 3:6]).ToQuaternion()
        expected = np.array([q.x(), q.y(), q.z(), q.w()])  # three.js order
        assert min(np.abs(np.array(quaternions[-1]) - s * expected).max() for s in (1, -1)) < 1e-9
    # Edges are animated: bar length = distance between the quads.
    for k, (a, b) in enumerate(edges):
        _, scales = tracks[f"/drake/replay_test/edges/{k}/bar"][".scale"]
        np.testing.assert_allclose(np.array(scales)[:, 0], np.linalg.norm(state[a, :3] - state[b, :3]))


def test_publish_sets_transforms_and_vrb_triad(meshcat):
    num_quads = 3
    state = random_states(num_quads, seed=2)
    builder = DiagramBuilder()
    visualizer = builder.AddSystem(SwarmVisualizer(meshcat, num_quads, PARAMS, prefix="publish_test"))
    source = builder.AddSystem(ConstantVectorSource(state.reshape(-1)))
    vrb = np.zeros((2, 5, 3))
    vrb[0, 0] = [1.0, 2.0, 3.0]
    vrb[1, 0] = [0.1, -0.2, 0.7]
    vrb_source = builder.AddSystem(ConstantVectorSource(vrb.reshape(-1)))
    builder.Connect(source.get_output_port(), visualizer.GetInputPort("state"))
    builder.Connect(vrb_source.get_output_port(), visualizer.GetInputPort("vrb_jet"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.1)
    assert visualizer.num_publishes >= 4  # periodic at 1/32 s
    for i in range(num_quads):
        transform = packed_transform(meshcat, f"publish_test/quads/{i}")
        np.testing.assert_allclose(transform[:3, 3], state[i, :3], atol=1e-12)
        np.testing.assert_allclose(transform[:3, :3],
                                   RollPitchYaw(state[i, 3:6]).ToRotationMatrix().matrix(), atol=1e-12)
    triad = packed_transform(meshcat, "publish_test/vrb")
    np.testing.assert_allclose(triad[:3, 3], vrb[0, 0])
    np.testing.assert_allclose(triad[:3, :3], RollPitchYaw(vrb[1, 0]).ToRotationMatrix().matrix(), atol=1e-12)


def test_set_edges_hides_surplus_edges_in_the_recording(meshcat, tmp_path):
    num_quads = 4
    visualizer = SwarmVisualizer(meshcat, num_quads, PARAMS, prefix="edges_test", show_vrb=False,
                                 edges=[[0, 1], [1, 2], [2, 3]])
    state = random_states(num_quads, seed=3)
    visualizer.start_recording()
    visualizer.draw(state[:, :3], state[:, 3:6], time=0.0)
    visualizer.set_edges([[0, 3]])
    visualizer.draw(state[:, :3], state[:, 3:6], time=1.0)
    visualizer.set_edges([[0, 3], [3, 1], [1, 0], [2, 0]])  # more than ever before: new objects
    visualizer.draw(state[:, :3], state[:, 3:6], time=2.0)
    tracks = animation_tracks(html_messages(visualizer.finish_recording(tmp_path / "e.html").read_text()))
    times, visible = tracks["/drake/edges_test/edges/2"][".visible"]
    assert list(zip(times, visible)) == [(0.0, True), (1.0, False), (2.0, True)]
    _, scales = tracks["/drake/edges_test/edges/0/bar"][".scale"]
    assert scales[1][0] == pytest.approx(np.linalg.norm(state[0, :3] - state[3, :3]))
    _, scales = tracks["/drake/edges_test/edges/3/bar"][".scale"]
    assert scales[-1][0] == pytest.approx(np.linalg.norm(state[2, :3] - state[0, :3]))
    with pytest.raises(ValueError, match="edges"):
        visualizer.set_edges([[0, 4]])
    with pytest.raises(ValueError, match="edges"):
        visualizer.set_edges([[1, 1]])


def test_non_finite_states_are_skipped_and_counted(meshcat):
    visualizer = SwarmVisualizer(meshcat, 3, PARAMS, prefix="nan_test", show_vrb=False)
    state = random_states(3, seed=4)
    visualizer.draw(state[:, :3], state[:, 3:6])
    state_bad = state.copy()
    state_bad[1, 0] = np.nan
    state_bad[0, :3] += 1.0
    visualizer.draw(state_bad[:, :3], state_bad[:, 3:6])
    assert visualizer.num_skipped_poses == 1
    np.testing.assert_allclose(packed_transform(meshcat, "nan_test/quads/0")[:3, 3], state_bad[0, :3])
    np.testing.assert_allclose(packed_transform(meshcat, "nan_test/quads/1")[:3, 3], state[1, :3])


def test_edge_poses_and_colors():
    rng = np.random.default_rng(5)
    positions = rng.normal(size=(5, 3))
    positions[4] = positions[3] + [0, 0, 0.5]  # vertical edge
    edges = np.array([[0, 1], [2, 3], [3, 4], [1, 1]])
    midpoints, rotations, lengths = edge_poses(positions, edges)
    for k, (a, b) in enumerate(edges):
        np.testing.assert_allclose(rotations[k].T @ rotations[k], np.eye(3), atol=1e-12)
        assert np.linalg.det(rotations[k]) == pytest.approx(1.0)
        np.testing.assert_allclose(midpoints[k], 0.5 * (positions[a] + positions[b]))
        if a != b:
            np.testing.assert_allclose(rotations[k][:, 0] * lengths[k], positions[b] - positions[a],
                                       atol=1e-12)
    assert lengths[3] > 0  # coincident quads: a tiny, invertible bar
    for n in (4, 10, 200):
        colors = quad_colors(n)
        assert colors.shape == (n, 4)
        assert len({tuple(np.round(c, 6)) for c in colors}) == n


def test_bad_arguments(meshcat):
    with pytest.raises(ValueError, match="obstacles"):
        SwarmVisualizer(meshcat, 2, PARAMS, prefix="bad", obstacles=[[0, 0, -1]])
    with pytest.raises(ValueError, match="obstacles"):
        SwarmVisualizer(meshcat, 2, PARAMS, prefix="bad", obstacles=[0, 0, 1, 2])
    with pytest.raises(ValueError, match="num_quads"):
        SwarmVisualizer(meshcat, 0, PARAMS)


def test_trails_are_drawn_from_the_flown_positions(meshcat, tmp_path):
    visualizer = SwarmVisualizer(meshcat, 2, PARAMS, prefix="trail_test", show_vrb=False, trails=True)
    visualizer.start_recording()
    euler = np.zeros((2, 3))
    for k in range(40):  # 1.25 s at 32 Hz, the quads move along x
        positions = np.array([[0.1 * k, 0.0, 1.0], [0.0, 0.1 * k, 2.0]])
        visualizer.draw(positions, euler, time=k / 32)
    messages = html_messages(visualizer.finish_recording(tmp_path / "t.html").read_text())
    lines = {m["path"]: m for m in messages if m["type"] == "set_object" and "trails" in m["path"]}
    assert set(lines) == {"/drake/trail_test/trails/0", "/drake/trail_test/trails/1"}
    # The line's vertices (meshcat packs them as a msgpack float32 extension, type 23).
    geometry = lines["/drake/trail_test/trails/0"]["object"]["geometries"][0]
    attribute = geometry["data"]["attributes"]["position"]
    vertices = np.frombuffer(attribute["array"].data, dtype=np.float32).reshape(-1, 3)
    np.testing.assert_allclose(vertices, np.column_stack([0.4 * np.arange(10), np.zeros(10), np.ones(10)]),
                               atol=1e-6)
    # Sampled every 4th publish (8 Hz): positions 0, 0.4, ..., 3.6 m.
    samples = np.array(visualizer._trail_points)
    np.testing.assert_allclose(samples[:, 0, 0], 0.4 * np.arange(10))
    np.testing.assert_allclose(samples[:, 1, 1], 0.4 * np.arange(10))
    visualizer.clear_trails()
    assert not meshcat.HasPath("trail_test/trails/0")


def test_edge_length_is_keyed_only_when_it_changes_and_replays_exactly(meshcat, tmp_path):
    visualizer = SwarmVisualizer(meshcat, 2, PARAMS, prefix="scale_test", show_vrb=False, edges=[[0, 1]])
    visualizer.start_recording()
    euler = np.zeros((2, 3))
    for k in range(8):
        # Rigid translation for frames 0..4 (length 1), then the quads separate (length 1.5, 2, 2.5).
        separation = 1.0 + 0.5 * max(0, k - 4)
        positions = np.array([[0.1 * k, 0.0, 1.0], [0.1 * k + separation, 0.0, 1.0]])
        visualizer.draw(positions, euler, time=k / 32)
    tracks = animation_tracks(html_messages(visualizer.finish_recording(tmp_path / "s.html").read_text()))
    times, scales = tracks["/drake/scale_test/edges/0/bar"][".scale"]
    # Keys: first frame, the held value re-keyed at frame 4, then every changing frame.
    np.testing.assert_allclose(times, np.array([0, 4, 5, 6, 7]) / 32)
    np.testing.assert_allclose(np.array(scales)[:, 0], [1.0, 1.0, 1.5, 2.0, 2.5])
    # The bar's pose is keyed every frame (it moves with the quads).
    times, positions = tracks["/drake/scale_test/edges/0"][".position"]
    assert len(times) == 8


def test_formation_edges_follow_the_planner_ports_in_the_same_frame(meshcat):
    from drake_vrb.monitoring.visualizer import quad_edges

    slot_edges = [np.array([[0, 1], [1, 2]]), np.array([[0, 2]])]
    visualizer = SwarmVisualizer(meshcat, 3, PARAMS, prefix="follow_test", show_vrb=False,
                                 formation_edges=slot_edges)
    context = visualizer.CreateDefaultContext()
    visualizer.GetInputPort("state").FixValue(context, random_states(3).reshape(-1))
    for index, slot_of_quad in ((0, [0, 1, 2]), (0, [2, 0, 1]), (1, [1, 2, 0])):
        visualizer.GetInputPort("formation_index").FixValue(context, [index])
        visualizer.GetInputPort("slot_assignment").FixValue(context, slot_of_quad)
        visualizer.ForcedPublish(context)
        expected = quad_edges(slot_edges[index], slot_of_quad)
        np.testing.assert_array_equal(visualizer.edges, expected)
        # Each drawn edge joins the quads that hold the slots of a formation edge.
        holder = {slot: quad for quad, slot in enumerate(slot_of_quad)}
        assert {tuple(e) for e in visualizer.edges} == {(holder[a], holder[b]) for a, b in slot_edges[index]}
