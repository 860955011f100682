"""Linearize a swarm diagram (or a sub-diagram named by its subsystems) at an operating point.

:func:`linearize_swarm` walks the diagram's connections (Drake's ``connection_map``), gives
every stage on a path to the requested outputs a linear model (:mod:`.stage_models`, chosen by
the stage's class, so a stage added to the diagram later gets the finite-difference model of
its own update without code here) and closes the loop:

    dx[k+1] = A dx[k] + sum_w B[w] dw[k],      dy[k] = C[y] dx[k] + sum_w D[y, w] dw[k]

in deviations from the operating point, one planning period per step, with sparse matrices: the
flight core is block diagonal and the fields couple only neighbours, so 200 quads stay cheap.
Inputs ``w`` are the signals that come from outside the modelled stages: the operator's stick
(``stick``), the planner's slot jets (held: requests are events), a force on each quad
(``external_force``) and a velocity added to each quad's field flow (``flow_disturbance``), or
for a sub-diagram every signal that enters it. States that influence no output (counters,
last-sample records) are left out and counted (``dropped``).
"""

import dataclasses

import numpy as np
import scipy.sparse as sp

from drake_vrb.analysis.field_model import field_model
from drake_vrb.analysis.flight_core import flight_core_model
from drake_vrb.analysis.stage_models import (
    LinearizationError,
    composer_model,
    finite_difference_model,
    held_model,
    safety_model,
)
from drake_vrb.fields.field_system import VectorFieldSystem
from drake_vrb.formations.planner import FormationPlanner
from drake_vrb.operator_input.stick_filter import JoystickFilter
from drake_vrb.quadrotor.controller import FlatnessController
from drake_vrb.quadrotor.plant import SwarmQuadrotorPlant
from drake_vrb.safety.filter import SafetyFilter
from drake_vrb.vrb.kinematics import VrbComposer
from drake_vrb.vrb.sources import VrbTeleopSource

FLIGHT_CORE = "flight_core"
# Short names of the inputs the analyses use (the signal they name: "stage.port").
INPUT_ALIASES = {"operator.operator_command": "stick", f"{FLIGHT_CORE}.external_force": "external_force",
                 "vector_fields.flow_disturbance": "flow_disturbance"}
# Outputs of the whole-swarm analyses: name -> (subsystem, port), the first present of each.
DEFAULT_OUTPUTS = {"state": [("plant", "state")], "vrb_jet": [("vrb_source", "vrb_jet")],
                   "flat_reference": [("safety", "flat_reference"), ("composer", "flat_reference")],
                   "local_reference": [("vector_fields", "local_reference")]}
STATE_GROUPS = {JoystickFilter: {0: "stick filter"}, VrbTeleopSource: {0: "VRB"}}


@dataclasses.dataclass
class SwarmLinearization:
    """The closed loop's linear model (module docstring); matrices scipy sparse.

    Attributes:
        period: s, one step. A: ``(n, n)``. B: ``{input: (n, m)}``. C: ``{output: (k, n)}``.
        D: ``{(output, input): (k, m)}``. x0, drift: ``(n,)`` the operating state and its change
        over one step. labels: ``(group, quad, component)`` of each state (see StageModel).
        stages: ``{stage: method}``. dropped: ``{what: count}``. operating_point: set by the
        caller (an OperatingPoint) or None. num_quads: N.
    """

    period: float
    A: sp.csr_matrix
    B: dict
    C: dict
    D: dict
    x0: np.ndarray
    drift: np.ndarray
    labels: list
    stages: dict
    dropped: dict
    num_quads: int
    operating_point: object = None

    @property
    def num_states(self):
        return self.A.shape[0]

    def feedthrough(self, output, input_name):
        size = (self.C[output].shape[0], self.B[input_name].shape[1])
        return self.D.get((output, input_name), sp.csr_matrix(size))

    def simulate(self, inputs, steps):
        """Outputs ``{output: (steps, k)}`` of the deviations for inputs ``{input: (steps, m)}``
        from zero deviation (the operating point)."""
        x = np.zeros(self.num_states)
        out = {name: np.zeros((steps, C.shape[0])) for name, C in self.C.items()}
        for k in range(steps):
            w = {name: np.asarray(value[k], dtype=float) for name, value in inputs.items()}
            for name, C in self.C.items():
                out[name][k] = C @ x + sum((self.feedthrough(name, i) @ v for i, v in w.items()), np.zeros(C.shape[0]))
            x = self.A @ x + sum((self.B[i] @ v for i, v in w.items()), np.zeros(self.num_states))
        return out


