"""Rotor and airframe aerodynamics and the rotors' motors, as RotorPy models them, in Drake's
"+" rotor layout.

RotorPy (``rotorpy/vehicles/multirotor.py``, ``Multirotor.compute_body_wrench``): with the
airspeed ``v_air = R^T (v - wind)`` in the body frame and at rotor j the local airspeed
``v_j = v_air + w x r_j``,

* thrust ``T_j = k_eta W_j^2`` along body z, plus translational lift ``k_h (v_jx^2 + v_jy^2)``;
* rotor drag ("H-force") ``H_j = -W_j diag(k_d, k_d, k_z) v_j`` at the hub (``k_z``: the
  induced-inflow term, a thrust loss in an axial flow such as a neighbour's downwash);
* flapping moment ``-k_flap W_j (v_j x e3)``; yaw moment ``dir_j k_m W_j^2``;
* parasitic drag ``D = -|v_air| diag(c_Dx, c_Dy, c_Dz) v_air`` at the centre of mass;
* body force ``sum_j (T_j e3 + H_j) + D``, moment ``sum_j r_j x (T_j e3 + H_j) + yaw + flapping``.

Motors (RotorPy's): first order ``dW/dt = (W_cmd - W) / tau_m`` with ``W_cmd`` within
``[min_speed, max_speed]``, optional Gaussian noise added to the speed after each step.

Drake's rotor input ``u`` is a thrust command (``kF u`` N per rotor); the motor model turns it
into a speed command with the vehicle's own (assumed) rotor constant,
``W_cmd = sqrt(kF u / k_eta)``, so that with nothing else modelled the thrust is exactly
``kF u`` and the yaw moment ``kM u`` (``k_m = k_eta kM / kF``). Rotors (Drake's layout): 0 on
body +x, 1 on +y, 2 on -x, 3 on -y, turning so that ``Mz = kM (u0 - u1 + u2 - u3)``.
"""

import dataclasses
import math

import numpy as np

from drake_vrb.math.checks import check_non_negative, check_positive
from drake_vrb.math.rotations import cross_last

# Yaw moment sign of each rotor (Drake: Mz = kM (u0 - u1 + u2 - u3)).
ROTOR_DIRECTIONS = np.array([1.0, -1.0, 1.0, -1.0])
# Unit arm directions of Drake's "+" layout (body frame).
ROTOR_ARMS = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def rotor_positions(arm_length):
    """``(4, 3)`` rotor hubs in the body frame (m), Drake's "+" layout."""
    return float(arm_length) * ROTOR_ARMS


@dataclasses.dataclass(frozen=True)
class Aerodynamics:
    """RotorPy's aerodynamic coefficients (module docstring); all zero (the default): none.

    Attributes:
        parasitic_drag: ``(c_Dx, c_Dy, c_Dz)`` N/(m/s)^2, body axes.
        rotor_drag: ``k_d`` N/(rad/s m/s), in-plane rotor drag.
        inflow: ``k_z`` N/(rad/s m/s), axial (induced-inflow) rotor drag.
        translational_lift: ``k_h`` N/(m/s)^2.
        flapping: ``k_flap`` N m/(rad/s m/s).
    """

    parasitic_drag: tuple = (0.0, 0.0, 0.0)
    rotor_drag: float = 0.0
    inflow: float = 0.0
    translational_lift: float = 0.0
    flapping: float = 0.0

    def __post_init__(self):
        drag = tuple(check_non_negative(float(c), "Aerodynamics.parasitic_drag") for c in self.parasitic_drag)
        if len(drag) != 3:
            raise ValueError(f"Aerodynamics.parasitic_drag: expected 3 numbers, got {self.parasitic_drag!r}")
        object.__setattr__(self, "parasitic_drag", drag)
        for name in ("rotor_drag", "inflow", "translational_lift", "flapping"):
            object.__setattr__(self, name, check_non_negative(getattr(self, name), f"Aerodynamics.{name}"))

    @property
    def enabled(self):
        """True if any coefficient is non-zero (air velocity then acts on the quad)."""
        return any(self.parasitic_drag) or any((self.rotor_drag, self.inflow, self.translational_lift,
                                                self.flapping))


