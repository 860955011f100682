"""Batch queries of a :class:`~drake_vrb.geometry.shapes.ShapeTable`: signed distances and
gradients, support functions, and the (point, shape) entries within reach (compiled:
:mod:`drake_vrb.geometry.kernels`)."""

import numpy as np

from drake_vrb.geometry.kernels import closest_kernel, distances_kernel, near_kernel, reach_kernel, support_kernel


def signed_distances(table, points, shapes):
    """``(d (M,), gradient (M, 3))``: signed distances (m, inflation included) of ``points``
    ``(M, 3)`` (world) to the table's shapes ``shapes`` ``(M,)`` and the unit gradients."""
    points = np.ascontiguousarray(points, float).reshape(-1, 3)
    shapes = np.ascontiguousarray(np.broadcast_to(shapes, points.shape[:1]), np.int64)
    d, gradient = np.empty(len(points)), np.empty((len(points), 3))
    if len(points):
        distances_kernel(table.rows, table.vertices, table.triangles, table.planes, points, shapes, d, gradient)
    return d, gradient


def distance_matrix(table, points):
    """``(N, K)`` signed distances of ``points`` ``(N, 3)`` to every shape of the table."""
    points = np.asarray(points, float).reshape(-1, 3)
    K = len(table)
    d, _ = signed_distances(table, np.repeat(points, K, axis=0), np.tile(np.arange(K), len(points)))
    return d.reshape(len(points), K)


def closest(table, points, shapes, threshold):
    """``(smallest signed distance (m; inf without pairs), pairs below threshold)`` over every
    point of ``points`` ``(N, 3)`` and shape of ``shapes`` (indices into the table), pruned by
    bounding radii: the figures of the full distance matrix at a fraction of its cost."""
    points = np.ascontiguousarray(points, float).reshape(-1, 3)
    shapes = np.ascontiguousarray(shapes, np.int64)
    out = np.array([np.inf, 0.0])
    if len(points) and len(shapes):
        closest_kernel(table.rows, table.vertices, table.triangles, table.planes, points, shapes, float(threshold), out)
    return float(out[0]), int(out[1])


def support(table, shapes, directions):
    """``(M,)`` ``h(u) - u . p_WO`` (m, inflation included; inf where unbounded) of ``shapes``
    ``(M,)`` along the unit ``directions`` ``(M, 3)`` (world)."""
    directions = np.ascontiguousarray(directions, float).reshape(-1, 3)
    out = np.empty(len(directions))
    if len(directions):
        support_kernel(table.rows, table.vertices, np.ascontiguousarray(shapes, np.int64), directions, out)
    return out


def motion_reaches(table, shapes, directions):
    """``(M,)`` m: how far each moving shape ``shapes`` ``(M,)`` can reach along the unit
    ``directions`` ``(M, 3)`` over its horizon (0 for a still one)."""
    directions = np.ascontiguousarray(directions, float).reshape(-1, 3)
    out = np.empty(len(directions))
    if len(directions):
        reach_kernel(table.rows, np.ascontiguousarray(shapes, np.int64), directions, out)
    return out


def near_entries(table, points, reach, shorter=None):
    """``(points (M,), shapes (M,), d (M,), gradient (M, 3))``: every (point, shape) entry whose
    signed distance is below ``reach`` ``(N,)`` (m) less the shape's ``shorter`` ``(K,)`` (m,
    default 0), ordered by point then shape."""
    points = np.ascontiguousarray(points, float).reshape(-1, 3)
    reach = np.ascontiguousarray(np.broadcast_to(reach, points.shape[:1]), float)
    shorter = np.zeros(len(table)) if shorter is None else np.ascontiguousarray(shorter, float)
    size = max(16, 2 * len(points))
    while True:
        entries, d, gradient = np.empty((size, 2), np.int64), np.empty(size), np.empty((size, 3))
        count = 0 if len(table) == 0 else near_kernel(table.rows, table.vertices, table.triangles, table.planes,
                                                       points, reach, shorter, entries, d, gradient)
        if count <= size:
            return (entries[:count, 0].astype(np.intp), entries[:count, 1].astype(np.intp), d[:count],
                    gradient[:count])
        size = count
