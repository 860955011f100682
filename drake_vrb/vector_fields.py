"""The paper's layered vector fields (Sec. V) and the system that turns them into a C4 local
reference per quad.

Pure functions (vectorized numpy, no Drake):

* :func:`v0` -- formation field ``A (r_d - r)`` (Sec. V-A), VRB frame.
* :func:`v1_field` -- VRB obstacle field (eq. 2-3), world frame, horizontal; used by
  ``vrb_sources.VrbTeleopSource`` on the VRB's commanded velocity.
* :func:`v2_obstacles` -- per-quad obstacle repulsion (eq. 4), world frame, horizontal; rotate
  it into the VRB frame with ``R_v^T`` (eq. 5) -- :func:`v2_local` does both.
* :func:`v3_neighbours` -- inter-quad repulsion (Sec. V-C) over neighbour pairs found by
  :func:`neighbour_pairs` (``scipy.spatial.cKDTree.query_pairs``), so a step is O(N log N).

Obstacles are ``(K, 3)`` rows ``[x, y, radius]`` (world frame, m): vertical infinite cylinders.

Magnitudes (a deliberate refinement of eq. 2, 4 and V3, documented here once):

* Distances are to the cylinder SURFACE (``|p - o| - radius``), not to its axis, so one gain
  works for obstacles of any radius (this is how the paper's "C_k related to the radius" is
  realised: the Gaussian is shifted by the radius).
* Inside a ``clearance`` shell the magnitude is the full gain; beyond it it decays as a
  Gaussian ``exp(-x^2 / 2 sigma^2)`` of the distance ``x`` past the shell, shifted and rescaled
  so that it is exactly zero at ``cutoff`` (and beyond). The exact zero matters: in free space
  (no obstacle within ``obstacle_cutoff``, no neighbour closer than ``swarm_cutoff``) the fields
  vanish and the local reference EQUALS the planned slot target. ``swarm_cutoff`` must
  therefore be below the formations' slot spacing (the formation's safety diameter).
* V2 gets a tangential part (``obstacle_swirl`` x the radial one, counter-clockwise about +z):
  with the paper's purely radial field a quad whose slot path runs through a cylinder's axis is
  only pushed backwards, stalls in front of it and is finally dragged through it by V0
  (measured: clearance -0.5 m, i.e. through the axis); the swirl slides it round. Set 0 for
  the paper's field. For dense formations ``obstacle_parting`` turns each quad round its own
  side instead (the crowd parts like a stream round a post).
* Dense formations (the 200-quad letters, 1 m spacing, strokes 4 quads thick) also need
  ``swarm_guard_smoothed`` (V3 acting on the smoothed references too, against the smoothing
  chain's lag); see VectorFieldParams. Both are off by default (the paper's fields);
  diagrams/paper_200_msl.yaml turns them on and records the measured clearances.
* Vertical components are zero for obstacles (cylinders); V3 is 3-D in the VRB frame by
  default (``swarm_planar=False``) because 3-D formations such as the Pyramid may stack quads
  vertically, where a planar field would not push at all.

``VectorFieldSystem`` (one LeafSystem for the whole swarm) -- see its docstring for the
smoothing chain that makes the local reference C4.
"""

import dataclasses
import math

import numpy as np
import scipy.linalg
from scipy.spatial import cKDTree

from pydrake.systems.framework import LeafSystem

from drake_vrb.plant import rotation_from_rpy

SIZE = 5  # jet orders 0..4
DEFAULT_PERIOD = 1.0 / 128.0  # s, exact binary fraction


# ---- parameters ------------------------------------------------------------------------------

