"""Linear models of the swarm diagram's stages about an operating point, one period at a time.

Every stage becomes a :class:`StageModel` of deviations from its operating point over one
analysis period H (the planning period):

    dx[k+1] = A dx[k] + sum_p B[p] du_p[k]          (p: the stage's input ports)
    dy_q[k] = C[q] dx[k] + sum_p D[q, p] du_p[k]     (q: its output ports)

How each stage is linearized (``StageModel.method``):

* ``finite differences``: central differences of the stage's own periodic discrete update and
  output ports, evaluated by Drake on a clone of its context with the inputs fixed at their
  operating values (:func:`finite_difference_model`). Exact to round-off for the stages that are
  affine (the stick filter, the VRB chains); the VRB source's command rotation by its yaw is
  smooth, so its error is the differences' own (~1e-10). Any new vector-state discrete stage
  gets this model without further code.
* ``held``: a stage with abstract state whose output does not respond to small signals -- the
  formation planner (requests are events; its slot jets are a function of time of its plan) and
  operator sources; their outputs are inputs of the model, held at their operating values.
* ``identity``: the safety layer, which in free space passes the nominal reference through
  bit for bit (checked at the operating point: no quad sliding or braking).
* structured models, documented where they are built: the composer (Prop. 2, here), the vector
  fields (:mod:`drake_vrb.analysis.field_model`) and the flight core
  (:mod:`drake_vrb.analysis.flight_core`: controller and plant, by Drake's
  ``FirstOrderTaylorApproximation``).
"""

import dataclasses

import numpy as np
import scipy.sparse as sp
from pydrake.systems.framework import PortDataType

from drake_vrb.math.layouts import FLAT_OUTPUTS, FLAT_SIZE, JET_SIZE, LOCAL_JET_SIZE, VRB_EULER
from drake_vrb.safety.filter import STATUS
from drake_vrb.vrb.kinematics import euler_zyx_rotation_jet, flat_outputs, leibniz_operator

# Relative step of the central differences: truncation ~h^2 and round-off ~1e-16 / h balance
# near 1e-6 for functions whose second derivatives are of the size of their values.
RELATIVE_STEP = 1e-6


class LinearizationError(ValueError):
    """A stage cannot be linearized at this operating point; the message names it and says why."""


@dataclasses.dataclass
class StageModel:
    """One stage's linear model (module docstring). Matrices are scipy sparse (CSR).

    Attributes:
        name: the subsystem's name in the diagram.
        method: how it was linearized (module docstring).
        A: ``(n, n)``; B: ``{input port name: (n, m_p)}``; C: ``{output port name: (k_q, n)}``;
            D: ``{(output, input): (k_q, m_p)}`` (absent pairs are zero).
        x0: ``(n,)`` the operating state; drift: ``(n,)`` x0[k+1] - x0[k] (zero at an
            equilibrium; a cruising VRB's position advances).
        labels: ``(group, quad, component)`` of every state: group a mode family (e.g.
            ``"VRB"``), quad the quad's index or -1, component a readable name.
        inputs: extra inputs that are no Drake port (``{name: size}``), e.g. the field flow's
            disturbance; their B entries are keyed by these names.
        dropped: ``{description: count}`` states left out because they influence nothing
            (counters, last-sample records).
    """

    name: str
    method: str
    A: sp.csr_matrix
    B: dict
    C: dict
    D: dict
    x0: np.ndarray
    drift: np.ndarray
    labels: list
    inputs: dict = dataclasses.field(default_factory=dict)
    dropped: dict = dataclasses.field(default_factory=dict)

    @property
    def num_states(self):
        return self.A.shape[0]


def held_model(name, system):
    """A stage whose outputs are held at their operating values (no state, no response)."""
    C = {system.get_output_port(i).get_name(): sp.csr_matrix((system.get_output_port(i).size(), 0))
         for i in range(system.num_output_ports()) if _is_vector(system.get_output_port(i))}
    return StageModel(name, "held", sp.csr_matrix((0, 0)), {}, C, {}, np.zeros(0), np.zeros(0), [])


def _is_vector(port):
    return port.get_data_type() == PortDataType.kVectorValued


