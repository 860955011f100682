"""Transformations (the paper's Def. 4, CAPT [21]): collision-checked C4 motions between formations.

``plan_transformation(start, target, duration)``: ``start`` is a Formation (at rest, quad k at
its slot k) or the current local jets ``(N, 5, 3)`` (e.g. mid-transformation). Quads are
assigned to target slots by minimum total squared distance (CAPT's assignment,
``assignment.assign_min_sum``: an epsilon-optimal compiled auction with a dual certificate, or
scipy's exact ``linear_sum_assignment``). Each quad then follows, per axis, a polynomial in
u = t / T:

* from rest: ``r(t) = a + (b - a) s(u)`` with the degree-9 smoothstep
  ``s(u) = 126u^5 - 420u^6 + 540u^7 - 315u^8 + 70u^9`` (derivatives 1..4 zero at both ends),
  i.e. CAPT's synchronised straight lines with one shared C4 time scaling;
* from a moving jet: the degree-9 Hermite polynomial matching the jet's derivatives 0..4 at
  t = 0 and rest at the target at t = T (one 5x5 solve shared by all quads and axes), so the
  reference stays C4 across the switch.

Collision check (:mod:`drake_vrb.formations.separation`): the exact minimum pairwise distance
over the whole transformation and every pair closer than the safety diameter. Straight paths:
closed form per pair, over the pairs close at either end when the assignment carries a
certificate (CAPT's no-swap condition), else over all pairs. Curved paths: a complete
candidate sweep over time windows, then a Bernstein branch and bound per candidate pair (an
achieved minimum and a proven lower bound within 1e-10 relative). If the paths come closer
than the safety diameter, conflicting quads are layered vertically: quad i adds
``h_i (4u(1-u))^5`` to z (zero value and derivatives 1..4 at both ends, so endpoints and C4
are untouched), with levels from a greedy colouring of the conflict graph; the result is
re-checked, and if no layering works ``TransformationError`` names the pair, the time and the
distance. A plan is never returned with ``min_separation_lower_bound`` below the required
separation. Layering cannot help a pair
that starts or ends exactly at the safety diameter while closing in (the bump vanishes at
the ends): give formations some margin (CAPT: spacing > sqrt(2) x safety diameter makes
straight plans collision-free from rest). A start whose derivatives move the path by less
than 1e-9 m counts as at rest (the ~1e-12 residuals at the end of a transformation).

Jets: local positions ``(N, 5, 3)``, N quads, derivative order 0..4, xyz (VRB frame, m).
"""

import time

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from drake_vrb.formations import separation as sep
from drake_vrb.formations.assignment import assign_min_sum
from drake_vrb.formations.formation import Formation
from drake_vrb.formations.generators import min_pairwise_distance
from drake_vrb.math.checks import RTOL
from drake_vrb.math.layouts import JET_SIZE
from drake_vrb.math.polynomials import FACTORIALS, FALLING, MAX_DEGREE, powers


class TransformationError(ValueError):
    """No collision-free transformation was found (or the request was invalid)."""


# SMOOTHSTEP[m]: coefficient of u^m in the degree-9 smoothstep s(u) (derivatives 1..4 zero at 0, 1).
SMOOTHSTEP = np.array([0, 0, 0, 0, 0, 126, -420, 540, -315, 70], dtype=float)
# BUMP[m]: coefficient of u^m in (4 u (1 - u))^5: 0 with derivatives 1..4 zero at 0 and 1, peak 1.
BUMP = np.polynomial.polynomial.polypow([0.0, 4.0, -4.0], 5)
_DEGREE = MAX_DEGREE  # highest polynomial degree used (BUMP); coefficient arrays have 11 entries

# Hermite: c_0..c_4 from the start jet; c_5..c_9 solve p^(k)(1) = target_k, k = 0..4.
_HERMITE_A = FALLING[:JET_SIZE, 5:10]
_HERMITE_A_INV = np.linalg.inv(_HERMITE_A)
_HERMITE_B = FALLING[:JET_SIZE, :JET_SIZE]


