"""Clearance of the swarm: to obstacles (vertical cylinders) and between quads.

Obstacles are rows ``[x, y, radius]`` (world frame, m) of infinitely tall vertical cylinders.
Clearances are measured from logged or live positions; nothing here assumes the fields work.
"""

import math

import numpy as np
from numba import types
from pydrake.systems.framework import LeafSystem
from scipy.spatial import cKDTree

from drake_vrb.math import compiled
from drake_vrb.math.checks import as_obstacles, check_num_quads, check_positive
from drake_vrb.math.layouts import POSITION, STATE_SIZE
from drake_vrb.math.ports import vector_view
from drake_vrb.quadrotor.controller import FlightFault

# Entries of ClearanceMonitor's collision_counts output.
MIN_CLEARANCE, MIN_SEPARATION, OBSTACLE_COLLISIONS, QUAD_COLLISIONS = range(4)


def obstacle_surface_distances(positions, obstacles):
    """Horizontal distance of each quad centre to each cylinder surface.

    Args:
        positions: (..., N, 3) world positions [m].
        obstacles: (K, 3) rows [x, y, radius].
    Returns:
        (..., N, K) distances [m]; negative inside a cylinder.
    """
    obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    delta = positions[..., None, :2] - obstacles[:, :2]
    return np.linalg.norm(delta, axis=-1) - obstacles[:, 2]


def min_pairwise_separation(positions, tree=None):
    """Minimum centre-to-centre distance of one snapshot ``(N, 3)`` and the pair ``(i, j)``.

    Uses a KD-tree nearest-neighbour query, O(N log N); pass ``tree`` to reuse one.
    """
    if len(positions) < 2:
        return np.inf, (-1, -1)
    tree = cKDTree(positions) if tree is None else tree
    distances, indices = tree.query(positions, k=2)
    i = int(np.argmin(distances[:, 1]))
    return float(distances[i, 1]), (i, int(indices[i, 1]))


def clearance_metrics(t, positions, obstacles, quad_radius):
    """Summary clearances of a logged run.

    Args:
        t: (T,) sample times [s].
        positions: (T, N, 3) actual world positions [m].
        obstacles: (K, 3) rows [x, y, radius].
        quad_radius: m, radius of the disc enclosing one airframe.
    Returns:
        dict with ``min_obstacle_clearance`` (m, quad body to cylinder surface, i.e. centre
        distance minus quad_radius; +inf without obstacles), ``min_separation`` (m, centre to
        centre), ``obstacle_collisions`` (number of (sample, quad, obstacle) triples with
        clearance < 0), ``quad_collisions`` (number of (sample, pair) with separation <
        2 quad_radius), ``collisions`` (their sum) and per-sample series ``clearance_series``
        (T,), ``separation_series`` (T,).
    """
    positions = np.asarray(positions, dtype=float)
    obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    num_samples = positions.shape[0]
    if len(obstacles):
        clearance = obstacle_surface_distances(positions, obstacles) - quad_radius
        clearance_series = clearance.min(axis=(1, 2))
        obstacle_collisions = int(np.count_nonzero(clearance < 0))
    else:
        clearance_series = np.full(num_samples, np.inf)
        obstacle_collisions = 0
    separation_series = np.empty(num_samples)
    quad_collisions = 0
    for k in range(num_samples):
        tree = cKDTree(positions[k])
        separation_series[k] = min_pairwise_separation(positions[k], tree)[0]
        if separation_series[k] < 2 * quad_radius:
            quad_collisions += len(tree.query_pairs(2 * quad_radius))
    return {
        "min_obstacle_clearance": float(clearance_series.min()) if num_samples else np.inf,
        "min_separation": float(separation_series.min()) if num_samples else np.inf,
        "obstacle_collisions": obstacle_collisions,
        "quad_collisions": quad_collisions,
        "collisions": obstacle_collisions + quad_collisions,
        "clearance_series": clearance_series,
        "separation_series": separation_series,
    }


