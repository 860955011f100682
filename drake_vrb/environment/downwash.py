"""Downwash: the air a quad blows down, felt by the quads below it.

A simple model, each part from a textbook:

* **Slipstream** (momentum theory of a hovering rotor, e.g. Leishman, *Principles of Helicopter
  Aerodynamics*, 2nd ed. 2006, ch. 2): the four rotors of total disc area ``A = 4 pi r_p^2``
  carrying the quad's thrust T induce ``v_h = sqrt(T / (2 rho A))``, and the fully developed
  slipstream below moves at ``2 v_h`` with half the disc area.
* **Far wake** (a turbulent round jet, Pope, *Turbulent Flows*, 2000, sec. 5.1, from Hussein et
  al. 1994): the slipstream mixes into a self-similar jet whose centreline speed decays as
  ``u_c(d) = B sqrt(4 T / (pi rho)) / d`` at depth d (``sqrt(4 T / (pi rho))`` is ``U d_J``
  of a jet carrying the momentum flux T), ``B = 5.8``, with a Gaussian profile
  ``u = u_c exp(-ln 2 (r / r_half)^2)`` whose half-width grows as ``r_half = r_s + S d``,
  ``S = 0.094`` (``r_s = sqrt(2) r_p``, the slipstream's radius). The centreline speed is the
  smaller of the slipstream's and the jet's.

The wake is vertical (the upper quad's tilt and the wind do not carry it), it is cut beyond
three half-widths (0.2 % of the centreline) and faded out smoothly over the last fifth of
``depth``, and the wakes of several quads above add up. It is returned as an air velocity:
the plant's aerodynamics turn it into force (RotorPy's inflow term ``k_z`` -- the thrust a
rotor loses in an axial flow -- and the airframe's vertical drag), so a quad in a neighbour's
wake sinks by a physical cause, which the safety layer's taller-than-wide separation metric
(``safety.downwash_ratio``) stands for.
"""

import dataclasses
import math

import numpy as np
from numba import types
from pydrake.systems.framework import LeafSystem
from scipy.spatial import cKDTree

from drake_vrb.math import compiled
from drake_vrb.math.checks import check_num_quads, check_positive
from drake_vrb.math.compiled import IN1, IN2_STRIDED, OUT2, kernel
from drake_vrb.math.layouts import POSITION, ROTOR_COUNT, STATE_SIZE, XYZ
from drake_vrb.math.ports import vector_view

LN2 = math.log(2.0)
REACH = 3.0  # half-widths beyond which the wake is cut
FADE = 0.2  # share of the depth over which the wake fades out


@dataclasses.dataclass(frozen=True)
class WakeModel:
    """Figures of the wake (module docstring).

    Attributes:
        rotor_radius: r_p, m.
        depth: m below a quad beyond which its wake is not felt.
        jet_constant: B of the round jet's centreline decay (Pope: 5.8).
        spreading_rate: S, the jet's half-width growth (Pope: 0.094).
        air_density: rho, kg/m^3.
    """

    rotor_radius: float
    depth: float
    jet_constant: float = 5.8
    spreading_rate: float = 0.094
    air_density: float = 1.225

    def __post_init__(self):
        for f in dataclasses.fields(self):
            check_positive(getattr(self, f.name), f"WakeModel.{f.name}")

    @property
    def constants(self):
        """``(8,)`` of :func:`wake_kernel`: ``[1 / (2 rho A), 4 / (pi rho), B, S, r_s, depth, fade
        start, reach]``."""
        area = 4.0 * math.pi * self.rotor_radius ** 2
        return np.array([1.0 / (2.0 * self.air_density * area), 4.0 / (math.pi * self.air_density),
                         self.jet_constant, self.spreading_rate, math.sqrt(2.0) * self.rotor_radius, self.depth,
                         (1.0 - FADE) * self.depth, REACH])


@kernel()
def _wake_speed(thrust, depth, radial, c):
    """Downward speed (m/s) of a wake of ``thrust`` N at ``depth`` m below it and ``radial`` m
    off its axis, for the constants ``c`` of ``WakeModel.constants``."""
    if thrust <= 0.0 or depth <= 0.0 or depth >= c[5]:
        return 0.0
    half = c[4] + c[3] * depth
    if radial >= c[7] * half:
        return 0.0
    centre = min(2.0 * math.sqrt(thrust * c[0]), c[2] * math.sqrt(thrust * c[1]) / depth)
    speed = centre * math.exp(-LN2 * (radial / half) ** 2)
    if depth > c[6]:
        s = (c[5] - depth) / (c[5] - c[6])
        speed *= s * s * (3.0 - 2.0 * s)
    return speed


