"""Formation library (the paper's Def. 3-5, Sec. IV): formations and C4 transformations.

Frames and units: every position is in the VRB frame F_v (x forward, y left, z up), metres; the
VRB origin is the formation's centroid (the paper's Fig. 4 puts F_v at the centre of mass of each
formation). Times are seconds. Jets follow docs/interfaces.md: local positions ``(N, 5, 3)``,
N quads, derivative order 0..4, xyz.

Formations (Def. 3)
    ``Formation(name, positions (N, 3), safety_diameter, edges=None, recenter=False)``. The
    constructor VALIDATES (it does not silently move points): positions finite, centroid at the
    origin (pass ``recenter=True`` to subtract it; ``.recentred_by`` records the shift), every
    pair at least ``safety_diameter`` apart (the error names the pair and the distance). Edges
    (neighbour lines, drawn magenta as in Fig. 4) are computed when not given: Delaunay edges of
    the point set (2-D Delaunay in the plane of a planar formation, 3-D otherwise, a chain for a
    collinear one), keeping only edges up to 1.35 x the longer nearest-neighbour distance of
    their two ends, so a polygon keeps its sides and drops its diagonals.

Generators
    ``line``, ``polygon``, ``circle``, ``grid``, ``pyramid``, ``sphere``, ``from_text`` and
    ``from_points`` (an array, or a CSV / YAML point list). Each gives exactly N points at least
    ``spacing`` apart (default safety diameter = spacing). Text lies in the VRB x-y plane (reads
    normally from above, as Fig. 7's letters), see ``formation_generators.text_points``.

Transformations (Def. 4, CAPT [21])
    ``plan_transformation(start, target, duration)``: ``start`` is a Formation (at rest, quad k at
    its slot k) or the current local jets ``(N, 5, 3)`` (e.g. mid-transformation). Quads are
    assigned to target slots by minimum total squared distance (scipy's linear_sum_assignment,
    CAPT's assignment). Each quad then follows, per axis, a polynomial in u = t / T:

    * from rest: ``r(t) = a + (b - a) s(u)`` with the degree-9 smoothstep
      ``s(u) = 126u^5 - 420u^6 + 540u^7 - 315u^8 + 70u^9`` (derivatives 1..4 zero at both ends),
      i.e. CAPT's synchronised straight lines with one shared C4 time scaling;
    * from a moving jet: the degree-9 Hermite polynomial matching the jet's derivatives 0..4 at
      t = 0 and rest at the target at t = T (one 5x5 solve shared by all quads and axes), so the
      reference stays C4 across the switch.

    Collision check: the minimum pairwise distance over the whole transformation. Straight
    synchronised paths: the pair difference is ``d0 + s (d1 - d0)``, linear in the scalar s, so the
    minimum over s in [0, 1] is closed form (exact, all pairs). Curved paths: positions sampled at
    K times with per-quad speed bounds V_i = max |dr_i/du| from the Bernstein (convex hull) form,
    so any pair's distance between samples is within (V_i + V_j) h / 2 of a sample (a proven lower
    bound, ``min_separation_lower_bound``); the pairs that can reach the sampled minimum or the
    safety diameter are found with a KD-tree per sample and each of their local minima is refined
    by golden-section search on the exact polynomial. If the paths come closer than the safety
    diameter, conflicting quads are layered vertically: quad i adds ``h_i (4u(1-u))^5`` to z
    (zero value and derivatives 1..4 at both ends, so endpoints and C4 are untouched), with
    levels from a greedy colouring of the conflict graph; the result is re-checked, and if no
    layering works ``TransformationError`` names the pair, the time and the distance. A plan is
    never returned with ``min_separation < required separation``. Layering cannot help a pair
    that starts or ends exactly at the safety diameter while closing in (the bump vanishes at
    the ends): give formations some margin (CAPT: spacing > sqrt(2) x safety diameter makes
    straight plans collision-free from rest). A start whose derivatives move the path by less
    than 1e-9 m counts as at rest (the ~1e-12 residuals at the end of a transformation).

Library (Def. 5)
    ``FormationLibrary.load(path)``; ``.names``, ``[name or index]``, ``.transformation(a, b,
    duration=None)`` (cached; ``.transformations()`` builds all M(M-1)). A cached transformation
    starts from formation ``a`` at rest with quad k at slot k of ``a``; after it, quad k is at
    slot ``assignment[k]`` of ``b``. A caller that tracks the real swarm (whose quads are
    permuted after each transformation) should plan from the current local jets instead.

YAML schema (one library per file; loaded with Drake's ``pydrake.common.yaml.yaml_load``)::

    num_quads: 5                 # N, every formation must have exactly N points
    safety_diameter: 0.6         # m, minimum distance between any two quads
    transformation_duration: 4.0 # s, default T for library.transformation (optional, 5.0)
    formations:
      - name: Trapezoid          # unique
        positions: [[x, y, z], ...]   # OR generator: {...} OR points_file: file.csv
        recenter: true           # optional (default false): subtract the centroid
        edges: [[0, 1], ...]     # optional neighbour edges (drawing only)
      - name: Line
        generator: {kind: line, spacing: 1.2}   # kind: text|line|polygon|circle|grid|pyramid|sphere
                                                 # other keys: that generator's parameters

``points_file`` is a CSV (x,y,z per line; '#' comments; an optional header line) or a YAML list
of [x, y, z], relative to the library file. Unknown keys, wrong N, points closer than the safety
diameter, non-finite values and duplicate names raise ``FormationError`` naming the file, the
formation and the problem.
"""