def rigid_fit_residual(anchor, points):
    """Largest distance ``max_i |points_i - (R anchor_i + c)|`` after the best rigid motion
    (R, c) of ``anchor`` onto ``points`` (both ``(N, 3)``; Kabsch's least-squares fit). Pair
    distances are invariant under rigid motions, so no pair distance changed by more than twice
    this since ``anchor``. (With the kernels enabled, the two passes over the points are
    compiled; the 3 x 3 SVD stays numpy's.)"""
    if compiled.ENABLED:
        anchor_mean, points_mean, covariance = _centred_covariance(anchor, points)
    else:
        anchor_mean, points_mean = anchor.mean(axis=0), points.mean(axis=0)
        covariance = (anchor - anchor_mean).T @ (points - points_mean)
    u, _, vt = np.linalg.svd(covariance)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0  # a proper rotation, not a reflection
    rotation = (u * [1.0, 1.0, d]) @ vt          # (anchor - mean) @ rotation fits points - mean
    if compiled.ENABLED:
        return _max_residual(anchor, points, anchor_mean, points_mean, rotation)
    residual = (points - points_mean) - (anchor - anchor_mean) @ rotation
    return float(np.sqrt(np.einsum("nd,nd->n", residual, residual).max()))


@compiled.kernel(types.Tuple((compiled.OUT1, compiled.OUT1, compiled.OUT2))(compiled.IN2_STRIDED,
                                                                          compiled.IN2_STRIDED))
def _centred_covariance(anchor, points):
    n = anchor.shape[0]
    anchor_mean, points_mean = np.zeros(3), np.zeros(3)
    for i in range(n):
        for c in range(3):
            anchor_mean[c] += anchor[i, c]
            points_mean[c] += points[i, c]
    anchor_mean /= n
    points_mean /= n
    covariance = np.zeros((3, 3))
    for i in range(n):
        for r in range(3):
            a = anchor[i, r] - anchor_mean[r]
            for c in range(3):
                covariance[r, c] += a * (points[i, c] - points_mean[c])
    return anchor_mean, points_mean, covariance


@compiled.kernel(compiled.F8(compiled.IN2_STRIDED, compiled.IN2_STRIDED, compiled.IN1, compiled.IN1, compiled.IN2))
def _max_residual(anchor, points, anchor_mean, points_mean, rotation):
    largest = 0.0
    for i in range(anchor.shape[0]):
        a0, a1, a2 = anchor[i, 0] - anchor_mean[0], anchor[i, 1] - anchor_mean[1], anchor[i, 2] - anchor_mean[2]
        total = 0.0
        for c in range(3):
            r = (points[i, c] - points_mean[c]) - (a0 * rotation[0, c] + a1 * rotation[1, c] + a2 * rotation[2, c])
            total += r * r
        largest = max(largest, total)
    return math.sqrt(largest)


@compiled.kernel(types.Tuple((types.int64, compiled.F8, types.int64))(compiled.IN2_STRIDED, compiled.INDEX2,
                                                                     compiled.F8))
def _closest_listed_pair(points, pairs, contact):
    """(index of the closest pair, its distance, pairs at most ``contact`` apart when the
    closest is below ``contact``, else 0) of the listed ``pairs``."""
    best, best_distance = -1, np.inf
    for k in range(pairs.shape[0]):
        i, j = pairs[k, 0], pairs[k, 1]
        d0, d1, d2 = points[i, 0] - points[j, 0], points[i, 1] - points[j, 1], points[i, 2] - points[j, 2]
        distance = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if distance < best_distance:
            best, best_distance = k, distance
    contacts = 0
    if best_distance < contact:
        for k in range(pairs.shape[0]):
            i, j = pairs[k, 0], pairs[k, 1]
            d0, d1, d2 = points[i, 0] - points[j, 0], points[i, 1] - points[j, 1], points[i, 2] - points[j, 2]
            if math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) <= contact:
                contacts += 1
    return best, best_distance, contacts


