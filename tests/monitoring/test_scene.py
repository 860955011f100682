"""Tests of drake_vrb.monitoring.scene: rate limits, arrows, frames, colours, edges."""

import numpy as np
import pytest

from drake_vrb.math.rotations import rotation_from_rpy
from drake_vrb.monitoring.scene import (
    ByteBucket,
    CloudBuffer,
    Gate,
    arrow_pose,
    cloud_colors,
    quad_colors,
    quad_edges,
    vrb_pose,
)


def opened(gate, times):
    return [t for t in times if gate.ready(t)]


def test_gate_opens_every_kth_call_on_its_grid_and_never_bursts():
    period = 1 / 32
    times = np.arange(64) * period
    assert np.allclose(opened(Gate(4 * period, 0.5 * period), times), times[::4])
    # Jitter of a wall clock (+-40 % of a period) does not change the count.
    rng = np.random.default_rng(0)
    jittered = times + rng.uniform(-0.4, 0.4, len(times)) * period
    assert len(opened(Gate(4 * period, 0.5 * period), jittered)) == 16
    # Called less often than its interval: open at every call.
    sparse = np.arange(10) * 0.3
    assert np.allclose(opened(Gate(0.125, 0.5 * period), sparse), sparse)
    # After a stall the calls come in a burst (a simulation catching up): still at most one
    # opening per (interval - slack).
    burst = np.concatenate([[0.0], 5.0 + 0.001 * np.arange(200)])
    passed = opened(Gate(0.125, 0.5 * period), burst)
    assert np.all(np.diff(passed[1:]) >= 0.125 - 0.5 * period - 1e-12)


def test_byte_bucket_keeps_the_average_rate():
    bucket = ByteBucket(1000.0)
    sent = sum(100 for t in np.arange(0, 10, 0.01) if bucket.spend(t, 100))
    assert 10 * 1000 <= sent <= 11 * 1000 + 100
    # An object larger than a second's budget still goes out, then waits for the balance.
    bucket = ByteBucket(1000.0)
    assert bucket.spend(0.0, 5000) and not bucket.spend(1.0, 10) and bucket.spend(4.1, 10)


def test_arrow_pose_points_its_x_axis_along_the_vector():
    for vector in ([1.0, 0.0, 0.0], [0.0, -2.0, 0.0], [0.3, 0.4, 1.2], [0.0, 0.0, -1.0]):
        pose, scale = arrow_pose(np.array(vector), 2.0)
        R = pose[:, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 0] * scale, 2.0 * np.array(vector), atol=1e-12)
    assert arrow_pose(np.zeros(3), 2.0)[1] == 0.0


def test_vrb_pose_of_a_jet():
    jet = np.zeros((2, 5, 3))
    jet[0, 0], jet[1, 0] = [1.0, 2.0, 3.0], [0.1, -0.2, 0.7]
    R, p = vrb_pose(jet.reshape(-1))
    np.testing.assert_allclose(R, rotation_from_rpy(jet[1, 0][None])[0])
    np.testing.assert_allclose(p, [1.0, 2.0, 3.0])
    jet[0, 0, 1] = np.nan
    assert vrb_pose(jet) is None and vrb_pose(None) is None


def test_quad_edges_join_the_holders_of_the_slots():
    slot_edges = np.array([[0, 1], [1, 2]])
    slot_of_quad = np.array([2, 0, 1])  # quad 0 holds slot 2, ...
    holder = {slot: quad for quad, slot in enumerate(slot_of_quad)}
    assert {tuple(e) for e in quad_edges(slot_edges, slot_of_quad)} == {(holder[a], holder[b]) for a, b in slot_edges}


def test_colors_and_cloud_buffer():
    for n in (4, 10, 200):
        colors = quad_colors(n)
        assert colors.shape == (n, 4) and len({tuple(np.round(c, 6)) for c in colors}) == n
    rgb = cloud_colors(100)
    assert rgb.shape == (100, 3)
    assert np.all(rgb[:, 0] < 0.6)  # no orange or red among the swarm's own colours
    cloud = CloudBuffer(3).fill(np.arange(6.0).reshape(2, 3), np.array([[1.0, 0.0, 0.0], [0.0, 0.5, 1.0]]))
    assert cloud.size() == 2
    np.testing.assert_allclose(cloud.xyzs().T, np.arange(6.0).reshape(2, 3))
    np.testing.assert_array_equal(cloud.rgbs().T, [[255, 0, 0], [0, 128, 255]])