@dataclasses.dataclass
class VectorFieldParams:
    """Gains of V0, V2, V3 and of the reference smoothing chain (all SI).

    Starting points were the public reference numbers in DESIGN.md (Gaussians
    ``coef exp(-d^2 / 2 sigma^2)``: formation 1.0, obstacle 13.0, swarm 5.0, sigma 1.0, swarm
    clearance 0.4 m, obstacle clearance 0.8 m). Here the fields are velocities of the
    reference (m/s), so the gains were retuned: 13 m/s would drive the reference at up to
    13 m/s and deform a formation by 4-5 m. With these defaults, a VRB at 1 m/s (2 m/s) flying
    a slot straight at a 0.5 m cylinder keeps the reference >= 1.5 m (0.9 m) from its surface
    with peak reference acceleration ~2.2 (4.2) m/s^2; tests/test_vector_fields.py measures
    the clearance against the Drake default quad's radius (0.225 m).

    Attributes:
        formation_gain: A (1/s), V0 = A (r_d - r); also the rate at which a deformed
            reference relaxes back to its slot.
        smoothing_rate: lambda (1/s) of the 4-pole smoothing chain (see VectorFieldSystem).
        obstacle_gain: C (m/s), V2 magnitude inside the obstacle clearance shell.
        obstacle_sigma: m, Gaussian width of V2 beyond the shell.
        obstacle_clearance: m, shell around each cylinder surface with full-strength V2.
        obstacle_cutoff: m from the cylinder SURFACE beyond which V2 is exactly 0.
        obstacle_swirl: ratio of a tangential (counter-clockwise about +z) component added to
            the radial V2 (0 = the paper's purely radial field). A quad heading straight at a
            cylinder axis is otherwise only pushed backwards and stalls in front of it.
        obstacle_parting: turn the tangential part round the side each quad is already on
            (seen along its slot's world velocity; :func:`parting_direction`) instead of always
            counter-clockwise. A dense formation then parts round a cylinder like a stream
            round a post; with the one-way swirl every quad in front of the cylinder is sent
            round the same side and that side's crowd is bulldozed (without any swirl the
            quads in front are pushed straight ahead into the quads before them). Measured on
            a 5 x 13 block at 1 m spacing flown at 1.6 m/s through a 1.5 m cylinder with the
            diagrams/paper_200_msl.yaml fields: body clearance 1.13 m with parting, 0.40 m
            with the one-way swirl (tests/test_vector_fields.py).
        obstacle_parting_width: m, lateral offset over which the parting sense blends
            smoothly from one side to the other (a tanh, so V2 stays continuous).
        swarm_gain: D (m/s), V3 magnitude for neighbours inside ``swarm_clearance``.
        swarm_sigma: m, Gaussian width of V3.
        swarm_clearance: m, centre-to-centre distance with full-strength V3.
        swarm_cutoff: m, centre-to-centre neighbour radius (cKDTree); V3 is exactly 0 beyond.
            Keep it at or below the formation library's safety diameter (0.6 m in
            formations/*.yaml): then formations and collision-checked transformations are
            undisturbed and V3 acts only when two references come closer than planned.
        swarm_planar: zero the VRB-frame z component of V3.
        swarm_guard_smoothed: V3 also acts on pairs whose SMOOTHED references (what the quads
            fly, ``r_d + e``) are closer than their flow positions ``r_d + z``. The smoothing
            chain lags the flow by ~4 / smoothing_rate (0.5 s at 8 /s), so two quads deformed
            towards each other at ~1 m/s keep approaching for that long after V3 has stopped
            their flows: in the 200-quad letters the flows held 0.6 m while the references
            met at 0.35 m. With the guard V3 keeps pushing the flows apart (along the smoothed
            offset) until the references follow. In free space z = e = 0, so it changes
            nothing there; it is a feedback through the lag, but one-sided (repulsive only).
    """

    formation_gain: float = 1.0
    smoothing_rate: float = 8.0
    obstacle_gain: float = 5.0
    obstacle_sigma: float = 1.0
    obstacle_clearance: float = 0.8
    obstacle_cutoff: float = 3.0
    obstacle_swirl: float = 0.5
    swarm_gain: float = 2.0
    swarm_sigma: float = 0.3
    swarm_clearance: float = 0.4
    swarm_cutoff: float = 0.6
    obstacle_parting: bool = False
    obstacle_parting_width: float = 0.5
    swarm_planar: bool = False
    swarm_guard_smoothed: bool = False

    def __post_init__(self):
        for name in ("formation_gain", "smoothing_rate", "obstacle_sigma", "obstacle_cutoff",
                     "swarm_sigma", "swarm_cutoff", "obstacle_parting_width"):
            _positive(getattr(self, name), f"VectorFieldParams.{name}")
        for name in ("obstacle_gain", "swarm_gain", "obstacle_clearance", "swarm_clearance",
                     "obstacle_swirl"):
            _non_negative(getattr(self, name), f"VectorFieldParams.{name}")
        if self.obstacle_cutoff <= self.obstacle_clearance:
            raise ValueError(f"VectorFieldParams.obstacle_cutoff: expected > obstacle_clearance "
                             f"({self.obstacle_clearance}), got {self.obstacle_cutoff}")
        if self.swarm_cutoff <= self.swarm_clearance:
            raise ValueError(f"VectorFieldParams.swarm_cutoff: expected > swarm_clearance "
                             f"({self.swarm_clearance}), got {self.swarm_cutoff}")


@dataclasses.dataclass
class VrbFieldParams:
    """V1 (eq. 2-3): the VRB's own obstacle field, acting on its commanded velocity.

    Attributes:
        gain: B (m/s), magnitude at the cylinder surface. Choose it below the VRB's top stick
            speed so the operator can always overcome it (the VRB is virtual; the quads' own
            V2 keeps them off the obstacle) -- ``VrbDynamicsParams`` checks this.
        sigma_along: sigma_1 (m), Gaussian width along the heading v_hat.
        sigma_across: sigma_2 (m), width across the heading (smaller: passing sideways is
            repelled less than heading straight at the obstacle, Fig. 6 left).
        still_speed: m/s. v_hat = normalize(v_cmd + still_speed * heading): the commanded
            velocity's direction when moving, the VRB's heading (yaw) when (nearly) still,
            blended continuously in between.
    """

    gain: float = 0.6
    sigma_along: float = 1.5
    sigma_across: float = 0.5
    still_speed: float = 0.05

    def __post_init__(self):
        _non_negative(self.gain, "VrbFieldParams.gain")
        for name in ("sigma_along", "sigma_across", "still_speed"):
            _positive(getattr(self, name), f"VrbFieldParams.{name}")


def _positive(value, name):
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name}: expected a positive finite number, got {value!r}")


def _non_negative(value, name):
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{name}: expected a non-negative finite number, got {value!r}")


