"""Tests of drake_vrb.vrb.min_snap: minimum-snap trajectories and the flat-reference source."""

import math

import numpy as np
import pytest

from drake_vrb.quadrotor.controller import FlatTrajectorySource
from drake_vrb.vrb.min_snap import MinSnapTrajectory, MinSnapVrbTrajectory, flat_jet_function, min_snap_vrb

TIMES = np.array([0.0, 1.0, 2.5, 3.0, 5.0, 8.0])  # uneven segments (0.5 s to 3 s)
POSITIONS = np.array([[0.0, 0.0, 1.0], [1.0, 0.5, 1.5], [1.5, 2.0, 1.0],
                      [1.2, 2.4, 1.1], [-0.5, 1.0, 2.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def trajectory():
    return MinSnapTrajectory(TIMES, POSITIONS)


def one_sided_derivatives(trajectory, segment, s, orders=range(7)):
    """Derivatives (time) of ``segment`` at normalised time ``s`` from its coefficients --
    evaluated with numpy.polynomial, independently of ``.jets``."""
    coefficients = trajectory.segment_coefficients()[segment]  # (10, d)
    duration = TIMES[segment + 1] - TIMES[segment]
    out = []
    for r in orders:
        values = [np.polynomial.polynomial.polyval(s, np.polynomial.polynomial.polyder(coefficients[:, j], r))
                  for j in range(coefficients.shape[1])]
        out.append(np.array(values) / duration ** r)
    return np.array(out)


def snap_cost_by_quadrature(snap_function, times, points=40):
    """``sum integral |snap|^2 dt`` by Gauss-Legendre quadrature per segment (exact for the
    polynomial degrees used here)."""
    nodes, weights = np.polynomial.legendre.leggauss(points)
    total = 0.0
    for a, b in zip(times[:-1], times[1:]):
        t = 0.5 * (b - a) * nodes + 0.5 * (a + b)
        total += 0.5 * (b - a) * np.sum(weights * np.sum(snap_function(t) ** 2, axis=-1))
    return total


def test_passes_through_keyframes(trajectory):
    jets = trajectory.jets(TIMES)
    np.testing.assert_allclose(jets[:, 0], POSITIONS, atol=1e-9)
    assert trajectory.duration == 8.0 and trajectory.start_time == 0.0


def test_continuity_at_interior_knots(trajectory):
    # Derivatives 0..4 (C4, what the controller needs) equal from the left and the right to
    # round-off; 5 and 6 (C6 by construction) to the solver's accuracy.
    for k in range(1, len(TIMES) - 1):
        left = one_sided_derivatives(trajectory, k - 1, 1.0)
        right = one_sided_derivatives(trajectory, k, 0.0)
        for order in range(7):
            scale = max(1.0, np.abs(left[order]).max())
            tolerance = (1e-9 if order <= 4 else 1e-7) * scale
            np.testing.assert_allclose(left[order], right[order], atol=tolerance,
                                       err_msg=f"knot {k}, derivative {order}")
        # .jets at the knot agrees with the one-sided limits.
        np.testing.assert_allclose(trajectory.jet(TIMES[k]), right[:5],
                                   atol=1e-9 * max(1.0, np.abs(right[:5]).max()))


def test_rest_at_both_ends(trajectory):
    for t in (TIMES[0], TIMES[-1]):
        jet = trajectory.jet(t)
        np.testing.assert_allclose(jet[1:], 0.0, atol=1e-8)
    # One-sided limits inside the first/last segment too (not just the clamping).
    np.testing.assert_allclose(one_sided_derivatives(trajectory, 0, 0.0)[1:5], 0.0, atol=1e-8)
    np.testing.assert_allclose(one_sided_derivatives(trajectory, len(TIMES) - 2, 1.0)[1:5], 0.0, atol=1e-8)


def test_jets_match_finite_differences(trajectory):
    ts = np.linspace(0.05, 7.95, 37)
    h = 1e-4
    jets = trajectory.jets(ts)
    for k in range(1, 5):
        numeric = (trajectory.jets(ts + h)[:, k - 1] - trajectory.jets(ts - h)[:, k - 1]) / (2 * h)
        scale = max(1.0, np.abs(jets[:, k]).max())
        np.testing.assert_allclose(numeric, jets[:, k], atol=2e-5 * scale, err_msg=f"order {k}")


def test_to_drake_matches(trajectory):
    pp = trajectory.to_drake()
    for t in (0.3, 2.7, 6.1):
        for k in range(5):
            np.testing.assert_allclose(pp.EvalDerivative(t, k).ravel(), trajectory.jet(t)[k], atol=1e-9)


def local_time_program(times, fixed_end_orders=(1, 2, 3, 4), degree=9, continuity=6):
    """Independent formulation of the same program for ONE dimension, in local time
    ``tau = t - t_i`` and the monomial basis: returns (Q, A, rhs builder) with cost
    ``b^T Q b`` = integrated squared snap and constraint rows ``A`` (the rhs depends on the
    keyframe values)."""
    n = degree + 1
    durations = np.diff(times)
    num = len(durations)

    def row(segment, tau, order):
        out = np.zeros(n * num)
        for k in range(order, n):
            out[segment * n + k] = math.perm(k, order) * tau ** (k - order)
        return out

    q = np.zeros((n * num, n * num))
    for i, duration in enumerate(durations):
        for a in range(4, n):
            for b in range(4, n):
                q[i * n + a, i * n + b] = (math.perm(a, 4) * math.perm(b, 4)
                                           * duration ** (a + b - 7) / (a + b - 7))
    rows, kinds = [], []
    for i, duration in enumerate(durations):
        rows += [row(i, 0.0, 0), row(i, duration, 0)]
        kinds += [("key", i), ("key", i + 1)]
    for i in range(num - 1):
        for r in range(1, continuity + 1):
            rows.append(row(i, durations[i], r) - row(i + 1, 0.0, r))
            kinds.append(("zero", 0))
    for r in fixed_end_orders:
        rows += [row(0, 0.0, r), row(num - 1, durations[-1], r)]
        kinds += [("zero", 0), ("zero", 0)]

    def rhs(values):
        return np.array([values[index] if kind == "key" else 0.0 for kind, index in kinds])

    return q, np.array(rows), rhs


def local_coefficients(trajectory):
    """The trajectory's coefficients in local time: ``b_k = a_k / T^k``, ``(S * 10, d)``."""
    durations = np.diff(trajectory.times)
    a = trajectory.segment_coefficients()
    return (a / durations[:, None, None] ** np.arange(a.shape[1])[None, :, None]).reshape(-1, a.shape[2])


def test_snap_cost_is_minimal(trajectory):
    import scipy.linalg

    cost = trajectory.snap_cost()
    assert cost == pytest.approx(snap_cost_by_quadrature(lambda t: trajectory.jets(t)[:, 4], TIMES),
                                 rel=1e-9)
    q, a, rhs = local_time_program(TIMES)
    b = local_coefficients(trajectory)
    null = scipy.linalg.null_space(a)
    assert null.shape[1] > 0
    rng = np.random.default_rng(1)
    for j in range(3):
        # Feasible for the independent formulation (to round-off, which grows with the row
        # norm: 6th-derivative rows are ~1e5 times larger than position rows)...
        residual = np.abs(a @ b[:, j] - rhs(POSITIONS[:, j]))
        assert np.all(residual <= 1e-10 * np.linalg.norm(a, axis=1) * np.abs(b).max() + 1e-12)
        # ...and every feasible perturbation within it costs more (first-order optimality:
        # the gradient Q b is orthogonal to the feasible directions; second order: Q > 0 there).
        gradient = null.T @ q @ b[:, j]
        assert np.abs(gradient).max() < 1e-7 * np.abs(q @ b[:, j]).max()
        for _trial in range(5):
            delta = null @ rng.normal(size=null.shape[1]) * 10 ** rng.uniform(-3, 0)
            perturbed, optimal = b[:, j] + delta, b[:, j]
            assert perturbed @ q @ perturbed > optimal @ q @ optimal
    assert cost == pytest.approx(sum(b[:, j] @ q @ b[:, j] for j in range(3)), rel=1e-9)


def test_free_snap_at_the_ends_gives_the_degree_7_spline():
    # With derivatives 1..3 fixed at the ends (snap free) the function-space optimum is the
    # degree-7 spline that is C6 at the knots (Euler-Lagrange: p^(8) = 0 on each segment): the
    # degree-8/9 coefficients vanish although the program allows them, and C6 bumps
    # s^7 (1 - s)^7 q(s) of any degree (feasible: every derivative 0..6 vanishes at the knots)
    # only add cost. (The default also fixes snap = 0 at the ends, which the degree-7 spline
    # cannot satisfy; then degrees 8 and 9 are used.)
    fixed = np.zeros((4, 3))
    fixed[3] = np.nan
    trajectory = MinSnapTrajectory(TIMES, POSITIONS, fixed_derivatives={0: fixed, -1: fixed})
    coefficients = trajectory.segment_coefficients()
    assert np.abs(coefficients[:, 8:]).max() < 1e-7 * np.abs(coefficients).max()
    cost = trajectory.snap_cost()
    rng = np.random.default_rng(1)
    durations = np.diff(TIMES)
    bump = np.polynomial.Polynomial([0, 0, 0, 0, 0, 0, 0, 1]) * np.polynomial.Polynomial([1, -1]) ** 7
    for _trial in range(5):
        amplitude = rng.normal(size=(len(durations), 3, 3)) * 10 ** rng.uniform(-3, 0)

        def perturbed_snap(t, amplitude=amplitude):
            index = np.clip(np.searchsorted(TIMES, t, side="right") - 1, 0, len(durations) - 1)
            s = (t - TIMES[index]) / durations[index]
            snap = trajectory.jets(t)[:, 4].copy()
            for seg in range(len(durations)):
                mask = index == seg
                for j in range(3):
                    poly = bump * np.polynomial.Polynomial(amplitude[seg, j])
                    snap[mask, j] += poly.deriv(4)(s[mask]) / durations[seg] ** 4
            return snap

        assert snap_cost_by_quadrature(perturbed_snap, TIMES) > cost * (1 + 1e-9)


def test_clamped_outside_the_time_range(trajectory):
    before, after = trajectory.jet(-1.0), trajectory.jet(9.0)
    np.testing.assert_allclose(before[0], POSITIONS[0], atol=1e-12)
    np.testing.assert_allclose(after[0], POSITIONS[-1], atol=1e-9)
    assert not before[1:].any() and not after[1:].any()


def test_fixed_derivatives_are_honoured_and_nan_is_free():
    fixed = np.full((4, 3), np.nan)
    fixed[0] = [1.0, -0.5, 0.0]  # velocity at keyframe 2
    fixed[1, 2] = 0.3  # z acceleration
    rest = np.zeros((4, 3))
    trajectory = MinSnapTrajectory(TIMES, POSITIONS, fixed_derivatives={0: rest, 2: fixed, -1: rest})
    jet = trajectory.jet(TIMES[2])
    np.testing.assert_allclose(jet[1], fixed[0], atol=1e-8)
    assert jet[2, 2] == pytest.approx(0.3, abs=1e-8)
    np.testing.assert_allclose(trajectory.jets(TIMES)[:, 0], POSITIONS, atol=1e-9)
    # A free end: no constraint at the last keyframe -> velocity there is not forced to zero.
    free_end = MinSnapTrajectory(TIMES, POSITIONS, fixed_derivatives={0: rest})
    assert np.abs(free_end.jet(TIMES[-1] - 1e-9)[1]).max() > 1e-3
    # ...and its cost is lower than with rest at the end (fewer constraints).
    assert free_end.snap_cost() < MinSnapTrajectory(TIMES, POSITIONS).snap_cost()


def test_overconstrained_knot_falls_back_to_c4_and_says_so(trajectory):
    assert trajectory.c6.all()
    middle = np.array([[0.5, 0.0, -0.2], [0.1, 0.2, 0.0], [0.0, 0.3, 0.1], [np.nan] * 3])
    rest = np.zeros((4, 3))
    constrained = MinSnapTrajectory(TIMES[:3], POSITIONS[:3], fixed_derivatives={0: rest, 1: middle, 2: rest})
    # One free knot derivative per dimension cannot satisfy both C5 and C6.
    assert not constrained.c6.any()
    np.testing.assert_allclose(constrained.jet(TIMES[1])[1:4], middle[:3], atol=1e-9)
    left = one_sided_derivatives(constrained, 0, 1.0, orders=range(5))
    right = one_sided_derivatives(constrained, 1, 0.0, orders=range(5))
    np.testing.assert_allclose(left, right, atol=1e-8 * np.abs(left).max())


def test_one_dimensional_and_two_keyframes():
    trajectory = MinSnapTrajectory([0.0, 2.0], [0.0, 1.0])
    assert trajectory.jet(1.0).shape == (5, 1)
    assert trajectory.jet(1.0)[0, 0] == pytest.approx(0.5, abs=1e-12)  # symmetric rest-to-rest


def test_min_snap_vrb():
    euler = np.array([[0, 0, 0], [0.2, 0.1, 1.0], [0.0, -0.2, 2.0]])
    positions = POSITIONS[:3]
    vrb = min_snap_vrb(TIMES[:3], positions, euler)
    assert isinstance(vrb, MinSnapVrbTrajectory)
    jets = vrb.jets(TIMES[:3])
    assert jets.shape == (3, 2, 5, 3) and vrb.jet(0.5).shape == (2, 5, 3)
    np.testing.assert_allclose(jets[:, 0, 0], positions, atol=1e-9)
    np.testing.assert_allclose(jets[:, 1, 0], euler, atol=1e-9)
    h = 1e-5  # the Euler-angle jet is consistent
    numeric = (vrb.jet(1.7 + h)[1, 0] - vrb.jet(1.7 - h)[1, 0]) / (2 * h)
    np.testing.assert_allclose(numeric, vrb.jet(1.7)[1, 1], atol=1e-7)


def test_flat_trajectory_source(trajectory):
    yaw = MinSnapTrajectory(TIMES, np.linspace(0, 2, len(TIMES)))
    for source, expected_yaw in ((FlatTrajectorySource(1, flat_jet_function(trajectory)), lambda t: np.zeros(5)),
                                 (FlatTrajectorySource(1, flat_jet_function(trajectory, yaw)),
                                  lambda t: yaw.jet(t)[:, 0])):
        context = source.CreateDefaultContext()
        port = source.GetOutputPort("flat_reference")
        assert port.size() == 20
        for t in (0.0, 2.2, 7.0):
            context.SetTime(t)
            flat = port.Eval(context).reshape(1, 5, 4)
            np.testing.assert_allclose(flat[0, :, :3], trajectory.jet(t), atol=1e-15)
            np.testing.assert_allclose(flat[0, :, 3], expected_yaw(t), atol=1e-15)
    with pytest.raises(ValueError, match="trajectory"):
        flat_jet_function(yaw)  # 1-D


@pytest.mark.parametrize("kwargs, name", [
    (dict(times=[0.0, 1.0, 1.0], positions=np.zeros((3, 3))), "times"),
    (dict(times=[0.0, 2.0, 1.0], positions=np.zeros((3, 3))), "times"),
    (dict(times=[0.0], positions=np.zeros((1, 3))), "times"),
    (dict(times=[0.0, np.nan], positions=np.zeros((2, 3))), "times"),
    (dict(times=[0.0, 1.0], positions=np.zeros((3, 3))), "positions"),
    (dict(times=[0.0, 1.0], positions=[[0, 0, np.inf], [0, 0, 0]]), "positions"),
    (dict(times=[0.0, 1.0], positions=np.zeros((2, 3)), fixed_derivatives={5: np.zeros((4, 3))}),
     "fixed_derivatives"),
    (dict(times=[0.0, 1.0], positions=np.zeros((2, 3)), fixed_derivatives={0: np.zeros((3, 3))}),
     "fixed_derivatives"),
    (dict(times=[0.0, 1.0], positions=np.zeros((2, 3)), fixed_derivatives=[np.zeros((4, 3))]),
     "fixed_derivatives"),
])
def test_bad_input_errors_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        MinSnapTrajectory(**kwargs)


def test_bad_vrb_input_errors():
    with pytest.raises(ValueError, match="euler"):
        min_snap_vrb([0, 1], np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="positions"):
        min_snap_vrb([0, 1], np.zeros((2, 2)), np.zeros((2, 2)))
