"""V1 at the flight volume's planes: the teleoperated VRB slows and stops before the ground,
the ceiling and the fence walls, and slides along them.

A cylinder's V1 (eq. 2-3) is a push the operator can overcome, because the formation can part
round a post; it cannot part round the ground. So at a half-space ``{m . p >= b}`` of the
volume the VRB's own dynamics are certified instead: with zero command from any state, each
axis of the VRB chain (:func:`drake_vrb.vrb.sources.vrb_chain`) comes to rest along a known
path, linear in the state. Every tick the component of the commanded velocity along m is
raised just enough that this zero-command future of the next state keeps

    m . p_v(t) >= b + extent(m) + standoff      for all t >= 0,

``extent(m)`` being how far any slot of any formation reaches beyond the VRB origin towards the
plane at any yaw (the VRB may turn), and ``standoff`` the fields' ``boundary_cutoff``, so the
formation stops undeformed where V2 of the boundary is still zero. A zero command keeps the
condition (the zero-command future of the next state is the tail of this one's), so there is
always a command that meets it; the stick's own command passes untouched while it does, and the
tangential part always passes (the VRB slides along a wall). The future is checked on a grid
of ``1 / (16 max(a, alpha))`` s over ``15 / min(a, alpha)`` s plus its final rest value; the
VRB is virtual, the quads' own safety comes from the safety layer.
"""

import numpy as np
import scipy.linalg


def formation_extent(normal, slots):
    """m: the most any slot ``(M, 3)`` (VRB frame) reaches beyond the VRB origin towards a plane
    with the unit outward ``normal`` (into free space), over every yaw of the VRB."""
    normal = np.asarray(normal, float)
    slots = np.asarray(slots, float).reshape(-1, 3)
    if not len(slots):
        return 0.0
    horizontal = np.hypot(normal[0], normal[1])
    return float(np.max(horizontal * np.hypot(slots[:, 0], slots[:, 1]) - normal[2] * slots[:, 2]))


class BoundaryLimiter:
    """The limiter of the module docstring for one VRB chain.

    Args:
        half_spaces: ``[(normal (3,), offset)]``, free where ``normal . p >= offset`` (world, m).
        slots: ``(M, 3)`` every slot of every formation (VRB frame, m).
        standoff: m kept between the formation's slots and each plane.
        F: ``(5, 5)`` the chain of one axis on [p, v, a, j, s] (input: velocity command).
        phi, gamma: ``(5, 5)``, ``(5,)`` its exact one-tick step.
        rates: ``(slowest, fastest)`` 1/s, of the chain's stable poles.
    """

    def __init__(self, half_spaces, slots, standoff, F, phi, gamma, rates):
        self.normals = np.array([n for n, _ in half_spaces], float).reshape(-1, 3)
        self.limits = np.array([b + formation_extent(n, slots) + standoff for n, b in half_spaces], float)
        slowest, fastest = rates
        dt = 1.0 / (16.0 * fastest)
        times = np.append(np.arange(0.0, 15.0 / slowest, dt), 60.0 / slowest)
        position_rows = np.array([scipy.linalg.expm(F * t)[0] for t in times])   # p(t) = row . state
        self._from_state = position_rows @ phi       # future positions of the next state, zero input
        self._from_command = position_rows @ gamma   # ... per unit of command held this tick

    def __len__(self):
        return len(self.limits)

    def lowest_command(self, chains, k):
        """The least command along plane k's normal that keeps its condition (-inf: any), from
        the chain states ``chains`` ``(5, 3)`` ([p, v, a, j, s] x [x, y, z])."""
        along = chains @ self.normals[k]                       # (5,) the chain along the normal
        free = self._from_state @ along - self.limits[k]       # zero command: >= 0 everywhere?
        gain = self._from_command
        needs = gain > 1e-12 * gain.max()
        if np.all(free >= 0):
            return float(np.max(-free[needs] / gain[needs]))   # <= 0: a slower approach still holds
        # already too close (a start inside the limit): never approach further
        return 0.0

    def limit(self, chains, command):
        """``(command (3,), removed m/s)``: the velocity command ``command`` (world, m/s) raised
        along the normals of the planes whose condition it would break."""
        command = np.array(command, float)
        original = command.copy()
        for _ in range(8):      # cyclic projections onto the half-lines (several planes: a corner)
            moved = False
            for k in range(len(self.limits)):
                low = self.lowest_command(chains, k)
                along = command @ self.normals[k]
                if along < low:
                    command += (low - along) * self.normals[k]
                    moved = True
            if not moved:
                break
        return command, float(np.linalg.norm(command - original))

    def clearances(self, p_WV):
        """m: how far the VRB origin is past each plane's limit (>= 0 while kept)."""
        return self.normals @ np.asarray(p_WV, float) - self.limits
