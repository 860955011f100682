"""Transformations (the paper's Def. 4, CAPT [21]): collision-checked C4 motions between formations.

``plan_transformation(start, target, duration)``: ``start`` is a Formation (at rest, quad k at
its slot k) or the current local jets ``(N, 5, 3)`` (e.g. mid-transformation). Quads are
assigned to target slots by minimum total squared distance (scipy's linear_sum_assignment,
CAPT's assignment). Each quad then follows, per axis, a polynomial in u = t / T:

* from rest: ``r(t) = a + (b - a) s(u)`` with the degree-9 smoothstep
  ``s(u) = 126u^5 - 420u^6 + 540u^7 - 315u^8 + 70u^9`` (derivatives 1..4 zero at both ends),
  i.e. CAPT's synchronised straight lines with one shared C4 time scaling;
* from a moving jet: the degree-9 Hermite polynomial matching the jet's derivatives 0..4 at
  t = 0 and rest at the target at t = T (one 5x5 solve shared by all quads and axes), so the
  reference stays C4 across the switch.

Collision check: the minimum pairwise distance over the whole transformation. Straight
synchronised paths: the pair difference is ``d0 + s (d1 - d0)``, linear in the scalar s, so the
minimum over s in [0, 1] is closed form (exact, all pairs). Curved paths: positions sampled at
K times with per-quad speed bounds V_i = max |dr_i/du| from the Bernstein (convex hull) form,
so any pair's distance between samples is within (V_i + V_j) h / 2 of a sample (a proven lower
bound, ``min_separation_lower_bound``); the pairs that can reach the sampled minimum or the
safety diameter are found with a KD-tree per sample and each of their local minima is refined
by golden-section search on the exact polynomial. If the paths come closer than the safety
diameter, conflicting quads are layered vertically: quad i adds ``h_i (4u(1-u))^5`` to z
(zero value and derivatives 1..4 at both ends, so endpoints and C4 are untouched), with
levels from a greedy colouring of the conflict graph; the result is re-checked, and if no
layering works ``TransformationError`` names the pair, the time and the distance. A plan is
never returned with ``min_separation < required separation``. Layering cannot help a pair
that starts or ends exactly at the safety diameter while closing in (the bump vanishes at
the ends): give formations some margin (CAPT: spacing > sqrt(2) x safety diameter makes
straight plans collision-free from rest). A start whose derivatives move the path by less
than 1e-9 m counts as at rest (the ~1e-12 residuals at the end of a transformation).

Jets: local positions ``(N, 5, 3)``, N quads, derivative order 0..4, xyz (VRB frame, m).
"""

import dataclasses
from math import comb

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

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


def speed_bounds(coeffs):
    """Per-quad bound ``(N,)`` on |dr/du| over u in [0, 1] (Bernstein control-point hull)."""
    n = coeffs.shape[-1] - 1
    deriv = coeffs[..., 1:] * np.arange(1, n + 1)  # degree n - 1 polynomial, (N, 3, n)
    d = n - 1
    # Monomial -> Bernstein: b_j = sum_{i<=j} C(j, i) / C(d, i) a_i.
    to_bernstein = np.array([[comb(j, i) / comb(d, i) if i <= j else 0.0 for i in range(d + 1)]
                             for j in range(d + 1)])
    control = deriv @ to_bernstein.T  # (N, 3, d + 1)
    return np.linalg.norm(control, axis=1).max(axis=1)


def _smoothstep_inverse(s):
    """u in [0, 1] with s(u) = s (bisection; s is increasing). Scalar, pure-Python Horner."""
    lo, hi = 0.0, 1.0
    for _ in range(55):
        mid = 0.5 * (lo + hi)
        value = mid ** 5 * (126.0 + mid * (-420.0 + mid * (540.0 + mid * (-315.0 + mid * 70.0))))
        if value < s:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclasses.dataclass
class _Separation:
    distance: float          # minimum pairwise distance found (an achieved value)
    lower_bound: float       # proven lower bound on the true minimum
    pair: tuple              # (i, j), i < j
    u: float                 # normalised time of the minimum
    conflicts: np.ndarray    # (C, 2) pairs closer than the required separation


