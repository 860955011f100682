"""Braking certificates of the safety layer: numbers that are >= 0 exactly when braking keeps a
reference safe forever.

For a unit direction n, the certificate of a (quad, shape) entry is
``g = n . p - h_k(n) - margin - W(n . x)``, h_k the shape's support function
(:mod:`drake_vrb.geometry.shapes`; for the paper's vertical cylinder ``n . o_k + r_k`` with n
horizontal), and of a pair of quads ``g = n . S (p_i - p_j) - D - W(n . S (x_i - x_j))``
(S = diag(1, 1, 1/gamma): a separation ellipsoid taller than wide when gamma > 1, against
downwash), with W the exact worst future dip of the braked component
(:func:`drake_vrb.safety.braking.brake_dip`). g >= 0 means the braked reference stays in a
half-space that lies outside the shape (inflated by the margin) or outside the pair's
separation ellipsoid, forever; g does not decrease along a brake. A shape's direction is the
gradient of its distance (the support plane at the nearest point), or one remembered. The
acceleration certificate says the same of the acceleration box the quads can fly.
"""

import numpy as np
from scipy.spatial import cKDTree

from drake_vrb.geometry.queries import signed_distances, support
from drake_vrb.geometry.shapes import KIND, ORIGIN, PRISM, REACH, VERTICAL_CYLINDER, ShapeTable, cylinder_specs, pack
from drake_vrb.math import compiled
from drake_vrb.safety.braking import brake_accel_range, brake_dip
from drake_vrb.safety.kernels import (
    accel_kernel,
    certificate_kernel,
    free_certificates_kernel,
    obstacle_certificate_kernel,
    pair_certificate_kernel,
    path_bounds_kernel,
)
from drake_vrb.safety.near_entries import near_entries
from drake_vrb.safety.neighbours import grid_pairs, pairs_touching


def as_shape_table(obstacles):
    """A ShapeTable as is; vertical cylinders ``(K, 3)`` rows ``[x, y, radius]`` (or None) packed
    into one."""
    if isinstance(obstacles, ShapeTable):
        return obstacles
    return pack(cylinder_specs(np.zeros((0, 3)) if obstacles is None else obstacles))


def unit_rows(v, fallback):
    n = np.sqrt(np.einsum("...d,...d->...", v, v))
    ok = n > 1e-12
    out = np.where(ok[..., None], v / np.where(ok, n, 1.0)[..., None], fallback)
    return out, n


def certificate_value(pos, z, c):
    """pos - W(z) with the exact dip W computed only where the cheap bound
    (:meth:`BrakeDesign.dip_bound`) does not already decide the sign; the result is a certified
    lower bound of pos - W that is exact wherever it is negative and otherwise >= 0 (enough
    for the filter). Runs the compiled kernel when kernels are enabled."""
    brake = c.brake
    if compiled.ENABLED:
        g = np.empty(pos.shape[0])
        certificate_kernel(np.ascontiguousarray(pos), np.ascontiguousarray(z), brake.P, brake.nu,
                           brake.disp_gain, brake.omega, g)
        return g
    g = pos - brake.dip_bound(z)  # a lower bound: decides only where it is >= 0
    need = (g < 0) & (pos >= 0)
    if need.any():
        g[need] = pos[need] - brake_dip(z[need], brake.omega)
    return g


def _better(g, radial, alt, has_alt):
    """The better of the radial direction (rows 0..M-1 of g) and the alternative directions
    ``alt[has_alt]`` (the remaining rows of g): ``(g (M,), n (M, d))``."""
    M = radial.shape[0]
    if has_alt is None or not has_alt.any():
        return g[:M], radial
    g_best, n_best = g[:M].copy(), radial.copy()
    rows = np.flatnonzero(has_alt)
    wins = g[M:] > g_best[rows]
    g_best[rows[wins]] = g[M:][wins]
    n_best[rows[wins]] = alt[rows[wins]]
    return g_best, n_best