def as_obstacles(obstacles, name="obstacles"):
    """Validate obstacles: ``(K, 3)`` finite rows ``[x, y, radius > 0]`` (None -> (0, 3))."""
    if obstacles is None:
        return np.zeros((0, 3))
    arr = np.asarray(obstacles, dtype=float)
    if arr.size == 0:
        return np.zeros((0, 3))
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (K, 3) rows [x, y, radius], got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite numbers, got NaN or inf")
    if np.any(arr[:, 2] <= 0):
        raise ValueError(f"{name}: expected positive radii (column 2), got {arr[:, 2].tolist()}")
    return arr


# ---- magnitude profile -----------------------------------------------------------------------

def shifted_gaussian(distance, gain, sigma, clearance, cutoff):
    """Field magnitude: ``gain`` for ``distance <= clearance``, then a Gaussian in
    ``x = distance - clearance`` shifted and rescaled to reach exactly 0 at ``cutoff``.

    ``distance`` any shape (m); returns the same shape (the units of ``gain``). Continuous and
    monotone non-increasing in ``distance``.
    """
    return ShiftedGaussian(gain, sigma, clearance, cutoff)(distance)


class ShiftedGaussian:
    """:func:`shifted_gaussian` with its constants computed once (the systems evaluate it
    every step); ``profile(distance)`` gives exactly ``shifted_gaussian(distance, ...)``.

    ``zero_beyond`` (m): at and beyond this distance the value is 0 up to round-off (the
    cut-off plus a small margin; tests check exactly 0 for the shipped parameters), so callers
    may skip such distances altogether.
    """

    def __init__(self, gain, sigma, clearance, cutoff):
        self.gain, self.sigma, self.clearance, self.cutoff = gain, sigma, clearance, cutoff
        x_cut = cutoff - clearance
        self._floor = np.exp(-x_cut ** 2 / (2.0 * sigma ** 2))
        self._exponent_scale = -0.5 / sigma ** 2
        self._scale = gain / (1.0 - self._floor)
        # Where the profile is zero to round-off (a hair past the cut-off), so candidates
        # farther than this can be skipped.
        self.zero_beyond = cutoff + 1e-6 * max(1.0, cutoff)

    def __call__(self, distance):
        x = np.subtract(distance, self.clearance, out=np.empty(np.shape(distance)))
        np.maximum(x, 0.0, out=x)
        np.multiply(x, x, out=x)
        x *= self._exponent_scale
        np.exp(x, out=x)
        # beyond the cut-off exp(..) < floor, so clipping the shifted Gaussian at 0 zeroes it there
        x -= self._floor
        np.maximum(x, 0.0, out=x)
        x *= self._scale
        return x if x.ndim else x[()]


# ---- V0 --------------------------------------------------------------------------------------

def v0(r, r_d, A):
    """Formation field (Sec. V-A): ``A (r_d - r)``; ``r``, ``r_d`` ``(N, 3)`` VRB frame (m),
    ``A`` (1/s). Returns ``(N, 3)`` m/s."""
    return A * (np.asarray(r_d, dtype=float) - np.asarray(r, dtype=float))


# ---- V1 --------------------------------------------------------------------------------------

def v1_field(p_xy, velocity_xy, obstacles, params=None, heading_xy=None):
    """VRB obstacle field, eq. (2)-(3), world frame, horizontal.

    Args:
        p_xy: ``(2,)`` VRB horizontal position (world, m).
        velocity_xy: ``(2,)`` the VRB's commanded horizontal velocity (world, m/s); its
            direction is the heading v_hat of eq. (3).
        obstacles: ``(K, 3)`` ``[x, y, radius]``.
        params: VrbFieldParams.
        heading_xy: ``(2,)`` unit vector used for v_hat when the VRB is (nearly) still
            (default: +x). v_hat = normalize(velocity + still_speed * heading).
    Returns:
        ``(2,)`` repulsion (m/s): ``sum_k B exp(-d_k^T Sigma^-1 d_k) (p - o_k)/|p - o_k|`` with
        ``d_k`` the vector from the cylinder SURFACE to p (the radial offset shortened by the
        radius), Sigma^-1 = [v_hat, v_hat_perp] diag(1/2 sigma_1^2, 1/2 sigma_2^2) [..]^T.
        Zero at an obstacle's axis (direction undefined).
    """
    params = VrbFieldParams() if params is None else params
    obstacles = as_obstacles(obstacles)
    heading = (1.0, 0.0) if heading_xy is None else heading_xy
    return v1_field_unchecked(np.asarray(p_xy, dtype=float), velocity_xy, obstacles, params, heading)


def v1_field_unchecked(p_xy, velocity_xy, obstacles, params, heading_xy):
    """:func:`v1_field` without argument validation (``obstacles`` already checked)."""
    if obstacles.shape[0] == 0 or params.gain == 0.0:
        return np.zeros(2)
    hx, hy = float(heading_xy[0]), float(heading_xy[1])
    dx = float(velocity_xy[0]) + params.still_speed * hx
    dy = float(velocity_xy[1]) + params.still_speed * hy
    speed = math.hypot(dx, dy)
    if speed > 1e-12:
        hx, hy = dx / speed, dy / speed
    v_hat, v_perp = np.array([hx, hy]), np.array([-hy, hx])
    offset = p_xy[None, :] - obstacles[:, :2]  # (K, 2)
    centre_distance = np.hypot(offset[:, 0], offset[:, 1])
    if centre_distance.min() > 1e-12:
        unit = offset / centre_distance[:, None]
    else:  # on an axis the direction is undefined: no push from that obstacle
        safe = np.where(centre_distance > 1e-12, centre_distance, 1.0)
        unit = np.where(centre_distance[:, None] > 1e-12, offset / safe[:, None], 0.0)
    surface = np.maximum(centre_distance - obstacles[:, 2], 0.0)
    along = surface * (unit @ v_hat)
    across = surface * (unit @ v_perp)
    exponent = (along ** 2 / (2.0 * params.sigma_along ** 2)
                + across ** 2 / (2.0 * params.sigma_across ** 2))
    magnitude = params.gain * np.exp(-exponent)
    return magnitude @ unit