def _straight_separation(start, target, required, block=256):
    """Exact min over s in [0, 1] of |d0 + s (d1 - d0)| for all pairs of straight paths.

    ``start``, ``target``: ``(N, 3)``. Returns a ``_Separation`` (``u`` from the smoothstep).
    """
    n = len(start)
    best = (np.inf, -1, -1, 0.0)
    conflicts = []
    for lo in range(0, n - 1, block):
        rows = np.arange(lo, min(lo + block, n - 1))
        d0 = start[rows, None, :] - start[None, :, :]              # (B, N, 3)
        e = (target[rows, None, :] - target[None, :, :]) - d0
        ee = np.einsum("bnk,bnk->bn", e, e)
        s = np.where(ee > 0, -np.einsum("bnk,bnk->bn", d0, e) / np.where(ee > 0, ee, 1.0), 0.0)
        s = np.clip(s, 0.0, 1.0)
        closest = d0 + s[..., None] * e
        dist = np.sqrt(np.einsum("bnk,bnk->bn", closest, closest))
        dist[np.arange(n)[None, :] <= rows[:, None]] = np.inf      # only j > i
        b, j = np.unravel_index(int(np.argmin(dist)), dist.shape)
        if dist[b, j] < best[0]:
            best = (float(dist[b, j]), int(rows[b]), int(j), float(s[b, j]))
        bb, jj = np.nonzero(dist < required * (1 - RTOL))
        conflicts.append(np.stack([rows[bb], jj], axis=1))
    distance, i, j, s = best
    return _Separation(distance, distance, (i, j), _smoothstep_inverse(s),
                       np.concatenate(conflicts).reshape(-1, 2) if conflicts else np.zeros((0, 2), int))


def _golden_minimum(coeff_diff, lo, hi, iterations=48):
    """Vectorised golden-section minimisation of |p(u)|^2 over [lo, hi] per row.

    ``coeff_diff``: ``(P, 3, 11)`` pair-difference polynomials; ``lo``, ``hi``: ``(P,)``.
    """
    g = (np.sqrt(5) - 1) / 2

    def f(u):
        v = np.einsum("pkm,pm->pk", coeff_diff, powers(u))
        return np.einsum("pk,pk->p", v, v)

    a, b = lo.copy(), hi.copy()
    for _ in range(iterations):
        c, d = b - g * (b - a), a + g * (b - a)
        left = f(c) < f(d)
        a, b = np.where(left, a, c), np.where(left, d, b)
    u = 0.5 * (a + b)
    return np.sqrt(f(u)), u


