"""Virtual Rigid Body (VRB) kinematics: from the VRB jet and local positions to flat outputs.

Implements Prop. 1 and Prop. 2 of Zhou, Wang, Schwager: the position of quad i in the world
frame is ``p_i = p_v + R_v r_i`` (``r_i`` in the VRB frame F_v), and its derivatives follow
the Leibniz rule

    p_i^(k) = p_v^(k) + sum_{j=0..k} C(k, j) R_v^(j) r_i^(k-j),      k = 0..4,

which is Prop. 2 (time-varying ``r_i``, a transformation) and reduces to Prop. 1 when
``r_i`` is constant (``r_i^(m) = 0`` for m >= 1).

Layouts (docs/interfaces.md):

* VRB jet ``(2, 5, 3)``: ``[0]`` position p_v (world, m), ``[1]`` ZYX Euler angles
  ``[roll, pitch, yaw]`` (rad), derivative order 0..4 on axis 1. R_v = Rz(yaw) Ry(pitch) Rx(roll).
* local positions ``(N, 5, 3)`` in the VRB frame (m).
* flat outputs ``(N, 5, 4)``: ``[x, y, z, yaw]`` world frame, derivative order 0..4.
"""

import numpy as np

from drake_vrb import jets

from pydrake.systems.framework import LeafSystem

SIZE = jets.SIZE  # derivative orders 0..4

# LEIBNIZ[k, m, j] = C(k, m) if j == k - m else 0: the coefficient of R^(j) r^(m) in p^(k).
_LEIBNIZ = np.zeros((SIZE, SIZE, SIZE))
for _k in range(SIZE):
    for _m in range(_k + 1):
        _LEIBNIZ[_k, _m, _k - _m] = jets.BINOM[_k, _m]


def vrb_jet(position=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0)):
    """VRB jet ``(2, 5, 3)`` of a VRB at rest: ``position`` (world, m), ZYX ``euler``
    ``[roll, pitch, yaw]`` (rad); all derivatives 1..4 zero."""
    position = _as_finite(position, (3,), "position")
    euler = _as_finite(euler, (3,), "euler")
    out = np.zeros((2, SIZE, 3))
    out[0, 0] = position
    out[1, 0] = euler
    return out


def euler_zyx_rotation_jet(euler):
    """Jet of the VRB rotation R_v = Rz(yaw) Ry(pitch) Rx(roll).

    Args:
        euler: ``(5, 3)`` derivatives 0..4 of ``[roll, pitch, yaw]`` (rad, rad/s^k).

    Returns:
        ``(5, 3, 3)``: R_v and its time derivatives 0..4 (R_v maps VRB-frame vectors to world),
        exact via jet arithmetic (no finite differences).
    """
    euler = _as_finite(euler, (SIZE, 3), "euler")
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
    rotation = np.empty((SIZE, 3, 3))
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
    return np.einsum("kmj,jab->kamb", _LEIBNIZ, rotation_jet).reshape(3 * SIZE, 3 * SIZE)


def compose_world_positions(vrb, local):
    """World-frame position jets of all quads (paper Prop. 1 / Prop. 2).

    Args:
        vrb: ``(2, 5, 3)`` VRB jet (position p_v, ZYX Euler angles).
        local: ``(N, 5, 3)`` local position jets r_i in the VRB frame (m); constant r_i
            (zero derivatives) gives Prop. 1.

    Returns:
        ``(N, 5, 3)`` world positions p_i and derivatives 0..4 (m, m/s^k).
    """
    vrb = _as_finite(vrb, (2, SIZE, 3), "vrb")
    local = _as_local(local)
    return _compose(vrb, local)


def _compose(vrb, local, operator=None):
    # One (N, 15) x (15, 15) product: the whole swarm in a single BLAS call.
    if operator is None:
        operator = leibniz_operator(euler_zyx_rotation_jet(vrb[1]))
    world = local.reshape(local.shape[0], 3 * SIZE) @ operator.T
    world += vrb[0].reshape(3 * SIZE)
    return world.reshape(local.shape)