import dataclasses
import functools
import inspect
import itertools
import os

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from drake_vrb import formation_generators as gen
from drake_vrb.formation_generators import min_pairwise_distance

DEFAULT_TRANSFORMATION_DURATION = 5.0  # s, when a library file does not set one
# Relative slack in separation comparisons (round-off only).
_RTOL = 1e-9


class FormationError(ValueError):
    """An invalid formation or formation-library file."""


class TransformationError(ValueError):
    """No collision-free transformation was found (or the request was invalid)."""


# ----------------------------------------------------------------------------------- formations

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
    candidates = set()
    if rank <= 1:
        order = np.argsort(centred @ vt[0])
        candidates = {tuple(sorted((int(a), int(b)))) for a, b in zip(order[:-1], order[1:])}
    else:
        from scipy.spatial import Delaunay
        coords = centred @ vt[:rank].T
        try:
            simplices = Delaunay(coords).simplices
        except Exception:  # degenerate input for qhull: fall back to 3 nearest neighbours
            _, idx = cKDTree(positions).query(positions, k=min(4, n))
            simplices = idx
        for simplex in simplices:
            for a, b in itertools.combinations(simplex, 2):
                candidates.add((int(min(a, b)), int(max(a, b))))
    edges = np.array(sorted(candidates), dtype=int).reshape(-1, 2)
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
        if dmin < safety_diameter * (1 - _RTOL):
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
    """Regular polygon (horizontal) with N quads; see ``formation_generators.polygon_points``."""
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
    ``formation_generators.text_points`` for ``height``, ``plane``, ``family``, ``weight`` and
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
    if path.lower().endswith((".yaml", ".yml")):
        from pydrake.common.yaml import yaml_load
        data = yaml_load(filename=path)
        if isinstance(data, dict) and "positions" in data:
            data = data["positions"]
    else:
        with open(path) as f:
            rows = [line.split("#")[0].strip() for line in f]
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


# ----------------------------------------------------------------------------------- polynomials

# SMOOTHSTEP[m]: coefficient of u^m in the degree-9 smoothstep s(u) (derivatives 1..4 zero at 0, 1).
SMOOTHSTEP = np.array([0, 0, 0, 0, 0, 126, -420, 540, -315, 70], dtype=float)
# BUMP[m]: coefficient of u^m in (4 u (1 - u))^5: 0 with derivatives 1..4 zero at 0 and 1, peak 1.
BUMP = np.polynomial.polynomial.polypow([0.0, 4.0, -4.0], 5)
_DEGREE = 10  # highest polynomial degree used (BUMP); coefficient arrays have 11 entries
_FACT = np.array([1, 1, 2, 6, 24, 120, 720, 5040, 40320, 362880, 3628800], dtype=float)


def _falling(m, k):
    """m! / (m - k)! (0 when k > m)."""
    return _FACT[m] / _FACT[m - k] if k <= m else 0.0


# Hermite: c_0..c_4 from the start jet; c_5..c_9 solve p^(k)(1) = target_k, k = 0..4.
_HERMITE_A = np.array([[_falling(m, k) for m in range(5, 10)] for k in range(5)])
_HERMITE_A_INV = np.linalg.inv(_HERMITE_A)
_HERMITE_B = np.array([[_falling(m, k) for m in range(5)] for k in range(5)])


