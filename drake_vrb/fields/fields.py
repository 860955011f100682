"""The paper's layered vector fields on the quads (Sec. V), as pure vectorized numpy functions.

* :func:`v0` -- formation field ``A (r_d - r)`` (Sec. V-A), VRB frame.
* V1, the field on the VRB itself (eq. 2-3), lives with the VRB: ``drake_vrb.vrb.obstacle_field``.
* :func:`v2_obstacles` -- per-quad obstacle repulsion (eq. 4), world frame, horizontal; rotate
  it into the VRB frame with ``R_v^T`` (eq. 5) -- :func:`v2_local` does both.
* :func:`v3_neighbours` -- inter-quad repulsion (Sec. V-C) over neighbour pairs found by
  :func:`neighbour_pairs` (``scipy.spatial.cKDTree.query_pairs``), so a step is O(N log N).

Obstacles here are ``(K, 3)`` rows ``[x, y, radius]`` (world frame, m): the paper's vertical
infinite cylinders; :mod:`drake_vrb.fields.shape_fields` gives V2 of any other shape and of the
flight volume's boundaries.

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
* V2 gets a tangential part (``obstacle_swirl`` x the radial one) round the side each quad is
  already on, seen along its slot's velocity (:func:`parting_direction`): with the paper's
  purely radial field a quad whose slot path runs through a cylinder's axis is only pushed
  backwards, stalls in front of it and is finally dragged through it by V0, and with a one-way
  swirl a dense formation's crowd is bulldozed round one side; parting lets it flow round a
  post like a stream. Set ``obstacle_swirl`` 0 for the paper's field.
* The fields are evaluated where the quads will be: the smoothed reference (what a quad flies)
  lags the field flow by about 4 / smoothing_rate, so each (quad, cylinder) entry and each pair
  takes its magnitude at the nearer of its flow and reference distances (the direction stays
  the flow's, so the field stays continuous and the reference smooth). One-sided: it only
  repels more while the reference lags, so it cannot make the flow oscillate.
* Vertical components are zero for obstacles (cylinders); V3 is 3-D in the VRB frame by
  default (``swarm_planar=False``) because 3-D formations such as the Pyramid may stack quads
  vertically, where a planar field would not push at all.

``field_system.VectorFieldSystem`` (one LeafSystem for the whole swarm) turns them into a C4
local reference per quad.
"""

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from drake_vrb.fields.kernels import gather_kernel, pair_forces_kernel, pair_index
from drake_vrb.math import compiled
from drake_vrb.math.checks import check_non_negative, check_positive

# ---- parameters ------------------------------------------------------------------------------