def obstacle_certificate(x, shapes, cols, c, alt=None, has_alt=None):
    """``(g (M,), n (M, 3))``: the directional certificate of M (quad, shape) entries -- jets x
    ``(M, 5, 3)`` against the ShapeTable's shapes ``cols`` ``(M,)`` -- along the gradient of the
    distance or, where ``has_alt`` (M,) is set and it does better, along the unit ``alt``
    ``(M, 3)`` (horizontal for vertically infinite shapes). Compiled
    (``kernels.obstacle_certificate_kernel``) when kernels are enabled."""
    cols = np.asarray(cols, np.intp)
    M = len(cols)
    if compiled.ENABLED:
        g, n = np.empty(M), np.empty((M, 3))
        use_alt = np.zeros(M) if has_alt is None else has_alt.astype(float)
        obstacle_certificate_kernel(np.ascontiguousarray(x), cols.astype(np.int64),
                                    np.zeros((M, 3)) if alt is None else np.ascontiguousarray(alt), use_alt,
                                    shapes.rows, shapes.vertices, shapes.triangles, shapes.planes, c.margin,
                                    c.brake.P, c.brake.nu, c.brake.disp_gain, c.brake.omega, g, n)
        return g, n
    _, radial = signed_distances(shapes, x[:, 0], cols)
    rows = np.flatnonzero(has_alt) if has_alt is not None else np.zeros(0, np.intp)
    n = np.concatenate([radial, alt[rows]]) if rows.size else radial
    every = np.concatenate([np.arange(M), rows])
    k = cols[every]
    off = x[every, 0] - shapes.rows[k, ORIGIN:ORIGIN + 3]
    h = support(shapes, k, n)
    # n . off as the paper's cylinder takes it (horizontal, n_z = 0 exactly), then the vertical part
    pos = np.einsum("md,md->m", n[:, :2], off[:, :2]) + n[:, 2] * off[:, 2] - h - c.margin
    z = np.einsum("mkd,md->mk", x[every, 1:], n)
    g = certificate_value(np.where(np.isfinite(h), pos, -np.inf), z, c)
    return _better(g, radial, alt, has_alt)


def pair_certificate(x, pairs, c, alt=None, has_alt=None):
    """``(g (M,), n (M, 3))``: the directional pair certificate of the pairs ``(M, 2)`` (i, j) of
    jets x ``(N, 5, 3)`` (of ``x_i - x_j``) along the radial direction or, where ``has_alt``
    ``(M,)`` is set and it does better, along ``alt`` ``(M, 3)`` (unit directions in the
    separation metric's space). Compiled (``kernels.pair_certificate_kernel``) when kernels
    are enabled."""
    s = c.metric
    if compiled.ENABLED:
        M = len(pairs)
        g, n = np.empty(M), np.empty((M, 3))
        use_alt = np.zeros(M) if has_alt is None else has_alt.astype(float)
        pair_certificate_kernel(np.ascontiguousarray(x), np.ascontiguousarray(pairs, np.int64),
                                np.zeros((M, 3)) if alt is None else np.ascontiguousarray(alt), use_alt, s,
                                c.separation, c.brake.P, c.brake.nu, c.brake.disp_gain, c.brake.omega, g, n)
        return g, n
    dx = x[pairs[:, 0]] - x[pairs[:, 1]]
    dp = dx[:, 0] * s
    radial, _ = unit_rows(dp, np.array([1.0, 0.0, 0.0]))
    rows = np.flatnonzero(has_alt) if has_alt is not None else np.zeros(0, np.intp)
    n = np.concatenate([radial, alt[rows]]) if rows.size else radial
    every = np.concatenate([np.arange(len(dp)), rows])
    pos = np.einsum("md,md->m", n, dp[every]) - c.separation
    z = np.einsum("mkd,md->mk", dx[every, 1:], n * s)
    return _better(certificate_value(pos, z, c), radial, alt, has_alt)