def hermite_coefficients(start_jets, target_positions, duration):
    """Degree-9 polynomials in u = t / T from a start jet to rest at the target.

    Args:
        start_jets: ``(N, 5, 3)`` derivatives 0..4 (in t) at t = 0.
        target_positions: ``(N, 3)`` positions at t = T (derivatives 1..4 zero there).
        duration: T > 0 (s).
    Returns:
        ``(N, 3, 11)`` coefficients of u^0..u^10 (u^10 zero). With a start at rest this is
        exactly ``a + (b - a) s(u)``.
    """
    start_jets = np.asarray(start_jets, dtype=float)
    n = start_jets.shape[0]
    coeffs = np.zeros((n, 3, _DEGREE + 1))
    # d^k/du^k = T^k d^k/dt^k; p^(k)(0) = k! c_k.
    scale = duration ** np.arange(5) / _FACT[:5]
    low = start_jets.transpose(0, 2, 1) * scale  # (N, 3, 5)
    coeffs[..., :5] = low
    rhs = -low @ _HERMITE_B.T  # (N, 3, 5): -sum_{m<5} c_m m!/(m-k)!
    rhs[..., 0] += np.asarray(target_positions, dtype=float)
    coeffs[..., 5:10] = rhs @ _HERMITE_A_INV.T
    return coeffs


def _derivative_coefficients(coeffs, duration):
    """``(5, N, 3, 11)``: coefficients in u of d^k r / dt^k, k = 0..4."""
    out = np.zeros((5,) + coeffs.shape)
    current = coeffs.copy()
    m = np.arange(coeffs.shape[-1], dtype=float)
    for k in range(5):
        out[k] = current / duration ** k
        current = np.concatenate([current[..., 1:] * m[1:], np.zeros(coeffs.shape[:-1] + (1,))], axis=-1)
    return out


def _powers(u):
    return np.asarray(u, dtype=float)[..., None] ** np.arange(_DEGREE + 1)


def _speed_bounds(coeffs):
    """Per-quad bound ``(N,)`` on |dr/du| over u in [0, 1] (Bernstein control-point hull)."""
    n = coeffs.shape[-1] - 1
    deriv = coeffs[..., 1:] * np.arange(1, n + 1)  # degree n - 1 polynomial, (N, 3, n)
    d = n - 1
    # Monomial -> Bernstein: b_j = sum_{i<=j} C(j, i) / C(d, i) a_i.
    from math import comb
    to_bernstein = np.array([[comb(j, i) / comb(d, i) if i <= j else 0.0 for i in range(d + 1)]
                             for j in range(d + 1)])
    control = deriv @ to_bernstein.T  # (N, 3, d + 1)
    return np.linalg.norm(control, axis=1).max(axis=1)


def _smoothstep_inverse(s):
    """u in [0, 1] with s(u) = s (bisection; s is increasing). Scalar, pure-Python Horner."""
    lo, hi = 0.0, 1.0
    for _ in range(55):
        mid = 0.5 * (lo + hi)
        value = mid ** 5 * (126.0 + mid * (-420.0 + mid * (540.0 + mid * (-315.0 + mid * 70.0))))
        if value < s:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# ----------------------------------------------------------------------------------- checks

@dataclasses.dataclass
class _Separation:
    distance: float          # minimum pairwise distance found (an achieved value)
    lower_bound: float       # proven lower bound on the true minimum
    pair: tuple              # (i, j), i < j
    u: float                 # normalised time of the minimum
    conflicts: np.ndarray    # (C, 2) pairs closer than the required separation


def _straight_separation(start, target, required, block=256):
    """Exact min over s in [0, 1] of |d0 + s (d1 - d0)| for all pairs of straight paths.

    ``start``, ``target``: ``(N, 3)``. Returns a ``_Separation`` (``u`` from the smoothstep).
    """
    n = len(start)
    best = (np.inf, -1, -1, 0.0)
    conflicts = []
    for lo in range(0, n - 1, block):
        rows = np.arange(lo, min(lo + block, n - 1))
        d0 = start[rows, None, :] - start[None, :, :]              # (B, N, 3)
        e = (target[rows, None, :] - target[None, :, :]) - d0
        ee = np.einsum("bnk,bnk->bn", e, e)
        s = np.where(ee > 0, -np.einsum("bnk,bnk->bn", d0, e) / np.where(ee > 0, ee, 1.0), 0.0)
        s = np.clip(s, 0.0, 1.0)
        closest = d0 + s[..., None] * e
        dist = np.sqrt(np.einsum("bnk,bnk->bn", closest, closest))
        dist[np.arange(n)[None, :] <= rows[:, None]] = np.inf      # only j > i
        b, j = np.unravel_index(int(np.argmin(dist)), dist.shape)
        if dist[b, j] < best[0]:
            best = (float(dist[b, j]), int(rows[b]), int(j), float(s[b, j]))
        bb, jj = np.nonzero(dist < required * (1 - _RTOL))
        conflicts.append(np.stack([rows[bb], jj], axis=1))
    distance, i, j, s = best
    return _Separation(distance, distance, (i, j), _smoothstep_inverse(s),
                       np.concatenate(conflicts).reshape(-1, 2) if conflicts else np.zeros((0, 2), int))


