"""Flight-core timing: controller step, plant derivatives, and closed-loop real-time factor.

Run: python benchmarks/bench_flight_core.py [--quick]

Prints microseconds per controller step (flat_to_reference + se3_control + allocate_rotors),
per plant derivative evaluation and per plant RK4 step (4 derivative evaluations) for
N = 5, 200, 1000, and the real-time factor of
FlatnessController + SwarmQuadrotorPlant under Drake's Simulator at N = 200 for
  (a) the default controller rate (discrete, DEFAULT_PERIOD = 1/128 s) with the continuous
      plant (Drake's default RK3 integrator),
  (b) the fast path: continuous (feedthrough) controller + discrete RK4 plant at 1/128 s,
  (c) the fast path at 1/256 s.
"""

import argparse
import os
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_vrb.math.layouts import DEFAULT_PERIOD
from drake_vrb.quadrotor.controller import (
    FlatnessController,
    FlatTrajectorySource,
    controller_step,
)
from drake_vrb.quadrotor.flatness import flat_to_state_and_input
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import SwarmQuadrotorPlant, quadrotor_derivatives, rk4_step
from drake_vrb.quadrotor.se3 import ControllerGains


def circle_jets(num_quads, radius=1.0, omega=1.5):
    """Vectorized flat jets: each quad on a horizontal circle around its own grid cell."""
    side = int(np.ceil(np.sqrt(num_quads)))
    cells = np.stack(np.unravel_index(np.arange(num_quads), (side, side)), axis=1) * 3.0
    phase = np.linspace(0, 2 * np.pi, num_quads, endpoint=False)
    scale = radius * omega ** np.arange(5)
    # d^k/dt^k of (cos, sin)(theta) = scale_k * (cos, sin)(theta + k pi/2): signs cycle.
    cos_sign = np.array([1.0, 0.0, -1.0, 0.0, 1.0]) * scale
    sin_sign = np.array([0.0, -1.0, 0.0, 1.0, 0.0]) * scale

    def jets(t):
        c, s = np.cos(omega * t + phase)[:, None], np.sin(omega * t + phase)[:, None]
        flat = np.zeros((num_quads, 5, 4))
        flat[:, :, 0] = c * cos_sign + s * sin_sign
        flat[:, :, 1] = s * cos_sign - c * sin_sign
        flat[:, 0, :2] += cells
        flat[:, 0, 2] = 1.0
        return flat
    return jets


def time_call(fn, batches=7, batch_time=0.05):
    """Seconds per call: the fastest of several batches (the least disturbed on a shared box)."""
    fn()
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < batch_time:
        fn()
        count += 1
    best = np.inf
    for _ in range(batches):
        start = time.perf_counter()
        for _ in range(count):
            fn()
        best = min(best, (time.perf_counter() - start) / count)
    return best


def real_time_factor(num_quads, controller_period, plant_time_step, duration):
    params = QuadrotorParams.drake_default()
    jets = circle_jets(num_quads)
    builder = DiagramBuilder()
    # Fast path (continuous controller, discrete plant): count saturation at the plant step;
    # the sampler reuses the cached command, so this costs no extra controller evaluation.
    controller = builder.AddSystem(FlatnessController(
        num_quads, params, period=controller_period,
        saturation_sample_period=plant_time_step if controller_period is None else None))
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
    initial = context.Clone()
    # Best of five runs of the same simulation: the machine is shared, the minimum wall
    # time is the least disturbed measurement.
    wall = np.inf
    for _ in range(5):
        context.SetTimeStateAndParametersFrom(initial)
        simulator.Initialize()
        start = time.perf_counter()
        simulator.AdvanceTo(duration)
        wall = min(wall, time.perf_counter() - start)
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
    print(f"{'N':>6} {'controller step [us]':>22} {'plant derivative [us]':>22} "
          f"{'plant RK4 step [us]':>20}")
    for n in (5, 200, 1000):
        flat = circle_jets(n)(0.3)
        state, _ = flat_to_state_and_input(flat, params)
        state = state + 0.01 * rng.normal(size=state.shape)
        thrusts = np.full((n, 4), params.hover_rotor_thrust)
        t_ctrl = time_call(lambda: controller_step(flat, state, params, gains))
        t_plant = time_call(lambda: quadrotor_derivatives(state, thrusts, params))
        t_rk4 = time_call(lambda: rk4_step(state, thrusts, params, DEFAULT_PERIOD))
        print(f"{n:>6} {t_ctrl * 1e6:>22.1f} {t_plant * 1e6:>22.1f} {t_rk4 * 1e6:>20.1f}")
    duration = 0.5 if args.quick else 2.0
    print(f"\nN = 200, {duration:g} s simulated, controller period {DEFAULT_PERIOD} s "
          f"(1/{round(1 / DEFAULT_PERIOD)}):")
    rtf, err = real_time_factor(200, DEFAULT_PERIOD, None, duration)
    print(f"  (a) discrete controller + continuous plant (RK3):   real-time factor {rtf:6.2f}"
          f"  (final max tracking error {err:.2e} m)")
    rtf, err = real_time_factor(200, None, DEFAULT_PERIOD, duration)
    print(f"  (b) feedthrough controller + discrete RK4 plant:    real-time factor {rtf:6.2f}"
          f"  (final max tracking error {err:.2e} m)")
    rtf, err = real_time_factor(200, None, 1.0 / 256, duration)
    print(f"  (c) as (b) at 1/256 s:                              real-time factor {rtf:6.2f}"
          f"  (final max tracking error {err:.2e} m)")


if __name__ == "__main__":
    main()
