"""Collision-free transit of real vehicles between the ground and a formation: who goes to which
slot, and the paths there (and back), checked before anything flies.

A transit from ``start`` to ``goal`` (world ENU, m) moves every vehicle in three synchronized
phases: (1) vertically from its start to its transit layer, (2) horizontally at that layer along
the shortest path around the obstacles (a visibility graph over polygons circumscribed about the
inflated cylinders), (3) vertically down or up to its goal. Every segment is a rest-to-rest
motion with the degree-9 smoothstep of the formation planner (C4, zero velocity to snap at both
ends), so setpoints carry exact velocity and acceleration feed-forward.

Why it is collision-free: vehicles whose horizontal paths come within the separation of each
other get different layers (a greedy colouring), layers ``layer_spacing`` apart; in the vertical
phases every vehicle moves with one shared time scaling, so the vertical gap of two vehicles in
one column is linear in it and stays between its end values -- layers are ordered like the start
heights (phase 1) and the goal heights (phase 3) within a column. The plan is still sampled
end to end (:meth:`TransitPlan.check`) and refused with a message naming the vehicles when
anything comes closer than required.

Assignment of vehicles to slots: minimum total squared distance (scipy's linear_sum_assignment),
the formation planner's (CAPT's) cost.

A flight volume (:meth:`TransitPlan.volume_problem`): every vehicle's sampled path keeps the
clearance inside it -- from where it is inside, for a vehicle that starts outside (one its
autopilot stopped beyond a fence, flown back in).
"""

import dataclasses
import re

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse.csgraph import dijkstra
from scipy.spatial.distance import pdist

from drake_vrb.formations.transformation import SMOOTHSTEP
from drake_vrb.geometry.flight_volume import check_inside

SMOOTHSTEP_PEAK_VELOCITY = 2.4609375  # max s'(u) of the degree-9 smoothstep (at u = 1/2)
SMOOTHSTEP_PEAK_ACCELERATION = 9.3720  # max |s''(u)|
POLYGON_SIDES = 12
_VELOCITY = np.polynomial.polynomial.polyder(SMOOTHSTEP)
_ACCELERATION = np.polynomial.polynomial.polyder(_VELOCITY)


class TransitError(ValueError):
    """No collision-free transit; the message names the vehicles (by index) and the problem."""


def volume_problem(volume, points, margin, vertical=True):
    """What ``check_inside`` says of ``points`` ``(K, 3)`` (the key and the boundary, without its
    point index), or None if they are ``margin`` inside ``volume``."""
    try:
        check_inside(volume, points, margin, "flight_volume", vertical=vertical)
    except ValueError as error:
        return re.sub(r"quad \d+ at", "at", str(error))
    return None


def assign_slots(starts, slots):
    """``(N,)`` slot index of each vehicle: minimum total squared distance."""
    delta = np.asarray(starts, dtype=float)[:, None, :] - np.asarray(slots, dtype=float)[None, :, :]
    rows, cols = linear_sum_assignment(np.einsum("ijk,ijk->ij", delta, delta))
    assignment = np.empty(len(rows), dtype=int)
    assignment[rows] = cols
    return assignment


def segment_distances(points, a, b):
    """Distances of ``(K, 2)`` points to the segment ``a``-``b`` (2,)."""
    d = b - a
    length2 = float(d @ d)
    u = np.zeros(len(points)) if length2 == 0 else np.clip((points - a) @ d / length2, 0.0, 1.0)
    return np.linalg.norm(points - (a + u[:, None] * d), axis=1)