# ---- V2 --------------------------------------------------------------------------------------

def v2_obstacles(p_world, obstacles, params=None, velocity_world=None):
    """Per-quad obstacle repulsion, eq. (4), world frame.

    Args:
        p_world: ``(N, 3)`` quad reference positions (world, m).
        obstacles: ``(K, 3)`` ``[x, y, radius]``.
        params: VectorFieldParams (obstacle_gain, obstacle_sigma, obstacle_clearance,
            obstacle_cutoff, obstacle_swirl, obstacle_parting).
        velocity_world: ``(N, 3)`` the quads' slot velocities (world, m/s); used only with
            ``params.obstacle_parting`` (None = at rest).
    Returns:
        ``(N, 3)`` m/s, horizontal (z = 0): the radial part points from each cylinder axis to
        the quad, with the magnitude :func:`shifted_gaussian` of the distance to the cylinder
        SURFACE (zero on an axis); plus ``obstacle_swirl`` times it tangentially, either
        always counter-clockwise or, with ``obstacle_parting``, round the side the quad is on
        as seen along its own velocity (see VectorFieldParams).
    """
    params = VectorFieldParams() if params is None else params
    p_world = np.asarray(p_world, dtype=float)
    obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    out = np.zeros(p_world.shape)
    if obstacles.shape[0] == 0 or params.obstacle_gain == 0.0:
        return out
    offset = p_world[:, None, :2] - obstacles[None, :, :2]  # (N, K, 2)
    centre_distance = np.sqrt(np.einsum("nkd,nkd->nk", offset, offset))
    out[:, :2] = _v2_horizontal(offset, centre_distance, obstacles[:, 2], params, velocity_world)
    return out


def obstacle_profile(params):
    """The :class:`ShiftedGaussian` magnitude of V2 for ``params`` (VectorFieldParams)."""
    return ShiftedGaussian(params.obstacle_gain, params.obstacle_sigma, params.obstacle_clearance,
                           params.obstacle_cutoff)


def _v2_horizontal(offset, centre_distance, radii, params, velocity_world=None, profile=None):
    """Eq. (4) from the quad-obstacle geometry (the body of :func:`v2_obstacles`).

    ``offset`` ``(N, K, 2)`` quad minus obstacle axis and ``centre_distance`` ``(N, K)`` its
    norm (world, m); ``radii`` ``(K,)``; ``velocity_world`` ``(N, 2 or 3)`` or None;
    ``profile`` :func:`obstacle_profile` (built if None). Returns ``(N, 2)`` world m/s. Each
    row depends only on its own quad, so a subset of quads gives exactly those rows.
    """
    profile = obstacle_profile(params) if profile is None else profile
    magnitude = profile(centre_distance - radii)
    # (on an axis the offset is 0, so the floor only avoids 0/0 and the field is 0 there)
    scaled = (magnitude / np.maximum(centre_distance, 1e-12))[..., None] * offset  # (N, K, 2)
    out = scaled.sum(axis=1)
    if params.obstacle_swirl:
        # Tangential part: breaks the head-on symmetry in which a purely radial field only
        # pushes a quad backwards (a potential-field deadlock). Counter-clockwise about +z, or
        # with parting +1 = counter-clockwise / -1 = clockwise per (quad, obstacle) so that each
        # quad passes on its own side, like a stream parting round a post.
        if params.obstacle_parting and velocity_world is not None:
            tangential = params.obstacle_swirl * parting_direction(offset, velocity_world, params)[..., None] * scaled
        else:
            tangential = params.obstacle_swirl * scaled
        out[:, 0] -= tangential[..., 1].sum(axis=1)
        out[:, 1] += tangential[..., 0].sum(axis=1)
    return out


def parting_direction(offset, velocity_world, params):
    """``(N, K)`` in [-1, 1]: the sense (+1 counter-clockwise) in which quad n should turn
    round obstacle k so that it passes the obstacle on the side it is already on.

    ``offset`` ``(N, K, 2)`` quad minus obstacle axis (world, m); ``velocity_world``
    ``(N, 3)`` (or its ``(N, 2)`` horizontal part) or None. With ``v_hat`` the quad's
    direction of travel, the lateral offset ``l = v_hat x offset`` (m, > 0: the obstacle is
    on the quad's right) asks for a clockwise turn: ``-tanh(l / w + 1/2)`` with
    ``w = obstacle_parting_width``. The 1/2 settles the exactly head-on case (turn
    clockwise); the tanh keeps the field continuous. A quad at rest (speed below 1 cm/s) gets
    the counter-clockwise default.
    """
    if velocity_world is None:
        return np.ones(offset.shape[:2])
    velocity = np.asarray(velocity_world, dtype=float)[:, :2]
    speed = np.sqrt(np.einsum("nd,nd->n", velocity, velocity))
    heading = velocity / np.maximum(speed, 1e-12)[:, None]  # (rows at rest: replaced below)
    lateral = heading[:, None, 0] * offset[..., 1] - heading[:, None, 1] * offset[..., 0]
    turn = -np.tanh(lateral / params.obstacle_parting_width + 0.5)
    at_rest = speed <= 0.01
    if at_rest.any():
        turn[at_rest] = 1.0
    return turn


