"""The compiled certificates against their numpy originals, row for row.

Both evaluate the same closed forms (a few dozen operations per certificate; exp, cbrt, arccos
and cos within a few ulp of each other; cubic roots polished by Newton, where the dip is
stationary) in another order, so their values differ by round-off: ``roundoff(scale)`` = 1e3
eps times the certificate's scale in metres (or m/s^2). Their decisions (which pairs and entries
are near, which bound decides, the sign) agree on any CPU when no decision of the test data lies
within that round-off of its threshold: each test asserts that every one of them lies farther
than BAND, far above the round-off."""

import numpy as np
import pytest

from drake_vrb.geometry.queries import support
from drake_vrb.geometry.shapes import (
    BOUND,
    HALF_SPACE,
    INFLATION,
    KIND,
    ORIGIN,
    REACH,
    ShapeSpec,
    cylinder_specs,
    pack,
)
from drake_vrb.math import compiled
from drake_vrb.math.rotations import rotation_from_rpy
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.safety.certificates import (
    accel_certificate,
    candidate_pairs,
    candidate_pairs_of,
    certificate_value,
    free_certificates,
    jet_path_bounds,
    near_obstacle_entries,
    obstacle_certificate,
    pair_certificate,
)
from drake_vrb.safety.filter import SafetyParams, safety_constants

EPS = np.finfo(float).eps
BAND = 1e-9


def roundoff(scale):
    """How far round-off can move a certificate of ``scale`` (module doc)."""
    return 1e3 * EPS * scale


def along(x, pairs, n, c):
    """``(pos (M,), z (M, 4))`` of the pair certificate of ``pairs`` along the directions ``n``
    ``(M, 3)`` (in the separation metric's space), as ``certificates.pair_certificate`` forms them."""
    dx = x[pairs[:, 0]] - x[pairs[:, 1]]
    return np.einsum("md,md->m", n, dx[:, 0] * c.metric) - c.separation, np.einsum("mkd,md->mk", dx[:, 1:],
                                                                                      n * c.metric)


def pair_gaps(points, radii, D):
    """Every pair's distance from the candidate test |p_i - p_j| < D + r_i + r_j ``(P,)``."""
    i, j = np.triu_indices(len(points), 1)
    return np.abs(np.linalg.norm(points[i] - points[j], axis=1) - (D + radii[i] + radii[j]))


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
    # the decisions (cheap bound or exact dip, the sign) are clear of round-off; where the
    # bound is 0 (at rest, or moving away) both compute exactly pos - 0
    moving = bound > 0
    assert np.abs(pos - bound)[moving].min() > BAND and np.abs(reference[moving]).min() > BAND
    np.testing.assert_allclose(fast, reference, rtol=0, atol=roundoff(np.abs(pos).max() + bound.max()))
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
    # the decisions (the per-axis bound inside the box or the exact extremes) are clear of round-off
    peak = (np.abs(np.swapaxes(x[:, 1:], 1, 2)) @ constants.brake.acc_gain)
    easy = np.minimum(np.abs(peak[:, 0] ** 2 + peak[:, 1] ** 2 - constants.accel_horizontal ** 2),
                      np.abs(peak[:, 2] - min(constants.accel_up, constants.accel_down)))
    assert easy.min() > BAND
    np.testing.assert_allclose(fast, reference, rtol=0, atol=roundoff(peak.max()))


