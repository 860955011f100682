"""Downwash: the air a quad blows down, felt by the quads below it.

A simple model, each part from a textbook:

* **Slipstream** (momentum theory of a hovering rotor, e.g. Leishman, *Principles of Helicopter
  Aerodynamics*, 2nd ed. 2006, ch. 2): the four rotors of total disc area ``A = 4 pi r_p^2``
  carrying the quad's thrust T induce ``v_h = sqrt(T / (2 rho A))``, and the fully developed
  slipstream below moves at ``2 v_h`` with half the disc area.
* **Wake** (a turbulent round jet, Pope, *Turbulent Flows*, 2000, sec. 5.1, from Hussein et al.
  1994): the slipstream mixes into a self-similar jet whose centreline speed decays as
  ``u_c(d) = B sqrt(4 T / (pi rho)) / (d + d_0)`` at depth d (``sqrt(4 T / (pi rho))`` is
  ``U d_J`` of a jet carrying the momentum flux T), ``B = 5.8``, from a virtual origin
  ``d_0`` above the rotors chosen so that ``u_c(0) = 2 v_h`` (``d_0 = B sqrt(2 A / pi)``, the
  same for any thrust), with a Gaussian profile ``u = u_c exp(-ln 2 (r / r_half)^2)`` whose
  half-width grows as ``r_half = r_s + S d``, ``S = 0.094`` (``r_s = sqrt(2) r_p``, the
  slipstream's radius).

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
        """``(8,)`` of :func:`wake_kernel`: ``[d_0, 4 / (pi rho), B, S, r_s, depth, fade start,
        reach]``."""
        area = 4.0 * math.pi * self.rotor_radius ** 2
        return np.array([self.jet_constant * math.sqrt(2.0 * area / math.pi), 4.0 / (math.pi * self.air_density),
                         self.jet_constant, self.spreading_rate, math.sqrt(2.0) * self.rotor_radius, self.depth,
                         (1.0 - FADE) * self.depth, REACH])


def wake_speeds(thrusts, depths, radial, wake):
    """Downward speed (m/s) of wakes of ``thrusts`` N at ``depths`` m below them and ``radial``
    m off their axes (arrays, broadcast; module docstring)."""
    c = wake.constants
    thrusts, depths, radial = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (thrusts, depths, radial)))
    half = c[4] + c[3] * depths
    inside = (thrusts > 0) & (depths > 0) & (depths < c[5]) & (radial < c[7] * half)
    d = np.where(inside, depths, 1.0)
    t = np.where(inside, thrusts, 0.0)
    speed = c[2] * np.sqrt(t * c[1]) / (d + c[0]) * np.exp(-LN2 * (np.where(inside, radial, 0.0)
                                                                    / np.where(inside, half, 1.0)) ** 2)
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
    """:func:`wake_velocities` by a sweep along x: with the quads sorted by x, each looks only
    at those within the widest wake's reach in x (a window that moves along the sorted list),
    and evaluates the wake (:func:`wake_speeds`) only inside its three half-widths."""
    n = positions.shape[0]
    reach = c[7] * (c[4] + c[3] * c[5])
    order = np.argsort(positions[:, 0])
    jet = np.empty(n)
    for j in range(n):
        jet[j] = c[2] * math.sqrt(thrusts[j] * c[1]) if thrusts[j] > 0.0 else 0.0
    low = 0
    for a in range(n):
        i = order[a]
        xi, yi, zi = positions[i, 0], positions[i, 1], positions[i, 2]
        while positions[order[low], 0] < xi - reach:
            low += 1
        total = 0.0
        b = low
        while b < n and positions[order[b], 0] <= xi + reach:
            j = order[b]
            b += 1
            depth = positions[j, 2] - zi
            if depth <= 0.0 or depth >= c[5] or jet[j] == 0.0:
                continue
            dx, dy = positions[j, 0] - xi, positions[j, 1] - yi
            half = c[4] + c[3] * depth
            r2 = (dx * dx + dy * dy) / (half * half)
            if r2 >= c[7] * c[7]:
                continue
            speed = jet[j] / (depth + c[0]) * math.exp(-LN2 * r2)
            if depth > c[6]:
                s = (c[5] - depth) / (c[5] - c[6])
                speed *= s * s * (3.0 - 2.0 * s)
            total += speed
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
    air velocity at each quad (world frame, m/s, downward), sampled every ``period`` s (and at
    initialization) and held, as the wind is.

    Args:
        num_quads: N.
        wake: WakeModel.
        force_constant: kF, N per unit rotor input.
        period: s between samples.
    """

    def __init__(self, num_quads, wake, force_constant, period=1.0 / 32.0):
        super().__init__()
        self.num_quads = n = check_num_quads(num_quads, "DownwashField")
        self.wake = wake
        self.force_constant = check_positive(force_constant, "DownwashField force_constant")
        self.period = check_positive(period, "DownwashField period")
        self._constants = wake.constants
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE * n)
        self._thrust_port = self.DeclareVectorInputPort("rotor_thrusts", ROTOR_COUNT * n)
        index = self.DeclareDiscreteState(XYZ * n)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self._wind_port = self.DeclareStateOutputPort("wind_velocity", index)

    def get_state_input_port(self):
        return self._state_port

    def get_rotor_thrusts_input_port(self):
        return self._thrust_port

    def get_wind_velocity_output_port(self):
        return self._wind_port

    def _update(self, context, discrete_state):
        n = self.num_quads
        positions = vector_view(self._state_port, context).reshape(n, STATE_SIZE)[:, POSITION]
        thrusts = self.force_constant * vector_view(self._thrust_port, context).reshape(n, ROTOR_COUNT).sum(axis=1)
        out = discrete_state.get_mutable_vector(0).get_mutable_value().reshape(n, XYZ)
        if compiled.ENABLED:
            wake_kernel(positions, thrusts, self._constants, out)
        else:
            out[...] = wake_velocities(positions, thrusts, self.wake)
