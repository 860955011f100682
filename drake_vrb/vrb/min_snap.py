"""Minimum-snap piecewise-polynomial trajectories through keyframes, and a flat-reference source.

The paper's keyframed VRB trajectories (Sec. III, Fig. 3) and the single-quad example are
C4 curves through keyframe positions that minimise the integrated squared snap

    J = sum_i  integral_{t_i}^{t_{i+1}} |p''''(t)|^2 dt

(Mellinger and Kumar 2011). Each segment is a degree-9 polynomial in the normalised segment
time ``s = (t - t_i) / T_i`` in [0, 1] (time scaled per segment for conditioning), written in
Hermite form: its 10 coefficients are fixed by the derivatives 0..4 at its two knots. The
unknowns are therefore the free knot derivatives (1..4 at interior knots, and at the ends if
not fixed), shared by adjacent segments, so derivatives 0..4 are continuous by construction
(exact C4). Derivatives 5 and 6 are made continuous by linear equality constraints: without
fixed snap at the ends, the snap-optimal curve is the degree-7 spline, C6 at its knots, so
C6 costs nothing there and only adds smoothness. The program (quadratic cost, linear
equalities) is solved by Drake's ``MathematicalProgram`` / ``Solve`` (its exact
equality-constrained QP solver); this parametrization keeps the Hessian positive definite,
which is Drake's fast path (measured: a 40-keyframe 6-D trajectory in about 0.06 s, 100 keyframes
in about 0.6 s).

Jets: ``(5, d)``, derivative order 0..4 on axis 0.
"""

import math

import numpy as np
from pydrake.polynomial import Polynomial
from pydrake.solvers import MathematicalProgram, Solve
from pydrake.trajectories import PiecewisePolynomial

from drake_vrb.math.checks import finite_array
from drake_vrb.math.layouts import FLAT_OUTPUTS, JET_SIZE
from drake_vrb.math.polynomials import FALLING

DEGREE = 9  # polynomial degree per segment (10 coefficients)
CONTINUITY = 6  # C6 at interior knots: 0..4 via shared knot jets, 5..6 by constraints
SNAP = 4

_NUM_COEFFS = DEGREE + 1
# _FALLING[r, k] = k! / (k - r)!: d^r/ds^r s^k = _FALLING[r, k] s^(k - r).
_FALLING = FALLING[:_NUM_COEFFS, :_NUM_COEFFS]


def _snap_hessian():
    """``Q`` with ``integral_0^1 (d^4 p / ds^4)^2 ds = a^T Q a`` for ``p(s) = sum a_k s^k``."""
    q = np.zeros((_NUM_COEFFS, _NUM_COEFFS))
    for i in range(SNAP, _NUM_COEFFS):
        for j in range(SNAP, _NUM_COEFFS):
            q[i, j] = _FALLING[SNAP, i] * _FALLING[SNAP, j] / (i + j - 2 * SNAP + 1)
    return q


_SNAP_HESSIAN = _snap_hessian()


def _hermite_inverse():
    """``(10, 10)`` matrix mapping endpoint jets to monomial coefficients in ``s``.

    For ``p(s) = sum_k a_k s^k``: ``[p^(0..4)(0), p^(0..4)(1)] = H a`` (derivatives in s), so
    ``a = H^-1 [start jet; end jet]``. H is a fixed 10 x 10 matrix.
    """
    h = np.zeros((_NUM_COEFFS, _NUM_COEFFS))
    for r in range(JET_SIZE):
        h[r, r] = math.factorial(r)
        h[JET_SIZE + r] = _FALLING[r]
    return np.linalg.inv(h)


_HERMITE_INVERSE = _hermite_inverse()