@dataclasses.dataclass
class VectorFieldParams:
    """Gains of V0, V2, V3 and of the reference smoothing chain (all SI).

    Starting points were the numbers of a public ROS implementation of the paper (Gaussians
    ``coef exp(-d^2 / 2 sigma^2)``: formation 1.0, obstacle 13.0, swarm 5.0, sigma 1.0, swarm
    clearance 0.4 m, obstacle clearance 0.8 m). Here the fields are velocities of the
    reference (m/s), so the gains were retuned: 13 m/s would drive the reference at up to
    13 m/s and deform a formation by 4-5 m. With these defaults, a VRB at 1 m/s (2 m/s) flying
    a slot straight at a 0.5 m cylinder keeps the reference >= 1.5 m (0.9 m) from its surface
    with peak reference acceleration ~2.2 (4.2) m/s^2; tests/fields/test_fields.py measures
    the clearance against the Drake default quad's radius (0.225 m).

    Attributes:
        formation_gain: A (1/s), V0 = A (r_d - r); also the rate at which a deformed
            reference relaxes back to its slot.
        smoothing_rate: lambda (1/s) of the 4-pole smoothing chain (see VectorFieldSystem).
        obstacle_gain: C (m/s), V2 magnitude inside the obstacle clearance shell.
        obstacle_sigma: m, Gaussian width of V2 beyond the shell.
        obstacle_clearance: m, shell around each cylinder surface with full-strength V2.
        obstacle_cutoff: m from the cylinder SURFACE beyond which V2 is exactly 0.
        obstacle_swirl: ratio of the tangential part of V2 to the radial one (0 = the paper's
            purely radial field); it turns round the side each quad is on
            (:func:`parting_direction`). Measured on a 5 x 13 block at 1 m spacing flown at
            1.6 m/s through a 1.5 m cylinder: body clearance 1.13 m with parting, 0.40 m with a
            one-way swirl (tests/fields/test_fields.py).
        obstacle_parting_width: m, lateral offset over which the parting sense blends
            smoothly from one side to the other (a tanh, so V2 stays continuous).
        swarm_gain: D (m/s), V3 magnitude for neighbours inside ``swarm_clearance``.
        swarm_sigma: m, Gaussian width of V3.
        swarm_clearance: m, centre-to-centre distance with full-strength V3.
        swarm_cutoff: m, centre-to-centre neighbour radius; V3 is exactly 0 beyond. Above the
            formation library's safety diameter (0.6 m in formations/*.yaml), so V3 pushes
            references apart before the safety layer has to, and below the formations' slot
            spacing (1 m and more), so formations at rest are undisturbed.
        swarm_planar: zero the VRB-frame z component of V3.
        boundary_cutoff: m from a boundary of the flight volume (ground, ceiling, fence) where
            its V2 reaches exactly 0; the teleoperated VRB keeps its formation's slots this far
            off every boundary, so a formation at rest near one is not deformed.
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
    swarm_clearance: float = 0.7
    swarm_cutoff: float = 0.9
    obstacle_parting_width: float = 0.5
    swarm_planar: bool = False
    boundary_cutoff: float = 0.8

    def __post_init__(self):
        for name in ("formation_gain", "smoothing_rate", "obstacle_sigma", "obstacle_cutoff",
                     "swarm_sigma", "swarm_cutoff", "obstacle_parting_width", "boundary_cutoff"):
            check_positive(getattr(self, name), f"VectorFieldParams.{name}")
        for name in ("obstacle_gain", "swarm_gain", "obstacle_clearance", "swarm_clearance",
                     "obstacle_swirl"):
            check_non_negative(getattr(self, name), f"VectorFieldParams.{name}")
        if self.obstacle_cutoff <= self.obstacle_clearance:
            raise ValueError(f"VectorFieldParams.obstacle_cutoff: expected > obstacle_clearance "
                             f"({self.obstacle_clearance}), got {self.obstacle_cutoff}")
        if self.swarm_cutoff <= self.swarm_clearance:
            raise ValueError(f"VectorFieldParams.swarm_cutoff: expected > swarm_clearance "
                             f"({self.swarm_clearance}), got {self.swarm_cutoff}")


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


# ---- V2 --------------------------------------------------------------------------------------

def v2_obstacles(p_world, obstacles, params=None, velocity_world=None, p_reference=None):
    """Per-quad obstacle repulsion, eq. (4), world frame.

    Args:
        p_world: ``(N, 3)`` the quads' field-flow positions (world, m).
        obstacles: ``(K, 3)`` ``[x, y, radius]``.
        params: VectorFieldParams (obstacle_gain, obstacle_sigma, obstacle_clearance,
            obstacle_cutoff, obstacle_swirl, obstacle_parting_width).
        velocity_world: ``(N, 3)`` the quads' slot velocities (world, m/s), which pick the
            side each quad passes on (None = at rest: counter-clockwise).
        p_reference: ``(N, 3)`` the smoothed reference positions (world, m), or None; each
            (quad, cylinder) entry's magnitude then uses the nearer of the two surface
            distances (the direction stays the flow's, so the field stays continuous).
    Returns:
        ``(N, 3)`` m/s, horizontal (z = 0): the radial part points from each cylinder axis to
        the quad, with the magnitude :func:`shifted_gaussian` of the distance to the cylinder
        SURFACE (zero on an axis); plus ``obstacle_swirl`` times it tangentially round the
        side the quad is on as seen along its own velocity (see VectorFieldParams).
    """
    params = VectorFieldParams() if params is None else params
    p_world = np.asarray(p_world, dtype=float)
    obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    out = np.zeros(p_world.shape)
    if obstacles.shape[0] == 0 or params.obstacle_gain == 0.0:
        return out
    offset = p_world[:, None, :2] - obstacles[None, :, :2]  # (N, K, 2)
    centre_distance = np.sqrt(np.einsum("nkd,nkd->nk", offset, offset))
    surface = None
    if p_reference is not None:
        lagged = np.asarray(p_reference, dtype=float)[:, None, :2] - obstacles[None, :, :2]
        surface = np.minimum(centre_distance, np.sqrt(np.einsum("nkd,nkd->nk", lagged, lagged))) - obstacles[:, 2]
    out[:, :2] = v2_horizontal(offset, centre_distance, obstacles[:, 2], params, velocity_world, surface=surface)
    return out


def obstacle_profile(params):
    """The :class:`ShiftedGaussian` magnitude of V2 for ``params`` (VectorFieldParams)."""
    return ShiftedGaussian(params.obstacle_gain, params.obstacle_sigma, params.obstacle_clearance,
                           params.obstacle_cutoff)


def v2_horizontal(offset, centre_distance, radii, params, velocity_world=None, profile=None, surface=None):
    """Eq. (4) from the quad-obstacle geometry (the body of :func:`v2_obstacles`).

    ``offset`` ``(N, K, 2)`` quad minus obstacle axis and ``centre_distance`` ``(N, K)`` its
    norm (world, m); ``radii`` ``(K,)``; ``velocity_world`` ``(N, 2 or 3)`` or None;
    ``profile`` :func:`obstacle_profile` (built if None); ``surface`` ``(N, K)`` the distances
    the magnitude is taken at (default: ``centre_distance - radii``). Returns ``(N, 2)`` world
    m/s. Each row depends only on its own quad, so a subset of quads gives exactly those rows.
    """
    profile = obstacle_profile(params) if profile is None else profile
    magnitude = profile(centre_distance - radii if surface is None else surface)
    # (on an axis the offset is 0, so the floor only avoids 0/0 and the field is 0 there)
    scaled = (magnitude / np.maximum(centre_distance, 1e-12))[..., None] * offset  # (N, K, 2)
    out = scaled.sum(axis=1)
    if params.obstacle_swirl:
        # Tangential part: breaks the head-on symmetry in which a purely radial field only
        # pushes a quad backwards (a potential-field deadlock); +1 = counter-clockwise,
        # -1 = clockwise per (quad, obstacle), so that each quad passes on its own side.
        turn = parting_direction(offset, velocity_world, params)
        tangential = params.obstacle_swirl * turn[..., None] * scaled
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


def v2_local(r_local, vrb_position, vrb_rotation, obstacles, params=None, velocity_world=None,
             r_reference=None):
    """Eq. (5): V2 at the quads' local positions, expressed in the VRB frame.

    ``r_local`` ``(N, 3)`` VRB frame; ``vrb_position`` ``(3,)`` and ``vrb_rotation`` ``(3, 3)``
    (R_v, VRB -> world); ``velocity_world`` and the smoothed local reference ``r_reference``
    ``(N, 3)`` as in :func:`v2_obstacles`. Returns ``(N, 3)`` = R_v^T V2(p_v + R_v r) in the
    VRB frame (m/s).
    """
    p_world = vrb_position[None, :] + r_local @ vrb_rotation.T
    p_reference = None if r_reference is None else vrb_position[None, :] + r_reference @ vrb_rotation.T
    return v2_obstacles(p_world, obstacles, params, velocity_world, p_reference) @ vrb_rotation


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
            local reference, which lags ``r``). Each pair's magnitude is then taken at the
            shorter of ``|r_i - r_j|`` and ``|s_i - s_j|`` (direction ``r_i - r_j``), so a pair
            whose smoothed references are closer than their flow positions is pushed apart
            until they follow (the field system always passes it). ``pairs`` must then also contain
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
        field = v3_pair_field(r, pairs, params, swarm_profile(params), smoothed)
    return np.zeros((r.shape[0], 3)) if field is None else field


def swarm_profile(params):
    """The :class:`ShiftedGaussian` magnitude of V3 for ``params`` (VectorFieldParams)."""
    return ShiftedGaussian(params.swarm_gain, params.swarm_sigma, params.swarm_clearance,
                           params.swarm_cutoff)


_XYZ = np.arange(3)


def v3_pair_field(r, pairs, params, profile, r_smoothed=None, index=None):
    """The body of :func:`v3_neighbours` (validated arrays, ``profile`` =
    :func:`swarm_profile`); returns None where the field is exactly zero for every quad (no
    pair inside the cut-off), which is most steps of a formation flown at its spacing.
    Compiled (``fields.kernels``) when the kernels are enabled; ``index``:
    ``kernels.pair_index(pairs)`` if the caller keeps it (it is made here otherwise)."""
    if pairs.shape[0] == 0:
        return None
    if compiled.ENABLED:
        return _v3_compiled(r, pairs, params, profile, r_smoothed, index)
    i, j = pairs[:, 0], pairs[:, 1]
    offset = r[i] - r[j]
    if params.swarm_planar:
        offset[:, 2] = 0.0
    gap = np.sqrt(np.einsum("md,md->m", offset, offset))
    reach = gap
    if r_smoothed is not None:
        lagged = r_smoothed[i] - r_smoothed[j]
        if params.swarm_planar:
            lagged[:, 2] = 0.0
        reach = np.minimum(gap, np.sqrt(np.einsum("md,md->m", lagged, lagged)))
    # Candidates beyond the cut-off contribute exactly 0: drop them before the arithmetic.
    active = np.flatnonzero(reach < profile.zero_beyond)
    if active.size == 0:
        return None
    if active.size < gap.size:
        i, j, offset, gap, reach = i[active], j[active], offset[active], gap[active], reach[active]
    magnitude = profile(reach)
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


def _v3_compiled(r, pairs, params, profile, r_smoothed, index):
    """:func:`v3_pair_field` by ``fields.kernels``: the same arithmetic in the same order."""
    r = np.ascontiguousarray(r, dtype=float)
    pairs = np.ascontiguousarray(pairs, dtype=np.int64)
    force = np.empty((pairs.shape[0], 3))
    active = np.empty(pairs.shape[0])
    smoothed = r if r_smoothed is None else np.ascontiguousarray(r_smoothed, dtype=float)
    count = pair_forces_kernel(r, pairs, smoothed, float(params.swarm_planar), profile.zero_beyond, profile.clearance,
                               profile._exponent_scale, profile._floor, profile._scale,
                               0.0 if r_smoothed is None else 1.0, force, active)
    if count == 0:
        return None
    out = np.empty(r.shape)
    gather_kernel(force, active, *(pair_index(pairs, r.shape[0]) if index is None else index), out)
    return out
