"""Tests of drake_vrb.monitoring.scene_writer through SwarmVisualizer: what each representation
puts into the replay (decoded from the StaticHtml), the replay's size budget, and the live
stream's message and byte budgets (counted by a Meshcat that records what it sends)."""

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams

from drake_vrb.math.rotations import rotation_from_rpy
from drake_vrb.monitoring.view_plan import REPLAY_FIXED_BYTES, VisualizationConfig
from drake_vrb.monitoring.visualizer import SwarmVisualizer
from drake_vrb.quadrotor.params import QuadrotorParams

PARAMS = QuadrotorParams.drake_default()


def new_meshcat():
    return Meshcat(MeshcatParams(host="127.0.0.1", port=0))


def record(visualizer, frames, tmp_path, **draw):
    visualizer.start_recording(live=False)
    for t, positions, euler, jet, formation, _ in frames:
        visualizer.draw(positions, euler, t, vrb=jet, formation=formation,
                        assignment=np.arange(len(positions)), **draw)
    return visualizer.finish_recording(tmp_path / "replay.html").read_text()


def visible_snapshot(tracks, prefix, time):
    """Indices of the snapshots under ``prefix`` visible at ``time`` (step interpolation)."""
    shown = []
    for path, track in tracks.items():
        if path.startswith(prefix) and ".visible" in track:
            times, values = track[".visible"]
            k = np.searchsorted(times, time + 1e-9) - 1
            if k >= 0 and values[k]:
                shown.append(int(path.rsplit("/", 1)[1]))
    return shown


def test_full_view_replay_keys_every_quad_and_snapshots_the_edges(tmp_path, library_of, synthetic_flight,
                                                                  decode_replay, points_of):
    library = library_of(4)
    visualizer = SwarmVisualizer(new_meshcat(), 4, PARAMS, library=library, prefix="full")
    assert visualizer.plan.full
    frames = list(synthetic_flight(library, 1.0, visualizer.period, morph=(0.25, 0.75)))
    tracks, objects = decode_replay(record(visualizer, frames, tmp_path))
    times = np.array([f[0] for f in frames])
    for i in range(4):
        key_times, positions = tracks[f"/drake/full/quads/{i}"][".position"]
        np.testing.assert_allclose(key_times, times)  # every frame at 32 Hz
        np.testing.assert_allclose(positions, [f[1][i] for f in frames], atol=1e-12)
        _, quaternions = tracks[f"/drake/full/quads/{i}"][".quaternion"]
        assert len(quaternions) == len(frames)
        assert f"/drake/full/quads/{i}/mesh" in objects
    # The VRB frame is keyed every frame too; edges are line segments in its coordinates,
    # snapshotted while the formation changes shape and shown one at a time.
    vrb_times, vrb_positions = tracks["/drake/full/vrb"][".position"]
    np.testing.assert_allclose(vrb_positions, [f[3][0, 0] for f in frames], atol=1e-12)
    snapshots = sorted(p for p in objects if p.startswith("/drake/full/vrb/edges_snapshots/"))
    assert len(snapshots) > 3
    for t in times:
        assert len(visible_snapshot(tracks, "/drake/full/vrb/edges_snapshots/", t)) == 1
    # The snapshot shown at the end joins the quads of the second formation's edges.
    last = visible_snapshot(tracks, "/drake/full/vrb/edges_snapshots/", times[-1])[0]
    points, _ = points_of(objects[f"/drake/full/vrb/edges_snapshots/{last}"])
    relative = frames[-1][5]
    edges = library[1].edges
    np.testing.assert_allclose(points.reshape(-1, 2, 3), np.stack([relative[edges[:, 0]], relative[edges[:, 1]]], 1),
                               atol=1e-5)


