"""Compiled signed distances and support functions of the shape table (:mod:`.shapes`).

Closed forms per kind, one point at a time: the box, sphere, capsule, cylinder and half-space
as Drake computes them; the ellipsoid by Eberly's robust bisection ("Distance from a Point to
an Ellipse, an Ellipsoid, or a Hyperellipsoid", 2013; exact to round-off, where Drake's
iterative solution is good to about 3e-5 m); a convex hull from its planes inside and its
triangles outside (Ericson, "Real-Time Collision Detection", 5.1.5); a prism from its polygon's
edges. tests/geometry/test_kernels.py checks every kind against SceneGraph's
``ComputeSignedDistanceToPoint`` and against finite differences. The gradient is the unit
outward direction at the nearest point (inside: towards the nearest exit), as Drake's
``grad_W``. Every function takes the table's arrays (rows, vertices, triangles, planes) and a
shape index ``k``; ``DRAKE_VRB_KERNELS=numpy`` runs the same code as Python.
"""

import math

import numpy as np
from numba import types

from drake_vrb.geometry.shapes import (
    ACCELERATION,
    BOUND,
    BOX,
    CAP,
    CAPSULE,
    CYLINDER,
    ELLIPSOID,
    HALF_SPACE,
    HORIZON,
    INFLATION,
    KIND,
    ORIGIN,
    PLANAR,
    PLANE_COUNT,
    PLANE_FIRST,
    PRISM,
    REACH,
    ROTATION,
    SIZE,
    SPHERE,
    SPREAD,
    TRIANGLE_COUNT,
    TRIANGLE_FIRST,
    VELOCITY,
    VERTEX_COUNT,
    VERTEX_FIRST,
    VERTICAL_CYLINDER,
)
from drake_vrb.math.compiled import IN1, IN2, INDEX1, INDEX2, OUT1, OUT2, OUT_INDEX2, kernel

HORIZONTAL_TOLERANCE = 1e-12  # |u_z| beyond which a vertically infinite shape's support is infinite
NORMAL_TOLERANCE = 1e-9       # 1 - u . n below which a half-space's support is finite


@kernel()
def _local(rows, k, px, py, pz):
    """q = R_WO^T (p - p_WO) in the shape's frame."""
    dx, dy, dz = px - rows[k, ORIGIN], py - rows[k, ORIGIN + 1], pz - rows[k, ORIGIN + 2]
    r = ROTATION
    return (rows[k, r] * dx + rows[k, r + 3] * dy + rows[k, r + 6] * dz,
            rows[k, r + 1] * dx + rows[k, r + 4] * dy + rows[k, r + 7] * dz,
            rows[k, r + 2] * dx + rows[k, r + 5] * dy + rows[k, r + 8] * dz)


@kernel()
def _world(rows, k, qx, qy, qz):
    """R_WO q (a direction from the shape's frame to the world)."""
    r = ROTATION
    return (rows[k, r] * qx + rows[k, r + 1] * qy + rows[k, r + 2] * qz,
            rows[k, r + 3] * qx + rows[k, r + 4] * qy + rows[k, r + 5] * qz,
            rows[k, r + 6] * qx + rows[k, r + 7] * qy + rows[k, r + 8] * qz)


@kernel()
def _unit(x, y, z, fx, fy, fz):
    n = math.sqrt(x * x + y * y + z * z)
    if n > 1e-300:
        return x / n, y / n, z / n
    return fx, fy, fz


@kernel()
def _ellipse_root(r0, z0, z1, g):
    n0 = r0 * z0
    s0, s1 = z1 - 1.0, 0.0 if g < 0 else math.hypot(n0, z1) - 1.0
    s = 0.0
    for _ in range(200):
        s = 0.5 * (s0 + s1)
        if s == s0 or s == s1:
            break
        value = (n0 / (s + r0)) ** 2 + (z1 / (s + 1.0)) ** 2 - 1.0
        if value > 0:
            s0 = s
        elif value < 0:
            s1 = s
        else:
            break
    return s


