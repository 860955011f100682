"""``VectorFieldSystem``: the layered fields V0 + V2 + V3 smoothed into a C4 local reference.

The pure fields are in :mod:`drake_vrb.fields.fields`; this module adds the deformation chain
that integrates them (the paper's field flow) and smooths the result into a reference whose
derivatives 0..4 are exact.
"""

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_vrb.fields.fields import (
    NeighbourCache,
    VectorFieldParams,
    obstacle_profile,
    swarm_profile,
    v2_horizontal,
    v3_pair_field,
)
from drake_vrb.fields.kernels import (
    cylinders_lateral_kernel,
    cylinders_near_kernel,
    cylinders_push_kernel,
    pair_index,
)
from drake_vrb.fields.shape_fields import boundary_profile, v2_shapes
from drake_vrb.geometry.movers import MovingRowInputs
from drake_vrb.geometry.world import BOUNDARY_GROUPS, as_world
from drake_vrb.math import compiled
from drake_vrb.math.checks import check_num_quads, check_positive
from drake_vrb.math.layouts import (
    DEFAULT_PERIOD,
    JET_SIZE,
    LOCAL_JET_SIZE,
    VRB_EULER,
    VRB_JET_SIZE,
    VRB_POSITION,
)
from drake_vrb.math.linear_chains import companion, zoh_discretize
from drake_vrb.math.ports import vector_view
from drake_vrb.math.rotations import rotation_from_rpy

NEIGHBOUR_SKIN = 0.6
"""m: the V3 neighbour lists' skin (candidates within the cut-off plus this, rebuilt once a
point has moved half of it)."""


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