def test_cloud_view_replay_animates_the_vrb_frame_and_shows_one_cloud_at_a_time(tmp_path, library_of,
                                                                              synthetic_flight, decode_replay,
                                                                              points_of):
    library = library_of(300)
    visualizer = SwarmVisualizer(new_meshcat(), 300, PARAMS, library=library, prefix="cloud",
                                 transformation_duration=1.0)
    assert visualizer.plan.representation == "cloud"
    frames = list(synthetic_flight(library, 3.0, visualizer.period, morph=(1.0, 2.0)))
    tracks, objects = decode_replay(record(visualizer, frames, tmp_path))
    # The VRB frame carries the rigid motion: its pose is keyed every frame (32 Hz).
    key_times, positions = tracks["/drake/cloud/vrb"][".position"]
    assert len(key_times) == len(frames)
    np.testing.assert_allclose(positions[-1], frames[-1][3][0, 0], atol=1e-12)
    # Clouds (VRB coordinates) only when the shape changed: one while the formation was rigid
    # and flown and yawed (0-1 s and 2-3 s), at most 8 per second while it changed.
    clouds = {int(p.rsplit("/", 1)[1]): points_of(o) for p, o in objects.items()
              if p.startswith("/drake/cloud/vrb/cloud_snapshots/")}
    shown_at = {}
    for t, *_ in frames:
        (k,) = visible_snapshot(tracks, "/drake/cloud/vrb/cloud_snapshots/", t)
        shown_at[t] = k
    assert len({shown_at[t] for t in shown_at if t < 1.0}) == 1
    assert len({shown_at[t] for t in shown_at if t > 2.1}) == 1
    assert 4 <= len(clouds) <= 2 + 8
    # Every cloud holds all 300 quads; the one shown at t holds their relative positions at
    # the time it was taken, so within the shape tolerance of the current ones.
    tolerance = visualizer.plan.shape_tolerance
    for t, _, _, _, _, relative in frames:
        points, colors = clouds[shown_at[t]]
        assert points.shape == (300, 3)
        assert np.linalg.norm(points - relative, axis=1).max() <= tolerance + 1e-5 or 1.0 < t < 2.0
    # Two highlighted quads in full geometry, keyed every frame; the ghost of the formation
    # being flown to is shown during the transformation only.
    assert len(tracks["/drake/cloud/highlight/0"][".position"][0]) == len(frames)
    times, visible = tracks["/drake/cloud/vrb/ghost/1"][".visible"]
    assert [bool(v) for v in visible] == [False, True, False]
    assert times[1] == pytest.approx(1.0, abs=0.13) and times[2] == pytest.approx(2.0, abs=0.13)


def test_low_margin_quads_are_coloured_in_the_cloud_and_marked_in_full_geometry(tmp_path, library_of,
                                                                                synthetic_flight, decode_replay,
                                                                                points_of):
    library = library_of(40)
    # A cylinder the grid's corner quad 0 touches at t = 0 (the VRB flies away along +x).
    corner = library[0].positions[0] + [0.0, 0.0, 2.0]
    obstacles = [[corner[0] - 0.05, corner[1] - 0.4, 0.3]]
    for representation in ("cloud", "full"):
        visualizer = SwarmVisualizer(new_meshcat(), 40, PARAMS, obstacles, library=library, prefix=representation,
                                     config=VisualizationConfig(representation=representation))
        frames = list(synthetic_flight(library, 1.0, visualizer.period, morph=(5.0, 6.0), yaw_rate=0.0))
        tracks, objects = decode_replay(record(visualizer, frames, tmp_path))
        if representation == "cloud":
            first = objects["/drake/cloud/vrb/cloud_snapshots/0"]
            _, colors = points_of(first)
            np.testing.assert_allclose(colors[0], [1.0, 0.0, 0.0], atol=1e-6)  # inside: red
            assert np.all(np.abs(colors[5:] - [1.0, 0.0, 0.0]).max(axis=1) > 0.1)
            # Once it flew clear, a new cloud without the mark.
            last = max(int(p.rsplit("/", 1)[1]) for p in objects if "cloud_snapshots" in p)
            _, colors = points_of(objects[f"/drake/cloud/vrb/cloud_snapshots/{last}"])
            assert np.abs(colors[0] - [1.0, 0.0, 0.0]).max() > 0.1
        else:
            times, visible = tracks["/drake/full/quads/0/low_margin"][".visible"]
            assert visible[0] and not visible[-1]
            assert not any(tracks["/drake/full/quads/20/low_margin"][".visible"][1])


