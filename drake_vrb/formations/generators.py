"""Pure point generators for formations: arrays in, arrays out (no Formation objects here).

Every function returns local positions ``(N, 3)`` in metres in the VRB frame (x forward, y left,
z up) with the centroid at the origin (the paper's Fig. 4 puts the VRB frame at the formation's
centre of mass), and guarantees that every pair of points is at least ``spacing`` apart (or
raises ``ValueError`` saying why it cannot). ``drake_vrb.formations.formation`` wraps them
into ``Formation`` objects; use those wrappers unless you only want the points.
"""

import numpy as np
from matplotlib.font_manager import FontProperties
from matplotlib.path import Path
from matplotlib.textpath import TextPath
from numba import types
from scipy.spatial import cKDTree

from drake_vrb.math import compiled
from drake_vrb.math.checks import RTOL as _SPACING_RTOL
from drake_vrb.math.checks import check_positive


def _check_count(num_quads, minimum=1):
    if isinstance(num_quads, bool) or int(num_quads) != num_quads or num_quads < minimum:
        raise ValueError(f"num_quads: expected an integer >= {minimum}, got {num_quads!r}")
    return int(num_quads)


def _check_positive(name, value):
    return check_positive(float(value), name)


def _centred(points):
    points = np.asarray(points, dtype=float)
    return points - points.mean(axis=0)


def min_pairwise_distance(points):
    """Smallest distance between two rows of ``points`` ``(N, d)``: ``(distance, i, j)``, i < j.

    Uses a KD-tree, so it is O(N log N). For N < 2 returns ``(inf, -1, -1)``.
    """
    points = np.asarray(points, dtype=float)
    if len(points) < 2:
        return np.inf, -1, -1
    distance, index = cKDTree(points).query(points, k=2)
    k = int(np.argmin(distance[:, 1]))
    i, j = sorted((k, int(index[k, 1])))
    return float(distance[k, 1]), i, j


def line_points(num_quads, spacing, axis="y"):
    """``num_quads`` points on a line along VRB ``axis`` ('x', 'y' or 'z'), ``spacing`` apart."""
    n = _check_count(num_quads)
    spacing = _check_positive("spacing", spacing)
    if axis not in ("x", "y", "z"):
        raise ValueError(f"axis: expected 'x', 'y' or 'z', got {axis!r}")
    points = np.zeros((n, 3))
    points[:, "xyz".index(axis)] = spacing * np.arange(n)
    return _centred(points)


def polygon_points(num_quads, spacing, num_sides=None, center=False, rotation_deg=0.0):
    """Points on the perimeter of a regular polygon in the VRB x-y plane.

    Args:
        num_quads: number of points N (including the centre point if ``center``).
        spacing: side length of the polygon (m) when the perimeter holds exactly one point per
            vertex; otherwise points are spread evenly by arc length along the perimeter with the
            side length chosen so that consecutive points are ``spacing`` apart.
        num_sides: polygon sides (default: one vertex per perimeter point).
        center: put one extra point at the centre (e.g. a five-quad "Square": 4 corners + 1).
        rotation_deg: rotation about VRB z; at 0 the first vertex is on +x (the VRB's forward
            axis), so a square needs 45 to have its sides along x and y.

    The closest pair of points (including the centre) is exactly ``spacing`` apart.
    """
    n = _check_count(num_quads, 2 if center else 1)
    spacing = _check_positive("spacing", spacing)
    on_perimeter = n - 1 if center else n
    sides = on_perimeter if num_sides is None else int(num_sides)
    if sides < 3:
        raise ValueError(f"num_sides: expected an integer >= 3, got {num_sides!r} "
                         f"(with {on_perimeter} perimeter points)")
    if on_perimeter < sides:
        raise ValueError(f"polygon: {on_perimeter} perimeter points cannot mark {sides} vertices")
    # Arc-length parametrisation of the unit-circumradius polygon's perimeter.
    angles = 2 * np.pi * np.arange(sides + 1) / sides + np.deg2rad(float(rotation_deg))
    vertices = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    arc = np.arange(on_perimeter) * sides / on_perimeter  # in units of sides
    k = np.floor(arc).astype(int)
    frac = (arc - k)[:, None]
    xy = vertices[k] * (1 - frac) + vertices[k + 1] * frac
    # Scale so that the closest pair is exactly `spacing` apart.
    dmin, _, _ = min_pairwise_distance(xy)
    xy = xy * (spacing / dmin)
    points = np.zeros((n, 3))
    points[:on_perimeter, :2] = xy
    if center:
        radius = np.linalg.norm(xy, axis=1).min()
        if radius < spacing * (1 - _SPACING_RTOL):
            points[:on_perimeter, :2] *= spacing / radius
    return _centred(points)


