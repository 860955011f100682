"""Linearize the flight core at hover with Drake's Linearize and print what it says.

Closed loop: SwarmQuadrotorPlant(1) + continuous FlatnessController(1) + a constant hover flat
reference, for both vehicle presets. Open loop: the plant alone with the hover rotor input.

Run: python examples/hover_linearization.py [--yaw 0.5] [--position 0 0 1]
"""

import argparse

import numpy as np

from drake_vrb.math.layouts import DEFAULT_PERIOD
from drake_vrb.quadrotor.linearization import (
    closed_loop_eigenvalues,
    controllability,
    sampled_closed_loop_eigenvalues,
)
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.se3 import ControllerGains


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--yaw", type=float, default=0.0, help="hover yaw (rad)")
    parser.add_argument("--position", type=float, nargs=3, default=(0.0, 0.0, 1.0),
                        help="hover position x y z (m)")
    args = parser.parse_args()
    gains = ControllerGains()
    print(f"gains: kp={gains.kp} kv={gains.kv} (per unit mass), "
          f"kR={gains.kR} kw={gains.kw} (per unit inertia)")
    for preset in ("drake_default", "crazyflie"):
        params = QuadrotorParams.preset(preset)
        eigenvalues = closed_loop_eigenvalues(params, gains, args.position, args.yaw)
        eigenvalues = eigenvalues[np.argsort(eigenvalues.real)]
        rank, controllable = controllability(params, args.position, args.yaw)
        print(f"\n{preset}: mass {params.mass} kg, hover rotor input {params.hover_rotor_thrust:.4g}")
        print("  closed-loop eigenvalues (1/s):")
        for value in eigenvalues:
            print(f"    {value.real:+10.4f} {value.imag:+10.4f}j")
        print(f"  max real part {eigenvalues.real.max():+.4f} -> "
              f"{'stable' if eigenvalues.real.max() < 0 else 'NOT stable'}")
        for period in (DEFAULT_PERIOD, 1.0 / 256, 1.0 / 32, 1.0 / 16):
            z = sampled_closed_loop_eigenvalues(period, params, gains, args.position, args.yaw)
            print(f"  controller sampled at 1/{round(1 / period)} s: spectral radius "
                  f"{np.abs(z).max():.5f} ({'stable' if np.abs(z).max() < 1 else 'NOT stable'})")
        print(f"  open-loop controllability matrix rank {rank} of 12; "
              f"IsControllable: {controllable}")


if __name__ == "__main__":
    main()
