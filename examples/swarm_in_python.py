"""Build the swarm diagram in Python, add your own logger, simulate, and look at the result.

    python examples/swarm_in_python.py [--meshcat]

Loads the paper's obstacle experiment (five quads, two cylinders), builds the diagram with
`build_swarm_diagram`, logs its exported `clearance` port next to it, flies 15 s and prints the
closest approach; with --meshcat it also shows the flight live (open the printed URL).
"""

import argparse

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_vrb.diagram import build_swarm_diagram, initialize_context
from drake_vrb.scenario import load_scenario, shipped_file


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--meshcat", action="store_true", help="show the flight in Meshcat")
    args = parser.parse_args()

    scenario = load_scenario(shipped_file("diagrams/paper_exp2_obstacles.yaml"))
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import Meshcat, MeshcatParams
        meshcat = Meshcat(MeshcatParams(host="127.0.0.1"))  # this machine only (StartMeshcat listens everywhere)
        print(f"open {meshcat.web_url()}")

    builder = DiagramBuilder()
    swarm = builder.AddNamedSystem("swarm", build_swarm_diagram(scenario, meshcat=meshcat))
    clearance_log = LogVectorOutput(swarm.GetOutputPort("clearance"), builder, 1.0 / 32.0)
    diagram = builder.Build()

    simulator = Simulator(diagram)
    initialize_context(swarm, simulator.get_mutable_context(), scenario)
    if args.meshcat:
        simulator.set_target_realtime_rate(1.0)
    simulator.AdvanceTo(15.0)

    log = clearance_log.FindLog(simulator.get_context())
    clearance, separation = log.data()
    k = int(np.argmin(clearance))
    print(f"subsystems: {[s.get_name() for s in swarm.GetSystems()]}")
    print(f"closest approach to an obstacle: {clearance[k]:.3f} m (quad body to surface) "
          f"at t = {log.sample_times()[k]:.2f} s; min separation {separation.min():.3f} m")


if __name__ == "__main__":
    main()
