"""What the swarm flies among: the obstacles and the flight volume, grouped as the stages use them.

* ``cylinders`` ``(K, 3)`` rows ``[x, y, radius]``: the paper's vertical cylinders, which V1, V2
  and the monitors treat as the paper does (their arithmetic unchanged);
* ``shapes``: every other obstacle (Drake's shapes, meshes), each a convex ShapeSpec;
* ``boundaries``: the flight volume's pieces (ground, ceiling, fence walls and pockets,
  exclusion prisms and circles), grown by the volume's own margin;
* ``movers``: moving obstacles (:mod:`drake_vrb.geometry.movers`), and ``keep_outs``: rows
  held for quads that may fail (spheres, parked until a failure is detected);
* ``table``: all of them packed for the safety layer, cylinders first (so a cylinder's index
  is its row), then shapes, boundaries, movers and keep-outs.
"""

import dataclasses
import functools

import numpy as np
from scipy.spatial import ConvexHull

from drake_vrb.geometry.flight_volume import FlightVolume, volume_shapes
from drake_vrb.geometry.movers import PARKED, MovingRow
from drake_vrb.geometry.shapes import INFLATION, ROTATION, ShapeTable, cylinder_specs, pack
from drake_vrb.math.checks import as_obstacles

# Groups of table rows (``World.groups``).
OBSTACLE, GROUND, CEILING, FENCE, MOVER, KEEP_OUT = range(6)
GROUP_NAMES = ("obstacle", "ground", "ceiling", "fence", "mover", "keep-out")
BOUNDARY_GROUPS = (GROUND, CEILING, FENCE)
OBSTACLE_GROUPS = (OBSTACLE, MOVER)   # (a keep-out guards a failed quad, itself counted as a quad)


@dataclasses.dataclass(frozen=True, eq=False)
class World:
    """The obstacles and the flight volume of a run (module docstring)."""

    cylinders: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    shapes: tuple = ()
    volume: FlightVolume = None
    boundaries: tuple = ()
    movers: tuple = ()
    keep_outs: tuple = ()

    @classmethod
    def make(cls, cylinders=None, shapes=(), volume=None, movers=(), keep_outs=()):
        """``keep_outs``: ``(ShapeSpec, MovingRow)`` of the rows held for quads that may fail
        (parked far away until then)."""
        cylinders = np.zeros((0, 3)) if cylinders is None else np.asarray(cylinders, float).reshape(-1, 3)
        boundaries = ()
        if volume is not None:
            pieces, circles = volume_shapes(volume)
            circles = [dataclasses.replace(spec, name=f"exclusion circle {k}")
                       for k, spec in enumerate(cylinder_specs(circles))]
            boundaries = tuple(pieces + circles)
        return cls(cylinders, tuple(shapes), volume, boundaries, tuple(movers), tuple(keep_outs))

    @property
    def obstacle_shapes(self):
        """Every obstacle as a ShapeSpec: cylinders, then shapes."""
        return cylinder_specs(self.cylinders) + list(self.shapes)

    @property
    def specs(self):
        """Every row's ShapeSpec, movers and keep-outs at their parked or starting pose."""
        return self.obstacle_shapes + list(self.boundaries) + self._moving_specs()

    def _moving_specs(self):
        return ([dataclasses.replace(m.spec, p_WO=np.full(3, PARKED)) for m in self.movers]
                + [dataclasses.replace(spec, p_WO=np.full(3, PARKED)) for spec, _ in self.keep_outs])

    @property
    def first_mover(self):
        """The table row of the first mover (keep-outs follow the movers)."""
        return len(self.obstacle_shapes) + len(self.boundaries)

    @property
    def groups(self):
        """``(rows,)`` the group (OBSTACLE, GROUND, CEILING, FENCE, MOVER, KEEP_OUT) of each row."""
        named = {"ground": GROUND, "ceiling": CEILING}
        return np.array([OBSTACLE] * len(self.obstacle_shapes)
                        + [named.get(spec.name, FENCE) for spec in self.boundaries]
                        + [MOVER] * len(self.movers) + [KEEP_OUT] * len(self.keep_outs), int)

    @functools.cached_property
    def table(self):
        """Everything packed (cylinders, shapes, boundaries); boundaries grown by the volume's
        margin."""
        return self._pack(self.obstacle_shapes)

    @functools.cached_property
    def general_table(self):
        """The shapes and the boundaries without the cylinders (the fields' general path)."""
        return self._pack(list(self.shapes))

    @functools.cached_property
    def push_table(self):
        """The shapes V1 pushes the VRB from (the cylinders have the paper's own V1, the
        volume's planes the boundary limiter): the shapes and the fence pieces that are not
        planes."""
        return self._pack(list(self.shapes), [b for b in self.boundaries if b.kind != "half_space"], moving=False)

    def _pack(self, obstacles, boundaries=None, moving=True):
        boundaries = list(self.boundaries) if boundaries is None else boundaries
        table = pack(obstacles + boundaries + (self._moving_specs() if moving else []))
        if self.volume is not None and self.volume.margin and boundaries:
            rows = table.rows.copy()
            rows[len(obstacles):len(obstacles) + len(boundaries), INFLATION] = self.volume.margin
            table = table.with_rows(rows)
        return table

    @property
    def num_rows(self):
        return len(self.cylinders) + len(self.shapes) + len(self.boundaries) + len(self.movers) + len(self.keep_outs)

    def half_spaces(self):
        """``[(outward normal (3,), offset)]`` of the volume's half-spaces: free where
        ``normal . p >= offset`` (the volume's margin included)."""
        margin = self.volume.margin if self.volume is not None else 0.0
        return [(spec.R_WO[:, 2].copy(), float(spec.R_WO[:, 2] @ spec.p_WO) + margin)
                for spec in self.boundaries if spec.kind == "half_space"]

    def __bool__(self):
        return self.num_rows > 0

    @property
    def moving(self):
        """The :class:`~drake_vrb.geometry.movers.MovingRow` of each mover and keep-out, in
        table order (the order of ``obstacle_motion``)."""
        return [mover.moving_row() for mover in self.movers] + [row for _, row in self.keep_outs]

    def log_arrays(self):
        """The shapes other than the cylinders as plain arrays for ``log.npz``: ``shape_rows``
        ``(K, ROW)`` (the packed table: :mod:`drake_vrb.geometry.shapes` names its columns),
        ``shape_vertices`` ``(V, 3)``, ``shape_triangles`` ``(T, 3)``, ``shape_planes``
        ``(F, 4)``, ``shape_groups`` ``(K,)`` (0 obstacle, 1 ground, 2 ceiling, 3 fence) and
        ``shape_names`` ``(K,)``."""
        table = self.general_table
        return {"shape_rows": table.rows, "shape_vertices": table.vertices, "shape_triangles": table.triangles,
                "shape_planes": table.planes, "shape_groups": self.groups[len(self.cylinders):],
                "shape_names": np.array(table.names, dtype=str)}


