"""Obstacle shapes: what a scenario names, as Drake shapes and as one packed table.

Every obstacle is a convex shape (a non-convex obstacle is several of them; a mesh is its
convex hull, as Drake's ``Convex`` takes it). The fields, the safety layer and the monitors
need two numbers of a shape O at run time, both exact closed forms here (compiled:
:mod:`drake_vrb.geometry.kernels`) and both checked against Drake's SceneGraph:

* its signed distance and the gradient at a point (Drake's
  ``QueryObject.ComputeSignedDistanceToPoint``), which picks the direction a quad is pushed
  and certified along;
* its support function ``h(u) = max_{o in O} u . o``, which the safety layer's certificates
  rest on: the half-space ``{x : u . x >= h(u) + margin}`` lies outside O inflated by the
  margin for ANY unit u, so a certificate never depends on how accurately the distance was
  found (Drake's ellipsoid distance is iterative, good to about 3e-5 m; the support function
  is exact).

Kinds (:data:`KINDS`): the paper's infinitely tall ``vertical_cylinder`` (the existing
``obstacles: [{center, radius}]``), and Drake's ``sphere``, ``box``, ``capsule``,
``cylinder`` (finite, any axis), ``ellipsoid``, ``half_space`` and ``convex`` (points or an
OBJ mesh: its convex hull), plus ``prism``: a convex polygon extruded infinitely upwards and
downwards, which the flight volume's fence polygons are made of.

The table (:func:`pack`) holds one row of :data:`ROW` floats per shape: the kind, the pose
``X_WO`` (origin ``p_WO`` and ``R_WO``, row-major), the sizes, an inflation (m, added to the
support function: a fence's margin, a failed quad's keep-out), the offsets of a convex shape's
hull in shared ``vertices`` ``(V, 3)``, ``triangles`` ``(T, 3)`` and ``planes`` ``(F, 4)``
arrays (the shape's own frame O; ``n . q <= d`` inside) and, for a moving shape, its motion
over a horizon (:func:`set_motion`). Vertically infinite kinds are certified only along
horizontal directions (their support is infinite otherwise).
"""

import dataclasses

import numpy as np
from pydrake.geometry import Box, Capsule, Convex, Cylinder, Ellipsoid, HalfSpace, Sphere
from pydrake.math import RigidTransform, RotationMatrix

KINDS = ("vertical_cylinder", "sphere", "box", "capsule", "cylinder", "ellipsoid", "half_space", "convex",
         "prism")
(VERTICAL_CYLINDER, SPHERE, BOX, CAPSULE, CYLINDER, ELLIPSOID, HALF_SPACE, CONVEX, PRISM) = range(len(KINDS))
VERTICAL_KINDS = (VERTICAL_CYLINDER, PRISM)

# Columns of a table row.
KIND, ORIGIN, ROTATION, SIZE, INFLATION, BOUND = 0, 1, 4, 13, 16, 17
VERTEX_FIRST, VERTEX_COUNT, TRIANGLE_FIRST, TRIANGLE_COUNT, PLANE_FIRST, PLANE_COUNT = range(18, 24)
# A moving shape's reach over the next HORIZON seconds (:func:`set_motion`): VELOCITY v (3),
# nominal ACCELERATION a (3), SPREAD (m, what a bounded acceleration error adds), CAP (m, the
# most any point can travel), REACH (m, a bound of the whole motion term) and PLANAR (1: it
# moves only horizontally, as a person or a ground vehicle).
VELOCITY, ACCELERATION, HORIZON, SPREAD, CAP, REACH, PLANAR = 24, 27, 30, 31, 32, 33, 34
ROW = 35

# The sizes each kind takes (m), in the order of its SIZE columns.
SIZES = {"vertical_cylinder": ("radius",), "sphere": ("radius",), "box": ("size",),
         "capsule": ("radius", "length"), "cylinder": ("radius", "length"), "ellipsoid": ("semi_axes",),
         "half_space": (), "convex": (), "prism": ()}