def default_outputs(diagram):
    """:data:`DEFAULT_OUTPUTS` of ``diagram``: for each name, the first candidate it has."""
    out = {}
    for name, candidates in DEFAULT_OUTPUTS.items():
        present = [c for c in candidates if diagram.HasSubsystemNamed(c[0])]
        if present:
            out[name] = present[0]
    return out


def _stage_model(name, system, context, period):
    if isinstance(system, VectorFieldSystem):
        return field_model(name, system, context)
    if isinstance(system, VrbComposer):
        return composer_model(name, system, context)
    if isinstance(system, SafetyFilter):
        return safety_model(name, system, context)
    if isinstance(system, FormationPlanner) or system.num_input_ports() == 0:
        return held_model(name, system)
    return finite_difference_model(name, system, context, period, STATE_GROUPS.get(type(system)))


def _flight_core_pair(systems, names):
    controller, plant = systems.get("controller"), systems.get("plant")
    return ("controller" in names and "plant" in names and isinstance(controller, FlatnessController)
            and isinstance(plant, SwarmQuadrotorPlant) and plant.time_step is not None)


def linearize_swarm(diagram, context, period, outputs=None, subsystems=None):
    """The closed loop of ``diagram`` at ``context`` (module docstring).

    Args:
        diagram: a swarm diagram (``build_swarm_diagram``) or any Diagram of such stages.
        context: its root Context at the operating point.
        period: s, one step (the planning period; every modelled discrete stage runs at it, the
            flight core at a whole fraction of it).
        outputs: ``{name: (subsystem, output port)}``; default :data:`DEFAULT_OUTPUTS` (those present).
        subsystems: names of the stages to model (a sub-diagram); default every stage on a path to
            the outputs. Signals entering them from other stages become inputs named
            ``"stage.port"``.
    Returns:
        SwarmLinearization. Raises LinearizationError naming a stage that cannot be linearized.
    """
    systems = {s.get_name(): s for s in diagram.GetSystems()}
    outputs = default_outputs(diagram) if outputs is None else outputs
    for name, (system_name, port) in outputs.items():
        if system_name not in systems or not systems[system_name].HasOutputPort(port):
            raise LinearizationError(f"output '{name}': no subsystem '{system_name}' with an output port '{port}'")
    upstream = {(s.get_name(), s.get_input_port(i).get_name()): (src.get_name(), src.get_output_port(o).get_name())
                for (s, i), (src, o) in diagram.connection_map().items()}
    if subsystems is None:
        needed, frontier = set(), [system_name for system_name, _ in outputs.values()]
        while frontier:
            name = frontier.pop()
            if name in needed:
                continue
            needed.add(name)
            system = systems[name]
            if isinstance(system, FormationPlanner):
                continue  # held: its request input does not matter
            frontier += [upstream[(name, system.get_input_port(i).get_name())][0]
                         for i in range(system.num_input_ports())
                         if (name, system.get_input_port(i).get_name()) in upstream]
    else:
        needed = set(subsystems)
        unknown = needed - set(systems)
        if unknown:
            raise LinearizationError(f"subsystems {sorted(unknown)}: not in the diagram (it has {sorted(systems)})")
    # Ports of the original stages -> (model, port); the controller and plant are one model.
    alias = {}
    models = {}
    if _flight_core_pair(systems, needed):
        models[FLIGHT_CORE] = flight_core_model(FLIGHT_CORE, systems["controller"], systems["plant"], context, period)
        alias.update({("plant", "state"): (FLIGHT_CORE, "state"),
                      ("controller", "flat_reference"): (FLIGHT_CORE, "flat_reference"),
                      ("plant", "external_force"): (FLIGHT_CORE, "external_force")})
        needed -= {"controller", "plant"}
    for name in sorted(needed):
        models[name] = _stage_model(name, systems[name], context, period)
    source_of = {alias.get(key, key): key for key in alias}  # model port -> original port

    offsets, start = {}, 0
    for name, model in models.items():
        offsets[name] = start
        start += model.num_states
    total = start
    inputs, signals = {}, {}

    def placed(model_name, matrix):
        """``matrix`` (k, n_model) as (k, total) columns of that model's states."""
        out = sp.hstack([sp.csr_matrix((matrix.shape[0], offsets[model_name])), matrix,
                         sp.csr_matrix((matrix.shape[0], total - offsets[model_name] - matrix.shape[1]))])
        return out.tocsr()

    def exogenous(name, size):
        name = INPUT_ALIASES.get(name, name)
        inputs.setdefault(name, size)
        return sp.csr_matrix((size, total)), {name: sp.identity(size, format="csr")}

    def input_signal(model_name, port, size):
        original = source_of.get((model_name, port), (model_name, port))
        src = upstream.get(original)
        if src is not None:
            src_model, src_port = alias.get(src, src)
            if src_model in models and models[src_model].method != "held":
                return output_signal(src_model, src_port)
            return exogenous(f"{src[0]}.{src[1]}", size)
        return exogenous(f"{model_name}.{port}", size)

    def output_signal(model_name, port):
        key = (model_name, port)
        if key not in signals:
            model = models[model_name]
            if port not in model.C:
                raise LinearizationError(f"stage '{model_name}': no linear model of its output '{port}'")
            Cx, Dw = placed(model_name, model.C[port]), {}
            for (out, inp), D in model.D.items():
                if out != port:
                    continue
                in_x, in_w = input_signal(model_name, inp, D.shape[1])
                Cx = Cx + D @ in_x
                for w, matrix in in_w.items():
                    Dw[w] = Dw.get(w, 0) + D @ matrix
            signals[key] = (Cx.tocsr(), Dw)
        return signals[key]

    A = sp.block_diag([m.A for m in models.values() if m.num_states], format="csr") if total else sp.csr_matrix((0, 0))
    B = {}
    def rows(name, matrix):
        """``matrix`` (n_model, m) as rows of that model's states in (total, m)."""
        return sp.vstack([sp.csr_matrix((offsets[name], matrix.shape[1])), matrix,
                          sp.csr_matrix((total - offsets[name] - matrix.shape[0], matrix.shape[1]))]).tocsr()

    for name, model in models.items():
        for port, B_port in model.B.items():
            in_x, in_w = input_signal(name, port, B_port.shape[1])
            A = A + rows(name, B_port @ in_x)
            for w, matrix in in_w.items():
                B[w] = B.get(w, 0) + rows(name, B_port @ matrix)
    C, D = {}, {}
    for name, (system_name, port) in outputs.items():
        model_name, model_port = alias.get((system_name, port), (system_name, port))
        Cx, Dw = output_signal(model_name, model_port)
        C[name] = Cx
        D.update({(name, w): matrix.tocsr() for w, matrix in Dw.items()})
    for w, size in inputs.items():
        B.setdefault(w, sp.csr_matrix((total, size)))
    labels = [label for m in models.values() for label in m.labels]
    x0 = np.concatenate([m.x0 for m in models.values()] + [np.zeros(0)])
    drift = np.concatenate([m.drift for m in models.values()] + [np.zeros(0)])
    keep = _influential(A.tocsr(), C)
    dropped = {k: v for m in models.values() for k, v in m.dropped.items()}
    for index in np.flatnonzero(~keep):
        group = labels[index][0]
        dropped[f"{group}: states that reach no output"] = dropped.get(f"{group}: states that reach no output", 0) + 1
    index = np.flatnonzero(keep)
    n_quads = max((getattr(s, "num_quads", 0) for s in systems.values()), default=0)
    return SwarmLinearization(
        period=float(period), A=A.tocsr()[index][:, index], B={w: b.tocsr()[index] for w, b in B.items()},
        C={name: c.tocsr()[:, index] for name, c in C.items()}, D=D, x0=x0[index], drift=drift[index],
        labels=[labels[i] for i in index], stages={name: m.method for name, m in models.items()},
        dropped=dropped, num_quads=int(n_quads))


def _influential(A, C):
    """``(n,)`` bool: states with a path (through A) to a row of some output's C."""
    n = A.shape[0]
    keep = np.zeros(n, dtype=bool)
    for matrix in C.values():
        keep |= np.asarray(abs(matrix).sum(axis=0)).ravel() > 0
    magnitude = abs(A).tocsr()
    while True:  # add the states that feed a kept one, until nothing changes
        more = keep | (np.asarray(magnitude[keep].sum(axis=0)).ravel() > 0)
        if np.array_equal(more, keep):
            return keep
        keep = more