def _polynomial_separation(coeffs, required):
    """Minimum pairwise distance of quads following polynomials ``(N, 3, 11)`` in u over [0, 1].

    Sampling with a proven bound + exact refinement of the candidate pairs (see module doc).
    """
    n = coeffs.shape[0]
    speed = speed_bounds(coeffs)
    vmax = float(speed.max())
    # Samples so that the bound slack Vmax h stays below half the required separation (the
    # slack only widens the candidate search; candidates are refined exactly below).
    samples = int(np.clip(np.ceil(vmax / (0.5 * required)), 64, 4096)) + 1
    u = np.linspace(0.0, 1.0, samples)
    h = u[1] - u[0]
    positions = np.einsum("nkm,sm->snk", coeffs, powers(u))  # (S, N, 3)
    trees = [cKDTree(p) for p in positions]
    # Upper bound on the minimum from every 4th sample's nearest neighbours.
    upper = min(float(trees[k].query(positions[k], k=2)[0][:, 1].min()) for k in range(0, samples, 4))
    radius = max(upper, required) + vmax * h
    codes = [t.query_pairs(radius, output_type="ndarray") for t in trees]
    codes = np.concatenate([c[:, 0] * n + c[:, 1] for c in codes if len(c)])
    codes = np.unique(codes)
    pairs = np.stack([codes // n, codes % n], axis=1)
    diff = coeffs[pairs[:, 0]] - coeffs[pairs[:, 1]]  # (P, 3, 11)
    dist = np.linalg.norm(positions[:, pairs[:, 0]] - positions[:, pairs[:, 1]], axis=2).T  # (P, S)
    slack = 0.5 * (speed[pairs[:, 0]] + speed[pairs[:, 1]]) * h
    lower_bound = float((dist.min(axis=1) - slack).min())
    # Every sampled local minimum of every candidate pair, refined on [u_{k-1}, u_{k+1}].
    padded = np.pad(dist, ((0, 0), (1, 1)), constant_values=np.inf)
    is_min = (padded[:, 1:-1] <= padded[:, :-2]) & (padded[:, 1:-1] <= padded[:, 2:])
    p_idx, k_idx = np.nonzero(is_min)
    refined, u_star = _golden_minimum(diff[p_idx], u[np.maximum(k_idx - 1, 0)],
                                      u[np.minimum(k_idx + 1, samples - 1)])
    refined = np.minimum(refined, dist[p_idx, k_idx])  # never worse than the sample itself
    u_star = np.where(refined == dist[p_idx, k_idx], u[k_idx], u_star)
    per_pair = np.full(len(pairs), np.inf)
    np.minimum.at(per_pair, p_idx, refined)
    best = int(np.argmin(refined))
    conflicts = pairs[per_pair < required * (1 - RTOL)]
    return _Separation(float(refined[best]), min(lower_bound, float(refined[best])),
                       tuple(int(x) for x in pairs[p_idx[best]]), float(u_star[best]), conflicts)


def _greedy_levels(n, conflict_pairs):
    """Level index per quad (0, +1, -1, +2, ...) from a greedy colouring of the conflict graph."""
    neighbours = [set() for _ in range(n)]
    for i, j in conflict_pairs:
        neighbours[i].add(j)
        neighbours[j].add(i)
    colour = np.zeros(n, dtype=int)
    coloured = np.zeros(n, dtype=bool)
    for i in sorted(range(n), key=lambda k: -len(neighbours[k])):
        if not neighbours[i]:
            continue
        used = {colour[j] for j in neighbours[i] if coloured[j]}
        c = 0
        while c in used:
            c += 1
        colour[i], coloured[i] = c, True
    # colour 0 -> level 0, 1 -> +1, 2 -> -1, 3 -> +2, ...
    return np.where(colour % 2 == 1, (colour + 1) // 2, -(colour // 2))


class Transformation:
    """A transformation (Def. 4): time-varying local positions of N quads over [0, duration].

    Attributes:
        duration: T (s).
        assignment: ``(N,)`` int, target slot of each quad (quad k ends at
            ``target.positions[assignment[k]]``).
        start_positions, target_positions: ``(N, 3)`` per quad (target already permuted).
        min_separation: minimum pairwise distance over [0, T] (m), with ``min_separation_pair``
            (i, j) and ``min_separation_time`` (s); ``min_separation_lower_bound`` is a proven
            lower bound (equal to it for straight paths, where the minimum is exact).
        required_separation: the separation the plan was checked against (m).
        layer_offsets: ``(N,)`` peak z offsets (m) of the vertical layering (zeros if unused).
        straight: True when every path is CAPT's straight line with the shared time scaling.
        coefficients: ``(N, 3, 11)`` polynomial coefficients in u = t / T (u^0..u^10).
    """

    def __init__(self, coefficients, duration, assignment, separation, required_separation,
                 layer_offsets, straight, name=""):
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
        self.num_quads = coefficients.shape[0]
        self._deriv = _derivative_coefficients(coefficients, self.duration)  # (5, N, 3, 11)
        self.start_positions = coefficients[..., 0].copy()
        self.target_positions = coefficients.sum(axis=-1)

    @property
    def collision_free(self):
        return self.min_separation >= self.required_separation * (1 - RTOL)

    def jet(self, t):
        """Local jets ``(N, 5, 3)`` at time t (s); t is clamped to [0, duration]."""
        u = min(max(float(t) / self.duration, 0.0), 1.0)
        return np.einsum("knam,m->nka", self._deriv, powers(u))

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
        ``Transformation`` whose ``min_separation >= safety_diameter``.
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

    # CAPT assignment: minimum total squared distance.
    delta = start_positions[:, None, :] - target.positions[None, :, :]
    cost = np.einsum("ijk,ijk->ij", delta, delta)
    rows, cols = linear_sum_assignment(cost)
    assignment = np.empty(n, dtype=int)
    assignment[rows] = cols
    goal = target.positions[assignment]

    # At rest when the derivatives move the path by < 1e-9 m off CAPT's straight line (e.g. the
    # ~1e-12 residual velocities at the end of a previous transformation): then the exact
    # closed-form straight-line check applies.
    extent = max(1.0, float(np.abs(start_positions).max()), float(np.abs(target.positions).max()))
    at_rest = bool(np.abs(jets[:, 1:] * (duration ** np.arange(1, 5))[None, :, None]).max() <= 1e-9 * extent)
    base = hermite_coefficients(jets, goal, duration)
    if at_rest:
        separation = _straight_separation(start_positions, goal, required)
    else:
        separation = _polynomial_separation(base, required)
    coefficients = base
    offsets = np.zeros(n)
    conflict_set = set(map(tuple, separation.conflicts.tolist()))
    rounds = 0
    while separation.distance < required * (1 - RTOL) and resolve and rounds < max_layering_rounds:
        rounds += 1
        levels = _greedy_levels(n, conflict_set)
        # Levels are 1.5 required apart at mid-move, growing each round.
        offsets = levels * required * (1.5 + 0.5 * (rounds - 1))
        coefficients = base.copy()
        coefficients[:, 2, :] += offsets[:, None] * BUMP
        separation = _polynomial_separation(coefficients, required)
        conflict_set.update(map(tuple, separation.conflicts.tolist()))
    if separation.distance < required * (1 - RTOL):
        i, j = separation.pair
        how = (f"after {rounds} round(s) of vertical layering" if resolve and rounds
               else "with straight synchronised paths" if at_rest and not rounds else "")
        raise TransformationError(
            f"{label}: no collision-free plan {how}: quads {i} and {j} come {separation.distance:.4g} m "
            f"apart at t = {separation.u * duration:.4g} s of {duration:g} s (required "
            f"{required:g} m); {len(conflict_set)} conflicting pair(s)")
    return Transformation(coefficients, duration, assignment, separation, required, offsets,
                          straight=at_rest and rounds == 0, name=label)