def assert_clear_decisions(x, obstacles, c):
    """Every decision of the free check at jets x lies farther than BAND from its threshold:
    near or not (entries and pairs), the cheap bound or the exact dip, the certificate's sign."""
    brake = c.brake
    off = x[:, None, 0, :2] - obstacles[None, :, :2]
    surface = np.linalg.norm(off, axis=-1) - obstacles[None, :, 2]
    reach = c.margin + brake.path_bound(x[:, 1:, :2])
    assert np.abs(surface - reach[:, None]).min() > BAND
    row, col = np.nonzero(surface < reach[:, None])
    radial = off[row, col] / np.linalg.norm(off[row, col], axis=1, keepdims=True)
    pos = [np.linalg.norm(off[row, col], axis=1) - obstacles[col, 2] - c.margin]
    z = [np.einsum("mkd,md->mk", x[row, 1:, :2], radial)]
    points = x[:, 0] * c.metric
    radii = brake.path_bound((x[:, 1:] - x[:, 1:].mean(axis=0)) * c.metric)
    assert pair_gaps(points, radii, c.separation).min() > BAND
    pairs = candidate_pairs(points, radii, c.separation)
    dp = points[pairs[:, 0]] - points[pairs[:, 1]]
    for part, value in zip((pos, z), along(x, pairs, dp / np.linalg.norm(dp, axis=1, keepdims=True), c)):
        part.append(value)
    pos, z = np.concatenate(pos), np.concatenate(z)
    with compiled.use_kernels(False):
        g = certificate_value(pos.copy(), z, c)
    assert np.abs(pos - c.brake.dip_bound(z)).min(initial=np.inf) > BAND
    assert np.abs(g).min(initial=np.inf) > BAND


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
        assert_clear_decisions(x, obstacles, constants)
        assert fast[:3] == reference[:3]
        np.testing.assert_allclose(fast[3:5], reference[3:5], rtol=0, atol=roundoff(10.0))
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
    # the decisions (the cheap bound or the exact dip along either direction, which direction
    # wins) are clear of round-off; coincident pairs (7, 7) take the fallback direction exactly
    apart = pairs[:, 0] != pairs[:, 1]
    dp = (x[pairs[:, 0], 0] - x[pairs[:, 1], 0]) * constants.metric
    radial = dp / np.where(apart, np.linalg.norm(dp, axis=1), 1.0)[:, None]
    values = []
    for n in (radial, alt):
        pos, z = along(x, pairs, n, constants)
        assert np.abs(pos - constants.brake.dip_bound(z))[apart].min() > BAND
        with compiled.use_kernels(False):
            values.append(certificate_value(pos.copy(), z, constants))
    assert np.abs(values[0] - values[1])[apart & has_alt].min() > BAND
    for args in ((), (alt, has_alt)):
        with compiled.use_kernels(False):
            g_ref, n_ref = pair_certificate(x, pairs, constants, *args)
        with compiled.use_kernels(True):
            g, n = pair_certificate(x, pairs, constants, *args)
        assert (g_ref < 0).sum() > 100 and (g_ref >= 0).sum() > 100
        np.testing.assert_allclose(g, g_ref, rtol=0, atol=roundoff(np.abs(g_ref).max() + 10.0))
        np.testing.assert_allclose(n, n_ref, rtol=0, atol=roundoff(1.0))
    assert not np.allclose(n, pair_certificate(x, pairs, constants)[1])  # some alternatives won


def test_pairs_of_given_quads_match_the_full_candidate_list():
    """Compiled or not, the pairs of some quads are exactly the full list's pairs with a member
    among them, each once."""
    rng = np.random.default_rng(7)
    points = rng.uniform(0, 12, size=(300, 3)) * np.array([1, 1, 0.2])
    radii = rng.uniform(0, 0.8, 300)
    assert pair_gaps(points, radii, 0.6).min() > BAND    # no pair within round-off of the test
    full = {tuple(p) for p in candidate_pairs(points, radii, 0.6)}
    for quads in ([5, 17, 200], np.array([3]), rng.choice(300, 40, replace=False), np.arange(300),
                  np.arange(0, 300, 2)):                           # (a list too: any sequence of indices)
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


def test_path_bounds_kernel_matches_numpy(constants):
    """``jet_path_bounds`` compiled and in numpy: the same quadratic form ``y^T P y`` summed in
    another order, so its squares agree within the round-off of that sum -- 64 eps times the sum
    of the absolute terms (48 products of three factors, each rounded), over nu^2."""
    rng = np.random.default_rng(11)
    x = rng.normal(scale=3.0, size=(3000, 5, 3))
    brake = constants.brake
    for axes, offset, scale in ((3, None, None), (2, None, None), (3, rng.normal(size=(4, 3)), constants.metric)):
        with compiled.use_kernels(False):
            reference = jet_path_bounds(x, brake, axes, offset, scale)
        with compiled.use_kernels(True):
            fast = jet_path_bounds(x, brake, axes, offset, scale)
        y = np.abs((x[:, 1:] - (0.0 if offset is None else offset)) * (1.0 if scale is None else scale))[..., :axes]
        terms = np.einsum("nkd,kr,nrd->n", y, np.abs(brake.P), y)
        assert np.all(np.abs(fast ** 2 - reference ** 2) <= 64 * np.finfo(float).eps * terms / brake.nu ** 2)
        assert reference.min() > 0


