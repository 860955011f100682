"""Virtual Rigid Body (VRB) kinematics: from the VRB jet and local positions to flat outputs.

Implements Prop. 1 and Prop. 2 of Zhou, Wang, Schwager: the position of quad i in the world
frame is ``p_i = p_v + R_v r_i`` (``r_i`` in the VRB frame F_v), and its derivatives follow
the Leibniz rule

    p_i^(k) = p_v^(k) + sum_{j=0..k} C(k, j) R_v^(j) r_i^(k-j),      k = 0..4,

which is Prop. 2 (time-varying ``r_i``, a transformation) and reduces to Prop. 1 when
``r_i`` is constant (``r_i^(m) = 0`` for m >= 1).

Layouts (drake_vrb.math.layouts):

* VRB jet ``(2, 5, 3)``: ``[0]`` position p_v (world, m), ``[1]`` ZYX Euler angles
  ``[roll, pitch, yaw]`` (rad), derivative order 0..4 on axis 1. R_v = Rz(yaw) Ry(pitch) Rx(roll).
* local positions ``(N, 5, 3)`` in the VRB frame (m).
* flat outputs ``(N, 5, 4)``: ``[x, y, z, yaw]`` world frame, derivative order 0..4.
"""

import numpy as np
from numba import types
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from drake_vrb.math import compiled, jets
from drake_vrb.math.checks import check_num_quads, finite_array
from drake_vrb.math.layouts import (
    FLAT_OUTPUTS,
    JET_SIZE,
    LOCAL_JET_SIZE,
    VRB_EULER,
    VRB_EULER_OFFSET,
    VRB_JET_SIZE,
    VRB_POSITION,
    VRB_YAW_ENTRIES,
)
from drake_vrb.math.ports import vector_view

# LEIBNIZ[k, m, j] = C(k, m) if j == k - m else 0: the coefficient of R^(j) r^(m) in p^(k).
_LEIBNIZ = np.zeros((JET_SIZE, JET_SIZE, JET_SIZE))
for _k in range(JET_SIZE):
    for _m in range(_k + 1):
        _LEIBNIZ[_k, _m, _k - _m] = jets.BINOM[_k, _m]


def vrb_jet(position=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0)):
    """VRB jet ``(2, 5, 3)`` of a VRB at rest: ``position`` (world, m), ZYX ``euler``
    ``[roll, pitch, yaw]`` (rad); all derivatives 1..4 zero."""
    position = finite_array(position, "position", (3,))
    euler = finite_array(euler, "euler", (3,))
    out = np.zeros((2, JET_SIZE, 3))
    out[VRB_POSITION, 0] = position
    out[VRB_EULER, 0] = euler
    return out


def euler_zyx_rotation_jet(euler):
    """Jet of the VRB rotation R_v = Rz(yaw) Ry(pitch) Rx(roll).

    Args:
        euler: ``(5, 3)`` derivatives 0..4 of ``[roll, pitch, yaw]`` (rad, rad/s^k).

    Returns:
        ``(5, 3, 3)``: R_v and its time derivatives 0..4 (R_v maps VRB-frame vectors to world),
        exact via jet arithmetic (no finite differences).
    """
    euler = finite_array(euler, "euler", (JET_SIZE, 3))
    scalar = jets.as_scalar_jets(euler)  # (3, 5): roll, pitch, yaw scalar jets
    # sin and cos jets in one Faa di Bruno call (= jets.sin, jets.cos; fewer numpy calls).
    s0, c0 = np.sin(scalar[:, 0]), np.cos(scalar[:, 0])
    outer = np.stack([np.stack([s0, c0, -s0, -c0, s0], axis=-1),
                      np.stack([c0, -s0, -c0, s0, c0], axis=-1)])  # (2, 3, 5)
    (sr, sp, sy), (cr, cp, cy) = jets.compose(outer, scalar)
    # Batched jet products (a few numpy calls; this runs every step).
    sp_sr, sp_cr = _jet_products(np.stack([sp, sp]), np.stack([sr, cr]))
    left = np.stack([cy, cy, sy, cy, sy, sy, sy, cy, sy, cy, cp, cp])
    right = np.stack([cp, sp_sr, cr, sp_cr, sr, cp, sp_sr, cr, sp_cr, sr, sr, cr])
    p = _jet_products(left, right)
    rotation = np.empty((JET_SIZE, 3, 3))
    rotation[:, 0, 0] = p[0]
    rotation[:, 0, 1] = p[1] - p[2]
    rotation[:, 0, 2] = p[3] + p[4]
    rotation[:, 1, 0] = p[5]
    rotation[:, 1, 1] = p[6] + p[7]
    rotation[:, 1, 2] = p[8] - p[9]
    rotation[:, 2, 0] = -sp
    rotation[:, 2, 1] = p[10]
    rotation[:, 2, 2] = p[11]
    return rotation