@kernel()
def _ellipse_nearest(e0, e1, y0, y1):
    """Nearest point (x0, x1) of the ellipse with semi-axes e0 >= e1 > 0 to (y0, y1) >= 0."""
    if y1 > 0:
        if y0 > 0:
            z0, z1 = y0 / e0, y1 / e1
            g = z0 * z0 + z1 * z1 - 1.0
            if g == 0:
                return y0, y1
            r0 = (e0 / e1) ** 2
            s = _ellipse_root(r0, z0, z1, g)
            return r0 * y0 / (s + r0), y1 / (s + 1.0)
        return 0.0, e1
    numer0, denom0 = e0 * y0, e0 * e0 - e1 * e1
    if numer0 < denom0:
        xde0 = numer0 / denom0
        return e0 * xde0, e1 * math.sqrt(max(1.0 - xde0 * xde0, 0.0))
    return e0, 0.0


@kernel()
def _ellipsoid_nearest(e0, e1, e2, y0, y1, y2):
    """Nearest point of the ellipsoid with semi-axes e0 >= e1 >= e2 > 0 to y >= 0 (Eberly)."""
    if y2 > 0:
        if y1 > 0:
            if y0 > 0:
                z0, z1, z2 = y0 / e0, y1 / e1, y2 / e2
                g = z0 * z0 + z1 * z1 + z2 * z2 - 1.0
                if g == 0:
                    return y0, y1, y2
                r0, r1 = (e0 / e2) ** 2, (e1 / e2) ** 2
                n0, n1 = r0 * z0, r1 * z1
                s0, s1 = z2 - 1.0, 0.0 if g < 0 else math.sqrt(n0 * n0 + n1 * n1 + z2 * z2) - 1.0
                s = 0.0
                for _ in range(200):
                    s = 0.5 * (s0 + s1)
                    if s == s0 or s == s1:
                        break
                    value = (n0 / (s + r0)) ** 2 + (n1 / (s + r1)) ** 2 + (z2 / (s + 1.0)) ** 2 - 1.0
                    if value > 0:
                        s0 = s
                    elif value < 0:
                        s1 = s
                    else:
                        break
                return r0 * y0 / (s + r0), r1 * y1 / (s + r1), y2 / (s + 1.0)
            x1, x2 = _ellipse_nearest(e1, e2, y1, y2)
            return 0.0, x1, x2
        if y0 > 0:
            x0, x2 = _ellipse_nearest(e0, e2, y0, y2)
            return x0, 0.0, x2
        return 0.0, 0.0, e2
    denom0, denom1 = e0 * e0 - e2 * e2, e1 * e1 - e2 * e2
    numer0, numer1 = e0 * y0, e1 * y1
    if numer0 < denom0 and numer1 < denom1:
        xde0, xde1 = numer0 / denom0, numer1 / denom1
        discr = 1.0 - xde0 * xde0 - xde1 * xde1
        if discr > 0:
            return e0 * xde0, e1 * xde1, e2 * math.sqrt(discr)
    x0, x1 = _ellipse_nearest(e0, e1, y0, y1)
    return x0, x1, 0.0


@kernel()
def _ellipsoid_distance(a, b, c, qx, qy, qz):
    """(signed distance, outward unit normal at the nearest point) in the ellipsoid's frame."""
    e = np.array([a, b, c])
    q = np.array([qx, qy, qz])
    order = np.argsort(-e)
    x0, x1, x2 = _ellipsoid_nearest(e[order[0]], e[order[1]], e[order[2]], abs(q[order[0]]), abs(q[order[1]]),
                                    abs(q[order[2]]))
    nearest = np.empty(3)
    nearest[order[0]], nearest[order[1]], nearest[order[2]] = x0, x1, x2
    distance = 0.0
    for d in range(3):
        nearest[d] = math.copysign(nearest[d], q[d])
        distance += (q[d] - nearest[d]) ** 2
    distance = math.sqrt(distance)
    inside = (qx / a) ** 2 + (qy / b) ** 2 + (qz / c) ** 2 < 1.0
    nx, ny, nz = _unit(nearest[0] / (a * a), nearest[1] / (b * b), nearest[2] / (c * c), 0.0, 0.0, 1.0)
    return -distance if inside else distance, nx, ny, nz


