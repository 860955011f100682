"""Formations (the paper's Def. 3): N constant local positions in the VRB frame.

Frames and units: every position is in the VRB frame F_v (x forward, y left, z up), metres; the
VRB origin is the formation's centroid (the paper's Fig. 4 puts F_v at the centre of mass of
each formation).

``Formation(name, positions (N, 3), safety_diameter, edges=None, recenter=False)``. The
constructor VALIDATES (it does not silently move points): positions finite, centroid at the
origin (pass ``recenter=True`` to subtract it; ``.recentred_by`` records the shift), every pair
at least ``safety_diameter`` apart (the error names the pair and the distance). Edges
(neighbour lines, drawn magenta as in Fig. 4) are computed when not given: Delaunay edges of
the point set (2-D Delaunay in the plane of a planar formation, 3-D otherwise, a chain for a
collinear one), keeping only edges up to 1.35 x the longer nearest-neighbour distance of their
two ends, so a polygon keeps its sides and drops its diagonals.

Generators: ``line``, ``polygon``, ``circle``, ``grid``, ``pyramid``, ``sphere``, ``from_text``
and ``from_points`` (an array, or a CSV / YAML point list) wrap the pure point generators of
:mod:`drake_vrb.formations.generators`. Each gives exactly N points at least ``spacing`` apart
(default safety diameter = spacing). Text lies in the VRB x-y plane (reads normally from
above, as Fig. 7's letters).
"""

import functools
import itertools
import os

import numpy as np
from scipy.spatial import Delaunay, cKDTree

import drake_vrb.formations.generators as gen
from drake_vrb.formations.generators import min_pairwise_distance
from drake_vrb.math.bounded_yaml import InputFileError, load_yaml, read_text
from drake_vrb.math.checks import RTOL


class FormationError(ValueError):
    """An invalid formation or formation-library file."""


def _edges_for(positions):
    """Neighbour edges ``(E, 2)`` (i < j) for drawing: filtered Delaunay edges (see module doc)."""
    n = len(positions)
    if n < 2:
        return np.zeros((0, 2), dtype=int)
    if n == 2:
        return np.array([[0, 1]])
    centred = positions - positions.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    scale = max(sv[0], 1e-12)
    rank = int(np.sum(sv > 1e-9 * scale))
    if rank <= 1:
        order = np.argsort(centred @ vt[0])
        simplices = np.stack([order[:-1], order[1:]], axis=1)
    else:
        coords = centred @ vt[:rank].T
        try:
            simplices = Delaunay(coords).simplices
        except Exception:  # degenerate input for qhull: fall back to 3 nearest neighbours
            _, idx = cKDTree(positions).query(positions, k=min(4, n))
            simplices = idx
    # Every pair of corners of every simplex, once, sorted (i < j): as codes i n + j.
    simplices = np.asarray(simplices, dtype=np.int64)
    a, b = np.array(list(itertools.combinations(range(simplices.shape[1]), 2))).T
    lo, hi = np.minimum(simplices[:, a], simplices[:, b]), np.maximum(simplices[:, a], simplices[:, b])
    codes = np.unique((lo * n + hi)[lo != hi])
    edges = np.stack(np.divmod(codes, n), axis=1).astype(int).reshape(-1, 2)
    nearest = cKDTree(positions).query(positions, k=2)[0][:, 1]
    length = np.linalg.norm(positions[edges[:, 0]] - positions[edges[:, 1]], axis=1)
    keep = length <= 1.35 * np.maximum(nearest[edges[:, 0]], nearest[edges[:, 1]])
    return edges[keep]