@dataclasses.dataclass(frozen=True)
class ShapeSpec:
    """One convex obstacle shape, resolved: ``kind`` (a :data:`KINDS` entry), ``p_WO`` ``(3,)``
    and ``R_WO`` ``(3, 3)`` its pose (world, m), ``size`` ``(3,)`` (m; meaning per kind, below),
    ``points`` ``(P, 3)`` in the frame O for ``convex`` (its convex hull is the shape) and
    ``(P, 2)`` for ``prism`` (a convex polygon, counter-clockwise), ``name`` for messages.

    ``size``: vertical_cylinder, sphere ``[radius, 0, 0]``; box ``[x, y, z]`` full side lengths
    (Drake's ``Box``); capsule and cylinder ``[radius, length, 0]`` along the frame's z axis
    (Drake's: length of the cylindrical part); ellipsoid ``[a, b, c]`` semi-axes; half_space:
    the solid is ``z <= 0`` in the frame O (Drake's ``HalfSpace``), so its outward normal is
    ``R_WO`` z.
    """

    kind: str
    p_WO: np.ndarray
    R_WO: np.ndarray
    size: np.ndarray
    points: np.ndarray = None
    name: str = ""

    @property
    def code(self):
        return KINDS.index(self.kind)

    @property
    def vertical(self):
        return self.code in VERTICAL_KINDS


def rotation_to(axis):
    """A rotation whose z axis is the unit ``axis`` ``(3,)`` (the shortest turn from +z)."""
    z = np.asarray(axis, float) / np.linalg.norm(axis)
    if z[2] < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    v = np.array([-z[1], z[0], 0.0])
    c = z[2]
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def convex_hull(points):
    """``(vertices (V, 3), triangles (T, 3), planes (F, 4))`` of the convex hull of ``points``
    ``(P, 3)``: Drake's own hull (``Convex.GetConvexHull``, as SceneGraph takes it), its polygons
    fanned into triangles, and one plane ``n . q <= d`` per polygon (``n`` outward, unit)."""
    hull = Convex(np.asarray(points, float).T.copy(), "hull").GetConvexHull()
    vertices = np.array([hull.vertex(i) for i in range(hull.num_vertices())], float)
    triangles, planes = [], []
    for f in range(hull.num_faces()):
        face = hull.element(f)
        ids = [face.vertex(k) for k in range(face.num_vertices())]
        triangles += [(ids[0], ids[k], ids[k + 1]) for k in range(1, len(ids) - 1)]
        normal = np.asarray(hull.face_normal(f), float)
        planes.append([*normal, float(normal @ vertices[ids[0]])])
    return vertices, np.array(triangles, np.int64), np.array(planes, float)