def candidate_pairs(points, radii, D, quantile=0.9):
    """All pairs (i<j) with |points_i - points_j| < D + radii_i + radii_j (M,2). Compiled: a
    cell grid (``kernels.grid_pairs``); numpy: one KD-tree query_pairs at the common radius D + 2 r_q
    (r_q = quantile of radii) plus per-point queries for the points with radius above r_q."""
    n = len(points)
    if n < 2:
        return np.zeros((0, 2), np.intp)
    if compiled.ENABLED:
        return grid_pairs(points, radii, D).astype(np.intp, copy=False)
    if n <= 64:  # brute force costs fewer numpy calls than a tree at small N
        i, j = np.triu_indices(n, 1)
        dp = points[i] - points[j]
        keep = np.einsum("md,md->m", dp, dp) < (D + radii[i] + radii[j]) ** 2
        return np.stack([i[keep], j[keep]], 1).astype(np.intp)
    tree = cKDTree(points)
    if n > 20:
        kq = int(quantile * (n - 1))
        rq = float(np.partition(radii, kq)[kq])
    else:
        rq = float(radii.max())
    pairs = tree.query_pairs(D + 2 * rq, output_type="ndarray")
    big = np.flatnonzero(radii > rq)
    if big.size:
        hits = tree.query_ball_point(points[big], D + radii[big] + radii.max())
        lens = np.fromiter((len(h) for h in hits), np.intp, big.size)
        if lens.sum():
            j = np.concatenate([np.asarray(h, np.intp) for h in hits])
            i = np.repeat(big, lens)
            extra = np.stack([np.minimum(i, j), np.maximum(i, j)], 1)
            extra = extra[extra[:, 0] != extra[:, 1]]
            pairs = np.concatenate([pairs.reshape(-1, 2), extra])
            codes = np.unique(pairs[:, 0] * n + pairs[:, 1])
            pairs = np.stack(np.divmod(codes, n), 1)
    if pairs.size:  # exact filter on the bound (the tree radius is only an envelope)
        dp = points[pairs[:, 0]] - points[pairs[:, 1]]
        keep = np.einsum("md,md->m", dp, dp) < (D + radii[pairs[:, 0]] + radii[pairs[:, 1]]) ** 2
        pairs = pairs[keep]
    return pairs.reshape(-1, 2).astype(np.intp)


def candidate_pairs_of(points, radii, D, quads):
    """The pairs of :func:`candidate_pairs` with a member in ``quads`` (M,) ``(P, 2)``, at cost
    M N (a safety tick brakes few quads; for many, the full list filtered)."""
    quads = np.asarray(quads, np.intp)
    listed = np.zeros(len(points), bool)
    listed[quads] = True
    if quads.size * len(points) > 4_000_000:
        pairs = candidate_pairs(points, radii, D)
        return pairs[listed[pairs[:, 0]] | listed[pairs[:, 1]]]
    if compiled.ENABLED:
        return pairs_touching(points, radii, D, quads).astype(np.intp, copy=False)
    dp = points[quads, None] - points[None]
    hit = np.einsum("mnd,mnd->mn", dp, dp) < (D + radii[quads, None] + radii[None]) ** 2
    hit[np.arange(quads.size), quads] = False
    hit &= ~(listed[None] & (np.arange(len(points))[None] < quads[:, None]))   # each listed pair once
    row, j = np.nonzero(hit)
    i = quads[row]
    return np.stack([np.minimum(i, j), np.maximum(i, j)], 1).astype(np.intp)


def jet_path_bounds(x, brake, axes=3, offset=None, scale=None):
    """``(N,)`` ``brake.path_bound`` of every quad's velocity jet of ``x`` ``(N, 5, 3)``: of its
    components ``(x[:, 1:, d] - offset[:, d]) scale[d]`` (offset ``(4, 3)``, scale ``(3,)``)
    over the first ``axes`` axes. Compiled (``kernels.path_bounds_kernel``) when kernels are
    enabled."""
    offset = np.zeros((4, 3)) if offset is None else np.ascontiguousarray(offset, float)
    scale = np.ones(3) if scale is None else np.ascontiguousarray(scale, float)
    if compiled.ENABLED:
        out = np.empty(len(x))
        path_bounds_kernel(np.ascontiguousarray(x), brake.P, brake.nu, axes, offset, scale, out)
        return out
    return brake.path_bound(((x[:, 1:] - offset) * scale)[..., :axes])


def near_obstacle_entries(p_prev, reach_prev, p_next, reach_next, shapes):
    """``(rows, cols)``: the (quad, shape) entries whose signed distance at ``p_prev`` or at
    ``p_next`` (N, 3) is below the quad's reach -- ``reach_prev``, ``reach_next`` ``(2, N)``:
    horizontal (for vertically infinite shapes) and 3-D -- ordered by quad then shape."""
    if compiled.ENABLED:
        return near_entries(p_prev, reach_prev, p_next, reach_next, shapes)
    N, K = len(p_prev), len(shapes)
    vertical = np.isin(shapes.rows[:, KIND], (VERTICAL_CYLINDER, PRISM))
    near = np.zeros((N, K), bool)
    for p, reach in ((p_prev, reach_prev), (p_next, reach_next)):
        d, _ = signed_distances(shapes, np.repeat(p, K, axis=0), np.tile(np.arange(K), N))
        near |= d.reshape(N, K) - shapes.rows[:, REACH] < np.where(vertical[None], reach[0][:, None], reach[1][:, None])
    return np.nonzero(near)