@kernel()
def _triangle_nearest(px, py, pz, a, b, c):
    """Nearest point of the triangle (a, b, c) (each (3,)) to p (Ericson 5.1.5)."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = px - a[0], py - a[1], pz - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0 and d2 <= 0:
        return a[0], a[1], a[2]
    bpx, bpy, bpz = px - b[0], py - b[1], pz - b[2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0 and d4 <= d3:
        return b[0], b[1], b[2]
    vc = d1 * d4 - d3 * d2
    if vc <= 0 and d1 >= 0 and d3 <= 0:
        v = d1 / (d1 - d3)
        return a[0] + v * abx, a[1] + v * aby, a[2] + v * abz
    cpx, cpy, cpz = px - c[0], py - c[1], pz - c[2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0 and d5 <= d6:
        return c[0], c[1], c[2]
    vb = d5 * d2 - d1 * d6
    if vb <= 0 and d2 >= 0 and d6 <= 0:
        w = d2 / (d2 - d6)
        return a[0] + w * acx, a[1] + w * acy, a[2] + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0 and (d4 - d3) >= 0 and (d5 - d6) >= 0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2])
    denom = 1.0 / (va + vb + vc)
    v, w = vb * denom, vc * denom
    return a[0] + abx * v + acx * w, a[1] + aby * v + acy * w, a[2] + abz * v + acz * w


@kernel()
def _hull_distance(rows, vertices, triangles, planes, k, qx, qy, qz, flat):
    """Signed distance and unit gradient of a convex hull (``flat``: a prism's polygon, z
    ignored) in its frame: inside, the nearest plane; outside, the nearest triangle (prism: the
    nearest edge)."""
    first, count = int(rows[k, PLANE_FIRST]), int(rows[k, PLANE_COUNT])
    best, bn = -np.inf, first
    for f in range(first, first + count):
        value = planes[f, 0] * qx + planes[f, 1] * qy + planes[f, 2] * qz - planes[f, 3]
        if value > best:
            best, bn = value, f
    if best <= 0:
        return best, planes[bn, 0], planes[bn, 1], planes[bn, 2]
    nearest, nx, ny, nz = np.inf, qx, qy, qz
    if flat:
        v0, nv = int(rows[k, VERTEX_FIRST]), int(rows[k, VERTEX_COUNT])
        for e in range(nv):
            ax, ay = vertices[v0 + e, 0], vertices[v0 + e, 1]
            bx, by = vertices[v0 + (e + 1) % nv, 0], vertices[v0 + (e + 1) % nv, 1]
            ex, ey = bx - ax, by - ay
            t = min(max(((qx - ax) * ex + (qy - ay) * ey) / (ex * ex + ey * ey), 0.0), 1.0)
            cx, cy = ax + t * ex, ay + t * ey
            d2 = (qx - cx) ** 2 + (qy - cy) ** 2
            if d2 < nearest:
                nearest, nx, ny, nz = d2, qx - cx, qy - cy, 0.0
    else:
        t0, nt = int(rows[k, TRIANGLE_FIRST]), int(rows[k, TRIANGLE_COUNT])
        for t in range(t0, t0 + nt):
            cx, cy, cz = _triangle_nearest(qx, qy, qz, vertices[triangles[t, 0]], vertices[triangles[t, 1]],
                                           vertices[triangles[t, 2]])
            d2 = (qx - cx) ** 2 + (qy - cy) ** 2 + (qz - cz) ** 2
            if d2 < nearest:
                nearest, nx, ny, nz = d2, qx - cx, qy - cy, qz - cz
    distance = math.sqrt(nearest)
    ux, uy, uz = _unit(nx, ny, nz, planes[bn, 0], planes[bn, 1], planes[bn, 2])
    return distance, ux, uy, uz


@kernel()
def signed_distance(rows, vertices, triangles, planes, k, px, py, pz):
    """``(d, gx, gy, gz)``: signed distance (m) from p (world) to shape k's surface, less its
    inflation, and the unit gradient (world)."""
    kind = int(rows[k, KIND])
    s0, s1, s2 = rows[k, SIZE], rows[k, SIZE + 1], rows[k, SIZE + 2]
    if kind == VERTICAL_CYLINDER:
        ox, oy = px - rows[k, ORIGIN], py - rows[k, ORIGIN + 1]
        distance = math.sqrt(ox * ox + oy * oy)
        gx, gy, gz = (ox / distance, oy / distance, 0.0) if distance > 1e-12 else (1.0, 0.0, 0.0)
        return distance - s0 - rows[k, INFLATION], gx, gy, gz
    if kind == SPHERE:
        ox, oy, oz = px - rows[k, ORIGIN], py - rows[k, ORIGIN + 1], pz - rows[k, ORIGIN + 2]
        distance = math.sqrt(ox * ox + oy * oy + oz * oz)
        gx, gy, gz = _unit(ox, oy, oz, 0.0, 0.0, 1.0)
        return distance - s0 - rows[k, INFLATION], gx, gy, gz
    qx, qy, qz = _local(rows, k, px, py, pz)
    if kind == BOX:
        hx, hy, hz = 0.5 * s0, 0.5 * s1, 0.5 * s2
        dx, dy, dz = abs(qx) - hx, abs(qy) - hy, abs(qz) - hz
        if dx > 0 or dy > 0 or dz > 0:
            ex, ey, ez = max(dx, 0.0), max(dy, 0.0), max(dz, 0.0)
            distance = math.sqrt(ex * ex + ey * ey + ez * ez)
            lx, ly, lz = math.copysign(ex, qx) / distance, math.copysign(ey, qy) / distance, \
                math.copysign(ez, qz) / distance
        else:
            distance = max(dx, max(dy, dz))
            lx = math.copysign(1.0, qx) if dx == distance else 0.0
            ly = math.copysign(1.0, qy) if dy == distance and lx == 0.0 else 0.0
            lz = math.copysign(1.0, qz) if lx == 0.0 and ly == 0.0 else 0.0
    elif kind == CAPSULE:
        t = min(max(qz, -0.5 * s1), 0.5 * s1)
        length = math.sqrt(qx * qx + qy * qy + (qz - t) ** 2)
        distance = length - s0
        lx, ly, lz = _unit(qx, qy, qz - t, 1.0, 0.0, 0.0)
    elif kind == CYLINDER:
        radial = math.sqrt(qx * qx + qy * qy)
        ux, uy = (qx / radial, qy / radial) if radial > 1e-12 else (1.0, 0.0)
        dr, dz = radial - s0, abs(qz) - 0.5 * s1
        if dr > 0 and dz > 0:
            distance = math.sqrt(dr * dr + dz * dz)
            lx, ly, lz = ux * dr / distance, uy * dr / distance, math.copysign(dz, qz) / distance
        elif dr > dz:
            distance, lx, ly, lz = dr, ux, uy, 0.0
        else:
            distance, lx, ly, lz = dz, 0.0, 0.0, math.copysign(1.0, qz)
    elif kind == ELLIPSOID:
        distance, lx, ly, lz = _ellipsoid_distance(s0, s1, s2, qx, qy, qz)
    elif kind == HALF_SPACE:
        distance, lx, ly, lz = qz, 0.0, 0.0, 1.0
    else:
        distance, lx, ly, lz = _hull_distance(rows, vertices, triangles, planes, k, qx, qy, qz, kind == PRISM)
    gx, gy, gz = _world(rows, k, lx, ly, lz)
    return distance - rows[k, INFLATION], gx, gy, gz


@kernel()
def motion_reach(rows, k, ux, uy, uz):
    """m: how far shape k's points can reach along the unit u over its horizon (0 for a still
    shape): ``min(max_{0 <= s <= T} u . (v s + a s^2 / 2) + spread |u'|, cap |u'|)`` with u'
    the horizontal part of u for a planar mover, else u."""
    horizon = rows[k, HORIZON]
    if horizon <= 0.0:
        return 0.0
    along_v = ux * rows[k, VELOCITY] + uy * rows[k, VELOCITY + 1] + uz * rows[k, VELOCITY + 2]
    along_a = ux * rows[k, ACCELERATION] + uy * rows[k, ACCELERATION + 1] + uz * rows[k, ACCELERATION + 2]
    best = max(0.0, along_v * horizon + 0.5 * along_a * horizon * horizon)   # the ends s = 0, T
    if along_a < 0.0:
        s = -along_v / along_a                                               # the vertex of the parabola
        if 0.0 < s < horizon:
            best = max(best, along_v * s + 0.5 * along_a * s * s)
    scale = math.sqrt(ux * ux + uy * uy) if rows[k, PLANAR] != 0.0 else 1.0
    return min(best + scale * rows[k, SPREAD], scale * rows[k, CAP])


@kernel()
def relative_support(rows, vertices, k, ux, uy, uz):
    """``h(u) - u . p_WO`` (m) of shape k, inflation and motion over its horizon included, for
    the unit direction u (world); inf where the shape is unbounded along u."""
    return _still_support(rows, vertices, k, ux, uy, uz) + motion_reach(rows, k, ux, uy, uz)


@kernel()
def _still_support(rows, vertices, k, ux, uy, uz):
    kind = int(rows[k, KIND])
    s0, s1, s2 = rows[k, SIZE], rows[k, SIZE + 1], rows[k, SIZE + 2]
    inflation = rows[k, INFLATION]
    if kind == VERTICAL_CYLINDER:
        return s0 + inflation if abs(uz) <= HORIZONTAL_TOLERANCE else np.inf
    if kind == SPHERE:
        return s0 + inflation
    r = ROTATION
    wx = rows[k, r] * ux + rows[k, r + 3] * uy + rows[k, r + 6] * uz
    wy = rows[k, r + 1] * ux + rows[k, r + 4] * uy + rows[k, r + 7] * uz
    wz = rows[k, r + 2] * ux + rows[k, r + 5] * uy + rows[k, r + 8] * uz
    if kind == BOX:
        return 0.5 * (s0 * abs(wx) + s1 * abs(wy) + s2 * abs(wz)) + inflation
    if kind == CAPSULE:
        return 0.5 * s1 * abs(wz) + s0 + inflation
    if kind == CYLINDER:
        return 0.5 * s1 * abs(wz) + s0 * math.sqrt(wx * wx + wy * wy) + inflation
    if kind == ELLIPSOID:
        return math.sqrt((s0 * wx) ** 2 + (s1 * wy) ** 2 + (s2 * wz) ** 2) + inflation
    if kind == HALF_SPACE:
        return inflation if wz >= 1.0 - NORMAL_TOLERANCE else np.inf
    if kind == PRISM and abs(uz) > HORIZONTAL_TOLERANCE:
        return np.inf
    first, count = int(rows[k, VERTEX_FIRST]), int(rows[k, VERTEX_COUNT])
    best = -np.inf
    for v in range(first, first + count):
        best = max(best, wx * vertices[v, 0] + wy * vertices[v, 1] + wz * vertices[v, 2])
    return best + inflation


@kernel()
def distance_lower_bound(rows, k, px, py, pz):
    """A cheap lower bound of :func:`signed_distance` less the shape's motion reach (from the
    bounding radius): below it no point of the shape can come over its horizon."""
    kind = int(rows[k, KIND])
    if kind == HALF_SPACE:
        return _local(rows, k, px, py, pz)[2] - rows[k, INFLATION] - rows[k, REACH]
    dx, dy = px - rows[k, ORIGIN], py - rows[k, ORIGIN + 1]
    dz = 0.0 if kind == VERTICAL_CYLINDER or kind == PRISM else pz - rows[k, ORIGIN + 2]
    return math.sqrt(dx * dx + dy * dy + dz * dz) - rows[k, BOUND] - rows[k, INFLATION] - rows[k, REACH]


@kernel(types.void(IN2, IN2, INDEX2, IN2, IN2, INDEX1, OUT1, OUT2))
def distances_kernel(rows, vertices, triangles, planes, points, shapes, distance, gradient):
    """Signed distances ``(M,)`` and gradients ``(M, 3)`` of points ``(M, 3)`` to shapes ``(M,)``."""
    for m in range(points.shape[0]):
        d, gx, gy, gz = signed_distance(rows, vertices, triangles, planes, shapes[m], points[m, 0], points[m, 1],
                                        points[m, 2])
        distance[m], gradient[m, 0], gradient[m, 1], gradient[m, 2] = d, gx, gy, gz


@kernel(types.void(IN2, IN2, INDEX2, IN2, IN2, INDEX1, types.float64, OUT1))
def closest_kernel(rows, vertices, triangles, planes, points, shapes, threshold, out):
    """``out = [smallest signed distance, count below threshold]`` over every pair of points
    ``(N, 3)`` and shapes ``(S,)``; a pair whose :func:`distance_lower_bound` can neither lower
    the smallest nor count is skipped (exact: the bound is below the distance)."""
    best, count = np.inf, 0
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        for m in range(shapes.shape[0]):
            k = shapes[m]
            if distance_lower_bound(rows, k, px, py, pz) >= max(best, threshold):
                continue
            d = signed_distance(rows, vertices, triangles, planes, k, px, py, pz)[0]
            best = min(best, d)
            count += d < threshold
    out[0], out[1] = best, count


@kernel(types.void(IN2, IN2, INDEX1, IN2, OUT1))
def support_kernel(rows, vertices, shapes, directions, out):
    """:func:`relative_support` of shapes ``(M,)`` along unit directions ``(M, 3)``."""
    for m in range(shapes.shape[0]):
        out[m] = relative_support(rows, vertices, shapes[m], directions[m, 0], directions[m, 1], directions[m, 2])


@kernel(types.void(IN2, INDEX1, IN2, OUT1))
def reach_kernel(rows, shapes, directions, out):
    """:func:`motion_reach` of shapes ``(M,)`` along unit directions ``(M, 3)``."""
    for m in range(shapes.shape[0]):
        out[m] = motion_reach(rows, shapes[m], directions[m, 0], directions[m, 1], directions[m, 2])


@kernel(types.int64(IN2, IN2, INDEX2, IN2, IN2, IN1, IN1, OUT_INDEX2, OUT1, OUT2))
def near_kernel(rows, vertices, triangles, planes, points, reach, shorter, entries, distance, gradient):
    """(point, shape) entries whose signed distance (less a moving shape's reach) is below the
    point's ``reach`` ``(N,)`` less the shape's ``shorter`` ``(K,)``, in point-then-shape
    order: fills ``entries`` ``(M, 2)``, ``distance``, ``gradient`` while they have room and
    returns the count."""
    count = 0
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        for k in range(rows.shape[0]):
            limit = reach[i] - shorter[k]
            if distance_lower_bound(rows, k, px, py, pz) >= limit:
                continue
            d, gx, gy, gz = signed_distance(rows, vertices, triangles, planes, k, px, py, pz)
            if d - rows[k, REACH] < limit:       # (a moving shape: what it can reach)
                if count < entries.shape[0]:
                    entries[count, 0], entries[count, 1] = i, k
                    distance[count] = d
                    gradient[count, 0], gradient[count, 1], gradient[count, 2] = gx, gy, gz
                count += 1
    return count
