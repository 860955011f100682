"""Clearance figures against a World's shapes: the obstacles, the flight volume's boundaries
(ground contacts, fence and ceiling breaches) and the moving obstacles placed sample by sample
(``clearance.clearance_metrics`` and ``ClearanceMonitor`` use them)."""

import numpy as np

from drake_vrb.geometry.movers import PARKED, STATUS_SIZE, place_moving_rows
from drake_vrb.geometry.queries import closest, distance_matrix
from drake_vrb.geometry.world import CEILING, FENCE, GROUND, OBSTACLE_GROUPS


def _member(groups, values):
    """``np.isin(groups, values)`` for a few values, without its set-up (tens of us a call)."""
    return (np.asarray(groups)[:, None] == np.asarray(values)[None]).any(axis=1)


def shape_figures(positions, table, groups, quad_radius):
    """Per sample, against the shapes of a ShapeTable (``groups`` ``(K,)``: OBSTACLE, GROUND,
    CEILING, FENCE): ``(obstacle clearance (T,) m body to surface, obstacle collisions
    (quad, shape) entries, volume clearance (T,) m body to the nearest boundary, ground contacts,
    fence or ceiling breaches (quad centre beyond))``, from ``positions`` ``(T, N, 3)``. Exact,
    with the pairs that cannot matter pruned by bounding radii (``geometry.queries.closest``)."""
    positions = np.asarray(positions, float)
    T = positions.shape[0]
    obstacle = np.flatnonzero(_member(groups, OBSTACLE_GROUPS))
    boundary = np.flatnonzero(_member(groups, (GROUND, CEILING, FENCE)))
    ground = np.flatnonzero(groups == GROUND)
    crossing = np.flatnonzero((groups == CEILING) | (groups == FENCE))
    figures = [np.full(T, np.inf), 0, np.full(T, np.inf), 0, 0]
    for k in range(T):
        points = positions[k]
        if obstacle.size:
            d, collisions = closest(table, points, obstacle, quad_radius)
            figures[0][k], figures[1] = d - quad_radius, figures[1] + collisions
        if boundary.size:
            figures[2][k] = closest(table, points, boundary, -np.inf)[0] - quad_radius
        if ground.size:
            figures[3] += closest(table, points, ground, quad_radius)[1]
        if crossing.size:
            figures[4] += closest(table, points, crossing, 0.0)[1]
    return tuple(figures)


def moving_figures(positions, table, groups, first, moving, motion, quad_radius):
    """Per sample, against the moving rows (``first`` onwards, their MovingRows ``moving``)
    placed at ``motion`` ``(T, M, 12)``: ``(clearance (T,) m body to surface, collisions)``."""
    T = positions.shape[0]
    clearance, collisions = np.full(T, np.inf), 0
    rows = np.flatnonzero(_member(groups[first:first + len(moving)], OBSTACLE_GROUPS)) + first
    if not rows.size:
        return clearance, collisions
    seen = np.zeros((len(moving), STATUS_SIZE))
    for k in range(T):
        seen[:, 0] = motion[k, :, 0] < PARKED / 2      # (a mover not seen yet is parked)
        placed = table.with_rows(place_moving_rows(table.rows.copy(), first, moving, motion[k], seen, 0.0, 0.0,
                                                   swept=False))
        body = distance_matrix(placed, positions[k])[:, rows] - quad_radius
        clearance[k], collisions = body.min(), collisions + int(np.count_nonzero(body < 0))
    return clearance, collisions
