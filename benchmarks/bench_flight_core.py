"""Flight-core timing: controller step, plant derivatives, and closed-loop real-time factor.

Run: /work/venv/bin/python benchmarks/bench_flight_core.py [--quick]

Prints microseconds per controller step (flat_to_reference + se3_control + allocate_rotors)
and per plant derivative evaluation for N = 1, 200, 1000, and the real-time factor of
FlatnessController + SwarmQuadrotorPlant under Drake's Simulator at N = 200 for
  (a) the default controller rate (discrete, 1/256 s) with the continuous plant (RK3), and
  (b) the fast path: continuous (feedthrough) controller + discrete RK4 plant at 1/256 s,
  (c) the fast path at 1/128 s.
"""

import argparse
import os
import time

import numpy as np

from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_vrb.control import ControllerGains
from drake_vrb.controller import DEFAULT_PERIOD, FlatnessController, FlatTrajectorySource, controller_step
from drake_vrb.flatness import flat_to_state_and_input
from drake_vrb.params import QuadrotorParams
from drake_vrb.plant import SwarmQuadrotorPlant, quadrotor_derivatives


def circle_jets(num_quads, radius=1.0, omega=1.5):
    """Vectorized flat jets: each quad on a horizontal circle around its own grid cell."""
    side = int(np.ceil(np.sqrt(num_quads)))
    cells = np.stack(np.unravel_index(np.arange(num_quads), (side, side)), axis=1) * 3.0
    phase = np.linspace(0, 2 * np.pi, num_quads, endpoint=False)
    k = np.arange(5)[None, :]

    def jets(t):
        angle = omega * t + phase[:, None] + k * np.pi / 2
        flat = np.zeros((num_quads, 5, 4))
        flat[:, :, 0] = radius * omega ** k * np.cos(angle)
        flat[:, :, 1] = radius * omega ** k * np.sin(angle)
        flat[:, 0, :2] += cells
        flat[:, 0, 2] = 1.0
        return flat
    return jets


def time_call(fn, min_time=0.3):
    fn()
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < min_time:
        fn()
        count += 1
    return (time.perf_counter() - start) / count


def real_time_factor(num_quads, controller_period, plant_time_step, duration):
    params = QuadrotorParams.drake_default()
    jets = circle_jets(num_quads)
    builder = DiagramBuilder()
    controller = builder.AddSystem(FlatnessController(num_quads, params, period=controller_period))
    plant = builder.AddSystem(SwarmQuadrotorPlant(num_quads, params, time_step=plant_time_step))
    source = builder.AddSystem(FlatTrajectorySource(num_quads, jets))
    builder.Connect(source.get_output_port(0), controller.get_flat_reference_input_port())
    builder.Connect(plant.get_output_port(0), controller.get_state_input_port())
    builder.Connect(controller.get_output_port(0), plant.get_input_port(0))
    simulator = Simulator(builder.Build())
    context = simulator.get_mutable_context()
    x0, _ = flat_to_state_and_input(jets(0.0), params)
    x0[:, :3] += 0.1
    plant.set_swarm_state(plant.GetMyMutableContextFromRoot(context), x0)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - start
    final = plant.swarm_state(plant.GetMyContextFromRoot(context))
    error = np.abs(final[:, :3] - jets(duration)[:, 0, :3]).max()
    return duration / wall, error


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter simulations")
    args = parser.parse_args()
    params, gains = QuadrotorParams.drake_default(), ControllerGains()
    rng = np.random.default_rng(0)
    # Machine-load indicator: the 2-core machine is shared, timings scale with this figure
    # (about 0.6 us on an idle core).
    probe = np.ones((200, 3))
    print(f"numpy (200, 3) multiply: {time_call(lambda: probe * probe) * 1e6:.2f} us "
          f"(load average {os.getloadavg()[0]:.2f})\n")
    print(f"{'N':>6} {'controller step [us]':>22} {'plant derivative [us]':>22}")
    for n in (1, 200, 1000):
        flat = circle_jets(n)(0.3)
        state, _ = flat_to_state_and_input(flat, params)
        state = state + 0.01 * rng.normal(size=state.shape)
        thrusts = np.full((n, 4), params.hover_rotor_thrust)
        t_ctrl = time_call(lambda: controller_step(flat, state, params, gains))
        t_plant = time_call(lambda: quadrotor_derivatives(state, thrusts, params))
        print(f"{n:>6} {t_ctrl * 1e6:>22.1f} {t_plant * 1e6:>22.1f}")
    duration = 1.0 if args.quick else 4.0
    print(f"\nN = 200, {duration:g} s simulated, controller period {DEFAULT_PERIOD} s (1/256):")
    rtf, err = real_time_factor(200, DEFAULT_PERIOD, None, duration)
    print(f"  (a) discrete controller + continuous plant (RK3):   real-time factor {rtf:6.2f}"
          f"  (final max tracking error {err:.2e} m)")
    rtf, err = real_time_factor(200, None, DEFAULT_PERIOD, duration)
    print(f"  (b) feedthrough controller + discrete RK4 plant:    real-time factor {rtf:6.2f}"
          f"  (final max tracking error {err:.2e} m)")
    rtf, err = real_time_factor(200, None, 2 * DEFAULT_PERIOD, duration)
    print(f"  (c) as (b) at 1/128 s:                              real-time factor {rtf:6.2f}"
          f"  (final max tracking error {err:.2e} m)")


if __name__ == "__main__":
    main()
