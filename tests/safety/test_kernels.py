"""The compiled certificates against their numpy originals, row for row."""

import numpy as np
import pytest

from drake_vrb.geometry.shapes import ShapeSpec, cylinder_specs, pack
from drake_vrb.math import compiled
from drake_vrb.math.rotations import rotation_from_rpy
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.safety.certificates import (
    accel_certificate,
    candidate_pairs,
    candidate_pairs_of,
    certificate_value,
    free_certificates,
    near_obstacle_entries,
    pair_certificate,
)
from drake_vrb.safety.filter import SafetyParams, safety_constants


@pytest.fixture(scope="module")
def constants():
    return safety_constants(SafetyParams(), QuadrotorParams(), 0.6, 1.0 / 64.0)


def _jets(rng, count, scale):
    return rng.normal(size=(count, 5, 3)) * scale


def test_certificate_kernel_matches_numpy(constants):
    rng = np.random.default_rng(3)
    z = rng.normal(size=(4000, 4)) * np.array([2.0, 6.0, 30.0, 150.0])
    z[:50] = 0.0                                               # at rest
    z[50:100, 1:] = 0.0                                        # cruising
    bound = constants.brake.dip_bound(z)
    pos = rng.uniform(-0.2, 1.0, 4000) * bound              # mostly where only the exact dip decides
    with compiled.use_kernels(False):
        reference = certificate_value(pos.copy(), z, constants)
    with compiled.use_kernels(True):
        fast = certificate_value(pos.copy(), z, constants)
    # the exact branch must have been exercised, on both signs
    exact = (pos >= 0) & (pos < bound)
    assert (exact & (reference < 0)).sum() > 100 and (exact & (reference >= 0)).sum() > 100
    np.testing.assert_allclose(fast, reference, rtol=0, atol=1e-12)
    assert np.array_equal(fast >= 0, reference >= 0)


def test_accel_kernel_matches_numpy(constants):
    rng = np.random.default_rng(4)
    x = _jets(rng, 3000, np.array([1.0, 2.0, 4.0, 30.0, 200.0])[None, :, None])
    x[:100, 1:] *= 0.01                                         # well inside the box
    with compiled.use_kernels(False):
        reference = accel_certificate(x, constants)
    with compiled.use_kernels(True):
        fast = accel_certificate(x, constants)
    assert (reference < 0).sum() > 100 and (reference >= 0).sum() > 100
    np.testing.assert_allclose(fast, reference, rtol=0, atol=1e-12)


def test_free_certificates_kernel_matches_numpy(constants):
    """The free step's one-pass kernel finds the same entries and pairs, the same failing pairs
    and the same smallest certificates as the numpy path (KD-tree candidates, batched
    certificates)."""
    rng = np.random.default_rng(5)
    xs, ys = np.meshgrid(np.arange(12) * 0.9, np.arange(12) * 0.9, indexing="ij")
    obstacles = np.array([[11.5, 4.0, 0.8], [-1.5, 6.0, 0.5], [5.0, 11.3, 0.6]])  # just off the grid
    decided = set()
    for trial in range(40):
        x = _jets(rng, 144, np.array([0.0, 1.5, 3.0, 20.0, 100.0])[None, :, None] * (0.01 * 1.15 ** trial))
        x[:, 0] = np.stack([xs.ravel(), ys.ravel(), np.full(144, 2.0)], 1) + rng.normal(scale=0.04, size=(144, 3))
        with compiled.use_kernels(False):
            reference = free_certificates(x, obstacles, constants)
        with compiled.use_kernels(True):
            fast = free_certificates(x, obstacles, constants)
        assert fast[:3] == reference[:3]
        np.testing.assert_allclose(fast[3:5], reference[3:5], rtol=0, atol=1e-12)
        assert sorted(map(tuple, fast[5])) == sorted(map(tuple, reference[5]))   # the failing pairs
        assert reference[0] == (len(reference[5]) == 0 and reference[3] >= 0)
        decided.add(reference[0])
    assert decided == {True, False}