def v2_local(r_local, vrb_position, vrb_rotation, obstacles, params=None, velocity_world=None):
    """Eq. (5): V2 at the quads' local positions, expressed in the VRB frame.

    ``r_local`` ``(N, 3)`` VRB frame; ``vrb_position`` ``(3,)`` and ``vrb_rotation`` ``(3, 3)``
    (R_v, VRB -> world); ``velocity_world`` as in :func:`v2_obstacles`. Returns ``(N, 3)`` =
    R_v^T V2(p_v + R_v r) in the VRB frame (m/s).
    """
    p_world = vrb_position[None, :] + r_local @ vrb_rotation.T
    return v2_obstacles(p_world, obstacles, params, velocity_world) @ vrb_rotation


# ---- V3 --------------------------------------------------------------------------------------

def neighbour_pairs(r, cutoff):
    """Pairs ``(M, 2)`` (i < j) of points of ``r`` ``(N, 3)`` closer than ``cutoff`` (m),
    from a ``scipy.spatial.cKDTree`` (O(N log N) for bounded density)."""
    if len(r) < 2:
        return np.zeros((0, 2), dtype=np.intp)
    return cKDTree(r).query_pairs(cutoff, output_type="ndarray")


class NeighbourCache:
    """Verlet-list neighbour search: candidate pairs within ``cutoff + skin`` from one
    ``cKDTree``, reused until some point has moved more than ``skin / 2`` since the build.

    Any pair closer than ``cutoff`` now is among the candidates (two points close the gap by
    at most ``skin``), and :func:`v3_neighbours` gives exactly zero for candidates beyond the
    cut-off, so the field is identical to a fresh search every step -- only cheaper (slot
    targets move a few mm per step, so the tree is rebuilt every few dozen steps).
    """

    def __init__(self, cutoff, skin=0.3):
        self.cutoff = float(cutoff)
        self.skin = float(skin)
        self._anchor = None
        self._pairs = None
        self.builds = 0

    def pairs(self, r):
        if self._anchor is not None and self._anchor.shape == r.shape:
            moved = r - self._anchor
            stale = np.einsum("nd,nd->n", moved, moved).max() > (0.5 * self.skin) ** 2
        else:
            stale = True
        if stale:
            self._pairs = neighbour_pairs(r, self.cutoff + self.skin)
            self._anchor = r.copy()
            self.builds += 1
        return self._pairs


def v3_neighbours(r, pairs, params=None, r_smoothed=None):
    """Inter-quad repulsion (Sec. V-C, the equation after (5)), VRB frame.

    Args:
        r: ``(N, 3)`` local reference positions (VRB frame, m).
        pairs: ``(M, 2)`` neighbour index pairs (each unordered pair once), e.g. from
            :func:`neighbour_pairs` with ``params.swarm_cutoff``; pairs farther apart than the
            cut-off contribute exactly zero, so any superset of the true neighbours gives the
            same result.
        params: VectorFieldParams (swarm_gain, swarm_sigma, swarm_clearance, swarm_cutoff,
            swarm_planar).
        r_smoothed: optional ``(N, 3)`` positions the quads will actually fly (the smoothed
            local reference, which lags ``r``). Each pair then uses whichever offset is
            shorter, ``r_i - r_j`` or ``s_i - s_j`` (magnitude and direction), so a pair whose
            smoothed references are closer than their flow positions is pushed apart -- in the
            direction that separates the references -- until they follow
            (``VectorFieldParams.swarm_guard_smoothed``). ``pairs`` must then also contain
            the pairs closer than the cut-off in ``r_smoothed``. Equal to ``r`` in free space.
    Returns:
        ``(N, 3)`` m/s: ``V3_i = sum_{j in N_i} D g(|r_i - r_j|) (r_i - r_j)/|r_i - r_j|``.
        Coincident points (direction undefined) are pushed apart along the VRB x axis.
    """
    params = VectorFieldParams() if params is None else params
    r = np.asarray(r, dtype=float)
    pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
    smoothed = None if r_smoothed is None else np.asarray(r_smoothed, dtype=float)
    field = None
    if params.swarm_gain != 0.0:
        field = _v3_field(r, pairs, params, swarm_profile(params), smoothed)
    return np.zeros((r.shape[0], 3)) if field is None else field


def swarm_profile(params):
    """The :class:`ShiftedGaussian` magnitude of V3 for ``params`` (VectorFieldParams)."""
    return ShiftedGaussian(params.swarm_gain, params.swarm_sigma, params.swarm_clearance,
                           params.swarm_cutoff)


_XYZ = np.arange(3)


