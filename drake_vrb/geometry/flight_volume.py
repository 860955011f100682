"""The flight volume: the ground, an optional ceiling and horizontal fences, as the autopilots
know them (PX4 ``GF_MAX_VER_DIST`` and fence items ``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION``
/ ``_EXCLUSION``, ``_CIRCLE_INCLUSION`` / ``_EXCLUSION``; ArduPilot ``FENCE_ALT_MIN``,
``FENCE_ALT_MAX``, ``FENCE_RADIUS``, ``FENCE_MARGIN``), made of convex shapes the safety layer
certifies like any obstacle (:func:`volume_shapes`):

* the ground (on by default, at ``ground_height``) and the ceiling are half-spaces;
* the inclusion zone -- a polygon or a circle the swarm must stay inside -- is the half-spaces
  beyond its edges; a circle is certified as its inscribed polygon (at most ``CIRCLE_SAGITTA``
  inside the circle), a non-convex polygon as the half-spaces of its convex hull plus its
  pockets (the hull minus the polygon) as prisms;
* each exclusion polygon is a union of convex prisms (ear clipping, then Hertel and Mehlhorn's
  merge of triangles into convex pieces); each exclusion circle a vertical cylinder.

Everything is kept ``margin`` (the safety layer's obstacle margin plus the volume's own
``margin``, like ``FENCE_MARGIN``) from every boundary; :func:`check_inside` says which
boundary a point violates.
"""

import dataclasses
import math

import numpy as np

from drake_vrb.geometry.queries import distance_matrix
from drake_vrb.geometry.shapes import ShapeSpec, cylinder_specs, pack, rotation_to
from drake_vrb.math.checks import check_coordinates, check_non_negative

CIRCLE_SAGITTA = 0.02   # m, the most an inscribed polygon of a circle fence lies inside the circle
MAX_CIRCLE_SIDES = 64


@dataclasses.dataclass
class FenceZone:
    """A horizontal fence zone: ``polygon`` ``[[x, y], ...]`` (world, m; >= 3 vertices, either
    orientation, not self-intersecting), or a circle ``center`` [x, y] with ``radius`` (m)."""

    polygon: list[list[float]] = dataclasses.field(default_factory=list)
    center: list[float] = dataclasses.field(default_factory=list)
    radius: float = 0.0


@dataclasses.dataclass
class FlightVolume:
    """The volume the swarm flies in (scenario key ``flight_volume``; world frame, m).

    Attributes:
        ground: keep every quad above the ground plane z = ``ground_height``.
        ground_height: m.
        ceiling: m, the highest z (0, the default: no ceiling, as PX4's GF_MAX_VER_DIST).
        inclusion: a FenceZone to stay inside (none when it has neither polygon nor radius).
        exclusions: FenceZones to stay out of.
        margin: m kept from every boundary beyond the safety layer's obstacle margin (as
            ArduPilot's FENCE_MARGIN).
    """

    ground: bool = True
    ground_height: float = 0.0
    ceiling: float = 0.0
    inclusion: FenceZone = dataclasses.field(default_factory=FenceZone)
    exclusions: list[FenceZone] = dataclasses.field(default_factory=list)
    margin: float = 0.0

    def __post_init__(self):
        check_non_negative(self.margin, "flight_volume.margin")
        if self.ceiling and self.ground and self.ceiling <= self.ground_height:
            raise ValueError(f"flight_volume.ceiling: expected above ground_height ({self.ground_height}), "
                             f"got {self.ceiling}")
        for name, zone in [("inclusion", self.inclusion)] + [
                (f"exclusions[{k}]", zone) for k, zone in enumerate(self.exclusions)]:
            zone_shape(zone, f"flight_volume.{name}", optional=name == "inclusion")