def circle_points(num_quads, spacing=None, radius=None):
    """``num_quads`` points evenly on a horizontal circle; give ``radius`` or ``spacing`` (chord).

    With both, the radius is used and must give chords >= spacing.
    """
    n = _check_count(num_quads, 2)
    if radius is None:
        if spacing is None:
            raise ValueError("circle: give radius or spacing")
        spacing = _check_positive("spacing", spacing)
        radius = spacing / (2 * np.sin(np.pi / n))
    radius = _check_positive("radius", radius)
    chord = 2 * radius * np.sin(np.pi / n)
    if spacing is not None and chord < spacing * (1 - _SPACING_RTOL):
        raise ValueError(f"circle: radius {radius:g} m gives neighbours {chord:.4g} m apart, "
                         f"less than spacing {spacing:g} m (need radius >= "
                         f"{spacing / (2 * np.sin(np.pi / n)):.4g} m)")
    angles = 2 * np.pi * np.arange(n) / n
    points = np.stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros(n)], axis=1)
    return _centred(points)


def grid_points(num_quads, spacing, columns=None):
    """A horizontal rectangular grid filled row by row (rows along -x, columns along y).

    ``columns`` defaults to ceil(sqrt(N)); a partial last row is centred.
    """
    n = _check_count(num_quads)
    spacing = _check_positive("spacing", spacing)
    cols = int(np.ceil(np.sqrt(n))) if columns is None else int(columns)
    if cols < 1:
        raise ValueError(f"columns: expected an integer >= 1, got {columns!r}")
    rows = -(-n // cols)
    points = []
    for r in range(rows):
        in_row = min(cols, n - r * cols)
        y = (np.arange(in_row) - (in_row - 1) / 2) * spacing
        points.extend((-r * spacing, yy, 0.0) for yy in y)
    return _centred(np.array(points))


def pyramid_points(num_quads, spacing, hollow=False):
    """A square pyramid of stacked square layers (1, 4, 9, ... points from the apex down).

    Layers are ``spacing / sqrt(2)`` apart vertically, so every point is exactly ``spacing`` from
    its neighbours in the layer below (face-centred-cubic stacking). The bottom layer is filled
    with its points closest to the axis first, so the pyramid stays nearly symmetric; with
    ``hollow`` only the perimeter of each layer is used (a pyramid shell). N = 5 gives the
    paper's five-quad Pyramid: a square of side ``spacing`` and an apex above its centre.
    """
    n = _check_count(num_quads)
    spacing = _check_positive("spacing", spacing)
    dz = spacing / np.sqrt(2.0)
    points = []
    k = 1
    while len(points) < n:
        offsets = (np.arange(k) - (k - 1) / 2) * spacing
        xx, yy = np.meshgrid(offsets, offsets, indexing="ij")
        layer = np.stack([xx.ravel(), yy.ravel()], axis=1)
        if hollow and k > 2:
            edge = (np.abs(np.abs(layer) - offsets.max()) < 1e-9 * spacing).any(axis=1)
            layer = layer[edge]
        # Closest to the axis first; ties broken by angle for a deterministic, balanced fill.
        order = np.lexsort((np.arctan2(layer[:, 1], layer[:, 0]), np.round(np.hypot(*layer.T) / spacing, 9)))
        layer = layer[order][: n - len(points)]
        z = -(k - 1) * dz
        points.extend((x, y, z) for x, y in layer)
        k += 1
    return _centred(np.array(points))


def sphere_points(num_quads, spacing, radius=None):
    """``num_quads`` points spread over a sphere shell (Fibonacci lattice).

    Without ``radius`` the sphere is the smallest Fibonacci sphere whose closest pair is
    ``spacing`` apart; with ``radius`` the closest pair must reach ``spacing`` or ValueError.
    """
    n = _check_count(num_quads, 2)
    spacing = _check_positive("spacing", spacing)
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + np.sqrt(5.0)) * i
    rho = np.sqrt(1 - z ** 2)
    unit = np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
    dmin, _, _ = min_pairwise_distance(unit)
    needed = spacing / dmin
    if radius is None:
        radius = needed
    radius = _check_positive("radius", radius)
    if radius < needed * (1 - _SPACING_RTOL):
        raise ValueError(f"sphere: radius {radius:g} m puts {n} points closer than spacing "
                         f"{spacing:g} m (need radius >= {needed:.4g} m)")
    return _centred(unit * radius)