class MinSnapTrajectory:
    """Minimum-snap C4 trajectory through keyframes (d-dimensional, dimensions independent).

    Args:
        times: ``(K,)`` keyframe times (s), strictly increasing, K >= 2.
        positions: ``(K, d)`` keyframe values (any unit; m for positions, rad for angles).
        fixed_derivatives: None -- rest at the first and last keyframe (derivatives 1..4
            zero), every other derivative free; or a dict ``{keyframe_index: (4, d) array}``
            giving derivatives 1..4 at that keyframe, NaN meaning free. A dict REPLACES the
            default: keyframes not in it (including the ends) are free.

    Raises:
        ValueError: bad arguments (the message names the argument) or infeasible fixed
            derivatives (the solver reports no solution).

    Attribute ``c6`` ``(d,)`` bool: derivatives 5 and 6 are continuous too (always with the
    default ends; False only when fixed derivatives leave too little freedom, in which case
    that dimension is minimum-snap among C4 curves).

    Outside ``[start_time, end_time]`` the trajectory is clamped: the jet is the end value with
    zero derivatives 1..4 (consistent with the default rest-to-rest ends).
    """

    def __init__(self, times, positions, fixed_derivatives=None):
        times = finite_array(times, "times")
        if times.ndim != 1 or times.size < 2:
            raise ValueError(f"times: expected shape (K,) with K >= 2, got {times.shape}")
        durations = np.diff(times)
        if np.any(durations <= 0):
            bad = int(np.argmax(durations <= 0))
            raise ValueError(f"times: expected strictly increasing, but times[{bad + 1}] = "
                             f"{times[bad + 1]} <= times[{bad}] = {times[bad]}")
        positions = finite_array(positions, "positions")
        if positions.ndim == 1:
            positions = positions[:, None]
        if positions.ndim != 2 or positions.shape[0] != times.size:
            raise ValueError(f"positions: expected shape (K={times.size}, d), got {positions.shape}")
        num_keys, dim = positions.shape
        fixed = self._fixed_derivatives(fixed_derivatives, num_keys, dim)

        self._times = times
        self._durations = durations
        self._dim = dim
        self._values = positions
        self._coefficients, self.c6 = self._solve(times, durations, positions, fixed)  # (S, 10, d)
        # _jet_coefficients[i, r, k, :]: coefficient of s^k in the r-th TIME derivative on
        # segment i (physical units), so evaluating a jet is one gather + one einsum.
        seg_scale = durations[:, None] ** -np.arange(JET_SIZE)[None, :]  # (S, 5): T_i^-r
        jc = np.zeros((durations.size, JET_SIZE, _NUM_COEFFS, dim))
        for r in range(JET_SIZE):
            jc[:, r, :_NUM_COEFFS - r, :] = (self._coefficients[:, r:, :]
                                             * _FALLING[r, r:][None, :, None]
                                             * seg_scale[:, r, None, None])
        self._jet_coefficients = jc

    # ---- construction ---------------------------------------------------------------------

    @staticmethod
    def _fixed_derivatives(fixed_derivatives, num_keys, dim):
        """``(K, 4, d)`` array of fixed derivatives 1..4, NaN = free."""
        fixed = np.full((num_keys, SNAP, dim), np.nan)
        if fixed_derivatives is None:
            fixed[0] = 0.0
            fixed[-1] = 0.0
            return fixed
        if not isinstance(fixed_derivatives, dict):
            raise ValueError("fixed_derivatives: expected None or a dict {keyframe_index: (4, d) "
                             f"array}}, got {type(fixed_derivatives).__name__}")
        for key, value in fixed_derivatives.items():
            if not isinstance(key, (int, np.integer)) or not -num_keys <= key < num_keys:
                raise ValueError(f"fixed_derivatives: key {key!r} is not a keyframe index in "
                                 f"[{-num_keys}, {num_keys - 1}]")
            try:
                array = np.asarray(value, dtype=float)
            except (TypeError, ValueError) as error:
                raise ValueError(f"fixed_derivatives[{key}]: expected a numeric (4, {dim}) array") from error
            if array.shape != (SNAP, dim):
                raise ValueError(f"fixed_derivatives[{key}]: expected shape (4, {dim}) "
                                 f"(derivatives 1..4), got {array.shape}")
            if np.any(np.isinf(array)):
                raise ValueError(f"fixed_derivatives[{key}]: expected finite values or NaN (free), got inf")
            fixed[key] = array
        return fixed

    @staticmethod
    def _solve(times, durations, positions, fixed):
        """Segment coefficients ``(S, 10, d)`` in the monomial basis of ``s``.

        Knot jets ``X[k, r]`` = r-th time derivative at keyframe k (r = 0..4), scaled by
        ``T_ref^r`` (median segment duration) so that all unknowns have similar magnitude.
        Segment i's coefficients are linear in the jets of knots i and i + 1:
        ``a_i = H^-1 diag((T_i / T_ref)^r, ...) [X_i; X_{i+1}]``. One QP per dimension
        (dimensions are independent; each has its own fixed/free pattern).
        """
        num_segments, dim = durations.size, positions.shape[1]
        num_keys = num_segments + 1
        reference = float(np.median(durations))
        orders = np.arange(JET_SIZE)
        # maps[i]: (10, 5 K) from the stacked scaled knot jets to segment i's coefficients.
        maps = np.zeros((num_segments, _NUM_COEFFS, JET_SIZE * num_keys))
        for i, duration in enumerate(durations):
            scale = (duration / reference) ** orders
            maps[i][:, JET_SIZE * i:JET_SIZE * (i + 1)] = _HERMITE_INVERSE[:, :JET_SIZE] * scale
            maps[i][:, JET_SIZE * (i + 1):JET_SIZE * (i + 2)] = _HERMITE_INVERSE[:, JET_SIZE:] * scale
        # Snap cost: segment i contributes T_i^-7 a_i^T Q a_i; the factor T_ref^7 normalises
        # (no effect on the optimum).
        weights = (reference / durations) ** (2 * SNAP - 1)
        gram = np.zeros((JET_SIZE * num_keys, JET_SIZE * num_keys))
        for i in range(num_segments):  # each segment couples only its two knots' jets
            local = maps[i][:, JET_SIZE * i:JET_SIZE * (i + 2)]
            gram[JET_SIZE * i:JET_SIZE * (i + 2), JET_SIZE * i:JET_SIZE * (i + 2)] += (
                weights[i] * local.T @ _SNAP_HESSIAN @ local)
        # C5, C6 at interior knots: d^r p/dt^r from the left (s = 1 of segment i) equals the
        # right (s = 0 of segment i + 1); rows multiplied through by T_ref^r.
        rows = []
        for i in range(num_segments - 1):
            for r in range(JET_SIZE, CONTINUITY + 1):
                left = _FALLING[r] @ maps[i] * (reference / durations[i]) ** r
                right = math.factorial(r) * maps[i + 1][r] * (reference / durations[i + 1]) ** r
                rows.append(left - right)
        rows = np.array(rows).reshape(-1, JET_SIZE * num_keys)

        coefficients = np.empty((num_segments, _NUM_COEFFS, dim))
        c6 = np.zeros(dim, dtype=bool)
        for j in range(dim):
            known = np.zeros((num_keys, JET_SIZE), dtype=bool)
            values = np.zeros((num_keys, JET_SIZE))
            known[:, 0] = True
            values[:, 0] = positions[:, j]
            known[:, 1:] = ~np.isnan(fixed[:, :, j])
            values[:, 1:] = np.where(known[:, 1:], fixed[:, :, j], 0.0) * reference ** orders[1:]
            known, values = known.reshape(-1), values.reshape(-1)
            free = np.nonzero(~known)[0]
            jets = values.copy()
            if free.size:
                jets[free], c6[j] = MinSnapTrajectory._solve_free(gram, rows, values, free, j)
            else:  # everything fixed: C6 only if the fixed values happen to give it
                c6[j] = not rows.shape[0] or np.abs(rows @ values).max() <= 1e-9 * (1 + np.abs(values).max())
            coefficients[:, :, j] = maps @ jets
        return coefficients, c6

    @staticmethod
    def _solve_free(gram, rows, values, free, dimension):
        """Free knot jets ``f`` minimising ``X^T G X`` with ``X = values + E f`` subject to
        ``rows X = 0`` (C5/C6); cost ``f^T (E^T G E) f + 2 values^T G E f + const``.

        Returns ``(f, c6)``: ``c6`` False when the fixed derivatives leave too little freedom
        for C5/C6 and the curve is only C4 (then solved without those rows)."""
        def solve(with_continuity):
            prog = MathematicalProgram()
            f = prog.NewContinuousVariables(free.size, f"knot_jets_{dimension}")
            # AddQuadraticCost minimises 0.5 x^T Q x + b^T x.
            prog.AddQuadraticCost(2.0 * gram[np.ix_(free, free)], 2.0 * gram[free] @ values, f,
                                  is_convex=True)
            if with_continuity:
                matrix, rhs = rows[:, free], -rows @ values
                norms = np.linalg.norm(matrix, axis=1)
                usable = norms > 1e-12 * max(1.0, norms.max())
                if np.any(np.abs(rhs[~usable]) > 1e-9 * (1.0 + np.abs(rhs).max())):
                    return None  # a C5/C6 row with no free knot derivative is violated
                if np.any(usable):
                    # Unit-norm rows for conditioning.
                    prog.AddLinearEqualityConstraint(matrix[usable] / norms[usable, None],
                                                     rhs[usable] / norms[usable], f)
            result = Solve(prog)
            return result.GetSolution(f) if result.is_success() else result

        if rows.shape[0]:
            solution = solve(True)
            if isinstance(solution, np.ndarray):
                return solution, True
        solution = solve(False)
        if not isinstance(solution, np.ndarray):
            detail = ("" if solution is None else
                      f" ({solution.get_solver_id().name()}: {solution.get_solution_result()})")
            raise ValueError(f"MinSnapTrajectory: the minimum-snap program for dimension {dimension} "
                             f"has no solution{detail}")
        return solution, not rows.shape[0]

    # ---- queries --------------------------------------------------------------------------

    @property
    def start_time(self):
        """First keyframe time (s)."""
        return float(self._times[0])

    @property
    def end_time(self):
        """Last keyframe time (s)."""
        return float(self._times[-1])

    @property
    def duration(self):
        """``end_time - start_time`` (s)."""
        return float(self._times[-1] - self._times[0])

    @property
    def times(self):
        """``(K,)`` keyframe times (copy)."""
        return self._times.copy()

    @property
    def dim(self):
        """Number of trajectory dimensions d."""
        return self._dim

    def jets(self, ts):
        """Jets at many times: ``ts`` ``(T,)`` -> ``(T, 5, d)`` (derivatives 0..4).

        Times outside ``[start_time, end_time]`` are clamped: end value, zero derivatives 1..4.
        """
        ts = np.asarray(ts, dtype=float)
        if ts.ndim != 1:
            raise ValueError(f"ts: expected shape (T,), got {ts.shape}")
        if not np.all(np.isfinite(ts)):
            raise ValueError("ts: expected finite times, got NaN or inf")
        clamped = np.clip(ts, self._times[0], self._times[-1])
        index = np.clip(np.searchsorted(self._times, clamped, side="right") - 1,
                        0, self._durations.size - 1)
        s = (clamped - self._times[index]) / self._durations[index]
        powers = s[:, None] ** np.arange(_NUM_COEFFS)[None, :]  # (T, 10)
        out = np.einsum("tk,trkd->trd", powers, self._jet_coefficients[index])
        outside = (ts < self._times[0]) | (ts > self._times[-1])
        out[outside, 1:, :] = 0.0
        return out

    def jet(self, t):
        """Jet ``(5, d)`` at time ``t`` (s): derivatives 0..4 (clamped outside, see class)."""
        return self.jets(np.array([float(t)]))[0]

    def snap_cost(self):
        """Integrated squared snap ``sum_j integral |d^4 p_j/dt^4|^2 dt`` of the solution."""
        weights = self._durations ** -(2 * SNAP - 1)
        return float(np.einsum("i,ikd,kl,ild->", weights, self._coefficients,
                               _SNAP_HESSIAN, self._coefficients))

    def segment_coefficients(self):
        """``(S, 10, d)`` polynomial coefficients in the normalised time ``s`` of each segment
        (``p(t) = sum_k c[i, k] s^k``, ``s = (t - t_i) / T_i``) -- a copy."""
        return self._coefficients.copy()

    def to_drake(self):
        """The same curve as a ``pydrake.trajectories.PiecewisePolynomial`` (d x 1 values).

        Drake's segment polynomials are in local time ``t - t_i``, so the coefficient of
        ``(t - t_i)^k`` is ``c_k / T_i^k``.
        """
        polys = []
        for i, duration in enumerate(self._durations):
            local = self._coefficients[i] / duration ** np.arange(_NUM_COEFFS)[:, None]
            matrix = np.empty((self._dim, 1), dtype=object)
            for j in range(self._dim):
                matrix[j, 0] = Polynomial(local[:, j])
            polys.append(matrix)
        return PiecewisePolynomial(polys, list(self._times))


