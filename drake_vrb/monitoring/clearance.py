"""Clearance of the swarm: to obstacles, to the flight volume's boundaries and between quads.

Obstacles are rows ``[x, y, radius]`` (world frame, m) of infinitely tall vertical cylinders,
plus any other shape of a World's table (:mod:`drake_vrb.geometry.world`): obstacles, the
ground, the ceiling and the fences. A quad's body (a sphere of ``quad_radius``) collides with
an obstacle or touches the ground when it reaches it; a fence or the ceiling is breached when
the quad's centre crosses it (as an autopilot's geofence counts a breach). Clearances are
measured from logged or live positions; nothing here assumes the fields work.
"""

import math

import numpy as np
from numba import types
from pydrake.systems.framework import LeafSystem
from scipy.spatial import cKDTree

from drake_vrb.geometry.movers import MovingRowInputs
from drake_vrb.geometry.queries import distance_matrix
from drake_vrb.geometry.world import OBSTACLE_GROUPS, as_world
from drake_vrb.math import compiled
from drake_vrb.math.checks import check_num_quads, check_positive
from drake_vrb.math.layouts import POSITION, STATE_SIZE
from drake_vrb.math.ports import vector_view
from drake_vrb.monitoring.world_clearance import moving_figures, shape_figures
from drake_vrb.quadrotor.controller import FlightFault

# Entries of ClearanceMonitor's collision_counts output.
(MIN_CLEARANCE, MIN_SEPARATION, OBSTACLE_COLLISIONS, QUAD_COLLISIONS, MIN_VOLUME_CLEARANCE, GROUND_CONTACTS,
 FENCE_BREACHES) = range(7)
COUNT_NAMES = ("min_clearance", "min_separation", "obstacle_collisions", "quad_collisions", "min_volume_clearance",
               "ground_contacts", "fence_breaches")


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


