"""Linear model of the VectorFieldSystem: the deformation chains and the Jacobian of V2 + V3.

Per quad and coordinate the chain state ``[z, e, e', e'', e''']`` steps exactly as the stage
does (``chain[k+1] = Phi chain[k] + Gamma field[k]``, ``reference_chain`` discretised with a
zero-order hold), so the only linearization is that of the fields V2 + V3 with respect to the
flow ``z``, the smoothed reference ``e``, the slot positions and velocities and the VRB jet.
Those are central differences of the stage's own ``fields`` method, made sparse with the
formation's structure: quad i's field depends only on its own variables and those of its
neighbours (the pairs within V3's cut-off, in the flow or the smoothed reference), so all quads
of one colour of a distance-2 colouring of the neighbour graph are perturbed at once -- in free
space one colour, about 13 in a square lattice packed inside the cut-off, whatever N.

At rest the flow and the smoothed reference coincide, where the stage's one-sided magnitude
(each pair's V3 taken at the nearer of the two distances) has a corner: central differences
take the mean of its two sides, which is exact for disturbances slower than the smoothing
(the reference then follows the flow).
"""

import numpy as np
import scipy.sparse as sp

from drake_vrb.analysis.stage_models import RELATIVE_STEP, StageModel, steps_for
from drake_vrb.fields.field_system import reference_chain
from drake_vrb.fields.fields import neighbour_pairs
from drake_vrb.math.layouts import JET_SIZE
from drake_vrb.math.linear_chains import zoh_discretize

CHAIN_NAMES = ("z", "e", "e'", "e''", "e'''")
# m beyond V3's cut-off still counted as neighbours for the colouring (the differences' steps
# are far smaller, so no pair that the field sees is missed).
NEIGHBOUR_MARGIN = 1e-3


def neighbour_sets(flow, smoothed, cutoff):
    """``list of sets``: the neighbours of each quad (pairs closer than ``cutoff`` plus a margin
    in the flow positions or in the smoothed references, both ``(N, 3)``)."""
    sets = [set() for _ in range(flow.shape[0])]
    for positions in (flow, smoothed):
        for i, j in neighbour_pairs(positions, cutoff + NEIGHBOUR_MARGIN):
            sets[i].add(int(j))
            sets[j].add(int(i))
    return sets


def distance_two_colouring(neighbours):
    """``(N,)`` colours such that no two quads within two hops share one (greedy, in index
    order): perturbing a colour at once leaves every field row touched by at most one of them."""
    n = len(neighbours)
    colours = np.full(n, -1)
    for i in range(n):
        near = set(neighbours[i])
        for j in neighbours[i]:
            near |= neighbours[j]
        taken = {colours[j] for j in near if colours[j] >= 0}
        colour = 0
        while colour in taken:
            colour += 1
        colours[i] = colour
    return colours


def field_jacobians(system, slot_positions, slot_velocities, z, e, vrb):
    """Sparse Jacobians ``(3N, 3N)`` of ``system.fields`` (V2 + V3, VRB frame, m/s) with respect
    to z, e, the slot positions and the slot velocities, and ``(3N, 30)`` with respect to the VRB
    jet, at the given ``(N, 3)`` arrays and ``(2, 5, 3)`` jet (module docstring). With ``e``
    None the fields are taken at the flow alone (the paper's V3) and the e Jacobian is zero.

    Returns ``({"z": .., "e": .., "position": .., "velocity": ..}, vrb_jacobian, colours)``.
    """
    n = slot_positions.shape[0]
    flow_only = e is None
    base = {"z": z, "e": np.zeros_like(z) if flow_only else e, "position": slot_positions,
            "velocity": slot_velocities}

    def field(values, jet=vrb):
        return system.fields(values["position"], values["z"], jet, None if flow_only else values["e"],
                             values["velocity"])

    neighbours = neighbour_sets(slot_positions + z, slot_positions + base["e"], system.params.swarm_cutoff)
    closed = [np.array(sorted(s | {i})) for i, s in enumerate(neighbours)]
    colours = distance_two_colouring(neighbours)
    jacobians = {}
    for name, value in base.items():
        if flow_only and name == "e":
            jacobians[name] = sp.csr_matrix((3 * n, 3 * n))
            continue
        h = RELATIVE_STEP * max(1.0, float(np.abs(value).max(initial=0.0)))
        rows, cols, data = [], [], []
        for colour in range(colours.max(initial=-1) + 1):
            quads = np.flatnonzero(colours == colour)
            for axis in range(3):
                plus, minus = dict(base), dict(base)
                plus[name] = value.copy()
                minus[name] = value.copy()
                plus[name][quads, axis] += h
                minus[name][quads, axis] -= h
                change = (field(plus) - field(minus)) / (2.0 * h)
                for j in quads:
                    near = closed[j]
                    block = change[near]
                    keep = block != 0.0
                    r, b = np.nonzero(keep)
                    rows.append(3 * near[r] + b)
                    cols.append(np.full(r.size, 3 * j + axis))
                    data.append(block[keep])
        jacobians[name] = sp.csr_matrix((np.concatenate(data + [np.zeros(0)]),
                                         (np.concatenate(rows + [np.zeros(0, int)]),
                                          np.concatenate(cols + [np.zeros(0, int)]))), shape=(3 * n, 3 * n))
    flat = vrb.reshape(-1)
    columns = []
    for j, h in enumerate(steps_for(flat)):
        plus, minus = flat.copy(), flat.copy()
        plus[j] += h
        minus[j] -= h
        columns.append(((field(base, plus.reshape(vrb.shape)) - field(base, minus.reshape(vrb.shape)))
                        / (2.0 * h)).reshape(-1))
    return jacobians, sp.csr_matrix(np.column_stack(columns)), colours