class MinSnapVrbTrajectory:
    """Keyframed VRB trajectory: position and ZYX Euler angles, each minimum-snap.

    ``.jet(t)`` -> ``(2, 5, 3)`` VRB jet; ``.jets(ts)`` -> ``(T, 2, 5, 3)``.
    """

    def __init__(self, times, positions, euler, fixed_derivatives=None):
        positions = finite_array(positions, "positions")
        euler = finite_array(euler, "euler")
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise ValueError(f"positions: expected shape (K, 3), got {positions.shape}")
        if euler.shape != positions.shape:
            raise ValueError(f"euler: expected shape {positions.shape} (like positions), got {euler.shape}")
        # One 6-D trajectory [p_v, euler]: same knots, independent dimensions.
        self.trajectory = MinSnapTrajectory(times, np.hstack([positions, euler]), fixed_derivatives)

    @property
    def start_time(self):
        return self.trajectory.start_time

    @property
    def end_time(self):
        return self.trajectory.end_time

    @property
    def duration(self):
        return self.trajectory.duration

    def jets(self, ts):
        """``(T, 2, 5, 3)`` VRB jets."""
        out = self.trajectory.jets(ts)  # (T, 5, 6)
        return out.reshape(-1, JET_SIZE, 2, 3).transpose(0, 2, 1, 3)

    def jet(self, t):
        """``(2, 5, 3)`` VRB jet at time ``t``."""
        return self.jets(np.array([float(t)]))[0]