def clearance_metrics(t, positions, obstacles, quad_radius, shapes=None, moving=None):
    """Summary clearances of a logged run.

    Args:
        t: (T,) sample times [s].
        positions: (T, N, 3) actual world positions [m].
        obstacles: (K, 3) rows [x, y, radius].
        quad_radius: m, radius of the disc enclosing one airframe.
        shapes: ``(ShapeTable, groups (K_s,))`` of the other obstacles and the flight volume
            (:func:`shape_figures`), or None.
        moving: ``(first row, MovingRows, motion (T, M, 12))`` of the table's moving rows
            (:func:`moving_figures`), or None.
    Returns:
        dict with ``min_obstacle_clearance`` (m, quad body to obstacle surface, i.e. centre
        distance minus quad_radius; +inf without obstacles), ``min_separation`` (m, centre to
        centre), ``obstacle_collisions`` (number of (sample, quad, obstacle) triples with
        clearance < 0), ``quad_collisions`` (number of (sample, pair) with separation <
        2 quad_radius), ``ground_contacts`` ((sample, quad) with the body below the ground),
        ``collisions`` (the three together), ``fence_breaches`` ((sample, quad, boundary) with
        the centre beyond a fence or the ceiling), ``min_volume_clearance`` (m, body to the
        nearest boundary; +inf without a volume) and per-sample series ``clearance_series``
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
    volume_series, ground_contacts, fence_breaches = np.full(num_samples, np.inf), 0, 0
    if shapes is not None and len(shapes[1]) and num_samples:
        shape_clearance, shape_collisions, volume_series, ground_contacts, fence_breaches = shape_figures(
            positions, shapes[0], np.asarray(shapes[1]), quad_radius)
        clearance_series = np.minimum(clearance_series, shape_clearance)
        obstacle_collisions += shape_collisions
        if moving is not None:
            mover_clearance, mover_collisions = moving_figures(positions, shapes[0], np.asarray(shapes[1]), *moving,
                                                               quad_radius)
            clearance_series = np.minimum(clearance_series, mover_clearance)
            obstacle_collisions += mover_collisions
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
        "ground_contacts": ground_contacts,
        "collisions": obstacle_collisions + quad_collisions + ground_contacts,
        "fence_breaches": fence_breaches,
        "min_volume_clearance": float(volume_series.min()) if num_samples else np.inf,
        "clearance_series": clearance_series,
        "separation_series": separation_series,
        "volume_series": volume_series,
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
        - obstacle_motion (with moving obstacles)
        - obstacle_status (with moving obstacles)
        output_ports:
        - clearance
        - obstacle_distances
        - collision_counts (with a period)

    Input port ``state`` (12N, Drake QuadrotorPlant convention, quad-major; world frame, m);
    with moving obstacles ``obstacle_motion`` and ``obstacle_status`` place them where they are
    (``geometry.movers.MovingObstacles``' layout).
    Output ports, computed only when evaluated (e.g. by a logger at its own rate), so they cost
    nothing on steps where nobody reads them:

    * ``clearance`` (2): [min quad-body-to-obstacle-surface clearance (m, +inf without
      obstacles), min centre-to-centre separation (m)];
    * ``obstacle_distances`` (N K): every quad centre's distance to every obstacle's surface
      (m; the cylinders, then the other shapes), quad-major ``(N, K)`` -- the paper's Fig. 7
      panel.

    With a ``period``, a periodic update also keeps running totals, output ``collision_counts``
    (7, :data:`COUNT_NAMES`): [min clearance so far, min separation so far, (quad, obstacle)
    samples with clearance < 0, (pair) samples closer than 2 quad_radius, min body clearance to
    the flight volume's boundaries so far, (quad) samples with the body below the ground,
    (quad, boundary) samples with the centre beyond a fence or the ceiling], sampled every
    ``period`` s. The separation comes from a :class:`SeparationCache` (the same values as a
    KD-tree search per sample, at a fraction of its cost for thousands of quads: about 0.13 ms
    per sample between rebuilds instead of 4-10 ms for a KD-tree search at N = 5000).

    Args:
        num_quads: N.
        obstacles: a World (its cylinders, shapes and flight volume) or cylinders ``(K, 3)``.
        quad_radius: m, the radius of a quad's body.
        period: s, or None (no running totals).
    """

    def __init__(self, num_quads, obstacles, quad_radius, period=None):
        super().__init__()
        self._num_quads = check_num_quads(num_quads, "ClearanceMonitor")
        world = as_world(obstacles)
        self._obstacles = world.cylinders
        self._shapes = world.general_table
        self._groups = world.groups[len(world.cylinders):]
        self._quad_radius = check_positive(quad_radius, "ClearanceMonitor quad_radius")
        self._state = self.DeclareVectorInputPort("state", STATE_SIZE * self._num_quads)
        self._movers = MovingRowInputs(self, self._shapes, world.moving, world.first_mover - len(world.cylinders),
                                       swept=False)
        self._clearance_port = self.DeclareVectorOutputPort("clearance", 2, self._calc_clearance)
        num_obstacles = len(self._obstacles) + int(np.count_nonzero(np.isin(self._groups, OBSTACLE_GROUPS)))
        self._distances_port = self.DeclareVectorOutputPort(
            "obstacle_distances", self._num_quads * num_obstacles, self._calc_obstacle_distances)
        self._counts_port = None
        self._separation = SeparationCache(2.0 * self._quad_radius)  # a cache, not state
        if period is not None:
            totals = self.DeclareDiscreteState(np.array([np.inf, np.inf, 0.0, 0.0, np.inf, 0.0, 0.0]))
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._count)
            self._counts_port = self.DeclareStateOutputPort("collision_counts", totals)

    def get_state_input_port(self):
        return self._state

    def get_obstacle_motion_input_port(self):
        return self._movers.motion_port

    def get_obstacle_status_input_port(self):
        return self._movers.status_port

    def get_clearance_output_port(self):
        return self._clearance_port

    def get_obstacle_distances_output_port(self):
        return self._distances_port

    def get_collision_counts_output_port(self):
        return self._counts_port

    def collisions(self, context):
        """Samples so far with a quad inside an obstacle, two quads touching or a quad's body
        below the ground."""
        counts = self._counts_port.Eval(context)
        return int(counts[OBSTACLE_COLLISIONS] + counts[QUAD_COLLISIONS] + counts[GROUND_CONTACTS])

    def counts(self, context):
        """The running totals by name (:data:`COUNT_NAMES`)."""
        return dict(zip(COUNT_NAMES, map(float, self._counts_port.Eval(context))))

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
        volume, ground, breaches = np.inf, 0, 0
        if len(self._groups):
            shape_clearance, shape_collisions, volume, ground, breaches = shape_figures(
                positions[None], self._movers.table(context), self._groups, self._quad_radius)
            clearance, obstacle_collisions = min(clearance, shape_clearance[0]), obstacle_collisions + shape_collisions
            volume = volume[0]
        separation, _, quad_collisions = self._separation.update(positions)
        old = context.get_discrete_state(0).get_value()
        new = old.copy()
        new[MIN_CLEARANCE] = min(old[MIN_CLEARANCE], clearance)
        new[MIN_SEPARATION] = min(old[MIN_SEPARATION], separation)
        new[OBSTACLE_COLLISIONS] += obstacle_collisions
        new[QUAD_COLLISIONS] += quad_collisions
        new[MIN_VOLUME_CLEARANCE] = min(old[MIN_VOLUME_CLEARANCE], volume)
        new[GROUND_CONTACTS] += ground
        new[FENCE_BREACHES] += breaches
        discrete_state.get_mutable_vector(0).set_value(new)

    def _positions(self, context):
        return vector_view(self._state, context).reshape(self._num_quads, STATE_SIZE)[:, POSITION]

    def _surface_distances(self, context, positions):
        """``(N, K)`` centre distances to every obstacle: the cylinders, then the other shapes."""
        distances = obstacle_surface_distances(positions, self._obstacles)
        obstacle = np.isin(self._groups, OBSTACLE_GROUPS)
        if obstacle.any():
            shapes = distance_matrix(self._movers.table(context), positions)[:, obstacle]
            distances = np.concatenate([distances, shapes], axis=1)
        return distances

    def _calc_obstacle_distances(self, context, output):
        output.SetFromVector(self._surface_distances(context, self._positions(context)).reshape(-1))

    def _calc_clearance(self, context, output):
        positions = self._positions(context)
        distances = self._surface_distances(context, positions)
        clearance = float(distances.min() - self._quad_radius) if distances.size else np.inf
        output.SetFromVector([clearance, min_pairwise_separation(positions)[0]])