def zone_shape(zone, where, optional=False):
    """``("polygon", (P, 2) counter-clockwise)``, ``("circle", (center (2,), radius))`` or
    ``(None, None)`` (an empty inclusion); ValueError naming ``where`` otherwise."""
    has_polygon, has_circle = bool(zone.polygon), bool(zone.center) or zone.radius != 0.0
    if not has_polygon and not has_circle:
        if optional:
            return None, None
        raise ValueError(f"{where}: expected a polygon [[x, y], ...] or a center [x, y] and a radius")
    if has_polygon and has_circle:
        raise ValueError(f"{where}: expected a polygon or a circle (center and radius), not both")
    if has_circle:
        if len(zone.center) != 2 or not zone.radius > 0:
            raise ValueError(f"{where}: a circle needs center [x, y] and a positive radius, got "
                             f"center {zone.center} and radius {zone.radius}")
        check_coordinates(zone.center, f"{where}.center")
        return "circle", (np.asarray(zone.center, float), float(zone.radius))
    polygon = np.asarray(zone.polygon, float)
    if polygon.ndim != 2 or polygon.shape[1] != 2 or len(polygon) < 3:
        raise ValueError(f"{where}.polygon: expected at least 3 vertices [x, y], got {zone.polygon}")
    check_coordinates(polygon, f"{where}.polygon")
    if not np.all(np.isfinite(polygon)):
        raise ValueError(f"{where}.polygon: expected finite numbers")
    area = signed_area(polygon)
    if abs(area) < 1e-6:
        raise ValueError(f"{where}.polygon: the vertices enclose no area")
    if self_intersects(polygon):
        raise ValueError(f"{where}.polygon: the edges cross each other (expected a simple polygon)")
    return "polygon", polygon if area > 0 else polygon[::-1].copy()


def signed_area(polygon):
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def self_intersects(polygon):
    """True if two non-adjacent edges of the closed polygon ``(P, 2)`` meet."""
    n = len(polygon)
    for i in range(n):
        a, b = polygon[i], polygon[(i + 1) % n]
        for j in range(i + 2, n):
            if (j + 1) % n == i:
                continue
            c, d = polygon[j], polygon[(j + 1) % n]
            d1, d2 = _cross(c, d, a), _cross(c, d, b)
            d3, d4 = _cross(a, b, c), _cross(a, b, d)
            if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 * d2 <= 0 and d3 * d4 <= 0:
                return True
    return False


def convex_pieces(polygon):
    """Convex counter-clockwise pieces ``[(P_i, 2), ...]`` whose union is the simple
    counter-clockwise ``polygon``: ear clipping, then Hertel and Mehlhorn's greedy merge (drop a
    diagonal while both of its ends stay convex; at most 4 x the fewest pieces)."""
    if is_convex(polygon):
        return [polygon]
    index = list(range(len(polygon)))
    triangles = []
    while len(index) > 3:
        for k in range(len(index)):
            i, j, m = index[k - 1], index[k], index[(k + 1) % len(index)]
            a, b, c = polygon[i], polygon[j], polygon[m]
            if _cross(a, b, c) <= 1e-12:
                continue
            others = [polygon[v] for v in index if v not in (i, j, m)]
            if any(_cross(a, b, p) >= 0 and _cross(b, c, p) >= 0 and _cross(c, a, p) >= 0 for p in others):
                continue
            triangles.append([i, j, m])
            del index[k]
            break
        else:
            raise ValueError("polygon: could not be triangulated (is it simple?)")
    triangles.append(index)
    pieces = [list(t) for t in triangles]
    merged = True
    while merged:
        merged = False
        for a in range(len(pieces)):
            for b in range(a + 1, len(pieces)):
                joined = _join(pieces[a], pieces[b])
                if joined is not None and is_convex(polygon[joined]):
                    pieces[a] = joined
                    del pieces[b]
                    merged = True
                    break
            if merged:
                break
    return [polygon[p] for p in pieces]


def _join(p, q):
    """The polygon (vertex indices) of two counter-clockwise pieces sharing one edge, or None."""
    for s in range(len(p)):
        u, v = p[s], p[(s + 1) % len(p)]
        for t in range(len(q)):
            if q[t] == v and q[(t + 1) % len(q)] == u:
                rest = [q[(t + 2 + k) % len(q)] for k in range(len(q) - 2)]
                return p[:s + 1] + rest + p[s + 1:]
    return None


def is_convex(polygon):
    n = len(polygon)
    return all(_cross(polygon[i], polygon[(i + 1) % n], polygon[(i + 2) % n]) >= -1e-12 for i in range(n))


def hull_indices(polygon):
    """Indices of the convex hull's vertices of a counter-clockwise simple polygon, in order."""
    order = sorted(range(len(polygon)), key=lambda i: (polygon[i][0], polygon[i][1]))
    lower, upper = [], []
    for i in order:
        while len(lower) >= 2 and _cross(polygon[lower[-2]], polygon[lower[-1]], polygon[i]) <= 1e-12:
            lower.pop()
        lower.append(i)
    for i in reversed(order):
        while len(upper) >= 2 and _cross(polygon[upper[-2]], polygon[upper[-1]], polygon[i]) <= 1e-12:
            upper.pop()
        upper.append(i)
    hull = lower[:-1] + upper[:-1]
    start = hull.index(min(hull))
    return hull[start:] + hull[:start]