def _jet_products(left, right):
    """Row-wise products of scalar jets ``(M, 5) x (M, 5)`` -- :func:`jets.mul` (Leibniz
    rule) in one einsum."""
    return np.einsum("kij,ni,nj->nk", _LEIBNIZ, left, right)


def leibniz_operator(rotation_jet):
    """The (15, 15) linear map ``vec(r jet) -> vec((R_v r) jet)`` of Prop. 2.

    ``rotation_jet`` is ``(5, 3, 3)``; rows index ``(k, a)`` (derivative order k of world
    component a), columns ``(m, b)`` (order m of local component b), both flattened
    C-order, so that ``(R_v r)^(k) = sum_m C(k, m) R_v^(k-m) r^(m)``.
    """
    return np.einsum("kmj,jab->kamb", _LEIBNIZ, rotation_jet).reshape(3 * JET_SIZE, 3 * JET_SIZE)


def compose_world_positions(vrb, local):
    """World-frame position jets of all quads (paper Prop. 1 / Prop. 2).

    Args:
        vrb: ``(2, 5, 3)`` VRB jet (position p_v, ZYX Euler angles).
        local: ``(N, 5, 3)`` local position jets r_i in the VRB frame (m); constant r_i
            (zero derivatives) gives Prop. 1.

    Returns:
        ``(N, 5, 3)`` world positions p_i and derivatives 0..4 (m, m/s^k).
    """
    vrb = finite_array(vrb, "vrb", (2, JET_SIZE, 3))
    local = _as_local(local)
    return _compose(vrb, local)


def _compose(vrb, local, operator=None):
    # One (N, 15) x (15, 15) product: the whole swarm in a single BLAS call.
    if operator is None:
        operator = leibniz_operator(euler_zyx_rotation_jet(vrb[VRB_EULER]))
    world = local.reshape(local.shape[0], LOCAL_JET_SIZE) @ operator.T
    world += vrb[VRB_POSITION].reshape(LOCAL_JET_SIZE)
    return world.reshape(local.shape)


@compiled.kernel(types.void(compiled.IN2, compiled.IN2, compiled.IN1, compiled.IN1, compiled.OUT3))
def _compose_kernel(local, operator, vrb_position, yaw, out):
    """:func:`_compose` into ``out`` ``(N, 5, 4)`` with the VRB ``yaw`` jet ``(5,)`` as the 4th
    column (the composer's output). ``local`` ``(N, 15)``; only the blocks of order m <= k of the
    Prop. 2 ``operator`` are summed (the others are zero)."""
    for i in range(local.shape[0]):
        for k in range(JET_SIZE):
            for a in range(3):
                row = 3 * k + a
                total = 0.0
                for column in range(3 * (k + 1)):
                    total += operator[row, column] * local[i, column]
                out[i, k, a] = total + vrb_position[row]
            out[i, k, 3] = yaw[k]


def flat_outputs(vrb, local, yaw=None):
    """Flat outputs ``(N, 5, 4)`` = ``[x, y, z, yaw]`` jets of every quad.

    Args:
        vrb: ``(2, 5, 3)`` VRB jet.
        local: ``(N, 5, 3)`` local position jets (VRB frame, m).
        yaw: ``(N, 5)`` yaw jets of each quad (rad), or None for the VRB's yaw jet for every
            quad (the paper leaves yaw free; following the VRB heading keeps the nose forward).
    """
    vrb = finite_array(vrb, "vrb", (2, JET_SIZE, 3))
    local = _as_local(local)
    n = local.shape[0]
    out = np.empty((n, JET_SIZE, FLAT_OUTPUTS))
    out[:, :, :3] = _compose(vrb, local)
    if yaw is None:
        out[:, :, 3] = vrb[VRB_EULER, :, 2]
    else:
        out[:, :, 3] = finite_array(yaw, "yaw", (n, JET_SIZE))
    return out


