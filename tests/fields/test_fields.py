"""The pure fields V0, V2, V3: surface distances, exact zeros beyond the cut-off, neighbour search."""

import numpy as np
import pytest

from drake_vrb.fields.fields import (
    VectorFieldParams,
    neighbour_pairs,
    shifted_gaussian,
    v0,
    v2_local,
    v2_obstacles,
    v3_neighbours,
)
from drake_vrb.quadrotor.params import QuadrotorParams

H = 1.0 / 64.0
QUAD_RADIUS = QuadrotorParams.drake_default().radius  # 0.225 m
# The `fields` of diagrams/paper_200_msl.yaml (dense letters, 1 m spacing).
DENSE = dict(obstacle_gain=7.0, smoothing_rate=12.0, swarm_gain=5.0)


# ---------------------------------------------------------------------------- pure functions

def test_neighbour_search_equals_brute_force():
    rng = np.random.default_rng(4)
    params = VectorFieldParams()
    r = rng.uniform(-3.0, 3.0, size=(400, 3))
    r[:, 2] *= 0.2  # dense enough that many pairs are inside the cut-off
    pairs = neighbour_pairs(r, params.swarm_cutoff)
    i, j = np.triu_indices(len(r), k=1)
    distance = np.linalg.norm(r[i] - r[j], axis=1)
    brute = {(a, b) for a, b, d in zip(i, j, distance) if d < params.swarm_cutoff}
    assert len(brute) > 50
    assert {tuple(sorted(p)) for p in pairs.tolist()} == brute
    # the field over the KD-tree pairs equals the field summed over ALL pairs
    all_pairs = np.stack([i, j], axis=1)
    np.testing.assert_allclose(v3_neighbours(r, pairs, params), v3_neighbours(r, all_pairs, params),
                               rtol=0, atol=1e-12)
    # and a direct per-quad double loop of the paper's formula
    expected = np.zeros_like(r)
    for a in range(len(r)):
        for b in range(len(r)):
            if a != b:
                d = np.linalg.norm(r[a] - r[b])
                expected[a] += shifted_gaussian(d, params.swarm_gain, params.swarm_sigma,
                                                params.swarm_clearance, params.swarm_cutoff) * (r[a] - r[b]) / d
    np.testing.assert_allclose(v3_neighbours(r, pairs, params), expected, atol=1e-12)


def test_obstacle_field_uses_surface_distance_and_vanishes_beyond_cutoff():
    params = VectorFieldParams(obstacle_swirl=0.0)
    obstacles = np.array([[0.0, 0.0, 0.3], [20.0, 0.0, 1.5]])
    # same distance to the SURFACE of a thin and a thick cylinder -> same magnitude
    p = np.array([[0.3 + 1.2, 0.0, 1.0], [20.0, 1.5 + 1.2, 1.0]])
    field = v2_obstacles(p, obstacles, params)
    np.testing.assert_allclose(np.linalg.norm(field, axis=1), np.full(2, field[0, 0]), rtol=1e-12)
    np.testing.assert_allclose(field[0, 1:], 0.0, atol=1e-15)  # radial, horizontal
    assert field[1, 1] > 0 and field[0, 0] > 0
    # full gain inside the clearance shell, exactly zero beyond the cut-off
    inside = np.array([[0.3 + 0.5 * params.obstacle_clearance, 0.0, 0.0]])
    assert v2_obstacles(inside, obstacles[:1], params)[0, 0] == pytest.approx(params.obstacle_gain)
    far = np.array([[0.3 + params.obstacle_cutoff + 1e-9, 0.0, 0.0]])
    assert np.all(v2_obstacles(far, obstacles[:1], params) == 0.0)
    # eq. (5): in a yawed VRB frame the field is R_v^T times the world field
    yaw = 0.8
    rotation = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    r_local = np.array([[1.0, 0.5, 0.0]])
    p_v = np.array([-0.5, 0.2, 1.0])
    world = v2_obstacles(p_v + r_local @ rotation.T, obstacles, params)
    np.testing.assert_allclose(rotation @ v2_local(r_local, p_v, rotation, obstacles, params)[0], world[0])
    np.testing.assert_allclose(v0(np.zeros((2, 3)), np.ones((2, 3)), 2.0), 2.0 * np.ones((2, 3)))


# ---------------------------------------------------------------------------- fast paths

def test_profile_is_exactly_zero_where_callers_skip():
    """ShiftedGaussian equals shifted_gaussian and is exactly 0 from ``zero_beyond`` on (the
    system skips quads and pairs beyond it)."""
    from drake_vrb.fields.fields import ShiftedGaussian
    for args in ((5.0, 0.3, 0.5, 0.6), (7.0, 1.0, 0.8, 3.0)):
        profile = ShiftedGaussian(*args)
        distance = np.linspace(0.0, 2.0 * args[3], 20001)
        np.testing.assert_array_equal(profile(distance), shifted_gaussian(distance, *args))
        assert profile(args[3] - 1e-3) > 0.0
        beyond = profile.zero_beyond + np.geomspace(1e-12, 10.0, 2001)
        assert np.all(profile(np.concatenate([[profile.zero_beyond], beyond])) == 0.0)
        assert profile.zero_beyond - args[3] < 1e-5
