"""The (quad, shape) entries a braking tick of the safety layer must certify, compiled: those
whose signed distance at the previous or the next position is below the quad's braking reach
(``safety.certificates.near_obstacle_entries``, whose numpy twin tests every entry;
tests/safety/test_kernels.py compares them). Only the quads inside each shape's x-slab are
tested: outside it the shape's lower bound already rules the entry out.
"""

import numpy as np
from numba import types

from drake_vrb.geometry.kernels import distance_lower_bound, signed_distance
from drake_vrb.geometry.shapes import BOUND, HALF_SPACE, INFLATION, KIND, ORIGIN, PRISM, REACH, VERTICAL_CYLINDER
from drake_vrb.math.compiled import IN1, IN2, INDEX2, OUT_INDEX2, kernel


@kernel()
def _within(rows, vertices, triangles, planes, k, px, py, pz, reach):
    """Whether p's signed distance to shape k is below ``reach`` (the cheap bound first)."""
    if distance_lower_bound(rows, k, px, py, pz) >= reach:
        return False
    return signed_distance(rows, vertices, triangles, planes, k, px, py, pz)[0] - rows[k, REACH] < reach


@kernel()
def _mark_near(p, reach, reach_3d, rows, vertices, triangles, planes, near):
    """Sets ``near[i, k]`` where quad i at ``p`` (N, 3) is within its reach of shape k
    (:func:`_within`), testing only the quads whose x lies in the slab of shape k's bounding
    sphere widened by the largest reach: for any other quad ``distance_lower_bound`` (at least
    |x - x_k| less the bound) is above its reach, so :func:`_within` is False. Half-spaces have
    no slab, nor has any shape when a reach is infinite: every quad is tested."""
    n = p.shape[0]
    largest = largest_3d = 0.0
    for i in range(n):     # (a NaN reach compares False: that quad is near nothing either way)
        if reach[i] > largest:
            largest = reach[i]
        if reach_3d[i] > largest_3d:
            largest_3d = reach_3d[i]
    order = np.argsort(p[:, 0], kind="mergesort")
    xs = p[order, 0]
    for k in range(rows.shape[0]):
        vertical = rows[k, KIND] == VERTICAL_CYLINDER or rows[k, KIND] == PRISM
        lo, hi = 0, n
        if rows[k, KIND] != HALF_SPACE:
            width = rows[k, BOUND] + rows[k, INFLATION] + rows[k, REACH] + (largest if vertical else largest_3d)
            # (the slab's ends and the bound's subtractions round by a few eps of |x_k| + width)
            width += 1e-9 * (abs(rows[k, ORIGIN]) + width)
            lo = np.searchsorted(xs, rows[k, ORIGIN] - width, side="left")
            hi = np.searchsorted(xs, rows[k, ORIGIN] + width, side="right")
        for m in range(lo, hi):
            i = order[m]
            if _within(rows, vertices, triangles, planes, k, p[i, 0], p[i, 1], p[i, 2],
                       reach[i] if vertical else reach_3d[i]):
                near[i, k] = 1


@kernel(types.int64(IN2, IN1, IN1, IN2, IN1, IN1, IN2, IN2, INDEX2, IN2, OUT_INDEX2))
def _near_entries(p_prev, reach_prev, reach_prev_3d, p_next, reach_next, reach_next_3d, rows, vertices, triangles,
                  planes, out):
    """(quad, shape) entries whose signed distance at ``p_prev`` or ``p_next`` (N, 3) is below
    that quad's reach (horizontal for vertically infinite shapes, else the 3-D one); fills
    ``out`` while it has room, returns the count. The quads are pruned by slabs in x
    (:func:`_mark_near`)."""
    n, shapes = p_prev.shape[0], rows.shape[0]
    near = np.zeros((n, shapes), np.uint8)
    _mark_near(p_prev, reach_prev, reach_prev_3d, rows, vertices, triangles, planes, near)
    _mark_near(p_next, reach_next, reach_next_3d, rows, vertices, triangles, planes, near)
    count = 0
    for i in range(n):
        for k in range(shapes):
            if near[i, k]:
                if count < out.shape[0]:
                    out[count, 0], out[count, 1] = i, k
                count += 1
    return count


def near_entries(p_prev, reach_prev, p_next, reach_next, shapes):
    """``(rows, cols)`` of the (quad, shape) entries near at either position (see
    ``_near_entries``; ``reach_*`` ``(2, N)``: horizontal and 3-D), ordered by quad then shape."""
    args = [np.ascontiguousarray(a, float) for a in (p_prev, reach_prev[0], reach_prev[1], p_next, reach_next[0],
                                                     reach_next[1])]
    tables = (shapes.rows, shapes.vertices, shapes.triangles, shapes.planes)
    out = np.empty((4 * args[0].shape[0], 2), np.int64)
    count = _near_entries(*args, *tables, out)
    if count > out.shape[0]:
        out = np.empty((count, 2), np.int64)
        _near_entries(*args, *tables, out)
    return out[:count, 0].astype(np.intp), out[:count, 1].astype(np.intp)