def _golden_minimum(coeff_diff, lo, hi, iterations=48):
    """Vectorised golden-section minimisation of |p(u)|^2 over [lo, hi] per row.

    ``coeff_diff``: ``(P, 3, 11)`` pair-difference polynomials; ``lo``, ``hi``: ``(P,)``.
    """
    g = (np.sqrt(5) - 1) / 2

    def f(u):
        v = np.einsum("pkm,pm->pk", coeff_diff, _powers(u))
        return np.einsum("pk,pk->p", v, v)

    a, b = lo.copy(), hi.copy()
    for _ in range(iterations):
        c, d = b - g * (b - a), a + g * (b - a)
        left = f(c) < f(d)
        a, b = np.where(left, a, c), np.where(left, d, b)
    u = 0.5 * (a + b)
    return np.sqrt(f(u)), u


def _polynomial_separation(coeffs, required):
    """Minimum pairwise distance of quads following polynomials ``(N, 3, 11)`` in u over [0, 1].

    Sampling with a proven bound + exact refinement of the candidate pairs (see module doc).
    """
    n = coeffs.shape[0]
    speed = _speed_bounds(coeffs)
    vmax = float(speed.max())
    # Samples so that the bound slack Vmax h stays below half the required separation (the
    # slack only widens the candidate search; candidates are refined exactly below).
    samples = int(np.clip(np.ceil(vmax / (0.5 * required)), 64, 4096)) + 1
    u = np.linspace(0.0, 1.0, samples)
    h = u[1] - u[0]
    positions = np.einsum("nkm,sm->snk", coeffs, _powers(u))  # (S, N, 3)
    trees = [cKDTree(p) for p in positions]
    # Upper bound on the minimum from every 4th sample's nearest neighbours.
    upper = min(float(trees[k].query(positions[k], k=2)[0][:, 1].min()) for k in range(0, samples, 4))
    radius = max(upper, required) + vmax * h
    codes = [t.query_pairs(radius, output_type="ndarray") for t in trees]
    codes = np.concatenate([c[:, 0] * n + c[:, 1] for c in codes if len(c)])
    codes = np.unique(codes)
    pairs = np.stack([codes // n, codes % n], axis=1)
    diff = coeffs[pairs[:, 0]] - coeffs[pairs[:, 1]]  # (P, 3, 11)
    dist = np.linalg.norm(positions[:, pairs[:, 0]] - positions[:, pairs[:, 1]], axis=2).T  # (P, S)
    slack = 0.5 * (speed[pairs[:, 0]] + speed[pairs[:, 1]]) * h
    lower_bound = float((dist.min(axis=1) - slack).min())
    # Every sampled local minimum of every candidate pair, refined on [u_{k-1}, u_{k+1}].
    padded = np.pad(dist, ((0, 0), (1, 1)), constant_values=np.inf)
    is_min = (padded[:, 1:-1] <= padded[:, :-2]) & (padded[:, 1:-1] <= padded[:, 2:])
    p_idx, k_idx = np.nonzero(is_min)
    refined, u_star = _golden_minimum(diff[p_idx], u[np.maximum(k_idx - 1, 0)],
                                      u[np.minimum(k_idx + 1, samples - 1)])
    refined = np.minimum(refined, dist[p_idx, k_idx])  # never worse than the sample itself
    u_star = np.where(refined == dist[p_idx, k_idx], u[k_idx], u_star)
    per_pair = np.full(len(pairs), np.inf)
    np.minimum.at(per_pair, p_idx, refined)
    best = int(np.argmin(refined))
    conflicts = pairs[per_pair < required * (1 - _RTOL)]
    return _Separation(float(refined[best]), min(lower_bound, float(refined[best])),
                       tuple(int(x) for x in pairs[p_idx[best]]), float(u_star[best]), conflicts)


def _greedy_levels(n, conflict_pairs):
    """Level index per quad (0, +1, -1, +2, ...) from a greedy colouring of the conflict graph."""
    neighbours = [set() for _ in range(n)]
    for i, j in conflict_pairs:
        neighbours[i].add(j)
        neighbours[j].add(i)
    colour = np.zeros(n, dtype=int)
    coloured = np.zeros(n, dtype=bool)
    for i in sorted(range(n), key=lambda k: -len(neighbours[k])):
        if not neighbours[i]:
            continue
        used = {colour[j] for j in neighbours[i] if coloured[j]}
        c = 0
        while c in used:
            c += 1
        colour[i], coloured[i] = c, True
    # colour 0 -> level 0, 1 -> +1, 2 -> -1, 3 -> +2, ...
    return np.where(colour % 2 == 1, (colour + 1) // 2, -(colour // 2))


# ----------------------------------------------------------------------------------- transformation

class Transformation:
    """A transformation (Def. 4): time-varying local positions of N quads over [0, duration].

    Attributes:
        duration: T (s).
        assignment: ``(N,)`` int, target slot of each quad (quad k ends at
            ``target.positions[assignment[k]]``).
        start_positions, target_positions: ``(N, 3)`` per quad (target already permuted).
        min_separation: minimum pairwise distance over [0, T] (m), with ``min_separation_pair``
            (i, j) and ``min_separation_time`` (s); ``min_separation_lower_bound`` is a proven
            lower bound (equal to it for straight paths, where the minimum is exact).
        required_separation: the separation the plan was checked against (m).
        layer_offsets: ``(N,)`` peak z offsets (m) of the vertical layering (zeros if unused).
        straight: True when every path is CAPT's straight line with the shared time scaling.
        coefficients: ``(N, 3, 11)`` polynomial coefficients in u = t / T (u^0..u^10).
    """

    def __init__(self, coefficients, duration, assignment, separation, required_separation,
                 layer_offsets, straight, name=""):
        self.coefficients = coefficients
        self.duration = float(duration)
        self.assignment = assignment
        self.min_separation = separation.distance
        self.min_separation_lower_bound = separation.lower_bound
        self.min_separation_pair = separation.pair
        self.min_separation_time = separation.u * self.duration
        self.required_separation = float(required_separation)
        self.layer_offsets = layer_offsets
        self.straight = straight
        self.name = name
        self.num_quads = coefficients.shape[0]
        self._deriv = _derivative_coefficients(coefficients, self.duration)  # (5, N, 3, 11)
        self.start_positions = coefficients[..., 0].copy()
        self.target_positions = coefficients.sum(axis=-1)

    @property
    def collision_free(self):
        return self.min_separation >= self.required_separation * (1 - _RTOL)

    def jet(self, t):
        """Local jets ``(N, 5, 3)`` at time t (s); t is clamped to [0, duration]."""
        u = min(max(float(t) / self.duration, 0.0), 1.0)
        return np.einsum("knam,m->nka", self._deriv, _powers(u))

    def positions(self, times):
        """Positions ``(K, N, 3)`` at the times ``(K,)`` (clamped to [0, duration])."""
        u = np.clip(np.asarray(times, dtype=float) / self.duration, 0.0, 1.0)
        return np.einsum("nam,km->kna", self.coefficients, _powers(u))

    def __repr__(self):
        return (f"Transformation({self.name!r}, N={self.num_quads}, duration={self.duration:g}, "
                f"min_separation={self.min_separation:.4g} (quads {self.min_separation_pair} at "
                f"t={self.min_separation_time:.3g} s), layered={int(np.count_nonzero(self.layer_offsets))})")


def plan_transformation(start, target, duration, safety_diameter=None, resolve=True,
                        max_layering_rounds=6, name=""):
    """Plan a collision-checked C4 transformation of N quads to ``target``.

    Args:
        start: a ``Formation`` (at rest, quad k at slot k) or local jets ``(N, 5, 3)`` (VRB frame,
            derivatives 0..4 in t) of the quads now, e.g. mid-transformation.
        target: ``Formation`` with N points.
        duration: T > 0 (s).
        safety_diameter: required separation (m); default ``target.safety_diameter``.
        resolve: try vertical layering when straight / Hermite paths come too close.
        max_layering_rounds: layering attempts before giving up.
        name: label for messages.
    Returns:
        ``Transformation`` whose ``min_separation >= safety_diameter``.
    Raises:
        TransformationError naming the closest pair, the time and the distance when no
        collision-free plan is found (also when the start itself is already too close).
    """
    if not isinstance(target, Formation):
        raise TransformationError(f"target: expected a Formation, got {type(target).__name__}")
    try:
        duration = float(duration)
    except (TypeError, ValueError):
        raise TransformationError(f"duration: expected a number of seconds, got {duration!r}") from None
    if not np.isfinite(duration) or duration <= 0:
        raise TransformationError(f"duration: expected a positive finite number of seconds, got {duration}")
    if isinstance(start, Formation):
        jets = start.rest_jets()
        label = name or f"{start.name} -> {target.name}"
    else:
        jets = np.asarray(start, dtype=float)
        label = name or f"current state -> {target.name}"
        if jets.ndim != 3 or jets.shape[1:] != (5, 3):
            raise TransformationError(f"{label}: start jets must have shape (N, 5, 3), got {jets.shape}")
        if not np.isfinite(jets).all():
            raise TransformationError(f"{label}: start jets contain non-finite values")
    n = jets.shape[0]
    if n != target.num_quads:
        raise TransformationError(f"{label}: start has {n} quads, target {target.name!r} has {target.num_quads}")
    required = target.safety_diameter if safety_diameter is None else float(safety_diameter)
    if not np.isfinite(required) or required <= 0:
        raise TransformationError(f"safety_diameter: expected a positive number, got {safety_diameter!r}")
    start_positions = jets[:, 0]
    dstart, i0, j0 = min_pairwise_distance(start_positions)
    if dstart < required * (1 - _RTOL):
        raise TransformationError(f"{label}: at the start quads {i0} and {j0} are already {dstart:.4g} m "
                                  f"apart, closer than the required {required:g} m; no plan can be "
                                  f"collision-free (pass a smaller safety_diameter to plan anyway)")

    # CAPT assignment: minimum total squared distance.
    delta = start_positions[:, None, :] - target.positions[None, :, :]
    cost = np.einsum("ijk,ijk->ij", delta, delta)
    rows, cols = linear_sum_assignment(cost)
    assignment = np.empty(n, dtype=int)
    assignment[rows] = cols
    goal = target.positions[assignment]

    # At rest when the derivatives move the path by < 1e-9 m off CAPT's straight line (e.g. the
    # ~1e-12 residual velocities at the end of a previous transformation): then the exact
    # closed-form straight-line check applies.
    extent = max(1.0, float(np.abs(start_positions).max()), float(np.abs(target.positions).max()))
    at_rest = bool(np.abs(jets[:, 1:] * (duration ** np.arange(1, 5))[None, :, None]).max() <= 1e-9 * extent)
    base = hermite_coefficients(jets, goal, duration)
    if at_rest:
        separation = _straight_separation(start_positions, goal, required)
    else:
        separation = _polynomial_separation(base, required)
    coefficients = base
    offsets = np.zeros(n)
    conflict_set = set(map(tuple, separation.conflicts.tolist()))
    rounds = 0
    while separation.distance < required * (1 - _RTOL) and resolve and rounds < max_layering_rounds:
        rounds += 1
        levels = _greedy_levels(n, conflict_set)
        # Levels are 1.5 required apart at mid-move, growing each round.
        offsets = levels * required * (1.5 + 0.5 * (rounds - 1))
        coefficients = base.copy()
        coefficients[:, 2, :] += offsets[:, None] * BUMP
        separation = _polynomial_separation(coefficients, required)
        conflict_set.update(map(tuple, separation.conflicts.tolist()))
    if separation.distance < required * (1 - _RTOL):
        i, j = separation.pair
        how = (f"after {rounds} round(s) of vertical layering" if resolve and rounds
               else "with straight synchronised paths" if at_rest and not rounds else "")
        raise TransformationError(
            f"{label}: no collision-free plan {how}: quads {i} and {j} come {separation.distance:.4g} m "
            f"apart at t = {separation.u * duration:.4g} s of {duration:g} s (required "
            f"{required:g} m); {len(conflict_set)} conflicting pair(s)")
    return Transformation(coefficients, duration, assignment, separation, required, offsets,
                          straight=at_rest and rounds == 0, name=label)


# ----------------------------------------------------------------------------------- library

_GENERATORS = {
    "text": from_text,
    "line": line,
    "polygon": polygon,
    "circle": circle,
    "grid": grid,
    "pyramid": pyramid,
    "sphere": sphere,
}
_LIBRARY_KEYS = {"num_quads", "safety_diameter", "transformation_duration", "formations"}
_FORMATION_KEYS = {"name", "positions", "generator", "points_file", "edges", "recenter"}


class FormationLibrary:
    """A formation library (Def. 5): M formations of N quads and their M(M-1) transformations.

    Args:
        formations: list of ``Formation`` with the same N and unique names.
        transformation_duration: default T (s) for ``transformation``.
        source: where it came from (file path), for messages.

    ``names`` (list, library order; ``formation_index`` on the planner's port indexes it),
    ``library[name]`` or ``library[index]``, ``len``, iteration over formations,
    ``num_quads``, ``safety_diameter`` (the largest of the formations'),
    ``transformation(a, b, duration=None)`` (cached), ``transformations(duration=None)``.
    """

    def __init__(self, formations, transformation_duration=DEFAULT_TRANSFORMATION_DURATION, source="<memory>"):
        formations = list(formations)
        if not formations:
            raise FormationError(f"{source}: a formation library needs at least one formation")
        seen = {}
        for k, f in enumerate(formations):
            if not isinstance(f, Formation):
                raise FormationError(f"{source}: formations[{k}] is not a Formation")
            if f.name in seen:
                raise FormationError(f"{source}: duplicate formation name {f.name!r} "
                                     f"(formations {seen[f.name]} and {k})")
            seen[f.name] = k
            if f.num_quads != formations[0].num_quads:
                raise FormationError(f"{source}: formation {f.name!r} has {f.num_quads} points, "
                                     f"{formations[0].name!r} has {formations[0].num_quads}")
        duration = float(transformation_duration)
        if not np.isfinite(duration) or duration <= 0:
            raise FormationError(f"{source}: transformation_duration must be positive, got {transformation_duration!r}")
        self._formations = formations
        self._index = seen
        self.transformation_duration = duration
        self.source = source
        self._cache = {}

    @property
    def names(self):
        return [f.name for f in self._formations]

    @property
    def num_quads(self):
        return self._formations[0].num_quads

    @property
    def safety_diameter(self):
        return max(f.safety_diameter for f in self._formations)

    def __len__(self):
        return len(self._formations)

    def __iter__(self):
        return iter(self._formations)

    def __getitem__(self, key):
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            if not -len(self) <= key < len(self):
                raise IndexError(f"formation index {key} out of range for {len(self)} formations")
            return self._formations[key]
        if key not in self._index:
            raise KeyError(f"no formation {key!r} in {self.source}; have {self.names}")
        return self._formations[self._index[key]]

    def index(self, name):
        """Position of formation ``name`` in ``names``."""
        return self._index[self[name].name]

    def transformation(self, a, b, duration=None):
        """Cached ``plan_transformation(self[a], self[b], duration or the library default)``."""
        fa, fb = self[a], self[b]
        duration = self.transformation_duration if duration is None else float(duration)
        key = (fa.name, fb.name, duration)
        if key not in self._cache:
            self._cache[key] = plan_transformation(fa, fb, duration)
        return self._cache[key]

    def transformations(self, duration=None):
        """All M(M-1) transformations as a dict ``{(a, b): Transformation}``."""
        return {(a, b): self.transformation(a, b, duration)
                for a in self.names for b in self.names if a != b}

    @classmethod
    def load(cls, path):
        """Load a library file (schema in the module docstring); raises FormationError."""
        import yaml
        from pydrake.common.yaml import yaml_load
        path = os.fspath(path)
        try:
            data = yaml_load(filename=path)
        except (RuntimeError, yaml.YAMLError) as e:
            raise FormationError(f"{path}: not valid YAML: {' '.join(str(e).split())}") from None
        return cls.from_dict(data, source=path)

    @classmethod
    def from_dict(cls, data, source="<dict>"):
        """Build from the parsed YAML structure (see the module docstring)."""
        if not isinstance(data, dict):
            raise FormationError(f"{source}: expected a mapping with keys {sorted(_LIBRARY_KEYS)}")
        unknown = set(data) - _LIBRARY_KEYS
        if unknown:
            raise FormationError(f"{source}: unknown key(s) {sorted(unknown)}; expected {sorted(_LIBRARY_KEYS)}")
        for key in ("num_quads", "safety_diameter", "formations"):
            if key not in data:
                raise FormationError(f"{source}: missing key {key!r}")
        num_quads = data["num_quads"]
        if isinstance(num_quads, bool) or not isinstance(num_quads, int) or num_quads < 1:
            raise FormationError(f"{source}: num_quads must be a positive integer, got {num_quads!r}")
        safety = _number(data["safety_diameter"], f"{source}: safety_diameter")
        duration = _number(data.get("transformation_duration", DEFAULT_TRANSFORMATION_DURATION),
                           f"{source}: transformation_duration")
        entries = data["formations"]
        if not isinstance(entries, list) or not entries:
            raise FormationError(f"{source}: formations must be a non-empty list")
        base_dir = os.path.dirname(os.path.abspath(source)) if os.path.exists(source) else os.getcwd()
        formations, names = [], {}
        for k, entry in enumerate(entries):
            where = f"{source}: formations[{k}]"
            if not isinstance(entry, dict):
                raise FormationError(f"{where}: expected a mapping with keys {sorted(_FORMATION_KEYS)}")
            name = entry.get("name")
            if not isinstance(name, str) or not name.strip():
                raise FormationError(f"{where}: 'name' must be a non-empty string, got {name!r}")
            where = f"{source}: formation {name!r}"
            if name in names:
                raise FormationError(f"{source}: duplicate formation name {name!r} (formations {names[name]} and {k})")
            names[name] = k
            unknown = set(entry) - _FORMATION_KEYS
            if unknown:
                raise FormationError(f"{where}: unknown key(s) {sorted(unknown)}; expected {sorted(_FORMATION_KEYS)}")
            sources = [key for key in ("positions", "generator", "points_file") if key in entry]
            if len(sources) != 1:
                raise FormationError(f"{where}: give exactly one of 'positions', 'generator', 'points_file' "
                                     f"(got {sources or 'none'})")
            recenter = entry.get("recenter", False)
            if not isinstance(recenter, bool):
                raise FormationError(f"{where}: recenter must be true or false, got {recenter!r}")
            try:
                if "generator" in entry:
                    positions = _generate(entry["generator"], num_quads, safety, where)
                    recenter = True  # generators return centred points up to round-off
                elif "points_file" in entry:
                    positions = load_points(os.path.join(base_dir, entry["points_file"]))
                else:
                    positions = entry["positions"]
                positions = np.array(positions, dtype=float) if not isinstance(positions, np.ndarray) else positions
            except (TypeError, ValueError) as e:
                raise FormationError(f"{where}: {e}") from None
            if positions.ndim != 2 or positions.shape[1] != 3:
                raise FormationError(f"{where}: positions must be a list of [x, y, z], got shape {positions.shape}")
            if len(positions) != num_quads:
                raise FormationError(f"{where}: has {len(positions)} points, but num_quads is {num_quads}")
            try:
                formations.append(Formation(name, positions, safety, edges=entry.get("edges"), recenter=recenter))
            except FormationError as e:
                raise FormationError(f"{source}: {e}") from None
        return cls(formations, duration, source)


def _number(value, where):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise FormationError(f"{where}: expected a positive finite number, got {value!r}")
    return float(value)


def _generate(spec, num_quads, safety, where):
    if not isinstance(spec, dict) or "kind" not in spec:
        raise FormationError(f"{where}: generator must be a mapping with 'kind' "
                             f"(one of {sorted(_GENERATORS)}) and that generator's parameters")
    kind = spec["kind"]
    if kind not in _GENERATORS:
        raise FormationError(f"{where}: unknown generator kind {kind!r}; expected one of {sorted(_GENERATORS)}")
    function = _GENERATORS[kind]
    allowed = [p for p in inspect.signature(function).parameters
               if p not in ("num_quads", "safety_diameter", "name", "return_outline")]
    params = {k: v for k, v in spec.items() if k != "kind"}
    unknown = set(params) - set(allowed)
    if unknown:
        raise FormationError(f"{where}: unknown key(s) {sorted(unknown)} for generator {kind!r}; "
                             f"expected {allowed}")
    if "spacing" in allowed and "spacing" not in params and kind != "circle":
        params["spacing"] = safety
    try:
        formation = function(num_quads=num_quads, safety_diameter=safety, **params)
    except (TypeError, ValueError) as e:
        raise FormationError(f"{where}: generator {kind!r}: {e}") from None
    return formation.positions