def polygon_planes(polygon):
    """``(F, 4)`` planes ``n . q <= d`` (n horizontal, outward) of a convex counter-clockwise
    polygon ``(P, 2)``."""
    polygon = np.asarray(polygon, float)
    edge = np.roll(polygon, -1, axis=0) - polygon
    normal = np.stack([edge[:, 1], -edge[:, 0]], 1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return np.c_[normal, np.zeros(len(polygon)), np.einsum("pd,pd->p", normal, polygon)]


def bounding_radius(spec):
    """m: every point of the shape is within this of ``p_WO`` (horizontally for vertical kinds;
    inf for a half-space)."""
    s = spec.size
    if spec.kind in ("vertical_cylinder", "sphere"):
        return float(s[0])
    if spec.kind == "box":
        return float(0.5 * np.linalg.norm(s))
    if spec.kind == "capsule":
        return float(s[0] + 0.5 * s[1])
    if spec.kind == "cylinder":
        return float(np.hypot(s[0], 0.5 * s[1]))
    if spec.kind == "ellipsoid":
        return float(np.max(s))
    if spec.kind in ("convex", "prism"):
        return float(np.linalg.norm(spec.points, axis=1).max())
    return np.inf


@dataclasses.dataclass(frozen=True)
class ShapeTable:
    """The packed shapes (module docstring): ``rows`` ``(K, ROW)``, ``vertices`` ``(V, 3)``,
    ``triangles`` ``(T, 3)`` (indices into vertices), ``planes`` ``(F, 4)``; all C-contiguous
    for the compiled kernels. ``names`` ``(K,)`` for messages."""

    rows: np.ndarray
    vertices: np.ndarray
    triangles: np.ndarray
    planes: np.ndarray
    names: tuple = ()

    def __len__(self):
        return self.rows.shape[0]

    @property
    def kinds(self):
        return self.rows[:, KIND].astype(int)

    def with_rows(self, rows):
        """The same hulls with new rows (poses, inflations) -- for moving shapes."""
        return dataclasses.replace(self, rows=np.ascontiguousarray(rows, float))


def set_motion(rows, k, velocity, acceleration, horizon, spread=0.0, cap=np.inf, planar=False):
    """Give row k of ``rows`` a motion over the next ``horizon`` s: every point moves by
    ``velocity s + acceleration s^2 / 2`` plus at most ``spread`` m (bounded error) and never
    more than ``cap`` m -- horizontally only if ``planar``. The support function then bounds the
    shape over the whole horizon (the swept set: ``h(u) + min(max_s u . (v s + a s^2/2) +
    spread |u'|, cap |u'|)``, u' = u, or its horizontal part if planar)."""
    v, a = np.asarray(velocity, float), np.asarray(acceleration, float)
    rows[k, VELOCITY:VELOCITY + 3], rows[k, ACCELERATION:ACCELERATION + 3] = v, a
    rows[k, HORIZON], rows[k, SPREAD], rows[k, CAP], rows[k, PLANAR] = horizon, spread, cap, float(planar)
    rows[k, REACH] = min(np.linalg.norm(v) * horizon + 0.5 * np.linalg.norm(a) * horizon ** 2 + spread, cap)


def pack(specs):
    """The :class:`ShapeTable` of ``specs`` (a sequence of :class:`ShapeSpec`)."""
    rows = np.zeros((len(specs), ROW))
    vertices, triangles, planes = [np.zeros((0, 3))], [np.zeros((0, 3), np.int64)], [np.zeros((0, 4))]
    counts = [0, 0, 0]
    for k, spec in enumerate(specs):
        row = rows[k]
        row[KIND] = spec.code
        row[ORIGIN:ORIGIN + 3] = spec.p_WO
        row[ROTATION:ROTATION + 9] = np.asarray(spec.R_WO, float).reshape(9)
        row[SIZE:SIZE + 3] = spec.size
        row[BOUND] = bounding_radius(spec)
        if spec.kind in ("convex", "prism"):
            if spec.kind == "convex":
                v, t, p = convex_hull(spec.points)
            else:
                v = np.c_[spec.points, np.zeros(len(spec.points))]
                t, p = np.zeros((0, 3), np.int64), polygon_planes(spec.points)
            row[VERTEX_FIRST:PLANE_COUNT + 1] = [counts[0], len(v), counts[1], len(t), counts[2], len(p)]
            vertices.append(v)
            triangles.append(t + counts[0])
            planes.append(p)
            counts = [counts[0] + len(v), counts[1] + len(t), counts[2] + len(p)]
    return ShapeTable(rows, np.ascontiguousarray(np.concatenate(vertices)),
                      np.ascontiguousarray(np.concatenate(triangles)), np.ascontiguousarray(np.concatenate(planes)),
                      tuple(spec.name for spec in specs))


def cylinder_specs(cylinders):
    """Vertical cylinders ``(K, 3)`` rows ``[x, y, radius]`` as ShapeSpecs."""
    return [ShapeSpec("vertical_cylinder", np.array([x, y, 0.0]), np.eye(3), np.array([r, 0.0, 0.0]),
                      name=f"cylinder {k}") for k, (x, y, r) in enumerate(np.asarray(cylinders, float).reshape(-1, 3))]


def drake_shape(spec, height=20.0):
    """The Drake ``Shape`` of ``spec`` and the pose ``X_WG`` (RigidTransform) to register it at.
    Vertically infinite kinds become ``height`` m tall (centred on z = height / 2 - 1) for
    drawing and for SceneGraph's queries; the table keeps them infinite."""
    s = spec.size
    pose = RigidTransform(RotationMatrix(np.asarray(spec.R_WO, float)), np.asarray(spec.p_WO, float))
    if spec.kind == "vertical_cylinder":
        return Cylinder(float(s[0]), height), RigidTransform([spec.p_WO[0], spec.p_WO[1], 0.5 * height - 1.0])
    if spec.kind == "prism":
        z = np.array([-1.0, height - 1.0])
        points = np.concatenate([np.c_[spec.points, np.full(len(spec.points), zi)] for zi in z])
        return Convex(points.T.copy(), spec.name or "prism"), pose
    shape = {"sphere": lambda: Sphere(float(s[0])), "box": lambda: Box(*map(float, s)),
             "capsule": lambda: Capsule(float(s[0]), float(s[1])),
             "cylinder": lambda: Cylinder(float(s[0]), float(s[1])),
             "ellipsoid": lambda: Ellipsoid(*map(float, s)), "half_space": HalfSpace,
             "convex": lambda: Convex(np.asarray(spec.points, float).T.copy(), spec.name or "convex")}[spec.kind]()
    return shape, pose
