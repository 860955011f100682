"""The free candidate of the safety layer: how a deviated reference re-joins its nominal.

The deviation d = x - x_nom follows ``d^(5) = -K (d - c)`` (five real poles, exact ZOH over a
tick) toward a moving target c = (q, q', 0, 0, 0): q is a virtual offset whose error
``|d_p - q|`` is capped at ``rejoin_error`` and which shrinks at ``min(q_rate |q|,
rejoin_speed)``, so a reference that was held back catches up at a bounded extra speed and
acceleration, however far behind. With d = q = 0 the free candidate IS the nominal, bit for
bit. After a contact the chain's pull and target velocity are turned tangential where they
point into the constraint (the detour), so the reference flows round a cylinder or a neighbour
instead of pushing into it; exact ties go counter-clockwise round a cylinder and keep right
for a pair.
"""

import numpy as np


def _tie_tangent(n):
    """A fixed tangent for exact ties: z x n (counter-clockwise round an obstacle; for a pair
    the two quads get opposite ones, i.e. both keep right), x x n if n is near vertical."""
    t = np.stack([-n[:, 1], n[:, 0], np.zeros(len(n))], 1)
    tx = np.stack([np.zeros(len(n)), -n[:, 2], n[:, 1]], 1)
    small = np.sqrt(np.einsum("md,md->m", t, t)) < 0.3
    t[small] = tx[small]
    return t / np.linalg.norm(t, axis=1, keepdims=True)


def _turn(vec, n, tie):
    """Where vec points into the constraint (vec . n < 0), rotate its normal part into the
    tangent plane (magnitude kept): vec_t + |vec . n| t_hat, t_hat = vec's own tangential
    sense (tie tangent when vec is (nearly) normal)."""
    dot = np.einsum("md,md->m", vec, n)
    tang = vec - dot[:, None] * n
    tn = np.sqrt(np.einsum("md,md->m", tang, tang))
    use_tie = tn <= 1e-3 * np.sqrt(np.einsum("md,md->m", vec, vec))
    t_hat = np.where(use_tie[:, None], tie, tang / np.maximum(tn, 1e-300)[:, None])
    out = tang + (-dot)[:, None] * t_hat
    return np.where((dot < 0)[:, None], out, vec)


def detour(pull, vtarget, owners, normals):
    """Apply _turn for every contact (owner quad, unit normal pointing at the quad) to the
    chain's position pull (target - p) and velocity target, contact by contact."""
    pull, vtarget = pull.copy(), vtarget.copy()
    tie = _tie_tangent(normals)
    order = np.argsort(owners, kind="stable")
    owners, normals, tie = owners[order], normals[order], tie[order]
    first = np.r_[0, np.flatnonzero(np.diff(owners)) + 1]
    rank = np.arange(len(owners)) - np.repeat(first, np.diff(np.r_[first, len(owners)]))
    for r in range(int(rank.max()) + 1 if len(rank) else 0):
        sel = rank == r
        o = owners[sel]
        pull[o] = _turn(pull[o], normals[sel], tie[sel])
        vtarget[o] = _turn(vtarget[o], normals[sel], tie[sel])
    return pull, vtarget


def free_candidate(x_prev, nom_prev, nom, memory, c):
    """``(x_free (N, 5, 3), q (N, 3))``: the free continuation of the previous output jets
    ``x_prev`` toward the nominal (``nom_prev`` at the previous tick, ``nom`` now) and the new
    virtual offsets; ``memory`` holds the offsets and the last contacts, ``c`` the
    SafetyConstants."""
    brake, h = c.brake, c.period
    q = memory["q"].copy()
    qn = np.sqrt(np.einsum("nd,nd->n", q, q))
    # q moves to 0 at min(rejoin_rate |q|, rejoin_speed); the chain's target nom + q then moves
    # at v_nom + qdot, so r = qdot is its velocity offset (a consistent pursuit)
    rate = np.where(qn > 0, np.minimum(c.q_rate, c.rejoin_speed / np.maximum(qn, 1e-300)), 0.0)
    qdot = -rate[:, None] * q
    q = q + h * qdot
    d = x_prev - nom_prev
    err = d[:, 0] - q
    en = np.sqrt(np.einsum("nd,nd->n", err, err))
    over = en > c.rejoin_error
    if over.any():
        q[over] = d[over, 0] - err[over] * (c.rejoin_error / en[over])[:, None]
    r = qdot
    owners = memory["contact_owner"]
    if owners.size:
        u = np.unique(owners)
        pull_u, vt_u = detour(q[u] - d[u, 0], nom_prev[u, 1] + r[u], np.searchsorted(u, owners),
                               memory["contact_normal"])
        q[u] = d[u, 0] + pull_u
        r[u] = vt_u - nom_prev[u, 1]
    deviated = np.any(d != 0.0, axis=(1, 2)) | np.any(q != 0.0, axis=1) | np.any(r != 0.0, axis=1)
    x_free = nom.copy()
    if deviated.any():
        # exact ZOH of d^(5) = -K (d - c), c = (q, r, 0, 0, 0) held over the tick
        dd = np.matmul(brake.phi_rejoin, d[deviated])
        forcing = brake.rejoin_gains[0] * q[deviated] + brake.rejoin_gains[1] * r[deviated]
        dd += brake.gamma_rejoin[None, :, None] * forcing[:, None, :]
        x_free[deviated] = nom[deviated] + dd
    return x_free, q
