"""What a quadrotor can fly: its thrust envelope and the control periods it is stable at.

A reference is flyable only if every acceleration it asks for is within the thrust envelope:
the flatness controller commands the total force ``m (a + g e3)`` along the body z axis, and the
rotors give at most ``4 kF u_max`` along it (and never pull), so the commanded acceleration
must satisfy ``|a + g e3| <= 4 kF u_max / m`` with ``a_z >= -g`` (the body stays upright). Those
two give the classic limits: climb ``T/m - g``, horizontal ``sqrt((T/m)^2 - g^2)`` at constant
height, tilt ``acos(g m / T)``. The sampled hover loop (plant + controller with a zero-order
hold) is stable only below a control period that
``linearization.sampled_closed_loop_eigenvalues`` reveals.
"""

import dataclasses
import math

import numpy as np

from drake_vrb.quadrotor.linearization import sampled_closed_loop_eigenvalues
from drake_vrb.quadrotor.se3 import ControllerGains


@dataclasses.dataclass(frozen=True)
class FlightEnvelope:
    """Accelerations a quadrotor can produce (m/s^2) from its rotor limits.

    Attributes:
        thrust_acceleration: total thrust / mass at full rotor command, T/m.
        gravity: g.
    """

    thrust_acceleration: float
    gravity: float

    @property
    def max_climb_acceleration(self):
        """Straight up: T/m - g."""
        return self.thrust_acceleration - self.gravity

    @property
    def max_horizontal_acceleration(self):
        """At constant height (the thrust's vertical part holds the weight)."""
        return math.sqrt(max(self.thrust_acceleration ** 2 - self.gravity ** 2, 0.0))

    @property
    def max_tilt(self):
        """rad, the largest tilt that still holds the height: acos(g / (T/m))."""
        return math.acos(min(self.gravity / self.thrust_acceleration, 1.0))

    def excess(self, acceleration):
        """How far the accelerations ``(..., 3)`` (world, z up) are outside the envelope
        (m/s^2; <= 0 inside): ``max(|a + g e3| - T/m, -g - a_z)``."""
        a = np.asarray(acceleration, dtype=float)
        force = a + np.array([0.0, 0.0, self.gravity])
        return np.maximum(np.linalg.norm(force, axis=-1) - self.thrust_acceleration, -self.gravity - a[..., 2])

    def max_along(self, direction):
        """The largest ``P`` such that both ``+P u`` and ``-P u`` (``u`` the unit vector of
        ``direction``) are inside the envelope: accelerating and braking along ``u``."""
        u = np.asarray(direction, dtype=float)
        u_z = abs(float(u[2] / np.linalg.norm(u)))
        g, thrust = self.gravity, self.thrust_acceleration
        # |P u + g e3|^2 = P^2 + 2 P g u_z + g^2 <= (T/m)^2 for the upward sign, and P u_z <= g.
        peak = -g * u_z + math.sqrt(max(g * g * u_z * u_z + thrust * thrust - g * g, 0.0))
        return min(peak, g / u_z) if u_z > 0 else peak


def flight_envelope(params):
    """The :class:`FlightEnvelope` of ``QuadrotorParams`` ``params``."""
    return FlightEnvelope(4.0 * params.force_constant * params.max_rotor_thrust / params.mass,
                          params.gravity)


def control_period_is_stable(period, params, gains=None):
    """True iff the hover loop sampled every ``period`` s has all eigenvalues inside the
    unit circle."""
    gains = ControllerGains() if gains is None else gains
    return bool(np.max(np.abs(sampled_closed_loop_eigenvalues(period, params, gains))) < 1.0)


def max_stable_control_period(params, gains=None, upper=1.0, tolerance=1e-3):
    """Where the sampled hover loop loses stability below ``upper`` (s): the largest period
    ``upper / 2^k`` that is stable (halving, as the binary-fraction rates do), then bisection up
    to the first unstable period above it (relative ``tolerance``). ``upper`` if that is stable,
    0 if nothing down to 1e-5 s is."""
    high = float(upper)
    if control_period_is_stable(high, params, gains):
        return high
    low = high / 2.0
    while not control_period_is_stable(low, params, gains):
        if low < 1e-5:
            return 0.0
        low, high = low / 2.0, low
    while high - low > tolerance * low:
        middle = 0.5 * (low + high)
        low, high = (middle, high) if control_period_is_stable(middle, params, gains) else (low, middle)
    return low