# ----------------------------------------------------------------------------------- text

def text_polygons(text, family="DejaVu Sans", weight="bold"):
    """Closed glyph outlines of ``text`` at font size 1 (font units, baseline at y = 0).

    Returns a list of ``(K, 2)`` polygons; a point is inside the text when it is inside an odd
    number of them (even-odd rule, which handles holes such as in "O" or "B").
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"text: expected a non-empty string, got {text!r}")
    path = TextPath((0, 0), text, size=1.0, prop=FontProperties(family=family, weight=weight))
    polygons = [np.asarray(p, dtype=float) for p in path.to_polygons(closed_only=True)]
    return [p for p in polygons if len(p) >= 3]


def inside_polygons(points, polygons):
    """Even-odd inside test of ``points`` ``(M, 2)`` against ``polygons`` -> bool ``(M,)``."""
    points = np.asarray(points, dtype=float)
    inside = np.zeros(len(points), dtype=bool)
    for polygon in polygons:
        inside ^= Path(polygon).contains_points(points)
    return inside


def farthest_point_sample(candidates, count, start_index):
    """Indices ``(count,)`` of rows of ``candidates`` ``(M, d)`` picked greedily, each the
    farthest from those picked before (ties: the lowest index), starting at ``start_index``.

    The greedy loop is O(count x M): 25 million distances for 5000 quads, 1.2 s as numpy calls,
    0.05 s as the compiled kernel (drake_vrb.math.compiled), which does the same arithmetic, so
    both give the same indices."""
    candidates = np.ascontiguousarray(candidates, dtype=float)
    if compiled.ENABLED:
        return _farthest_point_kernel(candidates, int(count), int(start_index))
    chosen = np.empty(count, dtype=np.int64)
    chosen[0] = start_index
    squared = ((candidates - candidates[start_index]) ** 2).sum(axis=1)
    for k in range(1, count):
        chosen[k] = int(np.argmax(squared))
        delta = candidates - candidates[chosen[k]]
        np.minimum(squared, np.einsum("ij,ij->i", delta, delta), out=squared)
    return chosen


@compiled.kernel(types.int64[::1](compiled.IN2, types.int64, types.int64))
def _farthest_point_kernel(candidates, count, start_index):
    m, d = candidates.shape
    chosen = np.empty(count, dtype=np.int64)
    chosen[0] = start_index
    squared = np.empty(m)
    for i in range(m):
        total = 0.0
        for c in range(d):
            delta = candidates[i, c] - candidates[start_index, c]
            total += delta * delta
        squared[i] = total
    for k in range(1, count):
        best = 0
        for i in range(1, m):
            if squared[i] > squared[best]:
                best = i
        chosen[k] = best
        for i in range(m):
            total = 0.0
            for c in range(d):
                delta = candidates[i, c] - candidates[best, c]
                total += delta * delta
            if total < squared[i]:
                squared[i] = total
    return chosen


def _hex_lattice(lo, hi, pitch, offset):
    """Triangular-lattice points (nearest neighbours exactly ``pitch`` apart) covering [lo, hi]."""
    row = pitch * np.sqrt(3.0) / 2
    ys = np.arange(lo[1] - row + offset[1] * row, hi[1] + row, row)
    points = []
    for k, y in enumerate(ys):
        shift = (0.5 * pitch if k % 2 else 0.0) + offset[0] * pitch
        xs = np.arange(lo[0] - pitch + shift, hi[0] + pitch, pitch)
        points.append(np.stack([xs, np.full_like(xs, y)], axis=1))
    return np.concatenate(points)


def _lloyd(inside_grid, seeds, iterations):
    """Lloyd relaxation of ``seeds`` ``(count, 2)`` over the grid points ``inside_grid``.

    k-means over the grid points (a discrete centroidal Voronoi tessellation); each centre is
    finally snapped to the nearest grid point of its own cell, so every point stays inside.
    """
    count = len(seeds)
    centres = np.array(seeds, dtype=float)
    for _ in range(iterations):
        _, owner = cKDTree(centres).query(inside_grid)
        weight = np.bincount(owner, minlength=count)
        new = np.stack([np.bincount(owner, inside_grid[:, c], minlength=count) for c in range(2)], axis=1)
        occupied = weight > 0
        centres[occupied] = new[occupied] / weight[occupied, None]
    distance, owner = cKDTree(centres).query(inside_grid)
    # Per cell, the member grid point nearest to its centre (first after sorting by distance).
    order = np.lexsort((distance, owner))
    first = np.ones(len(order), dtype=bool)
    first[1:] = owner[order][1:] != owner[order][:-1]
    snapped = centres.copy()  # a cell without members (rare) keeps its centre, snapped below
    snapped[owner[order][first]] = inside_grid[order][first]
    empty = np.setdiff1d(np.arange(count), owner)
    if len(empty):
        snapped[empty] = inside_grid[cKDTree(inside_grid).query(centres[empty])[1]]
    return snapped


def text_points(text, num_quads, spacing, height=None, plane="xy", family="DejaVu Sans",
                weight="bold", method="auto", grid_per_spacing=6, iterations=12, return_outline=False):
    """Exactly ``num_quads`` points spread evenly over the glyphs of ``text``, >= ``spacing`` apart.

    Args:
        text: any string (matplotlib's TextPath draws it with ``family``/``weight``).
        num_quads: N.
        spacing: minimum distance between points (m).
        height: text scale in metres per font unit (about the capital-letter height / 0.73).
            ``None`` picks the smallest scale at which N points fit at ``spacing``; a given value
            raises ValueError when they do not fit.
        plane: 'xy' (default): glyph x -> VRB +x, glyph y -> VRB +y, so the text reads normally
            in a top view (x right, y up), as the paper's Fig. 7 shows its letters from above;
            'xz': upright in the vertical x-z plane (glyph y -> VRB +z).
        method: 'relax' (farthest-point seeds + Lloyd relaxation: the most even, stroke-
            following spread, about 1 s for 200 points), 'lattice' (a clipped triangular
            lattice: fast for thousands of points), or 'auto' (relax up to 500 points).
        grid_per_spacing: candidate grid resolution for 'relax' (grid cells per ``spacing``).
        iterations: Lloyd iterations for 'relax'.
        return_outline: also return the glyph polygons in the same frame (list of ``(K, 2)``
            arrays in the text plane's coordinates, i.e. (x, y) or (x, z)).

    Returns:
        ``(N, 3)`` points with centroid at the origin (and the outline if requested).
    """
    n = _check_count(num_quads)
    spacing = _check_positive("spacing", spacing)
    if plane not in ("xy", "xz"):
        raise ValueError(f"plane: expected 'xy' or 'xz', got {plane!r}")
    unit_polygons = text_polygons(text, family, weight)
    if not unit_polygons:
        raise ValueError(f"text {text!r}: no glyph outlines (only spaces or unsupported characters?)")
    lo = np.min([p.min(axis=0) for p in unit_polygons], axis=0)
    hi = np.max([p.max(axis=0) for p in unit_polygons], axis=0)
    # Glyph area at font size 1, from a fine grid.
    probe = 300
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], probe), np.linspace(lo[1], hi[1], probe))
    fraction = inside_polygons(np.stack([gx.ravel(), gy.ravel()], axis=1), unit_polygons).mean()
    unit_area = fraction * np.prod(hi - lo)
    if method == "auto":
        method = "relax" if n <= 500 else "lattice"
    if method not in ("relax", "lattice"):
        raise ValueError(f"method: expected 'auto', 'relax' or 'lattice', got {method!r}")
    if method == "relax":
        # Farthest-point seeds + Lloyd over a fine grid inside the glyphs, at the smallest scale
        # (from a little above hexagonal packing, 0.866 d^2 per point, up) where the relaxed
        # points respect `spacing`. Even, stroke-following spread; O(N x grid) per try.
        scales = np.sqrt(1.1 * n * spacing ** 2 / unit_area) * 1.03 ** np.arange(80)
    else:
        # A triangular lattice of pitch `spacing` clipped by the glyphs at the smallest scale
        # that holds N lattice points (best of 6 lattice offsets); extras are dropped by
        # farthest-point order. Guaranteed spacing, fast for thousands of points.
        scales = np.sqrt(0.866 * n * spacing ** 2 / unit_area) * 0.97 * 1.01 ** np.arange(300)
    if height is not None:
        scales = [_check_positive("height", height)]
    offsets = [(ox, oy) for ox in (0.0, 1 / 3, 2 / 3) for oy in (0.0, 0.5)]
    best = 0.0
    for scale in scales:
        if method == "lattice":
            lattice = max((lat[inside_polygons(lat / scale, unit_polygons)]
                           for lat in (_hex_lattice(lo * scale, hi * scale, spacing, o) for o in offsets)), key=len)
            best = max(best, len(lattice))
            if len(lattice) < n:
                continue
            xy = lattice[farthest_point_sample(lattice, n, int(np.argmin(lattice.sum(axis=1))))]
        else:
            cell = spacing / grid_per_spacing
            gx, gy = np.meshgrid(np.arange(lo[0] * scale, hi[0] * scale + cell, cell),
                                 np.arange(lo[1] * scale, hi[1] * scale + cell, cell))
            grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
            grid = grid[inside_polygons(grid / scale, unit_polygons)]
            if len(grid) < n:
                continue
            seeds = grid[farthest_point_sample(grid, n, int(np.argmin(grid.sum(axis=1))))]
            xy = _lloyd(grid, seeds, iterations)
            dmin = min_pairwise_distance(xy)[0]
            best = max(best, dmin)
            if dmin < spacing * (1 - _SPACING_RTOL):
                continue
        centroid = xy.mean(axis=0)
        xy = xy - centroid
        points = np.zeros((n, 3))
        points[:, 0] = xy[:, 0]
        points[:, 1 if plane == "xy" else 2] = xy[:, 1]
        if return_outline:
            return points, [p * scale - centroid for p in unit_polygons]
        return points
    if height is None:
        raise ValueError(f"text {text!r}: could not place {n} points {spacing:g} m apart at any "
                         f"scale up to {scales[-1]:.4g} m per font unit")
    found = f"room for {int(best)} points" if method == "lattice" else f"closest pair {best:.4g} m"
    raise ValueError(f"text {text!r}: {n} points do not fit {spacing:g} m apart at height "
                     f"{height:g} m per font unit ({found}); increase height "
                     f"or leave it unset to size the text automatically")