def hermite_coefficients(start_jets, target_positions, duration):
    """Degree-9 polynomials in u = t / T from a start jet to rest at the target.

    Args:
        start_jets: ``(N, 5, 3)`` derivatives 0..4 (in t) at t = 0.
        target_positions: ``(N, 3)`` positions at t = T (derivatives 1..4 zero there).
        duration: T > 0 (s).
    Returns:
        ``(N, 3, 11)`` coefficients of u^0..u^10 (u^10 zero). With a start at rest this is
        exactly ``a + (b - a) s(u)``.
    """
    start_jets = np.asarray(start_jets, dtype=float)
    n = start_jets.shape[0]
    coeffs = np.zeros((n, 3, _DEGREE + 1))
    # d^k/du^k = T^k d^k/dt^k; p^(k)(0) = k! c_k.
    scale = duration ** np.arange(JET_SIZE) / FACTORIALS[:JET_SIZE]
    low = start_jets.transpose(0, 2, 1) * scale  # (N, 3, 5)
    coeffs[..., :5] = low
    rhs = -low @ _HERMITE_B.T  # (N, 3, 5): -sum_{m<5} c_m m!/(m-k)!
    rhs[..., 0] += np.asarray(target_positions, dtype=float)
    coeffs[..., 5:10] = rhs @ _HERMITE_A_INV.T
    return coeffs


def _derivative_coefficients(coeffs, duration):
    """``(5, N, 3, 11)``: coefficients in u of d^k r / dt^k, k = 0..4."""
    out = np.zeros((5,) + coeffs.shape)
    current = coeffs.copy()
    m = np.arange(coeffs.shape[-1], dtype=float)
    for k in range(5):
        out[k] = current / duration ** k
        current = np.concatenate([current[..., 1:] * m[1:], np.zeros(coeffs.shape[:-1] + (1,))], axis=-1)
    return out