def chain_matrices(system):
    """Per-quad ``(Phi (15, 15), Gamma (15, 3), jet map (15, 15))`` of the stage's chain on the
    flattened ``(5, 3)`` state (entry 3 k + a: chain entry k of coordinate a): the stage's own
    ``reference_chain`` discretised as it does."""
    params = system.params
    F, G, jet_map = reference_chain(params.formation_gain, params.smoothing_rate)
    phi, gamma = zoh_discretize(F, G, system.period)
    identity = np.eye(3)
    return np.kron(phi, identity), np.kron(gamma, identity), np.kron(jet_map, identity)


def field_model(name, system, root_context):
    """StageModel of a VectorFieldSystem (module docstring). Inputs: ``slot_targets``,
    ``vrb_jet`` and ``flow_disturbance`` (3N, VRB frame, m/s: a velocity added to the field flow,
    as V2 + V3 are). The field magnitudes (an output-only record) are left out."""
    context = system.GetMyContextFromRoot(root_context)
    n = system.num_quads
    slots = np.array(system.get_slot_targets_input_port().Eval(context)).reshape(n, JET_SIZE, 3)
    vrb = np.array(system.get_vrb_jet_input_port().Eval(context)).reshape(2, JET_SIZE, 3)
    chain = np.array(context.get_discrete_state(0).value()).reshape(n, JET_SIZE, 3)
    jacobians, vrb_jacobian, colours = field_jacobians(system, slots[:, 0], slots[:, 1], chain[:, 0], chain[:, 1], vrb)
    phi, gamma, jet_map = chain_matrices(system)
    eye = sp.identity(n, format="csr")
    Phi = sp.kron(eye, sp.csr_matrix(phi), format="csr")
    Gamma = sp.kron(eye, sp.csr_matrix(gamma), format="csr")  # (15N, 3N)
    # z and e are entries 0..2 and 3..5 of each quad's 15 (chain entries 0 and 1)
    pick = {k: sp.kron(eye, sp.csr_matrix(np.eye(15)[3 * k:3 * k + 3]), format="csr") for k in (0, 1)}
    A = (Phi + Gamma @ (jacobians["z"] @ pick[0] + jacobians["e"] @ pick[1])).tocsr()
    slot_orders = {k: sp.kron(eye, sp.csr_matrix(np.eye(15)[3 * k:3 * k + 3]), format="csr") for k in (0, 1)}
    B = {"slot_targets": (Gamma @ (jacobians["position"] @ slot_orders[0]
                                   + jacobians["velocity"] @ slot_orders[1])).tocsr(),
         "vrb_jet": (Gamma @ vrb_jacobian).tocsr(),
         "flow_disturbance": Gamma}
    C = {"local_reference": sp.kron(eye, sp.csr_matrix(jet_map), format="csr")}
    D = {("local_reference", "slot_targets"): sp.identity(15 * n, format="csr")}
    x0 = chain.reshape(-1)
    new_chain, _ = system.step(chain, slots, vrb)
    labels = [("formation", i, f"{CHAIN_NAMES[k]}.{'xyz'[a]}") for i in range(n) for k in range(JET_SIZE)
              for a in range(3)]
    return StageModel(name, f"chain exact, V2 + V3 by central differences ({colours.max(initial=0) + 1} colours)",
                      A, B, C, D, x0, new_chain.reshape(-1) - x0, labels, inputs={"flow_disturbance": 3 * n},
                      dropped={f"{name}: field magnitudes": n})