def wake_speeds(thrusts, depths, radial, wake):
    """:func:`_wake_speed` of arrays (broadcast), numpy."""
    c = wake.constants
    thrusts, depths, radial = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (thrusts, depths, radial)))
    half = c[4] + c[3] * depths
    inside = (thrusts > 0) & (depths > 0) & (depths < c[5]) & (radial < c[7] * half)
    d = np.where(inside, depths, 1.0)
    t = np.where(inside, thrusts, 0.0)
    centre = np.minimum(2.0 * np.sqrt(t * c[0]), c[2] * np.sqrt(t * c[1]) / d)
    speed = centre * np.exp(-LN2 * (np.where(inside, radial, 0.0) / np.where(inside, half, 1.0)) ** 2)
    s = np.clip((c[5] - d) / (c[5] - c[6]), 0.0, 1.0)
    speed = np.where(d > c[6], speed * s * s * (3.0 - 2.0 * s), speed)
    return np.where(inside, speed, 0.0)


def wake_velocities(positions, thrusts, wake):
    """``(N, 3)`` downwash air velocities (world, m/s) at ``positions`` ``(N, 3)`` of quads
    with total thrusts ``thrusts`` ``(N,)`` N (numpy; the pairs within the widest wake's reach
    from a KD-tree)."""
    c = wake.constants
    reach = c[7] * (c[4] + c[3] * c[5])
    pairs = cKDTree(positions[:, :2]).query_pairs(reach, output_type="ndarray")
    below, above = np.concatenate([pairs[:, 0], pairs[:, 1]]), np.concatenate([pairs[:, 1], pairs[:, 0]])
    delta = positions[above] - positions[below]
    speed = wake_speeds(thrusts[above], delta[:, 2], np.hypot(delta[:, 0], delta[:, 1]), wake)
    out = np.zeros(positions.shape)
    np.add.at(out[:, 2], below, -speed)
    return out


@kernel(types.void(IN2_STRIDED, IN1, IN1, OUT2))
def wake_kernel(positions, thrusts, c, out):
    """:func:`wake_velocities` over a grid of square cells as wide as the widest wake, so each
    quad looks only at the quads above it in its own and the 8 neighbouring cells."""
    n = positions.shape[0]
    cell = c[7] * (c[4] + c[3] * c[5])
    cx = np.empty(n, np.int64)
    cy = np.empty(n, np.int64)
    for i in range(n):
        cx[i] = int(math.floor(positions[i, 0] / cell))
        cy[i] = int(math.floor(positions[i, 1] / cell))
    x0, y0 = cx.min() - 1, cy.min() - 1
    stride = cy.max() - y0 + 2
    keys = (cx - x0) * stride + (cy - y0)
    order = np.argsort(keys)
    sorted_keys = keys[order]
    for i in range(n):
        total = 0.0
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                key = (cx[i] + dx - x0) * stride + (cy[i] + dy - y0)
                start = np.searchsorted(sorted_keys, key, side="left")
                stop = np.searchsorted(sorted_keys, key, side="right")
                for slot in range(start, stop):
                    j = order[slot]
                    depth = positions[j, 2] - positions[i, 2]
                    if depth <= 0.0:
                        continue
                    radial = math.hypot(positions[j, 0] - positions[i, 0], positions[j, 1] - positions[i, 1])
                    total += _wake_speed(thrusts[j], depth, radial, c)
        out[i, 0] = 0.0
        out[i, 1] = 0.0
        out[i, 2] = -total


class DownwashField(LeafSystem):
    """The downwash air velocity at every quad (module docstring).

    .. pydrake_system::

        name: DownwashField
        input_ports:
        - state
        - rotor_thrusts
        output_ports:
        - wind_velocity

    ``state`` (12N): Drake quadrotor states (world, m); ``rotor_thrusts`` (4N): Drake rotor
    inputs u (each quad's thrust ``kF sum u``, N); ``wind_velocity`` (3N): ``(N, 3)`` the wakes'
    air velocity at each quad (world frame, m/s, downward), direct feedthrough.

    Args:
        num_quads: N.
        wake: WakeModel.
        force_constant: kF, N per unit rotor input.
    """

    def __init__(self, num_quads, wake, force_constant):
        super().__init__()
        self.num_quads = n = check_num_quads(num_quads, "DownwashField")
        self.wake = wake
        self.force_constant = check_positive(force_constant, "DownwashField force_constant")
        self._constants = wake.constants
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE * n)
        self._thrust_port = self.DeclareVectorInputPort("rotor_thrusts", ROTOR_COUNT * n)
        self._wind_port = self.DeclareVectorOutputPort("wind_velocity", XYZ * n, self._calc_wind)

    def get_state_input_port(self):
        return self._state_port

    def get_rotor_thrusts_input_port(self):
        return self._thrust_port

    def get_wind_velocity_output_port(self):
        return self._wind_port

    def _calc_wind(self, context, output):
        n = self.num_quads
        positions = vector_view(self._state_port, context).reshape(n, STATE_SIZE)[:, POSITION]
        thrusts = self.force_constant * vector_view(self._thrust_port, context).reshape(n, ROTOR_COUNT).sum(axis=1)
        out = output.get_mutable_value().reshape(n, XYZ)
        if compiled.ENABLED:
            wake_kernel(positions, thrusts, self._constants, out)
        else:
            out[...] = wake_velocities(positions, thrusts, self.wake)