class Formation:
    """A formation (Def. 3): N constant local positions in the VRB frame.

    Args:
        name: non-empty string.
        positions: ``(N, 3)`` metres in the VRB frame, centroid at the origin (paper Fig. 4).
        safety_diameter: metres; every pair of points must be at least this far apart.
        edges: optional ``(E, 2)`` integer pairs of neighbours (drawing only); computed when None.
        recenter: subtract the centroid instead of rejecting off-centre positions; the
            subtracted vector is kept in ``recentred_by`` (zeros otherwise).

    Attributes: ``name``, ``positions`` (read-only copy), ``safety_diameter``, ``edges``,
    ``num_quads``, ``min_separation`` (closest pair distance), ``is_planar`` (no z extent).
    Raises ``FormationError`` (a ValueError) on invalid input.
    """

    def __init__(self, name, positions, safety_diameter, edges=None, recenter=False):
        if not isinstance(name, str) or not name.strip():
            raise FormationError(f"formation name: expected a non-empty string, got {name!r}")
        where = f"formation {name!r}"
        try:
            positions = np.array(positions, dtype=float)
        except (TypeError, ValueError) as e:
            raise FormationError(f"{where}: positions must be numbers ({e})") from None
        if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) < 1:
            raise FormationError(f"{where}: positions must have shape (N, 3), got {positions.shape}")
        bad = np.argwhere(~np.isfinite(positions))
        if len(bad):
            i, c = bad[0]
            raise FormationError(f"{where}: position {i} has a non-finite {'xyz'[c]} "
                                 f"({positions[i, c]}); {len(bad)} non-finite value(s) in all")
        try:
            safety_diameter = float(safety_diameter)
        except (TypeError, ValueError):
            raise FormationError(f"{where}: safety_diameter must be a number, got {safety_diameter!r}") from None
        if not np.isfinite(safety_diameter) or safety_diameter <= 0:
            raise FormationError(f"{where}: safety_diameter must be positive and finite, got {safety_diameter}")
        centroid = positions.mean(axis=0)
        extent = max(float(np.ptp(positions, axis=0).max()), 1.0)
        if recenter:
            positions = positions - centroid
            self.recentred_by = centroid
        else:
            if np.linalg.norm(centroid) > 1e-6 * extent:
                raise FormationError(
                    f"{where}: centroid is at {np.round(centroid, 6).tolist()} m, but the VRB origin "
                    f"must be the formation's centroid (paper Fig. 4); subtract it or pass "
                    f"recenter=True ('recenter: true' in a library file)")
            self.recentred_by = np.zeros(3)
        dmin, i, j = min_pairwise_distance(positions)
        if dmin < safety_diameter * (1 - RTOL):
            raise FormationError(f"{where}: points {i} and {j} are {dmin:.4g} m apart, closer than "
                                 f"the safety diameter {safety_diameter:g} m")
        n = len(positions)
        if edges is None:
            edges = _edges_for(positions)
        else:
            try:
                edges = np.array(edges, dtype=float).reshape(-1, 2)
            except ValueError:
                raise FormationError(f"{where}: edges must be a list of [i, j] index pairs") from None
            invalid = (edges != np.round(edges)).any(axis=1) | ((edges < 0) | (edges >= n)).any(axis=1)
            if invalid.any():
                raise FormationError(f"{where}: edges must be integer pairs in [0, {n - 1}]; "
                                     f"{int(invalid.sum())} invalid, first {edges[invalid][0].tolist()}")
            edges = edges.astype(int)
            if (edges[:, 0] == edges[:, 1]).any():
                raise FormationError(f"{where}: an edge joins a point to itself")
        positions.setflags(write=False)
        edges.setflags(write=False)
        self.name = name
        self.positions = positions
        self.safety_diameter = safety_diameter
        self.edges = edges
        self.num_quads = n
        self.min_separation = dmin
        self.is_planar = bool(np.ptp(positions[:, 2]) <= 1e-9 * extent)

    def __repr__(self):
        return (f"Formation({self.name!r}, N={self.num_quads}, safety_diameter={self.safety_diameter:g}, "
                f"min_separation={self.min_separation:.4g})")

    def rest_jets(self):
        """``(N, 5, 3)`` jets of the formation at rest (derivatives 1..4 zero)."""
        jets = np.zeros((self.num_quads, 5, 3))
        jets[:, 0] = self.positions
        return jets


def _formation(name, default_name, points, spacing, safety_diameter, edges=None):
    safety = spacing if safety_diameter is None else safety_diameter
    return Formation(default_name if name is None else name, points, safety, edges=edges)


def line(num_quads, spacing, safety_diameter=None, axis="y", name=None):
    """Formation of N quads on a line along VRB ``axis``, ``spacing`` m apart."""
    return _formation(name, "Line", gen.line_points(num_quads, spacing, axis), spacing, safety_diameter)


def polygon(num_quads, spacing, num_sides=None, center=False, rotation_deg=0.0, safety_diameter=None, name=None):
    """Regular polygon (horizontal) with N quads; see ``generators.polygon_points``."""
    points = gen.polygon_points(num_quads, spacing, num_sides, center, rotation_deg)
    return _formation(name, "Polygon", points, spacing, safety_diameter)


