"""Compiled twins of the braking certificates (see drake_vrb.math.compiled).

A tick of the safety layer evaluates a few hundred certificates in a dozen small batches; in
numpy each batch costs a hundred array operations whatever its size, most of them in the cubic
of :func:`drake_vrb.safety.braking.brake_dip`. These kernels do one pass per batch, row by row,
with the same bounds and the same closed forms as their numpy originals
(:func:`drake_vrb.safety.certificates.certificate_value` and
:func:`~drake_vrb.safety.certificates.accel_certificate`); tests/safety/test_kernels.py compares
them.
"""

import math

import numpy as np
from numba import prange, types

from drake_vrb.geometry.kernels import distance_lower_bound, relative_support, signed_distance
from drake_vrb.geometry.shapes import KIND, ORIGIN, PRISM, REACH, VERTICAL_CYLINDER
from drake_vrb.math.compiled import (
    CHUNK,
    F8,
    IN1,
    IN2,
    IN3,
    INDEX1,
    INDEX2,
    OUT1,
    OUT2,
    OUT_INDEX2,
    kernel,
    parallel_kernel,
)
from drake_vrb.safety.neighbours import cell_grid, cell_range


@kernel()
def _cubic_roots(c3, c2, c1, c0, roots):
    """Real roots of c3 t^3 + c2 t^2 + c1 t + c0 into ``roots`` (3,), NaN for missing ones, as
    :func:`drake_vrb.safety.braking.real_cubic_roots`."""
    roots[0] = roots[1] = roots[2] = np.nan
    scale = max(max(abs(c3), abs(c2)), max(abs(c1), abs(c0))) + 1e-300
    if abs(c3) > 1e-9 * scale:
        a, b, c = c2 / c3, c1 / c3, c0 / c3
        p = b - a * a / 3.0
        q = 2.0 * a ** 3 / 27.0 - a * b / 3.0 + c
        disc = 0.25 * q * q + p ** 3 / 27.0
        if disc > 0:
            sq = math.sqrt(disc)
            roots[0] = np.cbrt(-0.5 * q + sq) + np.cbrt(-0.5 * q - sq) - a / 3.0
        else:
            pn = min(p, -1e-300)
            r = 2.0 * math.sqrt(-pn / 3.0)
            phi = math.acos(min(max(1.5 * q / pn * math.sqrt(-3.0 / pn), -1.0), 1.0)) / 3.0
            for k in range(3):
                roots[k] = r * math.cos(phi - 2.0 * math.pi * k / 3.0) - a / 3.0
    elif abs(c2) > 1e-9 * scale:
        disc = c1 * c1 - 4 * c2 * c0
        if disc >= 0:
            qq = -0.5 * (c1 + math.copysign(math.sqrt(disc), c1))
            roots[0] = qq / c2
            if qq != 0:
                roots[1] = c0 / qq
    elif abs(c1) > 1e-9 * scale:
        roots[0] = -c0 / c1
    for k in range(3):                                      # Newton polish
        t = roots[k]
        for _ in range(2):
            f = ((c3 * t + c2) * t + c1) * t + c0
            df = (3 * c3 * t + 2 * c2) * t + c1
            if abs(df) > 1e-300:
                t = t - f / df
        roots[k] = t


@kernel()
def _brake_coefficients(v, a, j, s, omega):
    b0 = v
    b1 = a / omega + b0
    b2 = 0.5 * (j / omega ** 2 + 2.0 * b1 - b0)
    b3 = (s / omega ** 3 + 6.0 * b2 - 3.0 * b1 + b0) / 6.0
    return b0, b1, b2, b3


@kernel()
def _displacement(b0, b1, b2, b3, tau, omega):
    """omega-scaled displacement of the brake after tau (braking.brake_dip's disp)."""
    e = math.exp(-tau)
    total = b0 * (1.0 - e)
    term = tau
    partial = 1.0 + term
    total += b1 * (1.0 - e * partial)
    term = term * tau / 2.0
    partial += term
    total += b2 * 2.0 * (1.0 - e * partial)
    term = term * tau / 3.0
    partial += term
    total += b3 * 6.0 * (1.0 - e * partial)
    return total / omega


