"""Real-time factor of the full swarm pipeline, headless, for several swarm sizes.

Every stage of ``build_swarm_diagram`` runs (scripted operator, joystick filter, VRB dynamics
with V1, formation planner with a formation switch, vector fields, composition, flatness
controller, vectorized plant, clearance monitor) plus the Meshcat visualizer recording the
replay, as ``drake-vrb simulate`` runs it. N = 5 and 200 fly the paper's scenarios; N = 50 and
1000 fly M -> S letter libraries generated here past the same two cylinders, with the
200-quad scenario's rates (64 Hz) and fields. "us/step" is wall time per control step of the
whole diagram.

Run:  python benchmarks/bench_swarm.py [--sizes 5 50 200 1000] [--duration 10] [--profile 200]
"""

import argparse
import cProfile
import pathlib
import pstats
import tempfile
import time

from drake_vrb.diagram import build_swarm_diagram, initialize_context
from drake_vrb.scenario import load_scenario
from drake_vrb.simulation import headless_meshcat, run_simulation

REPO = pathlib.Path(__file__).resolve().parent.parent
SHIPPED = {5: REPO / "diagrams" / "paper_exp2_obstacles.yaml", 200: REPO / "diagrams" / "paper_200_msl.yaml"}

GENERATED = """
num_quads: {n}
formations: {library}
initial_vrb: {{position: [-30.0, 0.0, 3.0], yaw: 0.0}}
obstacles:
  - {{center: [-6.0, 5.0], radius: 1.5}}
  - {{center: [14.0, -4.0], radius: 2.0}}
operator:
  interpolation: linear
  joystick: [[0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.8, 0.0, 0.0]]
  formation_requests: [{{time: 0.5, formation: S}}]
duration: 10.0
vrb_dynamics: {{e1: 6.0}}
# The 200-quad scenario's rates (and, as it, the default fields), so that N = 50, 200, 1000
# compare like for like.
rates: {{controller: 0.015625, planning: 0.015625}}
visualization: {{edges: false, period: 0.0625}}
"""

LIBRARY = """
num_quads: {n}
safety_diameter: 0.6
transformation_duration: 10.0
formations:
  - {{name: M, generator: {{kind: text, text: M, spacing: 1.0}}}}
  - {{name: S, generator: {{kind: text, text: S, spacing: 1.0}}}}
"""


def scenario_for(n, folder):
    if n in SHIPPED:
        return load_scenario(SHIPPED[n])
    library = folder / f"library_{n}.yaml"
    library.write_text(LIBRARY.format(n=n))
    path = folder / f"scenario_{n}.yaml"
    path.write_text(GENERATED.format(n=n, library=library))
    return load_scenario(path)


def profile_simulation(scenario, duration):
    """cProfile of the simulation loop alone (no output writing), top entries by own time."""
    from pydrake.systems.analysis import Simulator


    diagram = build_swarm_diagram(scenario, meshcat=headless_meshcat())
    simulator = Simulator(diagram)
    initialize_context(diagram, simulator.get_mutable_context(), scenario)
    diagram.GetSubsystemByName("visualizer").start_recording(live=False)
    simulator.Initialize()
    profiler = cProfile.Profile()
    profiler.enable()
    simulator.AdvanceTo(duration)
    profiler.disable()
    print(f"\nprofile of the simulation loop, N = {scenario.num_quads}, {duration} s simulated "
          f"(top 15 by own time):")
    pstats.Stats(profiler).sort_stats("tottime").print_stats(15)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 50, 200, 1000])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds per size")
    parser.add_argument("--profile", type=int, default=None, help="also print the profile of this size")
    args = parser.parse_args()
    print(f"{'N':>5} {'rate Hz':>7} {'sim s':>6} {'wall s':>7} {'RTF':>7} {'us/step':>8} {'collisions':>10}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = pathlib.Path(tmp)
        for n in args.sizes:
            scenario = scenario_for(n, folder)
            start = time.perf_counter()
            summary = run_simulation(scenario, folder / f"out_{n}", duration=args.duration, progress=False)
            if summary["error"]:
                raise SystemExit(f"N = {n}: the run stopped early: {summary['error']}")
            steps = summary["simulated_time"] / scenario.config.rates.controller
            print(f"{n:>5} {1 / scenario.config.rates.controller:>7.0f} {summary['simulated_time']:>6.1f} "
                  f"{summary['wall_time']:>7.2f} {summary['real_time_factor']:>7.2f} "
                  f"{1e6 * summary['wall_time'] / steps:>8.0f} "
                  f"{summary['collisions']:>10}   (incl. writing outputs: {time.perf_counter() - start:.1f} s)")
        if args.profile:
            profile_simulation(scenario_for(args.profile, folder), args.duration)

if __name__ == "__main__":
    main()
