"""Clearance figures against a World's shapes: the obstacles, the flight volume's boundaries
(ground contacts, fence and ceiling breaches) and the moving obstacles placed sample by sample
(``clearance.clearance_metrics`` and ``ClearanceMonitor`` use them)."""

import numpy as np

from drake_vrb.geometry.movers import PARKED, STATUS_SIZE, place_moving_rows
from drake_vrb.geometry.queries import distance_matrix
from drake_vrb.geometry.world import CEILING, FENCE, GROUND, OBSTACLE_GROUPS


def shape_figures(positions, table, groups, quad_radius):
    """Per sample, against the shapes of a ShapeTable (``groups`` ``(K,)``: OBSTACLE, GROUND,
    CEILING, FENCE): ``(obstacle clearance (T,) m body to surface, obstacle collisions
    (quad, shape) entries, volume clearance (T,) m body to the nearest boundary, ground contacts,
    fence or ceiling breaches (quad centre beyond))``, from ``positions`` ``(T, N, 3)``."""
    positions = np.asarray(positions, float)
    T, N = positions.shape[:2]
    obstacle, ground = np.isin(groups, OBSTACLE_GROUPS), groups == GROUND
    boundary = np.isin(groups, (GROUND, CEILING, FENCE))
    crossing = (groups == CEILING) | (groups == FENCE)
    figures = [np.full(T, np.inf), 0, np.full(T, np.inf), 0, 0]
    chunk = max(1, 4_000_000 // max(1, N * len(groups)))
    for start in range(0, T, chunk):
        block = positions[start:start + chunk]
        d = distance_matrix(table, block.reshape(-1, 3)).reshape(len(block), N, len(groups))
        body = d - quad_radius
        if obstacle.any():
            figures[0][start:start + chunk] = body[..., obstacle].min(axis=(1, 2))
            figures[1] += int(np.count_nonzero(body[..., obstacle] < 0))
        if boundary.any():
            figures[2][start:start + chunk] = body[..., boundary].min(axis=(1, 2))
        figures[3] += int(np.count_nonzero(body[..., ground] < 0))
        figures[4] += int(np.count_nonzero(d[..., crossing] < 0))
    return tuple(figures)


def moving_figures(positions, table, groups, first, moving, motion, quad_radius):
    """Per sample, against the moving rows (``first`` onwards, their MovingRows ``moving``)
    placed at ``motion`` ``(T, M, 12)``: ``(clearance (T,) m body to surface, collisions)``."""
    T = positions.shape[0]
    clearance, collisions = np.full(T, np.inf), 0
    rows = np.flatnonzero(np.isin(groups[first:first + len(moving)], OBSTACLE_GROUPS)) + first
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