class SeparationCache:
    """Exact minimum centre-to-centre separation of a moving point set, and its pairs closer
    than ``contact`` (m), from a Verlet list: the pairs within ``R`` (the last minimum, at
    least ``contact``, plus ``skin``) of one ``cKDTree``, reused while they provably contain
    the answer.

    All pairs within R are listed at a build, so the list's minimum is then the minimum of all
    pairs. Since the build, rigid motion aside (:func:`rigid_fit_residual`, so a flying,
    turning formation keeps its list), no point moved more than delta, so a pair outside the
    list is at least ``R - 2 delta`` apart: while the list's minimum is below that, it is the
    minimum of all pairs, and while ``contact <= R - 2 delta`` the list holds every contact.
    Otherwise the list is rebuilt. Same values as a fresh KD-tree search every sample, for a few
    list distances per quad (a swarm flying in formation rebuilds rarely).
    """

    def __init__(self, contact, skin=0.5):
        self.contact, self.skin = float(contact), float(skin)
        self._anchor = self._pairs = None
        self._radius = 0.0
        self._last = None  # last minimum separation: the next build's guess
        self.builds = 0

    def update(self, points):
        """``(min_separation, pair (i, j), contacts)`` of ``points`` ``(N, 3)``; ``contacts`` is
        the number of pairs at most ``contact`` apart when the minimum is below ``contact``
        (else 0), as :func:`clearance_metrics` counts them."""
        points = np.asarray(points, dtype=float)
        if len(points) < 2:
            return np.inf, (-1, -1), 0
        if self._anchor is not None and self._anchor.shape == points.shape:
            reach = self._radius - 2.0 * rigid_fit_residual(self._anchor, points)
            result = self._from_list(points)
            if result[0] < reach and self.contact <= reach:
                self._last = result[0]
                return result
        tree = cKDTree(points)
        result = None
        if self._last is not None:  # the minimum moves little between samples: try the last one
            self._radius = max(self._last, self.contact) + self.skin
            self._pairs = tree.query_pairs(self._radius, output_type="ndarray")
            if len(self._pairs):  # (every pair within R is listed: its minimum is the minimum)
                result = self._from_list(points)
        if result is None:
            self._radius = max(min_pairwise_separation(points, tree)[0], self.contact) + self.skin
            self._pairs = tree.query_pairs(self._radius, output_type="ndarray")
            result = self._from_list(points)
        self._anchor = points.copy()
        self._last = result[0]
        self.builds += 1
        return result

    def _from_list(self, points):
        if len(self._pairs) == 0:
            return np.inf, (-1, -1), 0
        if compiled.ENABLED:
            k, distance, contacts = _closest_listed_pair(points, self._pairs, self.contact)
            return float(distance), (int(self._pairs[k, 0]), int(self._pairs[k, 1])), int(contacts)
        offset = points[self._pairs[:, 0]] - points[self._pairs[:, 1]]
        distance = np.sqrt(np.einsum("md,md->m", offset, offset))
        k = int(np.argmin(distance))
        contacts = int(np.count_nonzero(distance <= self.contact)) if distance[k] < self.contact else 0
        return float(distance[k]), (int(self._pairs[k, 0]), int(self._pairs[k, 1])), contacts


class FlightDiverged(FlightFault):
    """The swarm's state became non-finite: the simulated flight diverged."""