class VectorFieldSystem(LeafSystem):
    """V0 + V2 + V3 in the VRB frame, smoothed into a C4 local reference for every quad.

    .. pydrake_system::

        name: VectorFieldSystem
        input_ports:
        - slot_targets
        - vrb_jet
        - obstacle_motion (with moving obstacles)
        - obstacle_status (with moving obstacles)
        output_ports:
        - local_reference
        - field_magnitude

    ``slot_targets`` (15N): the planner's slot jets r_i^d ``(N, 5, 3)`` (VRB frame, m).
    ``vrb_jet`` (30): the VRB jet ``(2, 5, 3)``. ``obstacle_motion`` and ``obstacle_status``
    place the moving obstacles' rows (``geometry.movers.MovingObstacles``' layout; V2 pushes from
    where a mover can be within ``mover_horizon``). ``local_reference`` (15N): p_VQ = r_i^d + e_i,
    jets ``(N, 5, 3)`` (VRB frame, m). ``field_magnitude`` (N): |V2 + V3| per quad (m/s) at the
    last update.

    Each coordinate of each quad's deformation carries the state ``[z, e, e', e'', e''']``:

        z' = -A z + V2(r^d + z) + V3(r^d + z)     (the paper's field flow, V0 = A (r^d - r))
        e  = z smoothed by four real poles at -lambda (no overshoot), so e^(0..4) are continuous
             and e^(5) is bounded -- the local reference r = r^d + e is C4 whatever the fields do.

    With the fields zero (free space) z = e = 0 stays exactly 0 and ``local_reference`` equals
    ``slot_targets`` bit for bit; near obstacles and neighbours the reference deforms and, once
    clear, relaxes back at the rate A. The fields are evaluated at the unsmoothed flow r^d + z
(a first-order system, stable for any repulsion stiffness, whereas feeding the smoothed e back
through four lags would oscillate for stiff fields) -- except where the smoothed reference
r^d + e, which the quad flies and which lags the flow, is nearer to a cylinder or to a
neighbour's reference: then that entry's magnitude is taken at the reference's distance (the
direction stays the flow's; one-sided, so it can over-separate briefly but not oscillate into
contact). V2 also reads the slot velocities
(order 1 of ``slot_targets``) to pick the side each quad passes a cylinder on.

    The linear part is discretised exactly (zero-order hold on the fields, ``expm`` once at
    construction); the fields are sampled every ``period``. Obstacle positions in the VRB frame
    use the VRB pose from ``vrb_jet`` and the quads' REFERENCE positions (not the measured
    state): there is no feedback from the plant, hence no loop through the controller.
    ``local_reference`` depends directly only on ``slot_targets`` (plus the state).

    Cost: each update evaluates V2 only for the quads within reach (radius + cut-off) of some
    obstacle and V3 only for the candidate pairs inside the cut-off -- everything skipped is
    exactly zero, so the field equals ``v2_local`` + ``v3_neighbours`` over ALL pairs bit for
    bit (tests/fields/test_field_system.py) -- and the chain is one ``(N, 15) x (15, 15)`` product.
    Measured on the 2-core development machine with the diagrams/paper_200_msl.yaml fields:
    about 0.4 ms per update for N = 200 near both cylinders (0.15 ms far from them), 0.8-1 ms
    for N = 1000 (1.2 / 2.0 ms before these shortcuts).
    """

    def __init__(self, num_quads, obstacles=None, params=None, period=DEFAULT_PERIOD, mover_horizon=1.25):
        super().__init__()
        self.num_quads = n = check_num_quads(num_quads, "VectorFieldSystem")
        check_positive(period, "VectorFieldSystem period")
        self.world = world = as_world(obstacles)
        self.obstacles = world.cylinders
        self._shapes = world.general_table     # every shape but the cylinders, and the boundaries
        self._is_boundary = np.isin(world.groups[len(world.cylinders):], BOUNDARY_GROUPS)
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
        self._boundary_profile = boundary_profile(self.params)
        # a quad farther than this from an obstacle's axis gets exactly zero V2 from it
        self._obstacle_reach_sq = (self._obstacle_radius + self._obstacle_profile.zero_beyond) ** 2
        self._swarm_profile = swarm_profile(self.params)
        # Not context state: pure caches, the field is the same with or without them.
        # (a wide skin: fewer rebuilds while formations re-form; the extra candidates, beyond the
        # cut-off, add exactly nothing)
        self._neighbours = NeighbourCache(self.params.swarm_cutoff, NEIGHBOUR_SKIN)
        self._smoothed_neighbours = NeighbourCache(self.params.swarm_cutoff, NEIGHBOUR_SKIN)
        self._union_of = (None, None)  # the two candidate lists self._union was made from
        self._union = self._union_index = None
        self._slot_port = self.DeclareVectorInputPort("slot_targets", LOCAL_JET_SIZE * n)
        self._vrb_port = self.DeclareVectorInputPort("vrb_jet", VRB_JET_SIZE)
        self._movers = MovingRowInputs(self, self._shapes, world.moving, world.first_mover - len(world.cylinders),
                                       mover_horizon, self.period)
        # State (N, 5, 3): axis 1 is [z, e, e', e'', e'''] (not a jet; see _jet_map).
        self._chain_index = self.DeclareDiscreteState(LOCAL_JET_SIZE * n)
        self._magnitude_index = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self._local_port = self.DeclareVectorOutputPort(
            "local_reference", LOCAL_JET_SIZE * n, self._calc_local_reference,
            prerequisites_of_calc={self._slot_port.ticket(),
                                   self.discrete_state_ticket(self._chain_index)})
        self._magnitude_port = self.DeclareStateOutputPort("field_magnitude", self._magnitude_index)

    def get_slot_targets_input_port(self):
        return self._slot_port

    def get_vrb_jet_input_port(self):
        return self._vrb_port

    def get_obstacle_motion_input_port(self):
        return self._movers.motion_port

    def get_obstacle_status_input_port(self):
        return self._movers.status_port

    def get_local_reference_output_port(self):
        return self._local_port

    def get_field_magnitude_output_port(self):
        return self._magnitude_port

    # -- pure step (also used by benchmarks) --
    def fields(self, slot_positions, z, vrb, e=None, slot_velocities=None, shapes=None):
        """V2 + V3 (VRB frame, ``(N, 3)``) at the flow positions ``slot_positions + z``, or
        where the smoothed references ``slot_positions + e`` are nearer (e None: the flow
        only)."""
        r = slot_positions + z
        smoothed = None if e is None else slot_positions + e
        total = np.zeros_like(r)
        frame = self._world_positions(r, smoothed, vrb) if self.params.obstacle_gain != 0.0 else None
        if self.obstacles.shape[0] and self.params.obstacle_gain != 0.0:
            near = self._obstacle_field(r, smoothed, vrb, slot_velocities, frame)
            if near is not None:
                rows, field = near
                total[rows] = field
        if len(self._shapes) and self.params.obstacle_gain != 0.0:
            near = self._shape_field(r, smoothed, vrb, slot_velocities, self._shapes if shapes is None else shapes,
                                     frame)
            if near is not None:
                rows, field = near
                total[rows] += field
        if self.num_quads > 1 and self.params.swarm_gain > 0:
            pairs = self._neighbours.pairs(r)
            if smoothed is not None:
                pairs = self._pair_union(pairs, self._smoothed_neighbours.pairs(smoothed))
            index = self._union_index if pairs is self._union else None
            field = v3_pair_field(r, pairs, self.params, self._swarm_profile, smoothed, index)
            if field is not None:
                total += field
        return total

    @staticmethod
    def _world_positions(r, smoothed, vrb):
        """``(R_WV, p_WQ, p_WR)``: the VRB's rotation and the world positions of the flow ``r``
        and of the smoothed references (None without them), shared by V2's parts."""
        R_WV = rotation_from_rpy(vrb[VRB_EULER, 0][None])[0]
        p_WR = None if smoothed is None else vrb[VRB_POSITION, 0] + smoothed @ R_WV.T
        return R_WV, vrb[VRB_POSITION, 0] + r @ R_WV.T, p_WR

    def _obstacle_field(self, r, smoothed, vrb, slot_velocities, frame=None):
        """Eq. (5) for the quads within reach of some obstacle: ``(rows, V2)`` with V2
        ``(len(rows), 3)`` in the VRB frame, or None if V2 is exactly zero for every quad.
        Equal to :func:`v2_local` on those rows (and it is zero on the others). ``frame``:
        ``_world_positions`` (made here if None)."""
        R_WV, p_WQ, p_WR = self._world_positions(r, smoothed, vrb) if frame is None else frame
        if compiled.ENABLED:
            return self._obstacle_field_compiled(r, smoothed, vrb, slot_velocities, R_WV, p_WQ, p_WR)
        offset = p_WQ[:, None, :2] - self._obstacle_xy  # (N, K, 2)
        distance_sq = np.einsum("nkd,nkd->nk", offset, offset)
        nearest_sq = distance_sq
        if smoothed is not None:
            lagged = p_WR[:, None, :2] - self._obstacle_xy
            nearest_sq = np.minimum(distance_sq, np.einsum("nkd,nkd->nk", lagged, lagged))
        rows = np.flatnonzero((nearest_sq < self._obstacle_reach_sq).any(axis=1))
        if rows.size == 0:
            return None
        if rows.size < r.shape[0]:
            offset, distance_sq, nearest_sq, r = offset[rows], distance_sq[rows], nearest_sq[rows], r[rows]
            if slot_velocities is not None:
                slot_velocities = slot_velocities[rows]
        velocity = self._slot_velocity(r, slot_velocities, vrb, R_WV)
        world = np.zeros((rows.size, 3))
        world[:, :2] = v2_horizontal(offset, np.sqrt(distance_sq), self._obstacle_radius, self.params,
                                      velocity, self._obstacle_profile,
                                      surface=np.sqrt(nearest_sq) - self._obstacle_radius)
        return rows, world @ R_WV

    def _obstacle_field_compiled(self, r, smoothed, vrb, slot_velocities, R_WV, p_WQ, p_WR):
        """``_obstacle_field`` by ``fields.kernels``: the same operations in the same order, with
        numpy's rotations, tanh and sums over the cylinders kept (so the result is the same)."""
        n, K = r.shape[0], self._obstacle_radius.shape[0]
        p_WR = p_WQ if smoothed is None else p_WR
        distance_sq, nearest_sq, rows = np.empty((n, K)), np.empty((n, K)), np.empty(n, np.int64)
        count = cylinders_near_kernel(p_WQ, p_WR, 0.0 if smoothed is None else 1.0, self._obstacle_xy[0],
                                      self._obstacle_reach_sq, distance_sq, nearest_sq, rows)
        if count == 0:
            return None
        rows = rows[:count]
        if count < n:
            r = r[rows]
            if slot_velocities is not None:
                slot_velocities = slot_velocities[rows]
        velocity = self._slot_velocity(r, slot_velocities, vrb, R_WV)
        turn = np.zeros((count, K))
        if self.params.obstacle_swirl:      # (fields.parting_direction)
            lateral, at_rest = np.empty((count, K)), np.empty(count, bool)
            cylinders_lateral_kernel(p_WQ, rows, np.ascontiguousarray(velocity), self._obstacle_xy[0], lateral,
                                     at_rest)
            turn = -np.tanh(lateral / self.params.obstacle_parting_width + 0.5)
            if at_rest.any():
                turn[at_rest] = 1.0
        profile = self._obstacle_profile
        scaled, tangential = np.empty((count, K, 2)), np.empty((count, K, 2))
        cylinders_push_kernel(p_WQ, rows, self._obstacle_xy[0], distance_sq, nearest_sq, self._obstacle_radius,
                              profile.clearance, profile._exponent_scale, profile._floor, profile._scale, turn,
                              float(self.params.obstacle_swirl), scaled, tangential)
        world = np.zeros((count, 3))
        world[:, :2] = scaled.sum(axis=1)       # (as fields.v2_horizontal sums)
        if self.params.obstacle_swirl:
            world[:, 0] -= tangential[..., 1].sum(axis=1)
            world[:, 1] += tangential[..., 0].sum(axis=1)
        return rows.astype(np.intp, copy=False), world @ R_WV

    def _shape_field(self, r, smoothed, vrb, slot_velocities, shapes, frame=None):
        """V2 of the shapes and the flight volume (:func:`~drake_vrb.fields.shape_fields.v2_shapes`)
        in the VRB frame: ``(rows, V2 (len(rows), 3))`` or None."""
        R_WV, p_WQ, p_WR = self._world_positions(r, smoothed, vrb) if frame is None else frame
        near = v2_shapes(p_WQ, shapes, self._is_boundary, self.params, self._obstacle_profile,
                         self._boundary_profile, lambda: self._slot_velocity(r, slot_velocities, vrb, R_WV), p_WR)
        if near is None:
            return None
        return near[0], near[1] @ R_WV

    @staticmethod
    def _slot_velocity(r, slot_velocities, vrb, R_WV):
        """World velocity of each slot: p_v' + R_v (omega x r + r_d'), yaw rate only (a
        teleoperated VRB is yaw-only; this only picks a side to pass on)."""
        local = np.zeros_like(r) if slot_velocities is None else slot_velocities.copy()
        yaw_rate = vrb[VRB_EULER, 1, 2]
        local[:, 0] -= yaw_rate * r[:, 1]
        local[:, 1] += yaw_rate * r[:, 0]
        return vrb[VRB_POSITION, 1] + local @ R_WV.T

    def _pair_union(self, pairs, smoothed_pairs):
        """Union of the two candidate lists sorted by (i, j) (= ``np.unique(.., axis=0)``),
        recomputed only when either was rebuilt (a NeighbourCache returns the same array
        object until its next build), with the compiled V3's index of it. Pairs are encoded as
        ``i N + j`` so that the union is a sort of one integer array."""
        if pairs is not self._union_of[0] or smoothed_pairs is not self._union_of[1]:
            n = self.num_quads
            codes = np.concatenate([pairs[:, 0] * n + pairs[:, 1], smoothed_pairs[:, 0] * n + smoothed_pairs[:, 1]])
            codes.sort()
            codes = codes[np.concatenate([[True], codes[1:] != codes[:-1]])] if codes.size else codes
            self._union = np.stack(np.divmod(codes, n), axis=1).astype(np.intp, copy=False)
            self._union_index = pair_index(self._union, n)
            self._union_of = (pairs, smoothed_pairs)
        return self._union

    def step(self, chain, slots, vrb, shapes=None):
        """One exact ZOH step: ``chain`` ``(N, 5, 3)``, slot jets ``(N, 5, 3)`` (or positions
        ``(N, 3)``), VRB jet ``(2, 5, 3)``, the shape table with the moving rows placed (None:
        as built) -> (next chain, field ``(N, 3)``)."""
        slots = np.asarray(slots, dtype=float)
        slot_velocities = slots[:, 1] if slots.ndim == 3 else None
        slot_positions = slots[:, 0] if slots.ndim == 3 else slots
        field = self.fields(slot_positions, chain[:, 0], vrb, chain[:, 1], slot_velocities, shapes)
        new_chain = (chain.reshape(-1, 3 * JET_SIZE) @ self._phi_rows).reshape(chain.shape)
        new_chain += self._gamma_column * field[:, None, :]
        return new_chain, field

    def _inputs(self, context):
        slots = vector_view(self._slot_port, context)
        vrb = vector_view(self._vrb_port, context)
        # Both come from the diagram's own systems: one reduction each (a sum is finite iff
        # every entry is, unless it overflows -- then the full test decides).
        if not (math.isfinite(slots.sum()) and math.isfinite(vrb.sum())) and not (
                np.all(np.isfinite(slots)) and np.all(np.isfinite(vrb))):
            raise RuntimeError("VectorFieldSystem: non-finite value on input 'slot_targets' or 'vrb_jet'")
        return slots.reshape(self.num_quads, JET_SIZE, 3), vrb.reshape(2, JET_SIZE, 3)

    def _update(self, context, discrete_state):
        slots, vrb = self._inputs(context)
        chain = context.get_discrete_state(self._chain_index).get_value().reshape(self.num_quads, JET_SIZE, 3)
        new_chain, field = self.step(chain, slots, vrb, self._movers.table(context))
        discrete_state.get_mutable_vector(self._chain_index).set_value(new_chain.reshape(-1))
        discrete_state.get_mutable_vector(self._magnitude_index).set_value(
            np.sqrt(np.einsum("nd,nd->n", field, field)))

    def deformation_jet(self, chain):
        """``(N, 5, 3)`` jets of e from the chain state ``(N, 5, 3)``."""
        chain = np.asarray(chain, dtype=float)
        return (chain.reshape(-1, 3 * JET_SIZE) @ self._jet_rows).reshape(chain.shape)

    def _calc_local_reference(self, context, output):
        slots = vector_view(self._slot_port, context)
        chain = context.get_discrete_state(self._chain_index).get_value()
        output.SetFromVector(slots + (chain.reshape(self.num_quads, 3 * JET_SIZE) @ self._jet_rows).reshape(-1))