def min_snap_vrb(times, positions, euler, fixed_derivatives=None):
    """Minimum-snap VRB trajectory through keyframes.

    Args:
        times: ``(K,)`` strictly increasing (s).
        positions: ``(K, 3)`` VRB positions p_v (world, m).
        euler: ``(K, 3)`` ZYX Euler angles ``[roll, pitch, yaw]`` (rad); not unwrapped -- give
            yaw keyframes continuous (e.g. 3.0 then 3.5, not 3.0 then -2.78).
        fixed_derivatives: as :class:`MinSnapTrajectory`, ``(4, 6)`` arrays over
            ``[p_v, euler]``; None = rest at both ends.

    Returns:
        :class:`MinSnapVrbTrajectory` with ``.jet(t) -> (2, 5, 3)``.
    """
    return MinSnapVrbTrajectory(times, positions, euler, fixed_derivatives)


def flat_jet_function(trajectory, yaw_trajectory=None):
    """``t -> (1, 5, 4)`` flat outputs of ONE quad from trajectories, for
    ``drake_vrb.quadrotor.controller.FlatTrajectorySource(1, ...)``.

    Args:
        trajectory: object with ``.jet(t) -> (5, 3)`` (xyz world, m) or ``(5, 4)`` (xyz and
            yaw), e.g. :class:`MinSnapTrajectory`.
        yaw_trajectory: object with ``.jet(t) -> (5, 1)`` or ``(5,)`` (rad), or None: yaw from
            a 4-D ``trajectory``, else yaw = 0.
    """
    sample = np.asarray(trajectory.jet(_start_time(trajectory)), dtype=float)
    if sample.shape not in ((JET_SIZE, 3), (JET_SIZE, 4)):
        raise ValueError(f"trajectory: .jet(t) must return shape (5, 3) or (5, 4), got {sample.shape}")
    if sample.shape == (JET_SIZE, 4) and yaw_trajectory is not None:
        raise ValueError("yaw_trajectory: must be None when trajectory already has yaw (5, 4)")
    if yaw_trajectory is not None:
        yaw_sample = np.asarray(yaw_trajectory.jet(_start_time(yaw_trajectory)), dtype=float)
        if yaw_sample.reshape(-1).shape != (JET_SIZE,):
            raise ValueError(f"yaw_trajectory: .jet(t) must return shape (5,) or (5, 1), "
                             f"got {yaw_sample.shape}")

    def flat(t):
        out = np.zeros((1, JET_SIZE, FLAT_OUTPUTS))
        out[0, :, :sample.shape[1]] = trajectory.jet(t)
        if yaw_trajectory is not None:
            out[0, :, 3] = np.asarray(yaw_trajectory.jet(t), dtype=float).reshape(JET_SIZE)
        return out

    return flat


def _start_time(trajectory):
    return float(getattr(trajectory, "start_time", 0.0))
