"""How a disturbance spreads through V3: lines and lattices of N quads, packed at a spacing.

The quads' references feel each other only through V3, which is exactly zero beyond
``swarm_cutoff``; the plants never feed back into the references (the fields read reference
positions, not measured ones), so a force on one quad moves no other quad at all. What can
spread is a deformation of the references: a velocity ``w`` added to quad 0's field flow (an
obstacle's push, say) moves its neighbours when they sit inside the cut-off. For a line (quad 0
at one end) and a square lattice (quad 0 at a corner) at spacing s, this module

1. finds the rest state of the deformation chains (packed inside the cut-off, V3 pushes the
   formation apart until V0 holds it: the chains are stepped until they stop), with the field
   the stage's own ``fields`` method takes at the flow (the paper's V3; at rest the smoothed
   reference coincides with the flow, where the stage's one-sided magnitude has a corner, and
   the flow's side is the one a push meets first),
2. linearizes them there (:func:`drake_vrb.analysis.field_model.field_jacobians`), and
3. measures the peak gain (over frequency, largest singular value) from ``w`` (m/s) to each
   quad's deformation (m), as N grows.

String stability in the sense of Swaroop and Hedrick (TAC 1996) asks that the gains stay bounded
uniformly in N; here the gain ratio of the farthest quad to quad 0 and the largest gain to any
other quad are reported per N (Tanner, Pappas and Kumar's leader-to-formation gain, T-RO 2004,
with quad 0 as the leader). The packed formation also limits the planning rate: the chains are
sampled every planning period with V3's stiffness fed back, and the largest period with every
eigenvalue inside the unit circle is reported.
"""

import numpy as np
import scipy.sparse as sp

from drake_vrb.analysis.field_model import chain_matrices, field_jacobians
from drake_vrb.analysis.frequency import frequency_grid
from drake_vrb.fields.field_system import VectorFieldSystem, reference_chain
from drake_vrb.math.layouts import JET_SIZE
from drake_vrb.math.linear_chains import zoh_discretize

REST_TOLERANCE = 1e-12  # m per step: the chains count as at rest
MAX_REST_STEPS = 40000


def line(n, spacing):
    """``(n, 3)`` slots along the VRB x axis, quad 0 at the end."""
    return np.c_[spacing * np.arange(n), np.zeros(n), np.zeros(n)]


def lattice(side, spacing):
    """``(side^2, 3)`` slots of a square lattice in the VRB xy plane, quad 0 at a corner."""
    i, j = np.meshgrid(np.arange(side), np.arange(side), indexing="ij")
    return np.c_[spacing * i.ravel(), spacing * j.ravel(), np.zeros(side * side)]


def flow_step(system, chain, slots, disturbance=None, matrices=None):
    """One exact step of the chains ``(N, 5, 3)`` with V2 + V3 taken at the flow (module
    docstring) plus a flow ``disturbance`` ``(N, 3)`` (m/s) or None; the VRB at rest.
    ``matrices``: ``chain_matrices(system)``, if at hand."""
    phi, gamma, _ = chain_matrices(system) if matrices is None else matrices
    field = system.fields(slots, chain[:, 0], np.zeros((2, JET_SIZE, 3)), None, np.zeros_like(slots))
    if disturbance is not None:
        field = field + disturbance
    n = slots.shape[0]
    return (chain.reshape(n, 15) @ phi.T + field @ gamma.T).reshape(chain.shape)


def rest_state(system, slots):
    """``(chain (N, 5, 3), steps)``: the chains stepped from zero (:func:`flow_step`) until they
    move less than REST_TOLERANCE per step, or ``(None, steps)`` if they do not within
    MAX_REST_STEPS."""
    chain = np.zeros((slots.shape[0], JET_SIZE, 3))
    matrices = chain_matrices(system)
    for step in range(MAX_REST_STEPS):
        new = flow_step(system, chain, slots, matrices=matrices)
        if np.abs(new - chain).max() < REST_TOLERANCE:
            return new, step
        chain = new
    return None, MAX_REST_STEPS


def packed_model(system, slots, chain):
    """``(A (15N, 15N), Gamma (15N, 3N), E (3N, 15N), jacobian)``: the chains linearized at
    ``chain``; E picks every quad's deformation e (m)."""
    n = slots.shape[0]
    vrb = np.zeros((2, JET_SIZE, 3))
    jacobians, _, _ = field_jacobians(system, slots, np.zeros_like(slots), chain[:, 0], None, vrb)
    phi, gamma, _ = chain_matrices(system)
    eye = sp.identity(n, format="csr")
    pick = [sp.kron(eye, sp.csr_matrix(np.eye(15)[3 * k:3 * k + 3]), format="csr") for k in (0, 1)]
    Gamma = sp.kron(eye, sp.csr_matrix(gamma), format="csr")
    coupling = jacobians["z"] @ pick[0] + jacobians["e"] @ pick[1]
    A = (sp.kron(eye, sp.csr_matrix(phi)) + Gamma @ coupling).tocsr()
    return A, Gamma, pick[1], coupling