def circle(num_quads, spacing=None, radius=None, safety_diameter=None, name=None):
    """N quads evenly on a horizontal circle (give ``radius`` or neighbour ``spacing``)."""
    points = gen.circle_points(num_quads, spacing, radius)
    if spacing is None and safety_diameter is None:
        raise FormationError("circle: give spacing or safety_diameter")
    return _formation(name, "Circle", points, spacing, safety_diameter)


def grid(num_quads, spacing, columns=None, safety_diameter=None, name=None):
    """Horizontal grid of N quads, ``spacing`` apart, ``columns`` wide (default ceil(sqrt N))."""
    return _formation(name, "Grid", gen.grid_points(num_quads, spacing, columns), spacing, safety_diameter)


def pyramid(num_quads, spacing, hollow=False, safety_diameter=None, name=None):
    """3-D square pyramid (layers 1, 4, 9, ... from the apex); N = 5 is the paper's Pyramid."""
    return _formation(name, "Pyramid", gen.pyramid_points(num_quads, spacing, hollow), spacing, safety_diameter)


def sphere(num_quads, spacing, radius=None, safety_diameter=None, name=None):
    """N quads on a sphere shell (Fibonacci lattice), closest pair >= ``spacing``."""
    return _formation(name, "Sphere", gen.sphere_points(num_quads, spacing, radius), spacing, safety_diameter)


@functools.lru_cache(maxsize=64)
def _cached_text_points(text, num_quads, spacing, height, plane, family, weight, method):
    points, outline = gen.text_points(text, num_quads, spacing, height=height, plane=plane,
                                      family=family, weight=weight, method=method, return_outline=True)
    points.setflags(write=False)
    return points, tuple(outline)


def from_text(text, num_quads, spacing, safety_diameter=None, name=None, height=None, plane="xy",
              family="DejaVu Sans", weight="bold", method="auto", return_outline=False):
    """Formation spelling ``text``: exactly N quads spread evenly over the glyphs, >= ``spacing`` apart.

    Text lies in the VRB x-y plane by default (glyph x -> VRB x, glyph y -> VRB y: readable from
    above in a top view with x right and y up, like the paper's Fig. 7). See
    ``generators.text_points`` for ``height``, ``plane``, ``family``, ``weight`` and
    ``method`` (``'relax'``: Lloyd-relaxed, default up to 500 quads; ``'lattice'``). With
    ``return_outline`` also returns the glyph polygons (list of ``(K, 2)`` in the text plane).
    Results are cached (relaxing 200 points takes about a second).
    """
    points, outline = _cached_text_points(str(text), int(num_quads), float(spacing),
                                          None if height is None else float(height), plane, family, weight,
                                          method)
    formation = _formation(name, str(text), points, spacing, safety_diameter)
    return (formation, [p.copy() for p in outline]) if return_outline else formation


def load_points(path):
    """Read a point list ``(N, 3)``: CSV (x,y,z per row; '#' comments; optional header) or YAML."""
    path = os.fspath(path)
    try:
        if path.lower().endswith((".yaml", ".yml")):
            data = load_yaml(path, what="point file")
            text = None
        else:
            text = read_text(path, what="point file")
    except InputFileError as e:
        raise FormationError(str(e)) from None
    if text is None:
        if isinstance(data, dict) and "positions" in data:
            data = data["positions"]
    else:
        rows = [line.split("#")[0].strip() for line in text.splitlines()]
        rows = [r for r in rows if r]
        if rows and not _is_number(rows[0].replace(";", ",").split(",")[0]):
            rows = rows[1:]  # header
        try:
            data = [[float(v) for v in r.replace(";", ",").split(",")] for r in rows]
        except ValueError as e:
            raise FormationError(f"{path}: not a CSV of numbers ({e})") from None
    try:
        points = np.array(data, dtype=float)
    except (TypeError, ValueError):
        raise FormationError(f"{path}: expected a list of [x, y, z] points") from None
    if points.ndim != 2 or points.shape[1] != 3:
        raise FormationError(f"{path}: expected rows of 3 numbers (x, y, z), got shape {points.shape}")
    return points


def _is_number(text):
    try:
        float(text)
        return True
    except ValueError:
        return False


def from_points(name, points, safety_diameter, edges=None, recenter=True):
    """Formation from an ``(N, 3)`` array or a CSV / YAML point-list file (re-centred by default)."""
    if isinstance(points, (str, os.PathLike)):
        points = load_points(points)
    return Formation(name, points, safety_diameter, edges=edges, recenter=recenter)