class VrbComposer(LeafSystem):
    """Composes the VRB jet and the swarm's local reference into world flat references
    (Prop. 1/2).

    .. pydrake_system::

        name: VrbComposer
        input_ports:
        - vrb_jet
        - local_reference
        output_ports:
        - flat_reference

    ``vrb_jet`` (30): the ``(2, 5, 3)`` VRB jet (p_WV and the ZYX angles of R_WV, derivatives
    0..4). ``local_reference`` (15N): ``(N, 5, 3)`` jets of each quad's position p_VQ in the
    VRB frame (m). ``flat_reference`` (20N): ``(N, 5, 4)`` flat outputs (:func:`flat_outputs`:
    p_WQ = p_WV + R_WV p_VQ and its derivatives, m; yaw = the VRB's yaw jet for every quad),
    direct feedthrough from both inputs.
    """

    def __init__(self, num_quads):
        super().__init__()
        self.num_quads = n = check_num_quads(num_quads, "VrbComposer")
        self._vrb_port = self.DeclareVectorInputPort("vrb_jet", VRB_JET_SIZE)
        self._local_port = self.DeclareVectorInputPort("local_reference", n * LOCAL_JET_SIZE)
        # The Prop. 2 operator of the VRB attitude jet: the attitude changes only at the VRB
        # source's updates (and for a teleoperated VRB only while it turns), the local
        # reference at every step, so the cache entry keeps the operator of the last attitude
        # and recomputes it only when the attitude's bytes differ.
        self._operator_cache = self.DeclareCacheEntry(
            "Leibniz operator of the VRB attitude",
            ValueProducer(allocate=lambda: AbstractValue.Make((b"", None)),
                          calc=self._calc_operator),
            {self._vrb_port.ticket()})
        self._flat_port = self.DeclareVectorOutputPort(
            "flat_reference", n * JET_SIZE * FLAT_OUTPUTS, self._calc_flat_reference,
            {self._operator_cache.ticket(), self._local_port.ticket()})

    def get_vrb_jet_input_port(self):
        return self._vrb_port

    def get_local_reference_input_port(self):
        return self._local_port

    def get_flat_reference_output_port(self):
        return self._flat_port

    def _calc_operator(self, context, value):
        attitude = self._vrb_port.Eval(context)[VRB_EULER_OFFSET:]
        key = attitude.tobytes()
        if key != value.get_value()[0]:
            operator = leibniz_operator(euler_zyx_rotation_jet(attitude.reshape(JET_SIZE, 3)))
            value.set_value((key, operator))

    def _calc_flat_reference(self, context, output):
        vrb = self._vrb_port.Eval(context)
        local = vector_view(self._local_port, context)
        operator = self._operator_cache.Eval(context)[1]
        # Written straight into the output vector: (N, 5, 4) = [p_i jet | the VRB's yaw jet].
        out = output.get_mutable_value().reshape(self.num_quads, JET_SIZE, FLAT_OUTPUTS)
        if compiled.ENABLED:
            _compose_kernel(local.reshape(self.num_quads, LOCAL_JET_SIZE), operator, vrb[:LOCAL_JET_SIZE],
                            vrb[VRB_YAW_ENTRIES].copy(), out)
            return
        out[:, :, :3] = _compose(vrb.reshape(2, JET_SIZE, 3), local.reshape(self.num_quads, JET_SIZE, 3),
                                 operator)
        out[:, :, 3] = vrb[VRB_YAW_ENTRIES]


def _as_local(local):
    array = np.asarray(local, dtype=float)
    if array.ndim != 3 or array.shape[1:] != (JET_SIZE, 3):
        raise ValueError(f"local: expected shape (N, {JET_SIZE}, 3), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError("local: expected finite values, got NaN or inf")
    return array