def largest_stable_period(params, coupling, n, upper=1.0):
    """s: the largest planning period with the chains and the fixed V3 feedback ``coupling``
    (3N x 15N, m/s per m) stable, by bisection below ``upper``; ``upper`` if that is stable."""
    F, G, _ = reference_chain(params.formation_gain, params.smoothing_rate)
    eye = sp.identity(n, format="csr")

    def stable(period):
        phi, gamma = zoh_discretize(F, G, period)
        A = (sp.kron(eye, sp.csr_matrix(np.kron(phi, np.eye(3))))
             + sp.kron(eye, sp.csr_matrix(np.kron(gamma, np.eye(3)))) @ coupling).toarray()
        return np.abs(np.linalg.eigvals(A)).max() < 1.0

    if stable(upper):
        return upper
    low, high = 1e-4, upper
    while high - low > 1e-3 * low:
        middle = 0.5 * (low + high)
        low, high = (middle, high) if stable(middle) else (low, middle)
    return low


def spread(system, slots, source=0, points=40, period_limit=True):
    """The spread of a flow disturbance at quad ``source`` through the packed formation
    ``slots`` (module docstring). Returns a dict: ``stable``, ``spectral_radius``,
    ``rest_steps``, ``max_push`` (m, the rest deformation), ``coupled_quads``, and when stable
    ``gains`` (N,) peak gain to each quad's deformation (m per m/s) and ``period_limit`` (s, if
    asked); or ``{"settles": False}`` when the packed formation finds no rest."""
    n = slots.shape[0]
    chain, steps = rest_state(system, slots)
    if chain is None:
        return {"settles": False}
    A, Gamma, pick_e, coupling = packed_model(system, slots, chain)
    radius = float(np.abs(np.linalg.eigvals(A.toarray())).max())
    coupled = int(np.count_nonzero(np.abs(coupling).sum(axis=1))) // 3
    out = {"settles": True, "stable": radius < 1.0, "spectral_radius": radius, "rest_steps": int(steps),
           "max_push": float(np.linalg.norm(chain[:, 1], axis=1).max()), "coupled_quads": coupled}
    if radius >= 1.0:  # a rest that the symmetric start reaches but any asymmetry leaves (buckling)
        return out
    B = Gamma[:, 3 * source:3 * source + 3].toarray().astype(complex)
    identity = sp.identity(A.shape[0], format="csc")
    gains = np.zeros(n)
    for omega in np.r_[0.0, frequency_grid(system.period, low=0.05, points=points)]:
        z = np.exp(1j * omega * system.period)
        x = sp.linalg.spsolve((z * identity - A).tocsc(), B)
        e = (pick_e @ x).reshape(n, 3, 3)
        gains = np.maximum(gains, np.linalg.svd(e, compute_uv=False)[:, 0])
    out.update(gains=gains, period_limit=largest_stable_period(system.params, coupling, n) if period_limit else None)
    return out


def study(params, period, spacings, line_sizes=(2, 4, 8, 16, 32), lattice_sides=(2, 3, 4, 5)):
    """The spread for lines of ``line_sizes`` and lattices of ``lattice_sides``^2 quads at each
    of ``spacings`` (m): a list of rows ``{"shape", "spacing", "num_quads", "settles", "stable",
    "spectral_radius", "max_push", "coupled_quads", "self_gain", "far_gain",
    "largest_other_gain", "gains", "period_limit"}`` (the gains when stable, the planning-period
    limit for the largest size of each shape)."""
    rows = []
    for spacing in spacings:
        for shape, sizes, make in (("line", line_sizes, line), ("lattice", lattice_sides, lattice)):
            for size in sizes:
                slots = make(size, spacing)
                n = slots.shape[0]
                result = spread(VectorFieldSystem(n, None, params, period), slots, period_limit=size == sizes[-1])
                gains = result.pop("gains", None)
                row = {"shape": shape, "spacing": float(spacing), "num_quads": n, **result}
                if gains is not None:
                    row.update(self_gain=float(gains[0]), far_gain=float(gains[-1]),
                               largest_other_gain=float(gains[1:].max(initial=0.0)), gains=gains.tolist())
                rows.append(row)
    return rows