LOG_ENTRIES = ("shape_rows", "shape_vertices", "shape_triangles", "shape_planes", "shape_groups", "shape_names")


def shapes_from_log(log):
    """``(ShapeTable, groups)`` of a log written with :meth:`World.log_arrays`, or None."""
    if "shape_rows" not in log or not len(log["shape_rows"]):
        return None
    arrays = [np.ascontiguousarray(log[f"shape_{name}"], np.int64 if name == "triangles" else float)
              for name in ("rows", "vertices", "triangles", "planes")]
    table = ShapeTable(*arrays, tuple(str(n) for n in log["shape_names"]))
    return table, np.asarray(log["shape_groups"], int)


def moving_from_log(log, shapes):
    """``(first row, MovingRows, motion (T, M, 12))`` of the moving rows of a log (the movers and
    the keep-outs: ``mover_motion``) and its ``shapes_from_log`` result, or None without any."""
    if shapes is None or "mover_motion" not in log:
        return None
    table, groups = shapes
    rows = np.flatnonzero(np.isin(groups, (MOVER, KEEP_OUT)))     # (the order of obstacle_motion)
    if not rows.size:
        return None
    moving = [MovingRow(table.rows[k, ROTATION:ROTATION + 9].reshape(3, 3), False, 0.0) for k in rows]
    return int(rows[0]), moving, np.asarray(log["mover_motion"], float)


def footprint(spec, height=None):
    """A closed outline ``(P, 2)`` of the shape seen from above (world xy, m), for plots; None
    for a half-space."""
    if spec.kind in ("vertical_cylinder", "sphere", "capsule", "cylinder", "ellipsoid", "box", "convex"):
        angle = np.linspace(0.0, 2.0 * np.pi, 65)
        if spec.kind in ("vertical_cylinder", "sphere"):
            return spec.p_WO[:2] + spec.size[0] * np.stack([np.cos(angle), np.sin(angle)], 1)
        points = _outline_points(spec)
        hull = ConvexHull(points[:, :2])
        return np.vstack([points[hull.vertices, :2], points[hull.vertices[:1], :2]])
    if spec.kind == "prism":
        return np.vstack([spec.points, spec.points[:1]]) + spec.p_WO[:2]
    return None


def _outline_points(spec):
    """Points on the shape's surface (world), enough for its outline from above."""
    s = spec.size
    rng = np.random.default_rng(0)
    if spec.kind == "convex":
        local = spec.points
    elif spec.kind == "box":
        local = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * 0.5 * s
    else:
        u = rng.normal(size=(600, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        if spec.kind == "ellipsoid":
            local = u * s
        else:
            local = u * s[0]
            local[:, 2] += np.sign(u[:, 2]) * 0.5 * s[1]
    return spec.p_WO + local @ np.asarray(spec.R_WO).T


def as_world(obstacles):
    """A World as is; vertical cylinders ``(K, 3)`` (or None) as a World of cylinders."""
    if isinstance(obstacles, World):
        return obstacles
    return World.make(as_obstacles(obstacles))