def _central(f, x0, steps):
    """Columns ``(f(x0 + h_j e_j) - f(x0 - h_j e_j)) / 2 h_j`` as a dense array."""
    columns = []
    for j, h in enumerate(steps):
        x = x0.copy()
        x[j] = x0[j] + h
        plus = f(x)
        x[j] = x0[j] - h
        columns.append((plus - f(x)) / (2.0 * h))
    return np.column_stack(columns) if columns else np.zeros((f(x0).size, 0))


def steps_for(values):
    """Central-difference steps for ``values``: RELATIVE_STEP scaled by each magnitude (at least 1)."""
    return RELATIVE_STEP * np.maximum(1.0, np.abs(values))


def finite_difference_model(name, system, root_context, period, group_labels=None):
    """Central differences of a LeafSystem's periodic discrete update and vector outputs.

    The stage's context is cloned from ``root_context`` with every connected input fixed at its
    operating value (unconnected optional inputs stay unconnected, keeping their meaning). The
    update must be the stage's unique periodic discrete update at ``period`` s.

    ``group_labels``: ``{discrete state group: mode family}`` for the labels (default: the
    stage's name). Raises LinearizationError for abstract or continuous state or another period.
    """
    operating = system.GetMyContextFromRoot(root_context)
    context = system.CreateDefaultContext()
    context.SetTimeStateAndParametersFrom(operating)
    if context.num_abstract_states() or context.num_continuous_states():
        kind = "abstract" if context.num_abstract_states() else "continuous"
        raise LinearizationError(f"stage '{name}': it has {kind} state and no linear model; give it one in "
                                 f"drake_vrb.analysis")
    groups = context.num_discrete_state_groups()
    if groups:
        attribute = system.GetUniquePeriodicDiscreteUpdateAttribute()
        if attribute is None or abs(attribute.period_sec() - period) > 1e-12 * period:
            raise LinearizationError(f"stage '{name}': its discrete update does not run once every analysis "
                                     f"period ({period:g} s); give it a linear model in drake_vrb.analysis")
    sizes = [context.get_discrete_state(g).size() for g in range(groups)]
    splits = np.cumsum(sizes)[:-1]
    inputs = []
    for i in range(system.num_input_ports()):
        port = system.get_input_port(i)
        if _is_vector(port) and port.HasValue(operating):
            value = np.array(port.Eval(operating), dtype=float)
            port.FixValue(context, value)
            inputs.append((port, value))
    outputs = [system.get_output_port(i) for i in range(system.num_output_ports())
               if _is_vector(system.get_output_port(i))]
    x0 = np.concatenate([np.array(context.get_discrete_state(g).value()) for g in range(groups)] + [np.zeros(0)])

    def set_state(x):
        for g, part in enumerate(np.split(x, splits) if groups else []):
            context.SetDiscreteState(g, part)

    def evaluate(x, which=None, value=None):
        set_state(x)
        if which is not None:
            which.FixValue(context, value)
        update = system.EvalUniquePeriodicDiscreteUpdate(context) if groups else None
        out = [np.concatenate([np.array(update.get_vector(g).value()) for g in range(groups)])] if groups else []
        out += [np.array(port.Eval(context), dtype=float) for port in outputs]
        return np.concatenate(out + [np.zeros(0)])

    n = x0.size
    base = evaluate(x0)
    jacobian_x = _central(evaluate, x0, steps_for(x0))
    B, C, D = {}, {}, {}
    rows = np.cumsum([n] + [port.size() for port in outputs])[:-1]
    for port, value in inputs:
        jacobian_u = _central(lambda u, port=port: evaluate(x0, port, u), value, steps_for(value))
        port.FixValue(context, value)
        parts = np.split(jacobian_u, rows)
        if groups:
            B[port.get_name()] = sp.csr_matrix(parts[0])
        for out, part in zip(outputs, parts[1 if groups else 0:]):
            if np.any(part):
                D[(out.get_name(), port.get_name())] = sp.csr_matrix(part)
    set_state(x0)
    parts = np.split(jacobian_x, rows)
    for out, part in zip(outputs, parts[1 if groups else 0:]):
        C[out.get_name()] = sp.csr_matrix(part)
    group_labels = group_labels or {}
    labels = [(group_labels.get(g, name), -1, f"{name}[{g}][{k}]") for g in range(groups) for k in range(sizes[g])]
    A = sp.csr_matrix(parts[0]) if groups else sp.csr_matrix((0, 0))
    drift = base[:n] - x0
    return StageModel(name, "finite differences", A, B, C, D, x0, drift, labels)