class ClearanceMonitor(LeafSystem):
    """Live clearance of the swarm.

    .. pydrake_system::

        name: ClearanceMonitor
        input_ports:
        - state
        output_ports:
        - clearance
        - obstacle_distances
        - collision_counts (with a period)

    Input port ``state`` (12N, Drake QuadrotorPlant convention, quad-major; world frame, m).
    Output ports, computed only when evaluated (e.g. by a logger at its own rate), so they cost
    nothing on steps where nobody reads them:

    * ``clearance`` (2): [min quad-body-to-obstacle-surface clearance (m, +inf without
      obstacles), min centre-to-centre separation (m)];
    * ``obstacle_distances`` (N K): every quad centre's distance to every cylinder surface (m),
      quad-major ``(N, K)`` -- the paper's Fig. 7 panel.

    With a ``period``, a periodic update also keeps running totals, output ``collision_counts``
    (4): [min clearance so far, min separation so far, (quad, obstacle) samples with clearance
    < 0, (pair) samples closer than 2 quad_radius], sampled every ``period`` s. The separation
    comes from a :class:`SeparationCache` (the same values as a KD-tree search per sample, at a
    fraction of its cost for thousands of quads: about 0.13 ms per sample between rebuilds
    instead of 4-10 ms for a KD-tree search at N = 5000).
    """

    def __init__(self, num_quads, obstacles, quad_radius, period=None):
        super().__init__()
        self._num_quads = check_num_quads(num_quads, "ClearanceMonitor")
        self._obstacles = as_obstacles(obstacles)
        self._quad_radius = check_positive(quad_radius, "ClearanceMonitor quad_radius")
        self._state = self.DeclareVectorInputPort("state", STATE_SIZE * self._num_quads)
        self._clearance_port = self.DeclareVectorOutputPort("clearance", 2, self._calc_clearance)
        self._distances_port = self.DeclareVectorOutputPort(
            "obstacle_distances", self._num_quads * len(self._obstacles), self._calc_obstacle_distances)
        self._counts_port = None
        self._separation = SeparationCache(2.0 * self._quad_radius)  # a cache, not state
        if period is not None:
            totals = self.DeclareDiscreteState(np.array([np.inf, np.inf, 0.0, 0.0]))
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._count)
            self._counts_port = self.DeclareStateOutputPort("collision_counts", totals)

    def get_state_input_port(self):
        return self._state

    def get_clearance_output_port(self):
        return self._clearance_port

    def get_obstacle_distances_output_port(self):
        return self._distances_port

    def get_collision_counts_output_port(self):
        return self._counts_port

    def collisions(self, context):
        """Samples so far with a quad inside an obstacle or two quads touching."""
        counts = self._counts_port.Eval(context)
        return int(counts[OBSTACLE_COLLISIONS] + counts[QUAD_COLLISIONS])

    def _count(self, context, discrete_state):
        positions = self._positions(context)
        if not math.isfinite(positions.sum()) and not np.all(np.isfinite(positions)):
            bad = np.flatnonzero(~np.all(np.isfinite(positions), axis=1))
            raise FlightDiverged(f"ClearanceMonitor: the state of quads {bad[:10].tolist()} is not finite: "
                               f"the flight diverged (check rotor_saturation_steps and the gains)")
        clearance, obstacle_collisions = np.inf, 0
        if len(self._obstacles):
            distances = obstacle_surface_distances(positions, self._obstacles) - self._quad_radius
            clearance, obstacle_collisions = float(distances.min()), int(np.count_nonzero(distances < 0))
        separation, _, quad_collisions = self._separation.update(positions)
        old = context.get_discrete_state(0).get_value()
        new = old.copy()
        new[MIN_CLEARANCE] = min(old[MIN_CLEARANCE], clearance)
        new[MIN_SEPARATION] = min(old[MIN_SEPARATION], separation)
        new[OBSTACLE_COLLISIONS] += obstacle_collisions
        new[QUAD_COLLISIONS] += quad_collisions
        discrete_state.get_mutable_vector(0).set_value(new)

    def _positions(self, context):
        return vector_view(self._state, context).reshape(self._num_quads, STATE_SIZE)[:, POSITION]

    def _calc_obstacle_distances(self, context, output):
        output.SetFromVector(obstacle_surface_distances(self._positions(context), self._obstacles).reshape(-1))

    def _calc_clearance(self, context, output):
        positions = self._positions(context)
        clearance = np.inf
        if len(self._obstacles):
            clearance = float(obstacle_surface_distances(positions, self._obstacles).min()
                              - self._quad_radius)
        output.SetFromVector([clearance, min_pairwise_separation(positions)[0]])