@kernel()
def _certificate(pos, z0, z1, z2, z3, P, nu, disp_gain, omega, roots):
    """One row of ``certificate_value``: pos - W(z) where the bounds do not decide."""
    quad = 0.0
    linear = 0.0
    for r in range(4):
        zr = z0 if r == 0 else z1 if r == 1 else z2 if r == 2 else z3
        row = z0 * P[0, r] + z1 * P[1, r] + z2 * P[2, r] + z3 * P[3, r]
        quad += row * zr
        linear += abs(zr) * disp_gain[r]
    bound = min(math.sqrt(max(quad, 0.0)) / nu, linear)
    b0, b1, b2, b3 = _brake_coefficients(z0, z1, z2, z3, omega)
    s1 = b0 + b1
    s2 = s1 + 2.0 * b2
    s3 = s2 + 6.0 * b3
    bound = min(bound, -min(min(0.0, b0), min(min(s1, s2), s3)) / omega)
    g = pos - bound
    if g < 0 and pos >= 0:
        low = min(0.0, s3 / omega)
        _cubic_roots(b3, b2, b1, b0, roots)
        for k in range(3):
            t = roots[k]
            if math.isfinite(t) and t > 0:
                low = min(low, _displacement(b0, b1, b2, b3, t, omega))
        g = pos + low
    return g


