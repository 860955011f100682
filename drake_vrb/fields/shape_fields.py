"""V2 (eq. 4) of any obstacle shape and of the flight volume's boundaries, world frame.

The paper's cylinder field pushes along the horizontal offset from the cylinder's axis; for a
shape of Drake's SceneGraph the push is along the gradient of its signed distance (the outward
normal at the nearest point, :mod:`drake_vrb.geometry`), with the same magnitude profile of the
distance to the surface (:class:`~drake_vrb.fields.fields.ShiftedGaussian`, exactly zero beyond
its cut-off) and, for a shape with a horizontal normal, the same parting swirl round the side
the quad is on (seen along its velocity, with the horizontal offset from the shape's origin).
On a vertical cylinder this is the paper's field. A moving shape pushes from the farthest it can
reach towards the quad within its horizon (:mod:`drake_vrb.geometry.movers`), so quads make
way before it arrives. The flight volume's boundaries (ground,
ceiling, fences) push with the obstacle gain over a short range of their own
(``VectorFieldParams.boundary_cutoff``) and without swirl: they only keep quads that the
formation or a neighbour press towards them off the boundary, and a formation that the VRB
keeps at that distance is not deformed at all.
"""

import numpy as np

from drake_vrb.fields.fields import ShiftedGaussian, parting_direction
from drake_vrb.geometry.queries import motion_reaches, near_entries, signed_distances
from drake_vrb.geometry.shapes import ACCELERATION, HORIZON, ORIGIN, VELOCITY


def out_of_the_way(table, shapes, points, normal):
    """``(M, 3)`` push directions: for a quad ahead of a moving shape (along where it goes within
    its horizon, ``v T + a T^2 / 2``), the part of its offset across that path (a quad under a
    falling one is pushed aside, not down before it); elsewhere the shape's ``normal``."""
    rows = table.rows[shapes]
    T = rows[:, HORIZON]
    path = rows[:, VELOCITY:VELOCITY + 3] * T[:, None] + 0.5 * rows[:, ACCELERATION:ACCELERATION + 3] * (T * T)[:, None]
    length = np.linalg.norm(path, axis=1)
    ahead = (T > 0) & (length > 1e-6)
    if not ahead.any():
        return normal
    along = path[ahead] / length[ahead, None]
    offset = points[ahead] - rows[ahead, ORIGIN:ORIGIN + 3]
    forward = np.einsum("md,md->m", offset, along)
    across = offset - forward[:, None] * along
    # (on the path's axis: a horizontal direction across it, or x when it is vertical)
    fallback = np.cross(along, np.array([0.0, 0.0, 1.0]))
    fallback[np.linalg.norm(fallback, axis=1) < 1e-6] = [1.0, 0.0, 0.0]
    width = np.linalg.norm(across, axis=1)
    across = np.where((width > 1e-6)[:, None], across, fallback)
    out = normal.copy()
    pick = np.flatnonzero(ahead)[forward > 0]
    out[pick] = (across / np.linalg.norm(across, axis=1, keepdims=True))[forward > 0]
    return out


def boundary_profile(params):
    """The V2 magnitude of the flight volume's boundaries: the obstacle gain at the boundary,
    a Gaussian of width ``boundary_cutoff / 2`` that is exactly zero at ``boundary_cutoff``."""
    return ShiftedGaussian(params.obstacle_gain, 0.5 * params.boundary_cutoff, 0.0, params.boundary_cutoff)


def v2_shapes(p_world, table, is_boundary, params, obstacle_profile, boundary, velocity_world=None,
              p_reference=None):
    """V2 of every shape of a ShapeTable, world frame.

    Args:
        p_world: ``(N, 3)`` the field-flow positions (world, m).
        table: the ShapeTable; ``is_boundary`` ``(K,)`` marks the flight volume's rows.
        params: VectorFieldParams; ``obstacle_profile``, ``boundary``: the magnitude profiles
            of obstacles and of boundaries.
        velocity_world: ``(N, 3)`` slot velocities (world, m/s), which pick the side to pass on
            (or a function giving them, called only if some quad is near a shape).
        p_reference: ``(N, 3)`` or None: the smoothed references; an entry's magnitude is then
            taken at the nearer of the two distances (its direction stays the flow's).
    Returns:
        ``(rows, field (len(rows), 3))``: the quads with a nonzero field and that field
        (m/s), or None where it is zero for every quad.
    """
    longest = max(obstacle_profile.zero_beyond, boundary.zero_beyond)
    reach = np.full(len(p_world), longest)
    if p_reference is not None:     # the flow is within reach + lag of whatever the reference is near
        lag = p_reference - p_world
        reach += np.sqrt(np.einsum("nd,nd->n", lag, lag))
    # each shape within its own profile's reach (beyond it the magnitude is exactly 0)
    shorter = longest - np.where(is_boundary, boundary.zero_beyond, obstacle_profile.zero_beyond)
    quads, shapes, distance, normal = near_entries(table, p_world, reach, shorter)
    if p_reference is not None and quads.size:
        distance = np.minimum(distance, signed_distances(table, p_reference[quads], shapes)[0])
    if quads.size and (table.rows[shapes, HORIZON] > 0).any():
        # a moving shape pushes from where it can be within its horizon, along the push, and a
        # quad in its way out of its path, not ahead of it
        distance = distance - motion_reaches(table, shapes, normal)
        normal = out_of_the_way(table, shapes, p_world[quads], normal)
    if quads.size == 0:
        return None
    if callable(velocity_world):
        velocity_world = velocity_world()
    boundary_entry = is_boundary[shapes]
    magnitude = np.where(boundary_entry, boundary(distance), obstacle_profile(distance))
    active = magnitude > 0
    if not active.any():
        return None
    quads, shapes, magnitude, normal = quads[active], shapes[active], magnitude[active], normal[active]
    boundary_entry = boundary_entry[active]
    push = magnitude[:, None] * normal
    if params.obstacle_swirl:
        swirl = ~boundary_entry & (np.abs(normal[:, 2]) < 1.0 - 1e-9)
        if swirl.any():
            offset = (p_world[quads[swirl], :2] - table.rows[shapes[swirl], ORIGIN:ORIGIN + 2])[:, None]
            velocity = None if velocity_world is None else velocity_world[quads[swirl]]
            turn = parting_direction(offset, velocity, params)[:, 0]
            tangential = params.obstacle_swirl * turn * magnitude[swirl]
            push[swirl, 0] -= tangential * normal[swirl, 1]
            push[swirl, 1] += tangential * normal[swirl, 0]
    rows, inverse = np.unique(quads, return_inverse=True)
    field = np.zeros((rows.size, 3))
    np.add.at(field, inverse, push)
    return rows, field