@dataclasses.dataclass(frozen=True)
class Motors:
    """The rotors' motors (RotorPy's model, module docstring).

    Attributes:
        thrust_coefficient: ``k_eta`` N/(rad/s)^2 that the speed command assumes.
        time_constant: ``tau_m`` s of the first-order speed response; 0: the speed follows the
            command at once (no rotor-speed states).
        min_speed, max_speed: rad/s, the range of the speed command (``inf``: no upper limit).
        noise: rad/s, standard deviation of the Gaussian noise added to each rotor's speed after
            every plant step (as RotorPy adds it after every simulator step); needs a
            ``time_constant``.
    """

    thrust_coefficient: float = 1.0
    time_constant: float = 0.0
    min_speed: float = 0.0
    max_speed: float = math.inf
    noise: float = 0.0

    def __post_init__(self):
        check_positive(self.thrust_coefficient, "Motors.thrust_coefficient")
        for name in ("time_constant", "min_speed", "noise"):
            check_non_negative(getattr(self, name), f"Motors.{name}")
        if not self.max_speed > self.min_speed:
            raise ValueError(f"Motors.max_speed: expected above min_speed {self.min_speed}, got {self.max_speed}")
        if self.noise > 0 and self.time_constant == 0:
            raise ValueError("Motors.noise: motor noise acts on the rotor speeds, which need a time_constant > 0")

    @property
    def dynamic(self):
        """True if the rotor speeds are states (a positive time constant)."""
        return self.time_constant > 0


def command_speeds(rotor_thrusts, force_constant, motors):
    """``(N, 4)`` rotor-speed commands (rad/s) of Drake rotor inputs ``u`` ``(N, 4)``:
    ``sqrt(kF max(u, 0) / k_eta)`` within ``[min_speed, max_speed]``."""
    speeds = np.sqrt(np.maximum(rotor_thrusts, 0.0) * (force_constant / motors.thrust_coefficient))
    return np.clip(speeds, motors.min_speed, motors.max_speed)


def body_wrench(body_rates, rotor_speeds, body_airspeed, arm_length, aerodynamics, thrust_coefficients,
                moment_coefficients):
    """RotorPy's ``compute_body_wrench`` for N quads in Drake's "+" layout.

    Args:
        body_rates: ``(N, 3)`` w (rad/s, body frame).
        rotor_speeds: ``(N, 4)`` W (rad/s).
        body_airspeed: ``(N, 3)`` ``R^T (v - wind)`` (m/s, body frame).
        arm_length: m.
        aerodynamics: Aerodynamics.
        thrust_coefficients, moment_coefficients: ``(N, 4)`` each rotor's k_eta and k_m.
    Returns:
        ``(force (N, 3) N, moment (N, 3) N m)``, body frame.
    """
    r = rotor_positions(arm_length)
    squared = rotor_speeds ** 2
    thrust = thrust_coefficients * squared
    rotor_force = np.zeros(rotor_speeds.shape + (3,))
    moment = np.zeros(body_rates.shape)
    force = np.zeros(body_rates.shape)
    if aerodynamics.enabled:
        local = body_airspeed[:, None, :] + cross_last(body_rates[:, None, :], r[None])
        drag = np.array([aerodynamics.rotor_drag, aerodynamics.rotor_drag, aerodynamics.inflow])
        rotor_force = -rotor_speeds[..., None] * drag * local
        thrust = thrust + aerodynamics.translational_lift * (local[..., 0] ** 2 + local[..., 1] ** 2)
        flap = -aerodynamics.flapping * rotor_speeds[..., None] * np.stack(
            [local[..., 1], -local[..., 0], np.zeros_like(thrust)], axis=-1)
        moment = moment + flap.sum(axis=1)
        speed = np.linalg.norm(body_airspeed, axis=1, keepdims=True)
        force = force - speed * np.asarray(aerodynamics.parasitic_drag) * body_airspeed
    rotor_force[..., 2] += thrust
    force = force + rotor_force.sum(axis=1)
    moment = moment + cross_last(np.broadcast_to(r, rotor_force.shape), rotor_force).sum(axis=1)
    moment[:, 2] += (ROTOR_DIRECTIONS * moment_coefficients * squared).sum(axis=1)
    return force, moment