@parallel_kernel(types.void(IN1, IN2, IN2, F8, IN1, F8, OUT1))
def certificate_kernel(pos, z, P, nu, disp_gain, omega, out):
    """``certificate_value``: ``pos`` ``(M,)``, braked components ``z`` ``(M, 4)``, the brake's
    ``P`` ``(4, 4)``, ``nu``, ``disp_gain`` ``(4,)``, ``omega``; writes g ``(M,)``."""
    count = pos.shape[0]
    for chunk in prange((count + CHUNK - 1) // CHUNK):
        roots = np.empty(3)
        for m in range(chunk * CHUNK, min(count, (chunk + 1) * CHUNK)):
            out[m] = _certificate(pos[m], z[m, 0], z[m, 1], z[m, 2], z[m, 3], P, nu, disp_gain, omega, roots)


@parallel_kernel(types.void(IN3, INDEX2, IN2, IN1, IN1, F8, IN2, F8, IN1, F8, OUT1, OUT2), items_arg=1)
def pair_certificate_kernel(x, pairs, alt, has_alt, metric, D, P, nu, disp_gain, omega, g, n):
    """``pair_certificate``: jets ``x`` ``(N, 5, 3)``, pairs ``(M, 2)`` (i, j), alternative
    directions ``alt`` ``(M, 3)`` used where ``has_alt`` ``(M,)`` is nonzero, the metric ``(3,)``
    and D; writes the better certificate ``g`` ``(M,)`` and its direction ``n`` ``(M, 3)``."""
    count = pairs.shape[0]
    for chunk in prange((count + CHUNK - 1) // CHUNK):
        roots = np.empty(3)
        dp = np.empty(3)
        for m in range(chunk * CHUNK, min(count, (chunk + 1) * CHUNK)):
            i, j = pairs[m, 0], pairs[m, 1]
            length = 0.0
            for d in range(3):
                dp[d] = (x[i, 0, d] - x[j, 0, d]) * metric[d]
                length += dp[d] * dp[d]
            length = math.sqrt(length)
            for d in range(3):
                n[m, d] = dp[d] / length if length > 1e-12 else (1.0 if d == 0 else 0.0)
            for pick in range(2 if has_alt[m] != 0.0 else 1):
                u0, u1, u2 = (n[m, 0], n[m, 1], n[m, 2]) if pick == 0 else (alt[m, 0], alt[m, 1], alt[m, 2])
                z0 = z1 = z2 = z3 = 0.0
                for k in range(4):
                    value = ((x[i, 1 + k, 0] - x[j, 1 + k, 0]) * u0 * metric[0]
                             + (x[i, 1 + k, 1] - x[j, 1 + k, 1]) * u1 * metric[1]
                             + (x[i, 1 + k, 2] - x[j, 1 + k, 2]) * u2 * metric[2])
                    if k == 0:
                        z0 = value
                    elif k == 1:
                        z1 = value
                    elif k == 2:
                        z2 = value
                    else:
                        z3 = value
                value = _certificate(u0 * dp[0] + u1 * dp[1] + u2 * dp[2] - D, z0, z1, z2, z3, P, nu, disp_gain,
                                     omega, roots)
                if pick == 0:
                    g[m] = value
                elif value > g[m]:
                    g[m] = value
                    n[m, 0], n[m, 1], n[m, 2] = u0, u1, u2


@parallel_kernel(types.void(IN3, IN1, F8, F8, F8, F8, OUT1))
def accel_kernel(x, acc_gain, omega, horizontal, up, down, out):
    """``accel_certificate``: jets ``x`` ``(N, 5, 3)``, the brake's ``acc_gain`` ``(4,)`` and
    ``omega``, the box ``horizontal, up, down`` (m/s^2); writes g ``(N,)``."""
    count = x.shape[0]
    for chunk in prange((count + CHUNK - 1) // CHUNK):
        roots = np.empty(3)
        hi = np.empty(3)
        lo = np.empty(3)
        for n in range(chunk * CHUNK, min(count, (chunk + 1) * CHUNK)):
            for d in range(3):
                bound = 0.0
                for k in range(4):
                    bound += abs(x[n, 1 + k, d]) * acc_gain[k]
                hi[d], lo[d] = bound, -bound
            easy = hi[0] ** 2 + hi[1] ** 2 <= horizontal ** 2 and hi[2] <= min(up, down)
            if not easy:
                for d in range(3):
                    b0, b1, b2, b3 = _brake_coefficients(x[n, 1, d], x[n, 2, d], x[n, 3, d], x[n, 4, d], omega)
                    q0, q1, q2, q3 = b1 - b0, 2 * b2 - b1, 3 * b3 - b2, -b3
                    _cubic_roots(b3, b2 - 6 * b3, b1 - 4 * b2 + 6 * b3, b0 - 2 * b1 + 2 * b2, roots)
                    top = max(x[n, 2, d], 0.0)
                    bottom = min(x[n, 2, d], 0.0)
                    for k in range(3):
                        t = roots[k]
                        if not (math.isfinite(t) and t > 0):
                            t = 0.0
                        value = omega * math.exp(-t) * (((q3 * t + q2) * t + q1) * t + q0)
                        top = max(top, value)
                        bottom = min(bottom, value)
                    hi[d], lo[d] = top, bottom
            peak_x = max(abs(hi[0]), abs(lo[0]))
            peak_y = max(abs(hi[1]), abs(lo[1]))
            g = horizontal - math.sqrt(peak_x ** 2 + peak_y ** 2)
            out[n] = min(g, min(up - hi[2], down + lo[2]))


@kernel()
def _path_bound(x, i, P, nu, axes, offset, scale):
    """The braking path bound of quad i's components ``(x[i, 1:, d] - offset[:, d]) scale[d]``
    summed over the first ``axes`` axes (``BrakeDesign.path_bound``)."""
    quad = 0.0
    for d in range(axes):
        y0 = (x[i, 1, d] - offset[0, d]) * scale[d]
        y1 = (x[i, 2, d] - offset[1, d]) * scale[d]
        y2 = (x[i, 3, d] - offset[2, d]) * scale[d]
        y3 = (x[i, 4, d] - offset[3, d]) * scale[d]
        quad += (y0 * P[0, 0] + y1 * P[1, 0] + y2 * P[2, 0] + y3 * P[3, 0]) * y0
        quad += (y0 * P[0, 1] + y1 * P[1, 1] + y2 * P[2, 1] + y3 * P[3, 1]) * y1
        quad += (y0 * P[0, 2] + y1 * P[1, 2] + y2 * P[2, 2] + y3 * P[3, 2]) * y2
        quad += (y0 * P[0, 3] + y1 * P[1, 3] + y2 * P[2, 3] + y3 * P[3, 3]) * y3
    return math.sqrt(max(quad, 0.0)) / nu


@parallel_kernel(types.void(IN3, IN2, F8, types.int64, IN2, IN1, OUT1))
def path_bounds_kernel(x, P, nu, axes, offset, scale, out):
    """``out[i]``: the braking path bound of quad i's components ``(x[i, 1:, d] - offset[:, d])
    scale[d]`` summed over the first ``axes`` axes, for jets ``x`` ``(N, 5, 3)``."""
    for i in prange(x.shape[0]):
        out[i] = _path_bound(x, i, P, nu, axes, offset, scale)


@kernel()
def shape_certificate(x, i, rows, vertices, k, ux, uy, uz, margin, P, nu, disp_gain, omega, roots):
    """The certificate of quad i's jet ``x[i]`` against shape k of the table along the unit u:
    ``u . (p - p_WO) - (h(u) - u . p_WO) - margin - W(u . y)``. A vertical cylinder's is the
    paper's cylinder's arithmetic, to the bit (u horizontal, p_WO at z = 0)."""
    if int(rows[k, KIND]) == VERTICAL_CYLINDER:
        ox, oy = x[i, 0, 0] - rows[k, ORIGIN], x[i, 0, 1] - rows[k, ORIGIN + 1]
        return _certificate(ux * ox + uy * oy - relative_support(rows, vertices, k, ux, uy, uz) - margin,
                            ux * x[i, 1, 0] + uy * x[i, 1, 1], ux * x[i, 2, 0] + uy * x[i, 2, 1],
                            ux * x[i, 3, 0] + uy * x[i, 3, 1], ux * x[i, 4, 0] + uy * x[i, 4, 1],
                            P, nu, disp_gain, omega, roots)
    h = relative_support(rows, vertices, k, ux, uy, uz)
    if not math.isfinite(h):
        return -np.inf
    pos = (ux * (x[i, 0, 0] - rows[k, ORIGIN]) + uy * (x[i, 0, 1] - rows[k, ORIGIN + 1])
           + uz * (x[i, 0, 2] - rows[k, ORIGIN + 2]) - h - margin)
    z = np.empty(4)
    for order in range(4):
        z[order] = ux * x[i, 1 + order, 0] + uy * x[i, 1 + order, 1] + uz * x[i, 1 + order, 2]
    return _certificate(pos, z[0], z[1], z[2], z[3], P, nu, disp_gain, omega, roots)


@parallel_kernel(types.void(IN3, INDEX1, IN2, IN1, IN2, IN2, INDEX2, IN2, F8, IN2, F8, IN1, F8, OUT1, OUT2),
                 items_arg=1)
def obstacle_certificate_kernel(x, shapes, alt, has_alt, rows, vertices, triangles, planes, margin, P, nu, disp_gain,
                                omega, g, n):
    """``obstacle_certificate``: jets ``x`` ``(M, 5, 3)`` against the table's shapes ``(M,)``
    along the gradient of the distance, or along ``alt`` ``(M, 3)`` where ``has_alt`` is nonzero
    and it does better; writes the certificate ``g`` ``(M,)`` and its direction ``n`` ``(M, 3)``."""
    count = shapes.shape[0]
    for chunk in prange((count + CHUNK - 1) // CHUNK):
        roots = np.empty(3)
        for m in range(chunk * CHUNK, min(count, (chunk + 1) * CHUNK)):
            k = shapes[m]
            _, ux, uy, uz = signed_distance(rows, vertices, triangles, planes, k, x[m, 0, 0], x[m, 0, 1], x[m, 0, 2])
            g[m] = shape_certificate(x, m, rows, vertices, k, ux, uy, uz, margin, P, nu, disp_gain, omega, roots)
            n[m, 0], n[m, 1], n[m, 2] = ux, uy, uz
            if has_alt[m] != 0.0:
                value = shape_certificate(x, m, rows, vertices, k, alt[m, 0], alt[m, 1], alt[m, 2], margin, P, nu,
                                          disp_gain, omega, roots)
                if value > g[m]:
                    g[m] = value
                    n[m, 0], n[m, 1], n[m, 2] = alt[m, 0], alt[m, 1], alt[m, 2]


@kernel()
def _quad_obstacles(x, i, rows, vertices, triangles, planes, P, nu, disp_gain, omega, margin, roots, zero, unit):
    """The obstacle tests of quad ``i`` in ``free_certificates_kernel``: ``(entries checked,
    smallest certificate)``."""
    entries, smallest = 0, np.inf
    reach_horizontal = margin + _path_bound(x, i, P, nu, 2, zero, unit)
    reach = margin + _path_bound(x, i, P, nu, 3, zero, unit)
    for k in range(rows.shape[0]):
        vertical = rows[k, KIND] == VERTICAL_CYLINDER or rows[k, KIND] == PRISM
        limit = reach_horizontal if vertical else reach
        if distance_lower_bound(rows, k, x[i, 0, 0], x[i, 0, 1], x[i, 0, 2]) >= limit:
            continue
        d, ux, uy, uz = signed_distance(rows, vertices, triangles, planes, k, x[i, 0, 0], x[i, 0, 1], x[i, 0, 2])
        if d - rows[k, REACH] < limit:
            entries += 1
            smallest = min(smallest, shape_certificate(x, i, rows, vertices, k, ux, uy, uz, margin, P, nu, disp_gain,
                                                       omega, roots))
    return entries, smallest


@kernel()
def _quad_pairs(x, i, points, radii, grid, D, metric, P, nu, disp_gain, omega, roots, dz, failing, fails):
    """The pair tests found from quad ``i`` in ``free_certificates_kernel`` (each pair from its
    member of larger radius r, ties: the lower index, among the cells within D + 2 r of it):
    ``(pairs checked, smallest certificate that holds, pairs failing)``; the failing ones (i < j)
    are written into ``failing`` from row ``fails`` on while it has room."""
    cells, first, members, shape, low, size, axes = grid
    checked, smallest, failed = 0, np.inf, 0
    reach = D + 2.0 * radii[i]
    c0_lo, c0_hi = cell_range(points[i, axes[0]] - low[0], reach, size, shape[0])
    c1_lo, c1_hi = cell_range(points[i, axes[1]] - low[1], reach, size, shape[1])
    for c0 in range(c0_lo, c0_hi + 1):
        for c1 in range(c1_lo, c1_hi + 1):
            cell = c0 * shape[1] + c1
            for m in range(first[cell], first[cell + 1]):
                j = members[m]
                if radii[j] > radii[i] or (radii[j] == radii[i] and j <= i):
                    continue
                lo, hi = min(i, j), max(i, j)
                dpx = points[lo, 0] - points[hi, 0]
                dpy = points[lo, 1] - points[hi, 1]
                dpz = points[lo, 2] - points[hi, 2]
                limit = D + radii[i] + radii[j]
                distance = math.sqrt(dpx * dpx + dpy * dpy + dpz * dpz)
                if distance * distance >= limit * limit:
                    continue
                checked += 1
                if distance > 1e-12:
                    nx, ny, nz = dpx / distance, dpy / distance, dpz / distance
                else:
                    nx, ny, nz = 1.0, 0.0, 0.0
                for k in range(4):
                    dz[k] = ((x[lo, 1 + k, 0] - x[hi, 1 + k, 0]) * nx * metric[0]
                             + (x[lo, 1 + k, 1] - x[hi, 1 + k, 1]) * ny * metric[1]
                             + (x[lo, 1 + k, 2] - x[hi, 1 + k, 2]) * nz * metric[2])
                g = _certificate(nx * dpx + ny * dpy + nz * dpz - D, dz[0], dz[1], dz[2], dz[3],
                                 P, nu, disp_gain, omega, roots)
                if g < 0:
                    if fails + failed < failing.shape[0]:
                        failing[fails + failed, 0], failing[fails + failed, 1] = lo, hi
                    failed += 1
                else:
                    smallest = min(smallest, g)
    return checked, smallest, failed


@parallel_kernel(types.void(IN3, IN2, IN2, INDEX2, IN2, IN2, F8, IN1, F8, F8, F8, IN1, IN2, OUT1, OUT_INDEX2),
                 min_items=256)   # (microseconds per quad while a swarm re-forms)
def free_certificates_kernel(x, rows, vertices, triangles, planes, P, nu, disp_gain, omega, margin, D, metric, ybar,
                             out, failing):
    """The obstacle and pair tests of ``step._free_step`` in one pass: jets ``x``
    ``(N, 5, 3)``, the shape table (``rows, vertices, triangles, planes``), the brake's ``P, nu,
    disp_gain, omega``, the margin and separation D (m), the metric ``(3,)`` and the reference
    velocity jet ``ybar`` ``(4, 3)``. Writes ``out`` (6,): [every certificate holds (1/0),
    (quad, shape) entries checked, pairs checked, smallest obstacle certificate, smallest pair
    certificate that holds, pairs failing], and the first ``len(failing)`` failing pairs (i < j)
    into ``failing``, in the order of their quads. An entry is checked when the quad's braking
    path can reach the shape (the horizontal path for vertically infinite shapes), along the
    gradient of its distance.

    Parallel over the quads: each quad's counts and smallest certificates are kept per quad and
    combined after (counts add exactly, minima do not depend on the order); the failing pairs
    are listed afterwards by the few quads that have any, in quad order."""
    n_quads, n_obstacles = x.shape[0], rows.shape[0]
    zero = np.zeros((4, 3))
    unit = np.ones(3)
    entries = np.zeros(n_quads, np.int64)
    min_obstacles = np.full(n_quads, np.inf)
    if n_obstacles > 0:
        for chunk in prange((n_quads + CHUNK - 1) // CHUNK):
            roots = np.empty(3)
            for i in range(chunk * CHUNK, min(n_quads, (chunk + 1) * CHUNK)):
                entries[i], min_obstacles[i] = _quad_obstacles(x, i, rows, vertices, triangles, planes, P, nu,
                                                               disp_gain, omega, margin, roots, zero, unit)
    checked = np.zeros(n_quads, np.int64)
    min_pairs = np.full(n_quads, np.inf)
    failed = np.zeros(n_quads, np.int64)
    if n_quads > 1:
        points = np.empty((n_quads, 3))
        radii = np.empty(n_quads)
        for i in prange(n_quads):
            for d in range(3):
                points[i, d] = x[i, 0, d] * metric[d]
            radii[i] = _path_bound(x, i, P, nu, 3, ybar, metric)
        grid = cell_grid(points, D + 2.0 * radii.mean())
        nothing = np.empty((0, 2), np.int64)
        for chunk in prange((n_quads + CHUNK - 1) // CHUNK):
            roots = np.empty(3)
            dz = np.empty(4)
            for i in range(chunk * CHUNK, min(n_quads, (chunk + 1) * CHUNK)):
                checked[i], min_pairs[i], failed[i] = _quad_pairs(x, i, points, radii, grid, D, metric, P, nu,
                                                                  disp_gain, omega, roots, dz, nothing, 0)
        fails = 0
        roots = np.empty(3)
        dz = np.empty(4)
        for i in range(n_quads):
            if failed[i] > 0:
                _quad_pairs(x, i, points, radii, grid, D, metric, P, nu, disp_gain, omega, roots, dz, failing, fails)
                fails += failed[i]
    min_obstacle, min_pair, holds = np.inf, np.inf, True
    for i in range(n_quads):
        min_obstacle = min(min_obstacle, min_obstacles[i])
        min_pair = min(min_pair, min_pairs[i])
        holds = holds and min_obstacles[i] >= 0 and failed[i] == 0
    out[0], out[1], out[2], out[3], out[4], out[5] = (1.0 if holds else 0.0, entries.sum(), checked.sum(),
                                                      min_obstacle, min_pair, failed.sum())