def test_near_obstacle_entries_pruned_by_slabs_are_exact():
    """The kernel tests only the quads within the x-slab of each shape's bounding sphere (widened
    by the largest reach); with small reaches over a wide field that skips most entries, and
    the list must still equal the numpy twin's, which tests every entry -- with inflated and
    moving shapes (their motion reach), quads whose lower bound is exactly their reach, a quad
    not finite, one infinite reach (every entry tested) and one NaN reach (near nothing)."""
    rng = np.random.default_rng(9)
    shapes = mixed_shapes(rng)
    rows = shapes.rows.copy()
    rows[:, INFLATION] += rng.uniform(0.0, 0.3, len(rows))
    rows[::3, REACH] = rng.uniform(0.0, 2.0, len(rows[::3]))
    shapes = shapes.with_rows(rows)
    n = 3000
    p_prev = rng.uniform(-5, 35, size=(n, 3))
    p_next = p_prev + rng.normal(scale=0.3, size=(n, 3))
    reach_prev, reach_next = rng.uniform(0, 1.5, (2, n)), rng.uniform(0, 1.5, (2, n))
    bounded = np.flatnonzero(rows[:, KIND] != HALF_SPACE)
    for i, k in enumerate(bounded):          # at the edge: |x - x_k| = bound + reach exactly
        p_prev[i] = rows[k, ORIGIN:ORIGIN + 3]
        p_prev[i, 0] += rows[k, BOUND] + rows[k, INFLATION] + rows[k, REACH] + reach_prev[1, i]
    p_next[len(bounded)] = np.nan
    for reach in (reach_next, np.where(np.arange(n) == 7, np.inf, reach_next),
                  np.where(np.arange(n) == 7, np.nan, reach_next)):
        with compiled.use_kernels(False):
            reference = near_obstacle_entries(p_prev, reach_prev, p_next, reach, shapes)
        with compiled.use_kernels(True):
            fast = near_obstacle_entries(p_prev, reach_prev, p_next, reach, shapes)
        assert all(np.array_equal(a, b) for a, b in zip(fast, reference))
        assert 0.01 * n * len(shapes) < len(reference[0]) < 0.2 * n * len(shapes)
    none = near_obstacle_entries(np.zeros((0, 3)), np.zeros((2, 0)), np.zeros((0, 3)), np.zeros((2, 0)), shapes)
    assert none[0].size == none[1].size == 0                  # no quads (a swarm all failed)


def test_obstacle_certificate_kernel_matches_numpy(constants):
    """The compiled (quad, shape) certificate against spheres, boxes and capsules (3-D shapes:
    their directions have a vertical part) picks the same direction and value as the numpy
    path, radial or the alternative where it does better; the alternative's own certificate is
    formed here from the shape's support function (``n . (p - o) - h(n) - margin - W``)."""
    rng = np.random.default_rng(8)
    specs = [ShapeSpec("sphere", rng.uniform(-3, 3, 3), np.eye(3), np.array([rng.uniform(0.3, 1.0), 0, 0]))
             for _ in range(4)]
    specs += [ShapeSpec(kind, rng.uniform(-3, 3, 3), rotation_from_rpy(rng.uniform(-3, 3, (1, 3)))[0],
                        rng.uniform(0.3, 1.0, 3)) for kind in ("box", "capsule") for _ in range(4)]
    shapes = pack(specs)
    x = _jets(rng, 1500, np.array([2.5, 1.0, 3.0, 20.0, 100.0])[None, :, None])
    cols = rng.integers(0, len(shapes), 1500)
    has_alt = rng.random(1500) < 0.5
    with compiled.use_kernels(False):
        g_radial, radial = obstacle_certificate(x, shapes, cols, constants)
        alt = radial + 0.7 * rng.normal(size=(1500, 3))        # tilted off the radial direction
        alt /= np.linalg.norm(alt, axis=1, keepdims=True)
        pos = np.einsum("md,md->m", alt, x[:, 0] - shapes.rows[cols, ORIGIN:ORIGIN + 3]) - support(
            shapes, cols, alt) - constants.margin
        z = np.einsum("mkd,md->mk", x[:, 1:], alt)
        assert np.abs(pos - constants.brake.dip_bound(z)).min() > BAND
        g_alt = certificate_value(pos, z, constants)
    assert np.abs(g_alt - g_radial)[has_alt].min() > BAND and (g_alt > g_radial)[has_alt].sum() > 20
    for args in ((), (alt, has_alt)):
        with compiled.use_kernels(False):
            g_ref, n_ref = obstacle_certificate(x, shapes, cols, constants, *args)
        with compiled.use_kernels(True):
            g, n = obstacle_certificate(x, shapes, cols, constants, *args)
        assert (g_ref < 0).sum() > 20 and (g_ref >= 0).sum() > 20
        np.testing.assert_allclose(g, g_ref, rtol=0, atol=roundoff(np.abs(g_ref).max() + 10.0))
        np.testing.assert_allclose(n, n_ref, rtol=0, atol=roundoff(1.0))
    np.testing.assert_allclose(g_ref, np.where(has_alt, np.maximum(g_radial, g_alt), g_radial), rtol=0,
                               atol=roundoff(np.abs(g_ref).max() + 10.0))