def horizontal_path(a, b, obstacles, margin):
    """Shortest ``(M, 2)`` polyline from ``a`` to ``b`` (xy) keeping ``margin`` m clear of every
    cylinder ``[x, y, r]``; TransitError if ``a`` or ``b`` is inside a margin or no path exists."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(obstacles) == 0:
        return np.array([a, b])
    centres, radii = obstacles[:, :2], obstacles[:, 2] + margin
    for name, point in (("start", a), ("goal", b)):
        inside = np.flatnonzero(np.linalg.norm(centres - point, axis=1) < radii)
        if inside.size:
            raise TransitError(f"the transit {name} {np.round(point, 3).tolist()} is within {margin:.2f} m of "
                               f"obstacle {int(inside[0])}")
    angles = 2 * np.pi * np.arange(POLYGON_SIDES) / POLYGON_SIDES
    # Circumscribed polygons (slightly larger) so that their edges clear the inflated circles.
    scale = radii / np.cos(np.pi / POLYGON_SIDES) * 1.001
    corners = (centres[:, None, :] + scale[:, None, None] * np.c_[np.cos(angles), np.sin(angles)][None]).reshape(-1, 2)
    free = np.all(np.linalg.norm(corners[:, None, :] - centres[None], axis=2) >= radii * 0.999, axis=1)
    nodes = np.vstack([a, b, corners[free]])
    n = len(nodes)
    weights = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            clear = np.all(segment_distances(centres, nodes[i], nodes[j]) >= radii * 0.999)
            if clear:
                weights[i, j] = weights[j, i] = max(np.linalg.norm(nodes[i] - nodes[j]), 1e-9)
    distances, predecessors = dijkstra(weights, indices=0, return_predecessors=True)
    if not np.isfinite(distances[1]):
        raise TransitError(f"no path from {np.round(a, 3).tolist()} to {np.round(b, 3).tolist()} around the obstacles")
    path, k = [1], 1
    while k != 0:
        k = predecessors[k]
        path.append(k)
    return nodes[path[::-1]]


def _cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def segment_distance(a, b, c, d):
    """Distance between the segments a-b and c-d (xy): 0 if they cross, else the smallest
    distance of an end point to the other segment."""
    d1, d2, d3, d4 = _cross(c, d, a), _cross(c, d, b), _cross(a, b, c), _cross(a, b, d)
    if d1 * d2 < 0 and d3 * d4 < 0:  # each segment's ends lie on both sides of the other
        return 0.0
    return float(min(segment_distances(np.array([a, b]), c, d).min(), segment_distances(np.array([c, d]), a, b).min()))


def polyline_distance(p, q):
    """Smallest distance between two ``(M, 2)`` polylines (a single point is a polyline)."""
    p = p if len(p) > 1 else np.vstack([p, p])
    q = q if len(q) > 1 else np.vstack([q, q])
    return min(segment_distance(p[i], p[i + 1], q[j], q[j + 1]) for i in range(len(p) - 1) for j in range(len(q) - 1))


def assign_layers(paths, start_z, goal_z, separation):
    """Layer index of each vehicle: vehicles whose horizontal paths come within ``separation``
    differ; within one column (start or goal xy closer than ``separation``) layers follow the
    start heights and the goal heights. Greedy, in order of goal height."""
    n = len(paths)
    order = np.lexsort((np.arange(n), start_z, goal_z))
    layers = np.full(n, -1)
    for i in order:
        below, taken = -1, set()
        for j in np.flatnonzero(layers >= 0):
            if polyline_distance(paths[i], paths[j]) < separation:
                taken.add(int(layers[j]))
                same_goal = np.linalg.norm(paths[i][-1] - paths[j][-1]) < separation
                same_start = np.linalg.norm(paths[i][0] - paths[j][0]) < separation
                lower = (same_goal and goal_z[j] <= goal_z[i]) or (same_start and start_z[j] < start_z[i])
                if lower:
                    below = max(below, int(layers[j]))
        layer = below + 1
        while layer in taken:
            layer += 1
        layers[i] = layer
    return layers


def rest_to_rest_duration(length, max_speed, max_acceleration, minimum=0.5):
    """Duration (s) of a smoothstep move of ``length`` m within the speed and acceleration limits."""
    if length <= 0:
        return 0.0
    return max(length * SMOOTHSTEP_PEAK_VELOCITY / max_speed,
               np.sqrt(length * SMOOTHSTEP_PEAK_ACCELERATION / max_acceleration), minimum)


@dataclasses.dataclass
class TransitPlan:
    """Per vehicle a polyline with per-segment durations, in three phases (module docstring).

    ``waypoints[i]``: ``(M_i, 3)``; ``segment_times[i]``: ``(M_i - 1,)`` start times of the
    segments; ``segment_durations[i]``; ``phase_ends``: the ends of phases 1 and 2 (s);
    ``duration``: the whole transit (s); ``layers`` (N,) world heights of the transit layers.
    """

    waypoints: list
    segment_times: list
    segment_durations: list
    phase_ends: tuple
    duration: float
    layers: np.ndarray

    def sample(self, t):
        """``(positions, velocities, accelerations)`` ``(N, 3)`` at transit time ``t`` (s)."""
        n = len(self.waypoints)
        p, v, a = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        for i, (points, starts, durations) in enumerate(zip(self.waypoints, self.segment_times,
                                                            self.segment_durations)):
            k = int(np.searchsorted(starts, t, side="right")) - 1
            if k < 0:
                p[i] = points[0]
                continue
            if k >= len(durations) or t >= starts[k] + durations[k]:
                p[i] = points[min(k + 1, len(points) - 1)]
                continue
            T = durations[k]
            u = (t - starts[k]) / T
            delta = points[k + 1] - points[k]
            P = np.polynomial.polynomial
            p[i] = points[k] + delta * P.polyval(u, SMOOTHSTEP)
            v[i] = delta * P.polyval(u, _VELOCITY) / T
            a[i] = delta * P.polyval(u, _ACCELERATION) / T ** 2
        return p, v, a

    def check(self, obstacles, separation, clearance, step=0.02):
        """Sample the plan every ``step`` s; TransitError naming the vehicles if two come closer
        than ``separation`` or one closer than ``clearance`` to an obstacle's surface. Returns
        ``(min separation, min obstacle clearance)``."""
        worst_pair, worst_obstacle = np.inf, np.inf
        n = len(self.waypoints)
        for t in np.append(np.arange(0.0, self.duration, step), self.duration):
            p, _, _ = self.sample(t)
            if n > 1:
                d = pdist(p)
                k = int(np.argmin(d))
                if d[k] < worst_pair:
                    worst_pair = float(d[k])
                if d[k] < separation:
                    i, j = _pair(k, n)
                    raise TransitError(f"vehicles {i} and {j} would come {d[k]:.3f} m apart at t = {t:.2f} s "
                                       f"(required {separation:.2f} m)")
            if len(obstacles):
                c = np.linalg.norm(p[:, None, :2] - obstacles[None, :, :2], axis=2) - obstacles[None, :, 2]
                i, k = np.unravel_index(int(np.argmin(c)), c.shape)
                worst_obstacle = min(worst_obstacle, float(c[i, k]))
                if c[i, k] < clearance:
                    raise TransitError(f"vehicle {i} would pass {c[i, k]:.3f} m from obstacle {k} at t = {t:.2f} s "
                                       f"(required {clearance:.2f} m)")
        return worst_pair, worst_obstacle

    def volume_problem(self, volume, clearance, step=0.05):
        """``(vehicle index, what check_inside says)`` of the first vehicle whose path, sampled
        every ``step`` s, comes within ``clearance`` of the flight volume's boundaries -- from its
        first sample that far inside, if it starts beyond a boundary -- or None."""
        times = np.append(np.arange(0.0, self.duration, step), self.duration)
        samples = np.array([self.sample(t)[0] for t in times])
        for k in range(samples.shape[1]):
            path = samples[:, k]
            start = 0
            if volume_problem(volume, path[0], -volume.margin):  # beyond a boundary itself, not only its margin
                start = next((n for n in range(len(path)) if not volume_problem(volume, path[n], clearance)), -1)
            problem = volume_problem(volume, path[start:], clearance)
            if problem:
                return k, problem
        return None


def _pair(k, n):
    """The pair ``(i, j)`` of entry ``k`` of a condensed distance matrix of n points."""
    i = 0
    while k >= n - 1 - i:
        k -= n - 1 - i
        i += 1
    return i, i + 1 + k


def plan_transit(starts, goals, obstacles, *, separation, clearance, layer_base, layer_spacing,
                 max_speed=2.0, max_climb=1.0, max_acceleration=2.0):
    """Plan a checked transit of N vehicles from ``starts`` to ``goals`` ``(N, 3)`` (module
    docstring). ``separation``: required distance between vehicles (m); ``clearance``: required
    distance from a vehicle's centre to an obstacle's surface (m); layers at ``layer_base + k
    layer_spacing`` (world z). Raises TransitError."""
    starts, goals = np.asarray(starts, dtype=float), np.asarray(goals, dtype=float)
    obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    n = len(starts)
    if layer_spacing < separation:
        raise TransitError(f"layer spacing {layer_spacing:.2f} m is less than the separation {separation:.2f} m")
    paths = []
    for i in range(n):
        try:
            paths.append(horizontal_path(starts[i, :2], goals[i, :2], obstacles, clearance))
        except TransitError as error:
            raise TransitError(f"vehicle {i}: {error}") from None
    layers = layer_base + layer_spacing * assign_layers(paths, starts[:, 2], goals[:, 2], separation)
    climb = max(rest_to_rest_duration(abs(layers[i] - starts[i, 2]), max_climb, max_acceleration) for i in range(n))
    descend = max(rest_to_rest_duration(abs(layers[i] - goals[i, 2]), max_climb, max_acceleration) for i in range(n))
    waypoints, times, durations = [], [], []
    horizontal_end = climb
    for i in range(n):
        flat = [np.r_[xy, layers[i]] for xy in paths[i]]
        points = [starts[i], *flat, goals[i]]
        horizontal = [rest_to_rest_duration(np.linalg.norm(flat[k + 1] - flat[k]), max_speed, max_acceleration)
                      for k in range(len(flat) - 1)]
        waypoints.append(np.array(points))
        durations.append([climb, *horizontal])
        times.append([0.0, *(climb + np.cumsum([0.0, *horizontal[:-1]]))][:1 + len(horizontal)])
        horizontal_end = max(horizontal_end, climb + sum(horizontal))
    for i in range(n):  # the last, shared vertical phase
        times[i].append(horizontal_end)
        durations[i].append(descend)
    plan = TransitPlan(waypoints, [np.array(t) for t in times], [np.array(d) for d in durations],
                       (climb, horizontal_end), horizontal_end + descend, layers)
    plan.check(obstacles, separation, clearance)
    return plan