def _v3_field(r, pairs, params, profile, r_smoothed=None):
    """The body of :func:`v3_neighbours` (validated arrays, ``profile`` =
    :func:`swarm_profile`); returns None where the field is exactly zero for every quad (no
    pair inside the cut-off), which is most steps of a formation flown at its spacing."""
    if pairs.shape[0] == 0:
        return None
    i, j = pairs[:, 0], pairs[:, 1]
    offset = r[i] - r[j]
    if params.swarm_planar:
        offset[:, 2] = 0.0
    gap = np.sqrt(np.einsum("md,md->m", offset, offset))
    if r_smoothed is not None:
        lagged = r_smoothed[i] - r_smoothed[j]
        if params.swarm_planar:
            lagged[:, 2] = 0.0
        lagged_distance = np.sqrt(np.einsum("md,md->m", lagged, lagged))
        np.copyto(offset, lagged, where=(lagged_distance < gap)[:, None])
        gap = np.minimum(gap, lagged_distance)
    # Candidates beyond the cut-off contribute exactly 0: drop them before the arithmetic.
    active = np.flatnonzero(gap < profile.zero_beyond)
    if active.size == 0:
        return None
    if active.size < gap.size:
        i, j, offset, gap = i[active], j[active], offset[active], gap[active]
    magnitude = profile(gap)
    force = offset * (magnitude / np.maximum(gap, 1e-12))[:, None]
    coincident = gap <= 1e-12
    if coincident.any():
        force[coincident] = 0.0
        force[coincident, 0] = magnitude[coincident]
    # sum_j over both ends of each pair: one bincount per end over flattened (quad, axis) bins
    size = 3 * r.shape[0]
    force = force.ravel()
    out = (np.bincount(((3 * i)[:, None] + _XYZ).ravel(), weights=force, minlength=size)
           - np.bincount(((3 * j)[:, None] + _XYZ).ravel(), weights=force, minlength=size))
    return out.reshape(r.shape[0], 3)


# ---- linear smoothing chains -----------------------------------------------------------------

def zoh_discretize(F, G, period):
    """Exact zero-order-hold discretisation of ``x' = F x + G u``: returns ``(Phi, Gamma)`` with
    ``x[k+1] = Phi x[k] + Gamma u[k]`` (expm of the augmented matrix, Van Loan)."""
    n, m = G.shape
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n] = F
    augmented[:n, n:] = G
    exp = scipy.linalg.expm(augmented * period)
    return exp[:n, :n], exp[:n, n:]


def companion(poles):
    """Companion matrix of ``prod (s - p)`` acting on ``[y, y', ..., y^(n-1)]``."""
    coefficients = np.real(np.poly(poles))  # monic, highest power first
    n = len(poles)
    F = np.zeros((n, n))
    F[:-1, 1:] = np.eye(n - 1)
    F[-1, :] = -coefficients[::-1][:n]
    return F


def reference_chain(formation_gain, smoothing_rate):
    """Continuous-time deformation chain of one coordinate (see VectorFieldSystem).

    State ``x = [z, e, e', e'', e''']``: ``z' = -A z + u`` (the paper's vector-field flow with
    V0 = -A z and u = V2 + V3), and ``e`` follows ``z`` through four real poles at
    ``-lambda``: ``e'''' = lambda^4 (z - e) - 4 lambda^3 e' - 6 lambda^2 e'' - 4 lambda e'''``.

    Returns ``(F (5, 5), G (5, 1), C (5, 5))`` where ``C x`` is the jet ``[e, e', .., e'''']``.
    """
    lam = smoothing_rate
    F = np.zeros((5, 5))
    F[0, 0] = -formation_gain
    smoothing = companion([-lam] * 4)  # acts on [e, e', e'', e''']
    F[1:, 1:] = smoothing
    F[4, 0] = lam ** 4
    G = np.zeros((5, 1))
    G[0, 0] = 1.0
    C = np.zeros((5, 5))
    C[:4, 1:] = np.eye(4)
    C[4, :] = F[4, :]
    return F, G, C


# ---- the system ------------------------------------------------------------------------------

