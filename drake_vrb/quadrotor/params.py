"""Physical parameters of one quadrotor (SI units), and constants derived from them."""

import dataclasses
import functools

import numpy as np

GRAVITY = 9.81  # m/s^2, the value pydrake.examples.QuadrotorPlant uses.


@dataclasses.dataclass(frozen=True)
class QuadrotorParams:
    """Rigid-body and rotor parameters in Drake's QuadrotorPlant convention.

    The plant's input per rotor is ``u`` (the "rotor thrust" command); rotor i produces thrust
    ``force_constant * u_i`` [N] along body +z and yaw moment ``moment_constant * u_i`` [N m]
    with alternating sign ("+" layout: rotor 0 on +x, 1 on +y, 2 on -x, 3 on -y).

    Attributes:
        mass: kg.
        arm_length: m, centre to rotor axis.
        inertia: (3, 3) kg m^2, body frame.
        force_constant: N per unit input (Drake's kF).
        moment_constant: N m per unit input (Drake's kM).
        max_rotor_thrust: upper bound on each rotor input ``u_i``; commands are clamped to
            ``[0, max_rotor_thrust]`` and every clamped step is counted.
        gravity: m/s^2.
    """

    mass: float = 0.775
    arm_length: float = 0.15
    inertia: tuple = ((0.0015, 0.0, 0.0), (0.0, 0.0025, 0.0), (0.0, 0.0, 0.0035))
    force_constant: float = 1.0
    moment_constant: float = 0.0245
    max_rotor_thrust: float = 4.75
    gravity: float = GRAVITY

    def __post_init__(self):
        inertia = np.asarray(self.inertia, dtype=float)
        if inertia.shape != (3, 3):
            raise ValueError(f"QuadrotorParams.inertia: expected a 3x3 matrix, got shape {inertia.shape}")
        object.__setattr__(self, "inertia", tuple(tuple(float(x) for x in row) for row in inertia))
        check_inertia(inertia)
        for name in ("mass", "arm_length", "force_constant", "moment_constant", "max_rotor_thrust", "gravity"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"QuadrotorParams.{name}: expected a positive finite number, got {value!r}")
        hover = self.mass * self.gravity / (4 * self.force_constant)
        if self.max_rotor_thrust <= hover:
            raise ValueError(
                f"QuadrotorParams.max_rotor_thrust: {self.max_rotor_thrust} cannot hover "
                f"(needs > {hover:.4g} per rotor)")

    @property
    def inertia_matrix(self):
        """(3, 3) numpy inertia matrix."""
        return np.array(self.inertia)

    @property
    def radius(self):
        """m, radius of the disc that encloses the airframe: arm plus a rotor of radius L/2.

        Clearances (quad body to obstacle surface, collisions between quads) use this value.
        """
        return 1.5 * self.arm_length

    @property
    def hover_rotor_thrust(self):
        """Per-rotor input that balances gravity."""
        return self.mass * self.gravity / (4 * self.force_constant)

    @classmethod
    def drake_default(cls):
        """The defaults of ``pydrake.examples.QuadrotorPlant()`` (m = 0.775 kg, L = 0.15 m,
        kF = 1, kM = 0.0245, I = diag(0.0015, 0.0025, 0.0035)).

        Drake models no rotor limit; ``max_rotor_thrust`` = 4.75 (thrust-to-weight 2.5) is this
        project's assumption so that saturation can be counted.
        """
        return cls()

    @classmethod
    def crazyflie(cls):
        """Crazyflie 2.x class micro quadrotor.

        Numbers from Crazyswarm2's simulator backend (and the Bitcraze Crazyflie 2.1 data):
        mass 0.034 kg, inertia diag(16.57, 16.66, 29.26) e-6 kg m^2, arm 0.046 m, torque-to-thrust
        ratio 0.006 m. Inputs are rotor thrusts in N (kF = 1), so kM = 0.006. Max thrust per
        rotor 0.15 N (about 60 g total, thrust-to-weight 1.8).
        """
        return cls(mass=0.034, arm_length=0.046,
                   inertia=((16.57e-6, 0, 0), (0, 16.66e-6, 0), (0, 0, 29.26e-6)),
                   force_constant=1.0, moment_constant=0.006, max_rotor_thrust=0.15)

    @classmethod
    def preset(cls, name):
        """``"drake_default"`` or ``"crazyflie"``."""
        presets = {"drake_default": cls.drake_default, "crazyflie": cls.crazyflie}
        if name not in presets:
            raise ValueError(f"unknown quadrotor preset {name!r}; expected one of {sorted(presets)}")
        return presets[name]()


def check_inertia(inertia):
    """ValueError unless ``inertia`` (3, 3) is a physical rotational inertia: finite,
    symmetric, positive definite, with principal moments satisfying the triangle inequality
    (each at most the sum of the other two, as for every real mass distribution)."""
    J = np.asarray(inertia, dtype=float)
    if not np.all(np.isfinite(J)):
        raise ValueError(f"QuadrotorParams.inertia: expected finite numbers, got {J.tolist()}")
    if not np.allclose(J, J.T, rtol=1e-9, atol=0.0):
        raise ValueError(f"QuadrotorParams.inertia: expected a symmetric matrix, got {J.tolist()}")
    moments = np.linalg.eigvalsh(J)
    if moments[0] <= 0:
        raise ValueError(f"QuadrotorParams.inertia: expected positive principal moments, got "
                         f"{moments.tolist()} kg m^2")
    if moments[2] > (moments[0] + moments[1]) * (1 + 1e-9):
        raise ValueError(f"QuadrotorParams.inertia: principal moments {moments.tolist()} kg m^2 violate the "
                         f"triangle inequality (the largest exceeds the sum of the other two: no mass "
                         f"distribution has them)")


def per_params_constants(compute):
    """Decorator: cache ``compute(params)`` by the identity of the (frozen) QuadrotorParams.

    ``functools.lru_cache`` would hash the dataclass on every call (~2 us, more than most
    numpy calls of the hot loops). The entry keeps a reference to ``params``, so its id
    cannot be reused while cached.
    """
    cache = {}

    @functools.wraps(compute)
    def constants(params):
        entry = cache.get(id(params))
        if entry is None or entry[0] is not params:
            if len(cache) >= 64:
                cache.clear()
            entry = cache[id(params)] = (params, compute(params))
        return entry[1]
    return constants


@per_params_constants
def torque_constants(params):
    """``(J, gyro)`` for ``tau = J w' + w x J w``: for a diagonal (principal-axes) inertia J is
    the ``(3, 1)`` column of its diagonal and gyro the column ``[Jz - Jy, Jx - Jz, Jy - Jx]``
    (``w x J w`` = gyro * w_j w_k); for a full inertia ``(J (3, 3), None)``."""
    J = params.inertia_matrix
    if np.any(J != np.diag(np.diag(J))):
        return J, None
    jx, jy, jz = np.diag(J)
    return np.diag(J)[:, None].copy(), np.array([[jz - jy], [jx - jz], [jy - jx]])