def test_replay_of_a_large_swarm_stays_within_its_budget(tmp_path, library_of, synthetic_flight):
    """The worst case: 5000 quads whose shape changes all the time (the formation morphs over
    the whole run), so every snapshot the budget allows is taken."""
    library = library_of(5000)
    config = VisualizationConfig(replay_mb_per_s=1.0)
    visualizer = SwarmVisualizer(new_meshcat(), 5000, PARAMS, library=library, config=config)
    seconds = 6.0
    frames = synthetic_flight(library, seconds, visualizer.period, morph=(0.0, seconds))
    size = len(record(visualizer, frames, tmp_path))
    stats = visualizer.replay_stats
    assert stats["cloud_updates_deferred"] > 0 and stats["edge_updates_deferred"] > 0  # the budget bit
    assert stats["cloud_updates"] >= seconds  # ... and still left a cloud per second or more
    # Within the budget per simulated second, plus one second saved up and one object of
    # each kind (a bucket lets one object through while its balance is positive).
    largest = 1.4 * 24 * 14000 * 4 / 3
    assert size - REPLAY_FIXED_BYTES <= config.replay_mb_per_s * 1e6 * (seconds + 1.0) + largest
    assert stats["estimated_shape_bytes"] <= size


@pytest.mark.parametrize("num_quads, speedup", [(5, 1.0), (5000, 1.0), (5000, 10.0)])
def test_live_stream_stays_within_its_message_and_byte_budgets(num_quads, speedup, clock, counting_meshcat,
                                                              library_of, synthetic_flight):
    """Counted at the Meshcat API: every message and its packed size, per second of wall
    clock, while the formation changes shape, a request is pending, the input is stale and
    quads pass an obstacle -- with the simulation at real time and 10 times faster."""
    library = library_of(num_quads)
    meshcat = counting_meshcat(new_meshcat(), clock)
    corner = library[0].positions[0] + [0.0, 0.0, 2.0]
    config = VisualizationConfig()
    visualizer = SwarmVisualizer(meshcat, num_quads, PARAMS, [[corner[0] + 1.0, corner[1] - 0.6, 0.3]],
                                 library=library, config=config, transformation_duration=2.0)
    visualizer.clock = clock
    visualizer.set_target_realtime_rate(1.0)
    meshcat.sent.clear()  # the initial scene is not part of the stream
    seconds = 4.0 * speedup
    for t, positions, euler, jet, formation, _ in synthetic_flight(library, seconds, visualizer.period,
                                                                   morph=(0.5 * speedup, 3.5 * speedup)):
        clock.now = t / speedup
        visualizer.draw(positions, euler, t, vrb=jet, formation=formation, assignment=np.arange(num_quads),
                        request=[1.0, 1.0], input_status=[0.0, t, 0.0], filtered_command=np.full(8, 0.5))
    wall = seconds / speedup
    messages, size = meshcat.rates(0.0, wall + 1e-9)
    assert messages <= config.live_messages_per_s
    # Bytes: the budget, plus one second saved up and one cloud and one edge set at the start.
    first = sum(s[3] for s in meshcat.sent if s[1] in ("SetObject", "SetLineSegments") and s[0] == 0.0)
    assert size * wall <= config.live_mb_per_s * 1e6 * (wall + 1.0) + first
    stats = visualizer.live_stats()
    assert stats["cloud_updates"] + stats["edge_updates"] > 2  # the shape did go out
    assert stats["status_updates"] >= 1 and stats["warning_tints"] == 1  # stale input: tinted once
    if speedup > 1:  # faster than real time: frames are dropped live, none in a recording
        assert stats["frames"] == len(list(synthetic_flight(library, seconds, visualizer.period)))
        poses = [s for s in meshcat.sent if s[1] == "SetTransform" and s[2] == "drake_vrb/vrb"]
        assert len(poses) <= wall * 32 + 1


def test_vrb_pose_and_relative_positions_agree(library_of, synthetic_flight):
    """p_WQ = p_WV + R_WV p_VQ for the flight used above (the frame helpers' convention)."""
    library = library_of(10)
    for _, positions, _, jet, _, relative in synthetic_flight(library, 1.0, 0.25):
        R_WV = rotation_from_rpy(jet[1, 0][None])[0]
        np.testing.assert_allclose(jet[0, 0] + relative @ R_WV.T, positions, atol=1e-12)