class VectorFieldSystem(LeafSystem):
    """V0 + V2 + V3 in the VRB frame, smoothed into a C4 local reference for every quad.

    Ports (docs/interfaces.md):
        input ``slot_targets`` (15N): the planner's r_i^d jets ``(N, 5, 3)`` (VRB frame).
        input ``vrb_jet`` (30): VRB jet ``(2, 5, 3)``.
        output ``local_reference`` (15N): r_i = r_i^d + e_i, jets ``(N, 5, 3)`` (VRB frame).
        output ``field_magnitude`` (N): |V2 + V3| per quad (m/s) at the last update.

    Each coordinate of each quad's deformation carries the state ``[z, e, e', e'', e''']``:

        z' = -A z + V2(r^d + z) + V3(r^d + z)     (the paper's field flow, V0 = A (r^d - r))
        e  = z smoothed by four real poles at -lambda (no overshoot), so e^(0..4) are continuous
             and e^(5) is bounded -- the local reference r = r^d + e is C4 whatever the fields do.

    With the fields zero (free space) z = e = 0 stays exactly 0 and ``local_reference`` equals
    ``slot_targets`` bit for bit; near obstacles and neighbours the reference deforms and, once
    clear, relaxes back at the rate A. The fields are evaluated at the unsmoothed flow r^d + z:
    the flow is a first-order system, stable for any repulsion stiffness, whereas feeding the
    smoothed e back through four lags would oscillate for stiff fields. The one exception is
    ``swarm_guard_smoothed``: V3 also repels pairs whose smoothed references are closer than
    their flows (one-sided, so it can over-separate briefly but not oscillate into contact).
    With ``obstacle_parting`` V2 also reads the slot velocities (order 1 of ``slot_targets``).

    The linear part is discretised exactly (zero-order hold on the fields, ``expm`` once at
    construction); the fields are sampled every ``period``. Obstacle positions in the VRB frame
    use the VRB pose from ``vrb_jet`` and the quads' REFERENCE positions (not the measured
    state): there is no feedback from the plant, hence no loop through the controller.
    ``local_reference`` depends directly only on ``slot_targets`` (plus the state).

    Cost: each update evaluates V2 only for the quads within reach (radius + cut-off) of some
    obstacle and V3 only for the candidate pairs inside the cut-off -- everything skipped is
    exactly zero, so the field equals ``v2_local`` + ``v3_neighbours`` over ALL pairs bit for
    bit (tests/test_vector_fields.py) -- and the chain is one ``(N, 15) x (15, 15)`` product.
    Measured on the 2-core development machine with the diagrams/paper_200_msl.yaml fields:
    about 0.4 ms per update for N = 200 near both cylinders (0.15 ms far from them), 0.8-1 ms
    for N = 1000 (1.2 / 2.0 ms before these shortcuts).
    """

    def __init__(self, num_quads, obstacles=None, params=None, period=DEFAULT_PERIOD):
        super().__init__()
        if int(num_quads) != num_quads or num_quads < 1:
            raise ValueError(f"VectorFieldSystem num_quads: expected a positive integer, got {num_quads!r}")
        _positive(period, "VectorFieldSystem period")
        self.num_quads = n = int(num_quads)
        self.obstacles = as_obstacles(obstacles)
        self.params = VectorFieldParams() if params is None else params
        self.period = float(period)
        F, G, self._jet_map = reference_chain(self.params.formation_gain, self.params.smoothing_rate)
        self._phi, gamma = zoh_discretize(F, G, self.period)
        self._gamma = gamma[:, 0]
        # The chain and jet maps act on axis 1 of (N, 5, 3); as (15, 15) maps of the flattened
        # (N, 15) rows the whole swarm is one matrix product (kron(M, I3) interleaves xyz).
        self._phi_rows = np.ascontiguousarray(np.kron(self._phi, np.eye(3)).T)
        self._jet_rows = np.ascontiguousarray(np.kron(self._jet_map, np.eye(3)).T)
        self._gamma_column = self._gamma[:, None].copy()
        # Constants of the per-step field evaluation (obstacles are fixed in the world frame).
        self._obstacle_xy = self.obstacles[None, :, :2].copy()  # (1, K, 2)
        self._obstacle_radius = self.obstacles[:, 2].copy()
        self._obstacle_profile = obstacle_profile(self.params)
        # a quad farther than this from an obstacle's axis gets exactly zero V2 from it
        self._obstacle_reach_sq = (self._obstacle_radius + self._obstacle_profile.zero_beyond) ** 2
        self._swarm_profile = swarm_profile(self.params)
        # Not context state: pure caches, the field is the same with or without them.
        self._neighbours = NeighbourCache(self.params.swarm_cutoff)
        self._smoothed_neighbours = NeighbourCache(self.params.swarm_cutoff)
        self._union_of = (None, None)  # the two candidate lists self._union was made from
        self._union = None
        self._slot_port = self.DeclareVectorInputPort("slot_targets", 15 * n)
        self._vrb_port = self.DeclareVectorInputPort("vrb_jet", 30)
        # State (N, 5, 3): axis 1 is [z, e, e', e'', e'''] (not a jet; see _jet_map).
        self._chain_index = self.DeclareDiscreteState(15 * n)
        self._magnitude_index = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "local_reference", 15 * n, self._calc_local_reference,
            prerequisites_of_calc={self.input_port_ticket(self._slot_port.get_index()),
                                   self.discrete_state_ticket(self._chain_index)})
        self.DeclareStateOutputPort("field_magnitude", self._magnitude_index)

    # -- pure step (also used by benchmarks) --
    def fields(self, slot_positions, z, vrb, e=None, slot_velocities=None):
        """V2 + V3 (VRB frame, ``(N, 3)``) at the flow positions ``slot_positions + z``;
        with the smoothed deformation ``e`` V3 also guards the smoothed references
        ``slot_positions + e`` (:func:`v3_neighbours` ``r_smoothed``)."""
        r = slot_positions + z
        total = np.zeros_like(r)
        if self.obstacles.shape[0] and self.params.obstacle_gain != 0.0:
            near = self._obstacle_field(r, vrb, slot_velocities)
            if near is not None:
                rows, field = near
                total[rows] = field
        if self.num_quads > 1 and self.params.swarm_gain > 0:
            pairs = self._neighbours.pairs(r)
            smoothed = None
            if e is not None:
                smoothed = slot_positions + e
                pairs = self._pair_union(pairs, self._smoothed_neighbours.pairs(smoothed))
            field = _v3_field(r, pairs, self.params, self._swarm_profile, smoothed)
            if field is not None:
                total += field
        return total

    def _obstacle_field(self, r, vrb, slot_velocities):
        """Eq. (5) for the quads within reach of some obstacle: ``(rows, V2)`` with V2
        ``(len(rows), 3)`` in the VRB frame, or None if V2 is exactly zero for every quad.
        Equal to :func:`v2_local` on those rows (and it is zero on the others)."""
        rotation = rotation_from_rpy(vrb[1, 0][None])[0]
        p_world = vrb[0, 0] + r @ rotation.T
        offset = p_world[:, None, :2] - self._obstacle_xy  # (N, K, 2)
        distance_sq = np.einsum("nkd,nkd->nk", offset, offset)
        rows = np.flatnonzero((distance_sq < self._obstacle_reach_sq).any(axis=1))
        if rows.size == 0:
            return None
        if rows.size < r.shape[0]:
            offset, distance_sq, r = offset[rows], distance_sq[rows], r[rows]
            if slot_velocities is not None:
                slot_velocities = slot_velocities[rows]
        velocity = None
        if self.params.obstacle_parting:
            # world velocity of each slot: p_v' + R_v (omega x r + r_d'), yaw rate only
            # (a teleoperated VRB is yaw-only; this only picks a side to pass on)
            local = np.zeros_like(r) if slot_velocities is None else slot_velocities.copy()
            yaw_rate = vrb[1, 1, 2]
            local[:, 0] -= yaw_rate * r[:, 1]
            local[:, 1] += yaw_rate * r[:, 0]
            velocity = vrb[0, 1] + local @ rotation.T
        world = np.zeros((rows.size, 3))
        world[:, :2] = _v2_horizontal(offset, np.sqrt(distance_sq), self._obstacle_radius, self.params,
                                      velocity, self._obstacle_profile)
        return rows, world @ rotation

    def _pair_union(self, pairs, smoothed_pairs):
        """Union of the two candidate lists sorted by (i, j) (= ``np.unique(.., axis=0)``),
        recomputed only when either was rebuilt (a NeighbourCache returns the same array
        object until its next build). Pairs are encoded as ``i N + j`` so that the union is a
        sort of one integer array."""
        if pairs is not self._union_of[0] or smoothed_pairs is not self._union_of[1]:
            n = self.num_quads
            codes = np.union1d(pairs[:, 0] * n + pairs[:, 1], smoothed_pairs[:, 0] * n + smoothed_pairs[:, 1])
            self._union = np.stack(np.divmod(codes, n), axis=1).astype(np.intp, copy=False)
            self._union_of = (pairs, smoothed_pairs)
        return self._union

    def step(self, chain, slots, vrb):
        """One exact ZOH step: ``chain`` ``(N, 5, 3)``, slot jets ``(N, 5, 3)`` (or positions
        ``(N, 3)``), VRB jet ``(2, 5, 3)`` -> (next chain, field ``(N, 3)``)."""
        slots = np.asarray(slots, dtype=float)
        slot_velocities = slots[:, 1] if slots.ndim == 3 else None
        slot_positions = slots[:, 0] if slots.ndim == 3 else slots
        smoothed = chain[:, 1] if self.params.swarm_guard_smoothed else None
        field = self.fields(slot_positions, chain[:, 0], vrb, smoothed, slot_velocities)
        new_chain = (chain.reshape(-1, 3 * SIZE) @ self._phi_rows).reshape(chain.shape)
        new_chain += self._gamma_column * field[:, None, :]
        return new_chain, field

    def _inputs(self, context):
        slots = self._slot_port.Eval(context)
        vrb = self._vrb_port.Eval(context)
        # Both come from the diagram's own systems: one reduction each (a sum is finite iff
        # every entry is, unless it overflows -- then the full test decides).
        if not (math.isfinite(slots.sum()) and math.isfinite(vrb.sum())) and not (
                np.all(np.isfinite(slots)) and np.all(np.isfinite(vrb))):
            raise RuntimeError("VectorFieldSystem: non-finite value on input 'slot_targets' or 'vrb_jet'")
        return slots.reshape(self.num_quads, SIZE, 3), vrb.reshape(2, SIZE, 3)

    def _update(self, context, discrete_state):
        slots, vrb = self._inputs(context)
        chain = context.get_discrete_state(self._chain_index).get_value().reshape(self.num_quads, SIZE, 3)
        new_chain, field = self.step(chain, slots, vrb)
        discrete_state.get_mutable_vector(self._chain_index).set_value(new_chain.reshape(-1))
        discrete_state.get_mutable_vector(self._magnitude_index).set_value(
            np.sqrt(np.einsum("nd,nd->n", field, field)))

    def deformation_jet(self, chain):
        """``(N, 5, 3)`` jets of e from the chain state ``(N, 5, 3)``."""
        chain = np.asarray(chain, dtype=float)
        return (chain.reshape(-1, 3 * SIZE) @ self._jet_rows).reshape(chain.shape)

    def _calc_local_reference(self, context, output):
        slots = self._slot_port.Eval(context)
        chain = context.get_discrete_state(self._chain_index).get_value()
        output.SetFromVector(slots + (chain.reshape(self.num_quads, 3 * SIZE) @ self._jet_rows).reshape(-1))