def greedy_levels(n, conflict_pairs):
    """Level per quad (0, +1, -1, +2, ...) from a greedy colouring of the conflict graph
    ``(C, 2)``: the most-conflicting quad first (ties by index), the least colour unused by its
    coloured neighbours. Only the conflicting quads are visited."""
    pairs = np.asarray(conflict_pairs, dtype=np.int64).reshape(-1, 2)
    colour = np.zeros(n, dtype=int)
    if len(pairs):
        pairs = np.unique(np.sort(pairs, axis=1), axis=0)
        pairs = pairs[pairs[:, 0] != pairs[:, 1]]
        a = np.concatenate([pairs[:, 0], pairs[:, 1]])
        b = np.concatenate([pairs[:, 1], pairs[:, 0]])
        order = np.argsort(a, kind="stable")
        neighbours = b[order].tolist()
        degree = np.bincount(a, minlength=n)
        first = np.concatenate([[0], np.cumsum(degree)]).tolist()
        visit = np.nonzero(degree)[0]
        colours = [0] * n
        done = [False] * n
        for i in visit[np.argsort(-degree[visit], kind="stable")].tolist():
            used = {colours[j] for j in neighbours[first[i]:first[i + 1]] if done[j]}
            c = 0
            while c in used:
                c += 1
            colours[i], done[i] = c, True
        colour = np.asarray(colours)
    # colour 0 -> level 0, 1 -> +1, 2 -> -1, 3 -> +2, ...
    return np.where(colour % 2 == 1, (colour + 1) // 2, -(colour // 2))


def oriented_levels(base, heights, pairs, required):
    """``heights`` ``(N,)`` (m at mid-move), with each connected group of conflicting quads
    turned up or down, whichever keeps its conflicting pairs farther apart (raising a quad that
    passes below another brings them closer)."""
    n = len(heights)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, group = connected_components(graph, directed=False)
    worst = []
    for sign in (1.0, -1.0):
        layered = base.copy()
        layered[:, 2, :] += (sign * heights)[:, None] * BUMP
        distance, _, _ = sep.pair_minimum(layered[pairs[:, 0]] - layered[pairs[:, 1]], 2.0 * required, required)
        per_group = np.full(n, np.inf)
        np.minimum.at(per_group, group[pairs[:, 0]], distance)
        worst.append(per_group)
    return np.where(worst[1][group] > worst[0][group], -1.0, 1.0) * heights


class Transformation:
    """A transformation (Def. 4): time-varying local positions of N quads over [0, duration].

    Attributes:
        duration: T (s).
        assignment: ``(N,)`` int, target slot of each quad (quad k ends at
            ``target.positions[assignment[k]]``).
        start_positions, target_positions: ``(N, 3)`` per quad (target already permuted).
        min_separation: minimum pairwise distance over [0, T] (m), with ``min_separation_pair``
            (i, j) and ``min_separation_time`` (s); ``min_separation_lower_bound`` is a proven
            lower bound (equal for straight paths; within 1e-10 relative for curved ones).
        required_separation: the separation the plan was checked against (m).
        layer_offsets: ``(N,)`` peak z offsets (m) of the vertical layering (zeros if unused).
        straight: True when every path is CAPT's straight line with the shared time scaling.
        coefficients: ``(N, 3, 11)`` polynomial coefficients in u = t / T (u^0..u^10).
        planning_info: how the plan was made: seconds spent (``assign_s``, ``check_s``,
            ``layering_s``), layering ``rounds``, ``conflicts`` (pairs), ``assignment_cost``
            (m^2), the certificate ``tau`` and the auction's ``epsilon`` (m^2), ``bids``.
    """

    def __init__(self, coefficients, duration, assignment, separation, required_separation,
                 layer_offsets, straight, name="", planning_info=None):
        self.coefficients = coefficients
        self.duration = float(duration)
        self.assignment = assignment
        self.min_separation = separation.distance
        self.min_separation_lower_bound = separation.lower_bound
        self.min_separation_pair = separation.pair
        self.min_separation_time = separation.u * self.duration
        self.required_separation = float(required_separation)
        self.layer_offsets = layer_offsets
        self.straight = straight
        self.name = name
        self.planning_info = dict(planning_info or {})
        self.num_quads = coefficients.shape[0]
        # (N 5 3, 11) rows: a jet is one matrix-vector product (an einsum over the (5, N, 3, 11)
        # array took 2.3x longer at 5000 quads)
        self._jet_rows = np.ascontiguousarray(
            _derivative_coefficients(coefficients, self.duration).transpose(1, 0, 2, 3)).reshape(-1, MAX_DEGREE + 1)
        self.start_positions = coefficients[..., 0].copy()
        self.target_positions = coefficients.sum(axis=-1)

    @property
    def collision_free(self):
        return self.min_separation_lower_bound >= self.required_separation * (1 - RTOL)

    def jet(self, t):
        """Local jets ``(N, 5, 3)`` at time t (s); t is clamped to [0, duration]."""
        u = min(max(float(t) / self.duration, 0.0), 1.0)
        return (self._jet_rows @ powers(u)).reshape(self.num_quads, JET_SIZE, 3)

    def positions(self, times):
        """Positions ``(K, N, 3)`` at the times ``(K,)`` (clamped to [0, duration])."""
        u = np.clip(np.asarray(times, dtype=float) / self.duration, 0.0, 1.0)
        return np.einsum("nam,km->kna", self.coefficients, powers(u))

    def __repr__(self):
        return (f"Transformation({self.name!r}, N={self.num_quads}, duration={self.duration:g}, "
                f"min_separation={self.min_separation:.4g} (quads {self.min_separation_pair} at "
                f"t={self.min_separation_time:.3g} s), layered={int(np.count_nonzero(self.layer_offsets))})")


def plan_transformation(start, target, duration, safety_diameter=None, resolve=True,
                        max_layering_rounds=6, name=""):
    """Plan a collision-checked C4 transformation of N quads to ``target``.

    Args:
        start: a ``Formation`` (at rest, quad k at slot k) or local jets ``(N, 5, 3)`` (VRB frame,
            derivatives 0..4 in t) of the quads now, e.g. mid-transformation.
        target: ``Formation`` with N points.
        duration: T > 0 (s).
        safety_diameter: required separation (m); default ``target.safety_diameter``.
        resolve: try vertical layering when straight / Hermite paths come too close.
        max_layering_rounds: layering attempts before giving up.
        name: label for messages.
    Returns:
        ``Transformation`` whose ``min_separation_lower_bound >= safety_diameter``.
    Raises:
        TransformationError naming the closest pair, the time and the distance when no
        collision-free plan is found (also when the start itself is already too close).
    """
    if not isinstance(target, Formation):
        raise TransformationError(f"target: expected a Formation, got {type(target).__name__}")
    try:
        duration = float(duration)
    except (TypeError, ValueError):
        raise TransformationError(f"duration: expected a number of seconds, got {duration!r}") from None
    if not np.isfinite(duration) or duration <= 0:
        raise TransformationError(f"duration: expected a positive finite number of seconds, got {duration}")
    if isinstance(start, Formation):
        jets = start.rest_jets()
        label = name or f"{start.name} -> {target.name}"
    else:
        jets = np.asarray(start, dtype=float)
        label = name or f"current state -> {target.name}"
        if jets.ndim != 3 or jets.shape[1:] != (5, 3):
            raise TransformationError(f"{label}: start jets must have shape (N, 5, 3), got {jets.shape}")
        if not np.isfinite(jets).all():
            raise TransformationError(f"{label}: start jets contain non-finite values")
    n = jets.shape[0]
    if n != target.num_quads:
        raise TransformationError(f"{label}: start has {n} quads, target {target.name!r} has {target.num_quads}")
    required = target.safety_diameter if safety_diameter is None else float(safety_diameter)
    if not np.isfinite(required) or required <= 0:
        raise TransformationError(f"safety_diameter: expected a positive number, got {safety_diameter!r}")
    start_positions = jets[:, 0]
    dstart, i0, j0 = min_pairwise_distance(start_positions)
    if dstart < required * (1 - RTOL):
        raise TransformationError(f"{label}: at the start quads {i0} and {j0} are already {dstart:.4g} m "
                                  f"apart, closer than the required {required:g} m; no plan can be "
                                  f"collision-free (pass a smaller safety_diameter to plan anyway)")

    # CAPT assignment: minimum total squared distance (with its no-swap certificate tau).
    clock = time.perf_counter()
    assigned = assign_min_sum(start_positions, target.positions)
    assignment = assigned.slot
    goal = target.positions[assignment]
    info = {"assign_s": time.perf_counter() - clock, "assignment_cost": assigned.cost,
            "tau": assigned.tau, "epsilon": assigned.epsilon, "bids": assigned.bids}

    # At rest when the derivatives move the path by < 1e-9 m off CAPT's straight line (e.g. the
    # ~1e-12 residual velocities at the end of a previous transformation): then the exact
    # closed-form straight-line check applies.
    extent = max(1.0, float(np.abs(start_positions).max()), float(np.abs(target.positions).max()))
    at_rest = bool(np.abs(jets[:, 1:] * (duration ** np.arange(1, 5))[None, :, None]).max() <= 1e-9 * extent)
    certified = np.isfinite(assigned.tau)
    base = hermite_coefficients(jets, goal, duration)
    clock = time.perf_counter()
    swept = None  # the curved check's candidate sweep, reused by the layering rounds
    if at_rest and certified:
        separation = sep.straight_pruned(start_positions, goal, required, assigned.tau)
    elif at_rest:
        separation = sep.straight_all_pairs(start_positions, goal, required)
    else:
        separation, swept = sep.polynomial_separation(base, required)
    info["check_s"] = time.perf_counter() - clock
    coefficients = base
    offsets = np.zeros(n)
    conflicts = [separation.conflicts]
    rounds = 0
    # Level height per quad, in multiples of the required separation: 1.5 at first, then x 1.6
    # each round for the quads still in conflict (a pair that meets late in the move, where the
    # bump is low, needs more height; the quads already clear keep theirs).
    height = np.full(n, 1.5)
    clock = time.perf_counter()
    while separation.lower_bound < required * (1 - RTOL) and resolve and rounds < max_layering_rounds:
        rounds += 1
        if rounds > 1:
            height[np.unique(separation.conflicts)] *= 1.6
        pairs = np.unique(np.sort(np.concatenate(conflicts), axis=1), axis=0)
        offsets = oriented_levels(base, greedy_levels(n, pairs) * height * required, pairs, required)
        coefficients = base.copy()
        coefficients[:, 2, :] += offsets[:, None] * BUMP
        if at_rest and certified:
            separation = sep.layered_straight_separation(coefficients, start_positions, goal, offsets, required,
                                                         assigned.tau)
        else:
            separation, _ = sep.polynomial_separation(coefficients, required, base=swept)
        conflicts.append(separation.conflicts)
    info.update(layering_s=time.perf_counter() - clock, rounds=rounds)
    num_conflicts = len(np.unique(np.sort(np.concatenate(conflicts), axis=1), axis=0))
    info["conflicts"] = num_conflicts
    if separation.lower_bound < required * (1 - RTOL):
        i, j = separation.pair
        how = (f"after {rounds} round(s) of vertical layering" if resolve and rounds
               else "with straight synchronised paths" if at_rest and not rounds else "")
        raise TransformationError(
            f"{label}: no collision-free plan {how}: quads {i} and {j} come {separation.distance:.4g} m "
            f"apart at t = {separation.u * duration:.4g} s of {duration:g} s (required "
            f"{required:g} m); {num_conflicts} conflicting pair(s)")
    return Transformation(coefficients, duration, assignment, separation, required, offsets,
                          straight=at_rest and rounds == 0, name=label, planning_info=info)
