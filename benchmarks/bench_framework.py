"""What Drake's systems framework costs a stage of the swarm pipeline, apart from its own math.

A stage of ``build_swarm_diagram`` is a LeafSystem with a periodic discrete update (a Python
callback), a state of a few numbers per quad and a vector output port that the next stage reads
as a view (``drake_vrb.math.ports.vector_view``). This times such a stage doing no work -- its
update writes back its state, its output copies the state out, a reader views it -- for state
sizes of the swarm's vectors (15 N local jets, 20 N flat outputs, 12 N states), i.e. the most a
fused pass could save per stage it fuses. Compare with the stages' own times per step that
``bench_swarm.py`` prints.

Run:  python benchmarks/bench_framework.py [--sizes 200 1000 5000 10000] [--stages 8]
"""

import argparse
import time

import numpy as np
from bench_swarm import load, machine
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from drake_vrb.math.ports import vector_view

PERIOD = 1.0 / 64.0


class IdleStage(LeafSystem):
    """A stage with ``size`` numbers of discrete state, updated every PERIOD to itself, and an
    output port of them."""

    def __init__(self, size):
        super().__init__()
        self._state = self.DeclareDiscreteState(np.zeros(size))
        self.DeclarePeriodicDiscreteUpdateEvent(PERIOD, 0.0, self._update)
        self.DeclareVectorOutputPort("out", size, self._calc,
                                     prerequisites_of_calc={self.discrete_state_ticket(self._state)})

    def _update(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._state).set_value(context.get_discrete_state(self._state).get_value())

    def _calc(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state).get_value())


class Reader(LeafSystem):
    """Views its input every PERIOD, as the next stage of the pipeline does."""

    def __init__(self, size):
        super().__init__()
        self._input = self.DeclareVectorInputPort("in", size)
        self.DeclarePeriodicPublishEvent(PERIOD, 0.0, self._read)

    def _read(self, context):
        vector_view(self._input, context)


def cost_per_stage(size, stages, seconds=10.0):
    """Wall microseconds per tick and stage of ``stages`` idle stages of ``size`` numbers."""
    builder = DiagramBuilder()
    for _ in range(stages):
        stage, reader = builder.AddSystem(IdleStage(size)), builder.AddSystem(Reader(size))
        builder.Connect(stage.get_output_port(0), reader.get_input_port(0))
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    simulator.AdvanceTo(0.25)
    start = time.perf_counter()
    simulator.AdvanceTo(0.25 + seconds)
    return 1e6 * (time.perf_counter() - start) / (seconds / PERIOD) / stages


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[200, 1000, 5000, 10000], help="swarm sizes N")
    parser.add_argument("--stages", type=int, default=8, help="idle stages in the diagram")
    args = parser.parse_args(argv)
    print(f"{machine()}; {load()}")
    print(f"{'N':>6}  " + "  ".join(f"{name:>22}" for name in ("12 N (state) us/stage", "15 N (jets) us/stage",
                                                                "20 N (flat) us/stage")))
    for n in args.sizes:
        print(f"{n:>6}  " + "  ".join(f"{cost_per_stage(width * n, args.stages):>22.1f}" for width in (12, 15, 20)))
    print(load())


if __name__ == "__main__":
    main()