def circle_polygon(center, radius):
    """The inscribed regular polygon (counter-clockwise) of a circle, its sides such that it
    lies at most CIRCLE_SAGITTA inside (at least 8, at most MAX_CIRCLE_SIDES)."""
    sides = math.ceil(math.pi / math.acos(max(1.0 - CIRCLE_SAGITTA / radius, -1.0)))
    sides = int(min(max(sides, 8), MAX_CIRCLE_SIDES))
    angle = 2.0 * np.pi * np.arange(sides) / sides
    return center + radius * np.stack([np.cos(angle), np.sin(angle)], 1)


def _wall(a, b, name):
    """The half-space beyond the edge a -> b of a counter-clockwise zone (outside is on its right)."""
    edge = b - a
    outward = np.array([edge[1], -edge[0], 0.0]) / math.hypot(edge[0], edge[1])
    return ShapeSpec("half_space", np.array([a[0], a[1], 0.0]), rotation_to(-outward), np.zeros(3), name=name)


def volume_shapes(volume):
    """``(shapes [ShapeSpec], cylinders (C, 3) [x, y, radius])`` of a FlightVolume."""
    shapes, cylinders = [], []
    if volume.ground:
        shapes.append(ShapeSpec("half_space", np.array([0.0, 0.0, volume.ground_height]), np.eye(3), np.zeros(3),
                                name="ground"))
    if volume.ceiling:
        shapes.append(ShapeSpec("half_space", np.array([0.0, 0.0, volume.ceiling]), np.diag([1.0, -1.0, -1.0]),
                                np.zeros(3), name="ceiling"))
    kind, value = zone_shape(volume.inclusion, "flight_volume.inclusion", optional=True)
    if kind is not None:
        polygon = circle_polygon(*value) if kind == "circle" else value
        hull = hull_indices(polygon)
        for k, i in enumerate(hull):
            shapes.append(_wall(polygon[i], polygon[hull[(k + 1) % len(hull)]], f"fence edge {k}"))
        for k, i in enumerate(hull):      # pockets of a non-convex inclusion: the hull minus the polygon
            j = hull[(k + 1) % len(hull)]
            chain = [(i + m) % len(polygon) for m in range(((j - i) % len(polygon)) + 1)]
            if len(chain) > 2:
                pocket = polygon[chain][::-1]      # the chain runs clockwise round the pocket
                for piece in convex_pieces(pocket):
                    shapes.append(_prism(piece, f"fence pocket {k}"))
    for z, zone in enumerate(volume.exclusions):
        kind, value = zone_shape(zone, f"flight_volume.exclusions[{z}]")
        if kind == "circle":
            cylinders.append([*value[0], value[1]])
        else:
            shapes += [_prism(piece, f"exclusion {z}") for piece in convex_pieces(value)]
    return shapes, np.array(cylinders, float).reshape(-1, 3)


def _prism(piece, name):
    centre = piece.mean(axis=0)
    return ShapeSpec("prism", np.array([centre[0], centre[1], 0.0]), np.eye(3), np.zeros(3), piece - centre,
                     name=name)


def check_inside(volume, points, margin, where="flight_volume", vertical=True):
    """Raise ValueError naming the boundary if a point of ``points`` ``(N, 3)`` (world, m) is
    not at least ``margin`` (m; plus the volume's own margin) inside the volume;
    ``vertical=False`` leaves out the ground (vehicles standing on it)."""
    points = np.asarray(points, float).reshape(-1, 3)
    margin = margin + volume.margin
    shapes, cylinders = volume_shapes(dataclasses.replace(volume, ground=volume.ground and vertical))
    shapes += cylinder_specs(cylinders)
    if not shapes or not len(points):
        return
    distance = distance_matrix(pack(shapes), points)
    i, k = np.unravel_index(np.argmin(distance), distance.shape)
    if distance[i, k] < margin:
        name = shapes[k].name.replace("cylinder", "exclusion circle")
        key = {"ground": "ground_height", "ceiling": "ceiling"}.get(name, "inclusion" if "fence" in name else
                                                                     "exclusions")
        at = f"quad {i} at ({points[i, 0]:.3f}, {points[i, 1]:.3f}, {points[i, 2]:.3f})"
        where_it_is = (f"is inside the {name}" if distance[i, k] <= 0 else
                       f"is {distance[i, k]:.3f} m from the {name}, within the margin {margin:.3f} m")
        raise ValueError(f"{where}.{key}: {at} {where_it_is}")
