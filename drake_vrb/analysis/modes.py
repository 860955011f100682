"""Modes of a SwarmLinearization: eigenvalues with damping and time constants, by mode shape.

The closed loop is nearly a cascade -- stick filter -> VRB -> fields -> composer -> flight
core, with the fields coupling neighbours -- so its A matrix is block triangular up to a
permutation: the eigenvalues are those of its strongly connected blocks (scipy's
``connected_components``), each small (one quad's loop, one chain, one cluster of neighbours),
whatever N. Each eigenvalue is named by the states it participates in most (participation factors
``|v_i w_i|`` of its right and left eigenvectors, which do not depend on the states' units;
the labels' mode family: ``VRB``, ``stick filter``, ``formation`` -- each quad's deformation
relative to its slot --, ``translation``, ``attitude``) and by the quads it moves.

Repeated poles of the chains (four at the smoothing rate, three at the VRB's alpha) are
defective: their computed eigenvalues scatter by about (eps |A|)^(1/m) for multiplicity m, so
eigenvalues closer than :data:`CLUSTER` are reported as one mode with a multiplicity.
"""

import dataclasses

import numpy as np
from scipy.sparse.csgraph import connected_components

CLUSTER = 1e-3  # in z; a 4-fold pole scatters by ~(1e-16)^(1/4) = 1e-4
FAMILY_NAMES = {"VRB": "VRB (virtual dynamics)", "stick filter": "stick filter",
                "formation": "formation-relative (V0 flow + C4 smoothing)", "translation": "quad translation",
                "attitude": "quad attitude"}


@dataclasses.dataclass
class Mode:
    """One eigenvalue (or a cluster of equal ones) of the one-period map.

    Attributes:
        z: complex eigenvalue; lam: its continuous equivalent log(z) / period (1/s).
        family: mode family (FAMILY_NAMES keys, or a stage's name).
        quads: the quads its eigenvector moves (empty: none, e.g. the VRB).
        count: how many eigenvalues the cluster holds (quads x multiplicity).
    """

    z: complex
    lam: complex
    family: str
    quads: tuple
    count: int = 1

    @property
    def damping(self):
        """zeta = -Re(lam) / |lam|; None for an integrator (lam = 0), 1 for a one-step delay (z = 0)."""
        size = abs(self.lam)
        if not np.isfinite(size):
            return 1.0
        return None if size < 1e-9 else float(-self.lam.real / size)

    @property
    def time_constant(self):
        """s, -1 / Re(lam) (0 for z = 0, negative for a growing mode); None for an integrator."""
        return None if abs(self.lam.real) < 1e-9 else float(-1.0 / self.lam.real)

    @property
    def frequency(self):
        """Hz, |Im lam| / 2 pi (the oscillation of the mode; 0 for a real pole)."""
        return float(abs(self.lam.imag) / (2.0 * np.pi))


def eigen_blocks(A):
    """``list of index arrays``: the strongly connected blocks of A's sparsity graph."""
    count, labels = connected_components(A != 0, directed=True, connection="strong")
    order = np.argsort(labels, kind="stable")
    return np.split(order, np.flatnonzero(np.diff(labels[order])) + 1) if A.shape[0] else []


def eigenvalues(linearization):
    """``list of Mode`` (one per eigenvalue), block by block."""
    A, labels, period = linearization.A.tocsr(), linearization.labels, linearization.period
    out = []
    for block in eigen_blocks(A):
        values, vectors = np.linalg.eig(A[block][:, block].toarray())
        left = np.linalg.pinv(vectors)  # rows: left eigenvectors, scaled so that w_k v_k = 1
        for k, (value, vector) in enumerate(zip(values, vectors.T)):
            weight = np.abs(vector * left[k])
            families = {}
            for w, index in zip(weight, block):
                families[labels[index][0]] = families.get(labels[index][0], 0.0) + w
            family = max(families, key=families.get)
            quads = tuple(sorted({labels[index][1] for w, index in zip(weight, block)
                                  if w > 1e-6 * weight.max() and labels[index][1] >= 0}))
            lam = np.log(complex(value)) / period if value != 0 else complex(-np.inf)
            out.append(Mode(complex(value), complex(lam), family, quads))
    return out


def grouped(modes):
    """Modes of one family with equal eigenvalues (within CLUSTER) merged, sorted by family and
    decay rate (slowest first); the quads are merged too."""
    out = []
    for mode in sorted(modes, key=lambda m: (m.family, -abs(m.z), m.z.imag)):
        for other in out:
            if other.family == mode.family and abs(other.z - mode.z) < CLUSTER:
                other.count += 1
                other.quads = tuple(sorted(set(other.quads) | set(mode.quads)))
                break
        else:
            out.append(dataclasses.replace(mode))
    return sorted(out, key=lambda m: (list(FAMILY_NAMES).index(m.family) if m.family in FAMILY_NAMES else 9,
                                      -abs(m.z)))


OPERATOR_FAMILIES = ("VRB", "stick filter")


def stability(modes):
    """``{"spectral_radius", "stable", "integrators", "slowest", "least_damped"}``: the largest
    |z| apart from the operator's integrators (the VRB's position and yaw and the stick filter's
    yaw: eigenvalues exactly 1), whether every other mode is inside the unit circle, and the
    slowest and least damped of those (Modes)."""
    integrators = [m for m in modes if m.family in OPERATOR_FAMILIES and abs(m.z - 1.0) < 1e-9]
    rest = [m for m in modes if m not in integrators and np.isfinite(m.lam.real)]
    radius = max((abs(m.z) for m in rest), default=0.0)
    slowest = max(rest, key=lambda m: abs(m.z), default=None)
    damped = [m for m in rest if m.damping is not None]
    least = min(damped, key=lambda m: m.damping, default=None)
    return {"spectral_radius": float(radius), "stable": bool(radius < 1.0), "integrators": len(integrators),
            "slowest": slowest, "least_damped": least}