def accel_certificate(x, c):
    """g (N,) >= 0 iff braking from jets x (N,5,3) keeps the acceleration in the box
    |a_xy| <= accel_horizontal, -accel_down <= a_z <= accel_up for all future t (per-axis exact
    extremes; the horizontal norm is bounded by the norm of the per-axis peaks).  It is
    non-decreasing along a full brake (the future of a brake is part of the brake)."""
    if compiled.ENABLED:
        g = np.empty(x.shape[0])
        accel_kernel(np.ascontiguousarray(x), c.brake.acc_gain, c.brake.omega, c.accel_horizontal,
                     c.accel_up, c.accel_down, g)
        return g
    y = np.swapaxes(x[:, 1:], 1, 2).reshape(-1, 4)                     # (N*3, 4)
    bound = np.abs(y) @ c.brake.acc_gain                                   # sup |a| <= bound
    hi, lo = bound.copy(), -bound
    bh = bound.reshape(-1, 3)
    easy = ((bh[:, 0] ** 2 + bh[:, 1] ** 2 <= c.accel_horizontal ** 2)
            & (bh[:, 2] <= min(c.accel_up, c.accel_down)))
    need = np.repeat(~easy, 3)
    if need.any():
        hi[need], lo[need] = brake_accel_range(y[need], c.brake.omega)
    hi, lo = hi.reshape(-1, 3), lo.reshape(-1, 3)
    peak = np.maximum(np.abs(hi), np.abs(lo))
    gh = c.accel_horizontal - np.sqrt(peak[:, 0] ** 2 + peak[:, 1] ** 2)
    return np.minimum(gh, np.minimum(c.accel_up - hi[:, 2], c.accel_down + lo[:, 2]))


def free_certificates(x, shapes, c):
    """The radial certificates of jets x ``(N, 5, 3)`` for every (quad, shape) entry and
    every pair the ball bound does not clear: ``(all hold, entries checked, pairs checked,
    smallest obstacle certificate, smallest pair certificate that holds, the failing pairs
    (F, 2) (i < j))``. Compiled (``kernels.free_certificates_kernel``) when kernels are
    enabled."""
    brake = c.brake
    shapes = as_shape_table(shapes)
    ybar = x[:, 1:].mean(axis=0)             # any common velocity jet keeps the pair bound valid
    if compiled.ENABLED:
        figures = np.empty(6)
        failing = np.empty((max(64, x.shape[0]), 2), np.int64)   # (more: the kernel runs again)
        while True:
            free_certificates_kernel(np.ascontiguousarray(x), shapes.rows, shapes.vertices, shapes.triangles,
                                     shapes.planes, brake.P, brake.nu, brake.disp_gain, brake.omega, c.margin,
                                     c.separation, c.metric, ybar, figures, failing)
            if figures[5] <= len(failing):
                break
            failing = np.empty((int(figures[5]), 2), np.int64)
        return (bool(figures[0]), int(figures[1]), int(figures[2]), float(figures[3]), float(figures[4]),
                failing[:int(figures[5])].astype(np.intp, copy=False))
    g_o = g_p = np.zeros(0)
    pairs = np.zeros((0, 2), np.intp)
    if len(shapes):
        reach = c.margin + np.stack([brake.path_bound(x[:, 1:, :2]), brake.path_bound(x[:, 1:])])
        row, col = near_obstacle_entries(x[:, 0], reach, x[:, 0], reach, shapes)
        if row.size:
            g_o, _ = obstacle_certificate(x[row], shapes, col, c)
    if x.shape[0] > 1:
        radius = brake.path_bound((x[:, 1:] - ybar) * c.metric)
        pairs = candidate_pairs(x[:, 0] * c.metric, radius, c.separation)
        if pairs.size:
            g_p, _ = pair_certificate(x, pairs, c)
    holds = g_p >= 0
    certified = not ((g_o < 0).any() or (~holds).any())
    return (certified, int(g_o.size), int(g_p.size), float(g_o.min()) if g_o.size else np.inf,
            float(g_p[holds].min()) if holds.any() else np.inf, pairs[~holds])