def flat_outputs(vrb, local, yaw=None):
    """Flat outputs ``(N, 5, 4)`` = ``[x, y, z, yaw]`` jets of every quad.

    Args:
        vrb: ``(2, 5, 3)`` VRB jet.
        local: ``(N, 5, 3)`` local position jets (VRB frame, m).
        yaw: ``(N, 5)`` yaw jets of each quad (rad), or None for the VRB's yaw jet for every
            quad (the paper leaves yaw free; following the VRB heading keeps the nose forward).
    """
    vrb = _as_finite(vrb, (2, SIZE, 3), "vrb")
    local = _as_local(local)
    n = local.shape[0]
    out = np.empty((n, SIZE, 4))
    out[:, :, :3] = _compose(vrb, local)
    if yaw is None:
        out[:, :, 3] = vrb[1, :, 2]
    else:
        out[:, :, 3] = _as_finite(yaw, (n, SIZE), "yaw")
    return out


class VrbComposer(LeafSystem):
    """Composes the VRB jet and the swarm's local reference into world flat references.

    Input ports:
        ``vrb_jet`` (30): the ``(2, 5, 3)`` VRB jet, C-order.
        ``local_reference`` (15N): ``(N, 5, 3)`` local position jets, C-order.
    Output port:
        ``flat_reference`` (20N): ``(N, 5, 4)`` flat outputs (:func:`flat_outputs`, yaw = the
        VRB's yaw jet for every quad), direct feedthrough from both inputs.
    """

    def __init__(self, num_quads):
        super().__init__()
        if int(num_quads) != num_quads or num_quads < 1:
            raise ValueError(f"VrbComposer.num_quads: expected a positive integer, got {num_quads!r}")
        self.num_quads = int(num_quads)
        n = self.num_quads
        self._vrb_port = self.DeclareVectorInputPort("vrb_jet", 2 * SIZE * 3)
        self._local_port = self.DeclareVectorInputPort("local_reference", n * SIZE * 3)
        self.DeclareVectorOutputPort("flat_reference", n * SIZE * 4, self._calc_flat_reference)
        self._operator_key = self._operator = None  # cache, see _calc_flat_reference

    def _calc_flat_reference(self, context, output):
        vrb = self._vrb_port.Eval(context)
        local = self._local_port.Eval(context)
        # The VRB jet changes only at its source's updates, the local reference at every
        # controller step: keep the Prop. 2 operator of the last VRB attitude jet (keyed by
        # its bytes: one comparison, no numpy call).
        key = vrb[SIZE * 3:].tobytes()
        if key != self._operator_key:
            self._operator_key = key
            self._operator = leibniz_operator(euler_zyx_rotation_jet(vrb[SIZE * 3:].reshape(SIZE, 3)))
        # Written straight into the output vector: (N, 5, 4) = [p_i jet | the VRB's yaw jet].
        out = output.get_mutable_value().reshape(self.num_quads, SIZE, 4)
        out[:, :, :3] = _compose(vrb.reshape(2, SIZE, 3), local.reshape(self.num_quads, SIZE, 3),
                                 self._operator)
        out[:, :, 3] = vrb[SIZE * 3 + 2::3]


def _as_finite(value, shape, name):
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name}: expected a numeric array of shape {shape}, got {value!r}") from error
    if array.shape != tuple(shape):
        raise ValueError(f"{name}: expected shape {tuple(shape)}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: expected finite values, got NaN or inf")
    return array


def _as_local(local):
    array = np.asarray(local, dtype=float)
    if array.ndim != 3 or array.shape[1:] != (SIZE, 3):
        raise ValueError(f"local: expected shape (N, {SIZE}, 3), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError("local: expected finite values, got NaN or inf")
    return array
