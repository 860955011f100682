"""Linearize a sub-diagram of the swarm, named by its subsystems, where a flight has taken it.

    python examples/linearize_sub_diagram.py [--at 9.0] [--subsystems vector_fields composer]

Flies the paper's obstacle experiment (five quads past two cylinders) to a time, then
linearizes only the named stages there with `drake_vrb.analysis.assembly.linearize_swarm`: the
signals that enter them from the rest of the diagram become the model's inputs. Near a
cylinder, V2 stiffens the formation-relative modes of the quads it pushes: they leave the
free-space poles -A (V0's relaxation) and -lambda (the C4 smoothing), which this prints.
"""

import argparse

import numpy as np

from drake_vrb.analysis.assembly import linearize_swarm
from drake_vrb.analysis.modes import FAMILY_NAMES, eigenvalues, grouped
from drake_vrb.analysis.operating_point import simulated_diagram
from drake_vrb.scenario import load_scenario, shipped_file


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--at", type=float, default=9.0, help="time of the flight to linearize at (s)")
    parser.add_argument("--subsystems", nargs="+", default=["vector_fields", "composer"],
                        help="the stages to model (names from build_swarm_diagram)")
    args = parser.parse_args()

    scenario = load_scenario(shipped_file("diagrams/paper_exp2_obstacles.yaml"))
    diagram, context, point = simulated_diagram(scenario, args.at)
    outputs = {"flat_reference": ("composer", "flat_reference")} if "composer" in args.subsystems else None
    linear = linearize_swarm(diagram, context, scenario.config.rates.planning, outputs=outputs,
                             subsystems=args.subsystems)
    print(f"linearized {args.subsystems} at {point.description}: {linear.num_states} states")
    print(f"  how each stage was linearized: {linear.stages}")
    print(f"  inputs (signals entering the sub-diagram): {sorted(linear.B)}")
    free = {-scenario.config.fields.formation_gain, -scenario.config.fields.smoothing_rate}
    for mode in grouped(eigenvalues(linear)):
        moved = min(abs(mode.lam - pole) for pole in free) > 1e-2
        print(f"  {FAMILY_NAMES.get(mode.family, mode.family):<45} lambda {mode.lam.real:+8.3f} "
              f"{mode.lam.imag:+7.3f}j 1/s  x{mode.count:<3} quads {list(mode.quads)}"
              + ("   <- moved by the fields" if moved else ""))
    radius = np.abs(np.linalg.eigvals(linear.A.toarray())).max()
    print(f"  spectral radius {radius:.6f} ({'stable' if radius < 1 else 'NOT stable'})")


if __name__ == "__main__":
    main()