def safety_model(name, system, root_context):
    """The safety layer as the identity: in free space its reference IS the nominal (bit for
    bit). Raises LinearizationError when it intervenes at the operating point."""
    context = system.GetMyContextFromRoot(root_context)
    status = system.get_safety_status_output_port().Eval(context)
    sliding, braking = int(status[STATUS["sliding"]]), int(status[STATUS["braking"]])
    nominal = system.get_nominal_reference_input_port().Eval(context)
    flat = system.get_flat_reference_output_port().Eval(context)
    if sliding or braking or not np.array_equal(nominal, flat):
        raise LinearizationError(
            f"stage '{name}': the safety layer intervenes at this operating point ({sliding} quads sliding, "
            f"{braking} braking, references up to {status[STATUS['deviation']]:.3g} m off the nominal, re-joining "
            f"it); the analysis takes it as the identity, which holds in free space only -- choose a time where it "
            f"does not act (summary.json's safety figures and safety.png of a simulation show when)")
    size = FLAT_SIZE * system.num_quads
    return StageModel(name, "identity", sp.csr_matrix((0, 0)), {},
                      {"flat_reference": sp.csr_matrix((size, 0)), "speed_scale": sp.csr_matrix((1, 0))},
                      {("flat_reference", "nominal_reference"): sp.identity(size, format="csr")},
                      np.zeros(0), np.zeros(0), [])


def composer_jacobians(vrb, local):
    """Jacobians of the composer's ``flat_reference`` (20N) at the VRB jet ``vrb`` ``(2, 5, 3)``
    and local jets ``local`` ``(N, 5, 3)``.

    Prop. 2 is linear in the local jets: ``p_WQ^(k) = p_WV^(k) + sum_m C(k, m) R^(k-m) r^(m)``, so
    d flat / d local is the Leibniz operator of the VRB attitude jet (``leibniz_operator``, 15 x
    15) on the x, y, z rows of every quad, block diagonal. Its dependence on the VRB jet (position
    rows: the identity; attitude: R and its derivatives) is taken by central differences of
    ``flat_outputs``. Returns ``(d flat / d local (20N, 15N), d flat / d vrb (20N, 30))``.
    """
    n = local.shape[0]
    operator = leibniz_operator(euler_zyx_rotation_jet(vrb[VRB_EULER]))  # rows (k, a), columns (m, b)
    block = np.zeros((FLAT_SIZE, LOCAL_JET_SIZE))
    rows = (FLAT_OUTPUTS * np.arange(JET_SIZE)[:, None] + np.arange(3)).reshape(-1)  # flat index of (k, a)
    block[rows] = operator
    local_jacobian = sp.kron(sp.identity(n, format="csr"), sp.csr_matrix(block), format="csr")
    flat0 = vrb.reshape(-1)
    vrb_jacobian = _central(lambda v: flat_outputs(v.reshape(2, JET_SIZE, 3), local).reshape(-1), flat0,
                            steps_for(flat0))
    return local_jacobian, sp.csr_matrix(vrb_jacobian)


def composer_model(name, system, root_context):
    """The VrbComposer by :func:`composer_jacobians` (no state, direct feedthrough)."""
    context = system.GetMyContextFromRoot(root_context)
    vrb = np.array(system.get_vrb_jet_input_port().Eval(context)).reshape(2, JET_SIZE, 3)
    local = np.array(system.get_local_reference_input_port().Eval(context)).reshape(-1, JET_SIZE, 3)
    local_jacobian, vrb_jacobian = composer_jacobians(vrb, local)
    size = FLAT_SIZE * system.num_quads
    return StageModel(name, "Prop. 2 (Leibniz operator) + differences in the VRB jet", sp.csr_matrix((0, 0)), {},
                      {"flat_reference": sp.csr_matrix((size, 0))},
                      {("flat_reference", "local_reference"): local_jacobian,
                       ("flat_reference", "vrb_jet"): vrb_jacobian},
                      np.zeros(0), np.zeros(0), [])