def test_pair_certificate_kernel_matches_numpy(constants):
    """The compiled pair certificate picks the same direction and value as the numpy path,
    radial or the alternative where it does better."""
    rng = np.random.default_rng(6)
    x = _jets(rng, 400, np.array([1.5, 1.0, 3.0, 20.0, 100.0])[None, :, None])
    pairs = np.stack([rng.integers(0, 200, 3000), rng.integers(200, 400, 3000)], 1)
    pairs[:20, 1] = pairs[:20, 0] = 7                           # coincident: the fallback direction
    alt = rng.normal(size=(3000, 3))
    alt /= np.linalg.norm(alt, axis=1, keepdims=True)
    has_alt = rng.random(3000) < 0.5
    for args in ((), (alt, has_alt)):
        with compiled.use_kernels(False):
            g_ref, n_ref = pair_certificate(x, pairs, constants, *args)
        with compiled.use_kernels(True):
            g, n = pair_certificate(x, pairs, constants, *args)
        assert (g_ref < 0).sum() > 100 and (g_ref >= 0).sum() > 100
        np.testing.assert_allclose(g, g_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(n, n_ref, rtol=0, atol=1e-12)
    assert not np.allclose(n, pair_certificate(x, pairs, constants)[1])  # some alternatives won


def test_pairs_of_given_quads_match_the_full_candidate_list():
    rng = np.random.default_rng(7)
    points = rng.uniform(0, 12, size=(300, 3)) * np.array([1, 1, 0.2])
    radii = rng.uniform(0, 0.8, 300)
    full = {tuple(p) for p in candidate_pairs(points, radii, 0.6)}
    for quads in (np.array([3]), rng.choice(300, 40, replace=False), np.arange(300), np.arange(0, 300, 2)):
        expected = {p for p in full if p[0] in set(quads) or p[1] in set(quads)}
        for enabled in (False, True):
            with compiled.use_kernels(enabled):
                found = [tuple(p) for p in candidate_pairs_of(points, radii, 0.6, quads)]
            assert len(found) == len(set(found)) and set(found) == expected
    assert len(expected) > 300


def mixed_shapes(rng):
    """Vertical cylinders and boxes, spheres, a half-space (the ground) scattered over 30 m."""
    specs = cylinder_specs(np.column_stack([rng.uniform(0, 30, (15, 2)), rng.uniform(0.3, 2.0, 15)]))
    def centre():
        return np.r_[rng.uniform(0, 30, 2), rng.uniform(0, 6)]
    specs += [ShapeSpec("box", centre(), rotation_from_rpy(rng.normal(size=(1, 3)))[0], rng.uniform(0.3, 3.0, 3))
              for _ in range(6)]
    specs += [ShapeSpec("sphere", centre(), np.eye(3), np.r_[rng.uniform(0.2, 1.5), 0, 0]) for _ in range(4)]
    specs.append(ShapeSpec("half_space", np.zeros(3), np.eye(3), np.zeros(3)))
    return pack(specs)


def test_near_obstacle_entries_match_numpy():
    """Both paths decide each entry by the same compiled signed distance: the lists are equal."""
    rng = np.random.default_rng(8)
    p_prev = rng.uniform(0, 30, size=(2000, 3))
    p_next = p_prev + rng.normal(scale=0.5, size=(2000, 3))
    reach_prev, reach_next = rng.uniform(0, 14, (2, 2000)), rng.uniform(0, 14, (2, 2000))
    shapes = mixed_shapes(rng)
    with compiled.use_kernels(False):
        reference = near_obstacle_entries(p_prev, reach_prev, p_next, reach_next, shapes)
    with compiled.use_kernels(True):
        fast = near_obstacle_entries(p_prev, reach_prev, p_next, reach_next, shapes)
    assert len(reference[0]) > 8000                      # more than the first buffer holds
    assert all(np.array_equal(a, b) for a, b in zip(fast, reference))
    assert set(reference[1]) == set(range(len(shapes)))   # every kind took part
